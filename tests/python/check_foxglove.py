"""Reads a run's trajectory.mcap with the PyPI mcap reader and Foxglove's protobuf schemas, and
checks `/tf` against forward kinematics rebuilt here from `flinch check --json` alone.

Usage: check_foxglove.py TRAJECTORY.mcap CHECK.json. Decodes every message of every topic
(JSON ones with json, protobuf ones with mcap-protobuf-support and foxglove-schemas-protobuf),
then for each `/tf` message composes the transforms from `world` down and compares every joint's
position with the joint centres computed from the same tick's `/servo/present` ticks and `/root`
translation. Prints one JSON object with counts and the largest error.
"""

import json
import math
import sys

import numpy as np
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory


def axis_angle(axis, angle):
    """Rotation matrix about a unit axis (Rodrigues)."""
    x, y, z = axis
    k = np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]], dtype=float)
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * (k @ k)


def quat_matrix(q):
    x, y, z, w = q.x, q.y, q.z, q.w
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def fk(check, present, root):
    """World joint centres from check --json, present ticks (by servo ID) and the root translation."""
    local = {j["name"]: np.eye(3) for j in check["joints"]}
    for s in check["servos"]:
        angle = s["sign"] * (present[s["id"]] - s["offset_ticks"]) * 2 * math.pi / s["ticks_per_rev"]
        local[s["joint"]] = local[s["joint"]] @ axis_angle(s["axis"], angle)
    pos, rot, center = {}, {}, {}
    for j in check["joints"]:  # parents first
        c = np.array(j["center"], dtype=float)
        center[j["name"]] = c
        p = j["parent"]
        if p is None:
            pos[j["name"]] = c + np.array(root)
            rot[j["name"]] = local[j["name"]]
        else:
            pos[j["name"]] = pos[p] + rot[p] @ (c - center[p])
            rot[j["name"]] = rot[p] @ local[j["name"]]
    return pos


def main() -> None:
    with open(sys.argv[2], encoding="utf-8") as f:
        check = json.load(f)
    parents = {j["name"]: (j["parent"] or "world") for j in check["joints"]}
    counts, present, roots, tf, entities = {}, {}, {}, [], set()
    protobuf = DecoderFactory()
    decoders = {}
    with open(sys.argv[1], "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            topic = channel.topic
            counts[topic] = counts.get(topic, 0) + 1
            if channel.message_encoding == "json":
                decoded = json.loads(message.data)
            else:
                if channel.id not in decoders:
                    decoders[channel.id] = protobuf.decoder_for(channel.message_encoding, schema)
                decoded = decoders[channel.id](message.data)
            if topic == "/servo/present":
                present[message.log_time] = dict(zip(decoded["id"], decoded["present"]))
            elif topic == "/root":
                roots[message.log_time] = decoded["translation_m"]
            elif topic == "/tf":
                # The file's own schema and Foxglove's published one agree.
                assert decoded.DESCRIPTOR.full_name == "foxglove.FrameTransforms", schema.name
                tf.append((message.log_time, FrameTransforms.FromString(message.data)))
            elif topic == "/scene":
                assert decoded.DESCRIPTOR.full_name == "foxglove.SceneUpdate", schema.name
                scene = SceneUpdate.FromString(message.data)
                entities.update(e.id for e in scene.entities)
    times = [t for t, _ in tf]
    in_order = all(a < b for a, b in zip(times, times[1:]))
    worst = 0.0
    frames_ok = True
    for t, msg in tf:
        world = {"world": (np.zeros(3), np.eye(3))}
        base, joints = msg.transforms[0], msg.transforms[1:]
        # world under base_link, Z up: the humanoid's +Y maps to +Z, its +Z (front) to +X.
        frames_ok &= (base.parent_frame_id, base.child_frame_id) == ("base_link", "world")
        up = quat_matrix(base.rotation)
        frames_ok &= bool(np.allclose(up[:, 1], [0, 0, 1]) and np.allclose(up[:, 2], [1, 0, 0]))
        for tr in joints:
            frames_ok &= parents.get(tr.child_frame_id) == tr.parent_frame_id
            p, r = world[tr.parent_frame_id]
            v = tr.translation
            world[tr.child_frame_id] = (p + r @ np.array([v.x, v.y, v.z]), r @ quat_matrix(tr.rotation))
        frames_ok &= set(world) - {"world"} == set(parents)
        want = fk(check, present[t], roots[t])
        for name, c in want.items():
            worst = max(worst, float(np.max(np.abs(world[name][0] - c))))
    print(
        json.dumps(
            {
                "counts": counts,
                "tf_messages": len(tf),
                "tf_in_order": in_order,
                "tf_times_match_samples": sorted(times) == sorted(present),
                "frames_ok": bool(frames_ok),
                "position_error_m": worst,
                "scene_entities": sorted(entities),
                "root_travel_m": max((float(np.max(np.abs(v))) for v in roots.values()), default=0.0),
            }
        )
    )


if __name__ == "__main__":
    main()
