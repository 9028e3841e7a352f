"""An independent client of locd's Zenoh publisher: Eclipse Zenoh's Python API and the rosbags package's ROS 2 Jazzy
type store, nothing of locd's. Two commands:

    python zenoh_client.py ros ENDPOINT NAMESPACE DOMAIN COUNT
        Connects to the router at ENDPOINT, subscribes to the five ROS 2 topics of robot NAMESPACE on the keys
        rmw_zenoh would use (<domain>/<namespace>/<topic>/<DDS type>/<RIHS01 hash>, the hashes computed by rosbags
        from its type descriptions), decodes each sample with rosbags' CDR deserializer and its attachment as
        rmw_zenoh lays it out, takes the JSON poses on locd/NAMESPACE/pose, reads the ROS graph's liveliness tokens
        and queries locd/*/marks; prints one JSON object once every topic has COUNT samples.

    python zenoh_client.py router ENDPOINT LOG
        A Zenoh router listening on ENDPOINT (it serves as zenohd) with a subscriber on locd/*/pose in the same
        process that appends one JSON line per sample to LOG: the robot, the attachment's sequence number and the
        receive time. Prints "ready" once listening, runs until killed.
"""

import json
import math
import struct
import sys
import threading
import time

import zenoh

TOPICS = {
    "odom": "nav_msgs/msg/Odometry",
    "pose": "geometry_msgs/msg/PoseWithCovarianceStamped",
    "fix": "sensor_msgs/msg/NavSatFix",
    "tf": "tf2_msgs/msg/TFMessage",
    "diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
}


def session_config(mode, **endpoints):
    config = zenoh.Config()
    config.insert_json5("mode", json.dumps(mode))
    config.insert_json5("scouting/multicast/enabled", "false")
    for key, value in endpoints.items():
        config.insert_json5(f"{key}/endpoints", json.dumps(value))
    return config


def plain(value):
    """A decoded message as JSON-able values: dataclasses as dicts, arrays as lists, NaN as null."""
    import numpy

    if hasattr(value, "__dataclass_fields__"):
        return {name: plain(getattr(value, name)) for name in value.__dataclass_fields__ if not name.startswith("__")}
    if isinstance(value, numpy.ndarray):
        return [plain(v) for v in value.tolist()]
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, numpy.generic):
        return plain(value.item())
    if isinstance(value, float) and math.isnan(value):
        return None
    return value


def attachment(sample):
    """rmw_zenoh's attachment: sequence number and source time (int64 LE), GID length (1 byte) and GID."""
    if sample.attachment is None:
        return None
    raw = sample.attachment.to_bytes()
    sequence, source_ns, gid_len = struct.unpack_from("<qqB", raw)
    gid = raw[17 : 17 + gid_len]
    return {"seq": sequence, "time_ns": source_ns, "gid": gid.hex(), "bytes": len(raw)}


def dds_name(ros_type):
    package, kind, name = ros_type.split("/")
    return f"{package}::{kind}::dds_::{name}_"


def ros(endpoint, namespace, domain, count):
    # Imported here: the router starts without them, quickly.
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    hashes = {ros_type: store.hash_rihs01(ros_type) for ros_type in TOPICS.values()}
    got = {topic: [] for topic in TOPICS}
    got["json_pose"] = []
    lock = threading.Lock()
    done = threading.Event()
    wanted = {topic: (2 if topic == "diagnostics" else count) for topic in got}

    def keep(topic, entry):
        with lock:
            if len(got[topic]) < wanted[topic]:
                got[topic].append(entry)
            if all(len(got[t]) >= wanted[t] for t in got):
                done.set()

    def on_ros(topic, ros_type):
        def handle(sample):
            message = store.deserialize_cdr(bytes(sample.payload.to_bytes()), ros_type)
            keep(topic, {"key": str(sample.key_expr), "msg": plain(message), "attachment": attachment(sample),
                         "encoding": str(sample.encoding)})
        return handle

    def on_json(sample):
        keep("json_pose", {"key": str(sample.key_expr), "payload": sample.payload.to_bytes().decode(),
                           "attachment": attachment(sample)})

    session = zenoh.open(session_config("client", connect=[endpoint]))
    subscribers = []
    for topic, ros_type in TOPICS.items():
        key = f"{domain}/{namespace}/{topic}/{dds_name(ros_type)}/{hashes[ros_type]}"
        subscribers.append(session.declare_subscriber(key, on_ros(topic, ros_type)))
    subscribers.append(session.declare_subscriber(f"locd/{namespace}/pose", on_json))
    if not done.wait(60):
        sys.exit(f"not every topic in 60 s: {({t: len(v) for t, v in got.items()})}")
    tokens = [str(reply.ok.key_expr) for reply in session.liveliness().get(f"@ros2_lv/{domain}/**", timeout=5)
              if reply.ok is not None]
    marks = []
    for reply in session.get("locd/*/marks", timeout=5):
        if reply.ok is not None:
            marks.append({"key": str(reply.ok.key_expr), "payload": reply.ok.payload.to_bytes().decode()})
        else:
            marks.append({"error": reply.err.payload.to_bytes().decode()})
    with lock:
        print(json.dumps({"hashes": hashes, "topics": got, "tokens": tokens, "marks": marks}))
    session.close()


def router(endpoint, log_path):
    session = zenoh.open(session_config("router", listen=[endpoint]))
    log = open(log_path, "a", buffering=1)
    lock = threading.Lock()

    def on_pose(sample):
        seq = attachment(sample)["seq"] if sample.attachment is not None else None
        robot = str(sample.key_expr).split("/")[1]
        line = json.dumps({"robot": robot, "seq": seq, "t": time.time()})
        with lock:
            log.write(line + "\n")

    subscriber = session.declare_subscriber("locd/*/pose", on_pose)
    print("ready", flush=True)
    try:
        while True:
            time.sleep(3600)
    finally:
        subscriber.undeclare()


if __name__ == "__main__":
    if sys.argv[1] == "ros":
        ros(sys.argv[2], sys.argv[3], int(sys.argv[4]), int(sys.argv[5]))
    elif sys.argv[1] == "router":
        router(sys.argv[2], sys.argv[3])
    else:
        sys.exit(__doc__)
