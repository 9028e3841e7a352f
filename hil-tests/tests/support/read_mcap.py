"""Reads a locd recording with the `mcap` package, as an independent reader: for every channel its topic, schema and
encodings and how many messages it has; every JSON message checked against its channel's JSON Schema; the JSON
messages themselves printed for the test to compare. Output: one JSON object on stdout."""

import json
import sys

import jsonschema
from mcap.reader import make_reader

path = sys.argv[1]
channels = {}
json_messages = {}
with open(path, "rb") as f:
    reader = make_reader(f)
    summary = reader.get_summary()
    for channel in summary.channels.values():
        schema = summary.schemas.get(channel.schema_id)
        channels[channel.topic] = {
            "message_encoding": channel.message_encoding,
            "schema_name": schema.name if schema else None,
            "schema_encoding": schema.encoding if schema else None,
            "messages": 0,
        }
    validators = {}
    for schema, channel, message in reader.iter_messages():
        entry = channels[channel.topic]
        entry["messages"] += 1
        if channel.message_encoding != "json":
            continue
        if channel.topic not in validators:
            document = json.loads(schema.data)
            jsonschema.Draft202012Validator.check_schema(document)
            validators[channel.topic] = jsonschema.Draft202012Validator(document)
        value = json.loads(message.data)
        errors = [e.message for e in validators[channel.topic].iter_errors(value)]
        if errors:
            sys.exit(f"{channel.topic} message {message.sequence} breaks its schema: {errors}: {value}")
        json_messages.setdefault(channel.topic, []).append(
            {"log_time": message.log_time, "sequence": message.sequence, "value": value}
        )
json.dump({"channels": channels, "json": json_messages}, sys.stdout)
