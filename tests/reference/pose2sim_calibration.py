"""Pose2Sim's own calibration converters on the test files: what
`tests/calib_import.rs` compares our imports with.

Converts `tests/data/pose2sim_demo/Calib.qca.txt` (Qualisys) and the
EasyMocap pair `tests/data/easymocap/{intri,extri}.yml` with Pose2Sim's
`calib_qca_fun` and `calib_easymocap_fun`, then projects a grid of 3-D points
through each converted camera with OpenCV's `projectPoints` (the camera
matrix, distortion, Rodrigues rotation and translation Pose2Sim writes to its
TOML), and writes `tests/data/pose2sim_demo/projections.json`.

Run it from the repository root in an environment with Pose2Sim:

    python3 -m venv /tmp/p2s
    /tmp/p2s/bin/pip install --no-deps pose2sim==0.10.49
    /tmp/p2s/bin/pip install numpy opencv-python-headless rtoml lxml pandas \
        matplotlib scipy c3d anytree
    /tmp/p2s/bin/python tests/reference/pose2sim_calibration.py
"""

import json
from importlib.metadata import version
from pathlib import Path

import cv2
import numpy as np
from Pose2Sim.calibration import calib_easymocap_fun, calib_qca_fun

DATA = Path("tests/data")


def grid():
    """Points over a 4 m × 4 m × 2 m volume about the origin, metres."""
    axes = [np.linspace(-2.0, 2.0, 5), np.linspace(-2.0, 2.0, 5), np.linspace(0.0, 2.0, 3)]
    return np.array([[x, y, z] for x in axes[0] for y in axes[1] for z in axes[2]])


def projections(converted, points):
    _, names, sizes, distortions, matrices, rotations, translations = converted
    cameras = []
    for name, size, d, k, r, t in zip(names, sizes, distortions, matrices, rotations, translations):
        r, t = np.asarray(r, float), np.asarray(t, float)
        in_front = ((cv2.Rodrigues(r)[0] @ points.T).T + t)[:, 2] > 0
        pixels, _ = cv2.projectPoints(points, r, t, np.asarray(k, float), np.asarray(d, float))
        cameras.append(
            {
                "name": str(name),
                "size": [float(s) for s in size],
                "in_front": [bool(f) for f in in_front],
                "pixels": pixels.reshape(-1, 2).tolist(),
            }
        )
    return cameras


def main():
    points = grid()
    out = {
        "generator": f"tests/reference/pose2sim_calibration.py, Pose2Sim {version('pose2sim')}, "
        f"OpenCV {cv2.__version__}",
        "points_m": points.tolist(),
        "qualisys": projections(calib_qca_fun(str(DATA / "pose2sim_demo/Calib.qca.txt")), points),
        "easymocap": projections(
            calib_easymocap_fun(
                [str(DATA / "easymocap/extri.yml"), str(DATA / "easymocap/intri.yml")]
            ),
            points,
        ),
    }
    (DATA / "pose2sim_demo/projections.json").write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
