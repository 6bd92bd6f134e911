"""Plays the BVH that `tests/fit.rs` writes back with an independent reader
(PyPI `bvhio`) and compares every joint's position with the fitted model's
own forward kinematics, which the test writes beside it (`expected.json`:
per frame, per joint, BVH axes and units). `cargo xtask test` runs this after
the Rust tests; exits 1 when any joint is off by more than 1 mm.
"""

import json
import os
import sys

import bvhio


def main():
    directory = sys.argv[1]
    with open(os.path.join(directory, "expected.json")) as f:
        expected = json.load(f)
    metres_per_unit = expected["metres_per_unit"]
    root = bvhio.readAsHierarchy(os.path.join(directory, "motion.bvh"))
    worst = (0.0, None)
    for frame, joints in enumerate(expected["frames"]):
        root.loadPose(frame)
        found = {joint.Name: joint.PositionWorld for joint, _, _ in root.layout()}
        for name, position in joints.items():
            if name not in found:
                sys.exit(f"bvhio found no joint {name}")
            p = found[name]
            error = sum((a - b) ** 2 for a, b in zip((p.x, p.y, p.z), position)) ** 0.5 * metres_per_unit
            if error > worst[0]:
                worst = (error, f"frame {frame} {name}")
    print(f"bvhio: {len(expected['frames'])} frames, worst joint {worst[0] * 1e3:.4f} mm ({worst[1]})")
    if worst[0] > 1e-3:
        sys.exit("bvhio plays the BVH back more than 1 mm from the fitted joints")


if __name__ == "__main__":
    main()
