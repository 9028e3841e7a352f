"""A Foxglove WebSocket client written from the protocol alone (foxglove.sdk.v1): it subscribes to the topics it is
given, decodes each message by the schema the server advertised (protobuf from the FileDescriptorSet, or JSON), and
prints what it got per topic as one JSON object once every topic has COUNT messages.

    python foxglove_client.py ws://127.0.0.1:PORT TOPIC[,TOPIC...] COUNT
"""

import asyncio
import base64
import json
import struct
import sys

import websockets
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from google.protobuf.json_format import MessageToDict

MESSAGE_DATA = 0x01


def decoder(channel):
    """A function from a message's bytes to a dict, by the channel's advertised encoding and schema."""
    if channel["encoding"] == "json":
        return lambda payload: json.loads(payload)
    if channel["encoding"] != "protobuf":
        raise ValueError(f"{channel['topic']}: encoding {channel['encoding']}")
    files = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(channel["schema"]))
    pool = descriptor_pool.DescriptorPool()
    for file in files.file:
        pool.Add(file)
    message = message_factory.GetMessageClass(pool.FindMessageTypeByName(channel["schemaName"]))
    return lambda payload: MessageToDict(message.FromString(payload), preserving_proto_field_name=True)


async def main(url, topics, count):
    got = {topic: [] for topic in topics}
    subscribed = {}
    async with websockets.connect(url, subprotocols=["foxglove.sdk.v1"], max_size=None) as ws:
        while any(len(messages) < count for messages in got.values()):
            try:
                frame = await asyncio.wait_for(ws.recv(), 20)
            except asyncio.TimeoutError:
                counts = {topic: len(messages) for topic, messages in got.items()}
                sys.exit(f"nothing for 20 s; messages so far {counts}, subscribed {[t for t, _ in subscribed.values()]}")
            if isinstance(frame, str):
                message = json.loads(frame)
                if message.get("op") != "advertise":
                    continue
                new = []
                for channel in message["channels"]:
                    if channel["topic"] in got and channel["topic"] not in [t for t, _ in subscribed.values()]:
                        subscription = len(subscribed) + 1
                        subscribed[subscription] = (channel["topic"], decoder(channel))
                        new.append({"id": subscription, "channelId": channel["id"]})
                if new:
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
            elif frame[0] == MESSAGE_DATA:
                subscription, _log_time = struct.unpack_from("<IQ", frame, 1)
                topic, decode = subscribed[subscription]
                if len(got[topic]) < count:
                    got[topic].append(decode(frame[13:]))
    print(json.dumps(got))


if __name__ == "__main__":
    asyncio.run(main(sys.argv[1], sys.argv[2].split(","), int(sys.argv[3])))
