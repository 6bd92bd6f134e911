"""OpenCV's checkerboard corners and intrinsics on Pose2Sim's demo photos:
what `tests/board.rs` compares our detector and calibration with.

For each of `int_cam01_img` and `int_cam02_img` (4 × 7 inner corners, 60 mm
squares): `findChessboardCorners` then `cornerSubPix` with Pose2Sim's
settings (11 × 11 window, 30 iterations or 0.001 px), the time of each, and
`calibrateCamera` with Pose2Sim's flags (`CALIB_FIX_K3 | CALIB_USE_LU`);
written to `tests/data/pose2sim_demo/opencv_chessboard.json`.

    /tmp/p2s/bin/pip install numpy opencv-python-headless
    /tmp/p2s/bin/python tests/reference/opencv_chessboard.py ../shared/data/pose2sim_demo
"""

import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np

CORNERS = (4, 7)
SQUARE_M = 0.060
CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.001)


def main(demo):
    out = {"generator": f"tests/reference/opencv_chessboard.py, OpenCV {cv2.__version__}", "cameras": {}}
    objp = np.zeros((CORNERS[0] * CORNERS[1], 3), np.float32)
    objp[:, :2] = np.mgrid[0 : CORNERS[0], 0 : CORNERS[1]].T.reshape(-1, 2) * SQUARE_M
    for cam in ["cam01", "cam02"]:
        images = sorted((Path(demo) / f"calibration/intrinsics/int_{cam}_img").glob("*.jpg"))
        found, objpoints, imgpoints = [], [], []
        for path in images:
            gray = cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2GRAY)
            started = time.perf_counter()
            ok, corners = cv2.findChessboardCorners(gray, CORNERS, None)
            detected = time.perf_counter()
            if ok:
                corners = cv2.cornerSubPix(gray, corners, (11, 11), (-1, -1), CRITERIA)
            refined = time.perf_counter()
            found.append(
                {
                    "image": path.name,
                    "found": bool(ok),
                    "corners_px": corners.reshape(-1, 2).tolist() if ok else [],
                    "find_ms": 1e3 * (detected - started),
                    "subpix_ms": 1e3 * (refined - detected),
                }
            )
            if ok:
                objpoints.append(objp)
                imgpoints.append(corners)
        rms, k, dist, _, _ = cv2.calibrateCamera(
            objpoints, imgpoints, gray.shape[::-1], None, None, flags=cv2.CALIB_FIX_K3 + cv2.CALIB_USE_LU
        )
        out["cameras"][cam] = {
            "images": found,
            "calibrate_rms_px": rms,
            "camera_matrix": k.tolist(),
            "dist_coeffs": dist.ravel().tolist(),
        }
        print(cam, [f["found"] for f in found], "rms", rms, "f", k[0, 0], k[1, 1], "c", k[0, 2], k[1, 2])
    Path("tests/data/pose2sim_demo/opencv_chessboard.json").write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main(sys.argv[1])
