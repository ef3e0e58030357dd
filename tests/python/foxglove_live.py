"""A client of the Foxglove WebSocket protocol (subprotocol foxglove.sdk.v1), written from the
protocol's documentation with the `websockets` package: connects to `flinch run --foxglove`,
reads the channel advertisements, subscribes to /tf and /joint_states, and decodes what arrives.

Usage: foxglove_live.py ws://HOST:PORT SECONDS. Prints one JSON object: the advertised topics and
their encodings, how many messages arrived per topic, whether every /tf message decoded as a
foxglove.FrameTransforms with the 18 joints, and the log times' order.
"""

import asyncio
import json
import struct
import sys
import time

import websockets
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms

MESSAGE_DATA = 0x01


async def main(url: str, seconds: float) -> dict:
    deadline = time.monotonic() + 20
    while True:
        try:
            ws = await websockets.connect(url, subprotocols=["foxglove.sdk.v1"], max_size=None)
            break
        except OSError:
            if time.monotonic() > deadline:
                raise
            await asyncio.sleep(0.1)
    channels, subscribed, counts = {}, {}, {}
    tf_ok, joints, times = True, set(), []
    async with ws:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                raw = await asyncio.wait_for(ws.recv(), timeout=max(0.01, end - time.monotonic()))
            except asyncio.TimeoutError:
                break
            if isinstance(raw, str):
                msg = json.loads(raw)
                if msg.get("op") == "advertise":
                    subs = []
                    for ch in msg["channels"]:
                        channels[ch["id"]] = ch
                        if ch["topic"] in ("/tf", "/joint_states"):
                            sub_id = len(subscribed) + 1
                            subscribed[sub_id] = ch
                            subs.append({"id": sub_id, "channelId": ch["id"]})
                    if subs:
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                continue
            if raw[0] != MESSAGE_DATA:
                continue
            sub_id, log_time = struct.unpack_from("<IQ", raw, 1)
            payload = raw[13:]
            ch = subscribed[sub_id]
            counts[ch["topic"]] = counts.get(ch["topic"], 0) + 1
            if ch["topic"] == "/tf":
                tf = FrameTransforms.FromString(payload)
                names = {t.child_frame_id for t in tf.transforms}
                joints |= names
                tf_ok &= len(tf.transforms) >= 18
                times.append(log_time)
            else:
                json.loads(payload)
    return {
        "topics": sorted({c["topic"]: c["encoding"] for c in channels.values()}.items()),
        "schemas": sorted({c["topic"]: c["schemaName"] for c in channels.values()}.items()),
        "counts": counts,
        "tf_ok": bool(tf_ok),
        "frames": sorted(joints),
        "tf_in_order": all(a < b for a, b in zip(times, times[1:])),
    }


if __name__ == "__main__":
    print(json.dumps(asyncio.run(main(sys.argv[1], float(sys.argv[2])))))
