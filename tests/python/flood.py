"""Floods a flinch stage with hazard moves over Zenoh, as fast as RATE a second.

Listens on ENDPOINT (peer mode, no multicast scouting); once a JointState sample has arrived
(a puppet is up), adds a ball far from everything on KEY, then moves it RATE times a second
for SECONDS along a circle far from the puppets, and prints how many moves it put.

    flood.py ENDPOINT KEY RATE SECONDS
"""

import json
import math
import sys
import time

import zenoh

endpoint, key, rate, seconds = sys.argv[1], sys.argv[2], float(sys.argv[3]), float(sys.argv[4])
conf = zenoh.Config()
conf.insert_json5("mode", '"peer"')
conf.insert_json5("scouting/multicast/enabled", "false")
conf.insert_json5("listen/endpoints", json.dumps([endpoint]))
seen = []
with zenoh.open(conf) as session:
    sub = session.declare_subscriber("*/*/joint_states/**", lambda s: seen.append(1))
    print("ready", flush=True)
    start = time.monotonic()
    while not seen and time.monotonic() - start < 30:
        time.sleep(0.01)
    add = {"cmd": "add_hazard", "hazard": {"name": "flood", "kind": "sharp", "danger": 1.0,
           "margin_m": 0.02, "shape": {"type": "sphere", "center": [-10.0, 1.0, 0.0], "radius_m": 0.05}}}
    session.put(key, json.dumps(add).encode())
    publisher = session.declare_publisher(key)
    t0 = time.monotonic()
    sent = 0
    while True:
        now = time.monotonic() - t0
        if now >= seconds:
            break
        due = int(now * rate)
        while sent < due:
            a = sent * 0.01
            move = {"cmd": "move_hazard", "name": "flood", "position": [-10.0 + math.cos(a), 1.0, math.sin(a)]}
            publisher.put(json.dumps(move).encode())
            sent += 1
        time.sleep(0.0005)
    time.sleep(0.5)
print(json.dumps({"moves": sent, "seconds": seconds}))
