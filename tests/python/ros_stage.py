"""An independent ROS 2 client of a flinch stage, over Zenoh with eclipse-zenoh and rosbags.

Listens on ENDPOINT (peer mode, no multicast scouting) for SECONDS and prints one JSON object:
for every key a sample arrived on, each sample's attachment (sequence number, time, GID length)
and, for JointState and TFMessage keys, the message decoded by rosbags for ROS 2 Jazzy; and every
liveliness token seen under @ros2_lv. String messages (flinch's events) are JSON, decoded too.

    ros_stage.py ENDPOINT SECONDS [PUPPETS COMMANDS.json]

With PUPPETS and a command file (a list of [seconds, key, JSON text]), once JointState samples
of PUPPETS puppets have arrived, it puts each command's text on its key that many seconds later.
"""

import json
import sys
import threading
import time

import zenoh
from rosbags.typesys import Stores, get_typestore

endpoint, seconds = sys.argv[1], float(sys.argv[2])
puppets = int(sys.argv[3]) if len(sys.argv) > 3 else 0
commands = json.load(open(sys.argv[4])) if len(sys.argv) > 4 else []
typestore = get_typestore(Stores.ROS2_JAZZY)
lock = threading.Lock()
keys = {}
tokens = []


def attachment(att):
    if att is None:
        return None
    raw = att.to_bytes()
    if len(raw) != 33:
        return {"length": len(raw)}
    return {
        "length": 33,
        "sequence": int.from_bytes(raw[0:8], "little", signed=True),
        "time_ns": int.from_bytes(raw[8:16], "little", signed=True),
        "gid_length": raw[16],
    }


def decode(key, payload):
    if "::JointState_/" in key:
        m = typestore.deserialize_cdr(payload, "sensor_msgs/msg/JointState")
        return {
            "stamp": [m.header.stamp.sec, m.header.stamp.nanosec],
            "name": list(m.name),
            "position": [float(x) for x in m.position],
            "velocity": [float(x) for x in m.velocity],
        }
    if "::TFMessage_/" in key:
        m = typestore.deserialize_cdr(payload, "tf2_msgs/msg/TFMessage")
        return {
            "stamp": [m.transforms[0].header.stamp.sec, m.transforms[0].header.stamp.nanosec]
            if len(m.transforms)
            else None,
            "frames": [[t.header.frame_id, t.child_frame_id] for t in m.transforms],
            "first": [
                [m.transforms[0].transform.translation.x, m.transforms[0].transform.translation.y,
                 m.transforms[0].transform.translation.z],
                [m.transforms[0].transform.rotation.x, m.transforms[0].transform.rotation.y,
                 m.transforms[0].transform.rotation.z, m.transforms[0].transform.rotation.w],
            ]
            if len(m.transforms)
            else None,
        }
    if "::String_/" in key:
        m = typestore.deserialize_cdr(payload, "std_msgs/msg/String")
        return {"data": json.loads(m.data)}
    return None


def on_sample(sample):
    key = str(sample.key_expr)
    entry = {"attachment": attachment(sample.attachment)}
    try:
        entry["message"] = decode(key, sample.payload.to_bytes())
    except Exception as e:  # a sample that does not decode is reported, not fatal
        entry["error"] = repr(e)
    with lock:
        keys.setdefault(key, []).append(entry)


def on_token(sample):
    with lock:
        tokens.append([str(sample.kind), str(sample.key_expr)])


conf = zenoh.Config()
conf.insert_json5("mode", '"peer"')
conf.insert_json5("scouting/multicast/enabled", "false")
conf.insert_json5("listen/endpoints", json.dumps([endpoint]))
with zenoh.open(conf) as session:
    subscriber = session.declare_subscriber("**", on_sample)
    liveliness = session.liveliness().declare_subscriber("@ros2_lv/**", on_token, history=True)
    print("ready", flush=True)
    start = time.monotonic()
    if commands:
        def joint_keys():
            with lock:
                return sum(1 for k in keys if "::JointState_/" in k)

        while joint_keys() < puppets and time.monotonic() - start < seconds:
            time.sleep(0.01)
        t0 = time.monotonic()
        for at, key, text in commands:
            time.sleep(max(0.0, t0 + at - time.monotonic()))
            session.put(key, text.encode())
    time.sleep(max(0.0, start + seconds - time.monotonic()))
    with lock:
        out = json.dumps({"keys": keys, "tokens": tokens})
print(out)
