"""Checks a URDF written by `flinch export urdf` with yourdfpy, an independent URDF reader.

Usage: check_urdf.py CASES.json. The file holds the URDF's path and cases: servo joint values
(radians, by URDF joint name) and flinch's forward kinematics for them (each segment link's
origin and rotation in the `hanim` frame). Prints one JSON object: the largest position and
rotation errors, and how many links and cases were compared.
"""

import json
import sys

import numpy as np
import yourdfpy


def main() -> None:
    with open(sys.argv[1], encoding="utf-8") as f:
        spec = json.load(f)
    robot = yourdfpy.URDF.load(
        spec["urdf"], build_scene_graph=True, load_meshes=False, build_collision_scene_graph=False
    )
    actuated = set(robot.actuated_joint_names)
    worst_m = 0.0
    worst_rot = 0.0
    links = 0
    for case in spec["cases"]:
        cfg = case["angles"]
        missing = actuated.symmetric_difference(cfg)
        if missing:
            raise SystemExit(f"actuated joints differ from the servos: {sorted(missing)}")
        robot.update_cfg(cfg)
        for link, want in case["links"].items():
            t = robot.get_transform(frame_to=link, frame_from="hanim")
            worst_m = max(worst_m, float(np.max(np.abs(t[:3, 3] - np.array(want["position"])))))
            worst_rot = max(worst_rot, float(np.max(np.abs(t[:3, :3] - np.array(want["rotation"])))))
            links += 1
    up = robot.get_transform(frame_to="hanim", frame_from="base_link")[:3, :3]
    print(
        json.dumps(
            {
                "position_error_m": worst_m,
                "rotation_error": worst_rot,
                "links_compared": links,
                "cases": len(spec["cases"]),
                # Where the humanoid's +Y (up) and +Z (front) point in base_link.
                "hanim_up_in_base": up[:, 1].tolist(),
                "hanim_front_in_base": up[:, 2].tolist(),
            }
        )
    )


if __name__ == "__main__":
    main()
