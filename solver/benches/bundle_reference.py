"""The bar calibration's bundle problems solved by reference tools.

Reads the problems `cargo bench --bench calibrate` writes with
`BODYCAP_BENCH_BUNDLE=DIR` (`bundle_N.json`: start cameras, start points,
observations, bars) and solves each from the same start, one thread:

- scipy's `least_squares` (trf, sparse Jacobian structure given, finite
  differences), the same model: per camera rotation, centre, principal
  distance, principal point, k1, k2 (the first camera's pose held), the bar
  length as an observation of sigma `bar_sigma_m`;
- Ceres through pycolmap's bundle adjustment: the same image observations on
  a RADIAL camera (f, cx, cy, k1, k2); COLMAP has no bar-length term, so the
  gauge is its own (first camera's pose and the scale held).

Prints iterations, time per iteration, total time (Ceres: the median of
several solves, and the fastest) and the final RMS for each; `cargo xtask bench-calibrate` runs this after the criterion bench.
"""

import json
import os
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from scipy.optimize import least_squares  # noqa: E402
from scipy.sparse import lil_matrix  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402

CAMERA_PARAMETERS = 11  # rotation vector 3, centre 3, c, u0, v0, k1, k2
# Solves per problem: the machine's speed drifts between runs, so the
# fast solver is timed several times and its median reported (scipy takes
# about a second per solve, once is enough against its margin).
CERES_RUNS = 7
SCIPY_RUNS = 1


def load(path):
    with open(path) as f:
        problem = json.load(f)
    cameras = []
    for cam in problem["cameras"]:
        w, x, y, z = cam["rotation_wxyz"]
        # world_from_camera rotation; the state holds camera_from_world.
        camera_from_world = Rotation.from_quat([x, y, z, w]).inv()
        cameras.append(
            np.concatenate(
                [
                    camera_from_world.as_rotvec(),
                    cam["centre_m"],
                    [cam["c"], cam["u0"], cam["v0"], cam["k1"], cam["k2"]],
                ]
            )
        )
    observations = np.array(problem["observations"], dtype=float)
    return (
        problem,
        np.array(cameras),
        np.array(problem["points_m"], dtype=float),
        observations[:, 0].astype(int),
        observations[:, 1].astype(int),
        observations[:, 2:4],
        np.array(problem["bars"], dtype=int),
    )


def project(cameras, points, cam_index, point_index):
    c = cameras[cam_index]
    rotation = Rotation.from_rotvec(c[:, 0:3])
    p = rotation.apply(points[point_index] - c[:, 3:6])
    x, y = p[:, 0] / p[:, 2], p[:, 1] / p[:, 2]
    r2 = x * x + y * y
    rho = 1.0 + c[:, 9] * r2 + c[:, 10] * r2 * r2
    return np.stack([c[:, 7] + c[:, 6] * x * rho, c[:, 8] + c[:, 6] * y * rho], axis=1)


def solve_scipy(path):
    problem, cameras, points, cam_index, point_index, uv, bars = load(path)
    n_cameras, n_points = len(cameras), len(points)
    sigma, bar_sigma, bar_length = (
        problem["image_sigma_px"],
        problem["bar_sigma_m"],
        problem["bar_length_m"],
    )
    reference_pose = cameras[0, 0:6].copy()
    # Unknowns: camera 0's interior (5), the other cameras (11 each), points.
    def unpack(x):
        cams = np.empty_like(cameras)
        cams[0, 0:6] = reference_pose
        cams[0, 6:] = x[0:5]
        cams[1:] = x[5 : 5 + (n_cameras - 1) * CAMERA_PARAMETERS].reshape(-1, CAMERA_PARAMETERS)
        pts = x[5 + (n_cameras - 1) * CAMERA_PARAMETERS :].reshape(-1, 3)
        return cams, pts

    def residuals(x):
        cams, pts = unpack(x)
        image = ((uv - project(cams, pts, cam_index, point_index)) / sigma).ravel()
        lengths = np.linalg.norm(pts[bars[:, 0]] - pts[bars[:, 1]], axis=1)
        return np.concatenate([image, (bar_length - lengths) / bar_sigma])

    x0 = np.concatenate([cameras[0, 6:], cameras[1:].ravel(), points.ravel()])
    n_residuals = 2 * len(uv) + len(bars)
    structure = lil_matrix((n_residuals, len(x0)), dtype=int)
    point_base = 5 + (n_cameras - 1) * CAMERA_PARAMETERS
    for k, (c, p) in enumerate(zip(cam_index, point_index)):
        rows = [2 * k, 2 * k + 1]
        if c == 0:
            columns = list(range(0, 5))
        else:
            start = 5 + (c - 1) * CAMERA_PARAMETERS
            columns = list(range(start, start + CAMERA_PARAMETERS))
        columns += list(range(point_base + 3 * p, point_base + 3 * p + 3))
        for r in rows:
            structure[r, columns] = 1
    for k, (a, b) in enumerate(bars):
        row = 2 * len(uv) + k
        structure[row, list(range(point_base + 3 * a, point_base + 3 * a + 3))] = 1
        structure[row, list(range(point_base + 3 * b, point_base + 3 * b + 3))] = 1
    start = time.perf_counter()
    result = least_squares(
        residuals,
        x0,
        jac_sparsity=structure.tocsr(),
        method="trf",
        x_scale="jac",
        ftol=1e-8,
        xtol=1e-12,
        gtol=1e-12,
    )
    elapsed = time.perf_counter() - start
    image = result.fun[: 2 * len(uv)] * sigma
    return {
        "time_s": elapsed,
        "iterations": result.njev,
        "evaluations": result.nfev,
        "rms_px": float(np.sqrt(np.mean(image**2))),
        "status": result.message,
    }


def solve_ceres(path):
    import pycolmap

    problem, cameras, points, cam_index, point_index, uv, _ = load(path)
    reconstruction = pycolmap.Reconstruction()
    for k, c in enumerate(cameras):
        camera = pycolmap.Camera(
            model="RADIAL",
            width=problem.get("width_px", 768),
            height=problem.get("height_px", 576),
            params=[c[6], c[7], c[8], c[9], c[10]],
            camera_id=k + 1,
        )
        reconstruction.add_camera_with_trivial_rig(camera)
    # COLMAP's pixel centres are at +0.5 of ours.
    points2d = [[] for _ in cameras]
    for k, (c, u) in enumerate(zip(cam_index, uv)):
        points2d[c].append((k, u + 0.5))
    point_ids = {}
    images = []
    for k, c in enumerate(cameras):
        rotation = Rotation.from_rotvec(c[0:3])
        translation = -rotation.apply(c[3:6])
        x, y, z, w = rotation.as_quat()
        image = pycolmap.Image(
            name=f"cam{k + 1}",
            camera_id=k + 1,
            image_id=k + 1,
            keypoints=np.array([xy for _, xy in points2d[k]], dtype=float).reshape(-1, 2),
        )
        pose = pycolmap.Rigid3d(pycolmap.Rotation3d(np.array([x, y, z, w])), translation)
        reconstruction.add_image_with_trivial_frame(image, pose)
        images.append(image)
    tracks = {}
    index_in_image = [0 for _ in cameras]
    for k, (c, p) in enumerate(zip(cam_index, point_index)):
        tracks.setdefault(p, []).append((c + 1, index_in_image[c]))
        index_in_image[c] += 1
    for p, elements in tracks.items():
        track = pycolmap.Track()
        for image_id, point2d_index in elements:
            track.add_element(image_id, point2d_index)
        point_ids[p] = reconstruction.add_point3D(points[p], track)
    options = pycolmap.BundleAdjustmentOptions()
    options.refine_principal_point = True
    options.refine_focal_length = True
    options.refine_extra_params = True
    options.ceres.solver_options.num_threads = 1
    options.ceres.solver_options.function_tolerance = 1e-6
    options.ceres.solver_options.max_num_iterations = 100
    config = pycolmap.BundleAdjustmentConfig()
    for k in range(len(cameras)):
        config.add_image(k + 1)
    config.fix_gauge(pycolmap.BundleAdjustmentGauge.TWO_CAMS_FROM_WORLD)
    start = time.perf_counter()
    adjuster = pycolmap.create_default_bundle_adjuster(options, config, reconstruction)
    summary = adjuster.solve()
    elapsed = time.perf_counter() - start
    errors = []
    for p, point_id in point_ids.items():
        xyz = reconstruction.points3D[point_id].xyz
        for image_id, point2d_index in tracks[p]:
            image = reconstruction.images[image_id]
            projected = image.project_point(xyz)
            if projected is not None:
                errors.append(projected - image.points2D[point2d_index].xy)
    errors = np.array(errors)
    ceres = getattr(summary, "ceres_summary", summary)
    iterations = getattr(ceres, "num_successful_steps", None)
    if iterations is not None:
        iterations += getattr(ceres, "num_unsuccessful_steps", 0)
    return {
        "time_s": elapsed,
        "iterations": iterations,
        "rms_px": float(np.sqrt(np.mean(errors**2))) if len(errors) else float("nan"),
        "status": str(getattr(ceres, "termination_type", "?")),
    }


def main():
    directory = sys.argv[1] if len(sys.argv) > 1 else "target/bench-bundle"
    def order(name):
        label = name[len("bundle_") : -len(".json")]
        return (0, int(label), "") if label.isdigit() else (1, 0, label)

    names = sorted(
        (n for n in os.listdir(directory) if n.startswith("bundle_") and n.endswith(".json")),
        key=order,
    )
    if not names:
        sys.exit(f"no bundle_N.json in {directory}: run the calibrate bench with BODYCAP_BENCH_BUNDLE={directory}")
    for name in names:
        path = os.path.join(directory, name)
        positions = name[len("bundle_") : -len(".json")]  # a count, or "field"
        for label, solver, runs in (
            ("scipy least_squares", solve_scipy, SCIPY_RUNS),
            ("ceres (pycolmap)", solve_ceres, CERES_RUNS),
        ):
            try:
                results = [solver(path) for _ in range(runs)]
            except Exception as error:  # report and go on with the next solver
                print(f"{label:<20} {positions:>5} positions: failed: {error}")
                continue
            times = sorted(r["time_s"] for r in results)
            median_s = times[len(times) // 2]
            result = results[-1]
            iterations = result["iterations"]
            per_iteration = (
                f"{median_s * 1e3 / iterations:.2f} ms per iteration"
                if iterations
                else "? per iteration"
            )
            spread = f" (median of {runs}, fastest {times[0] * 1e3:.1f} ms)" if runs > 1 else ""
            print(
                f"{label:<20} {positions:>5} positions: {median_s * 1e3:9.1f} ms total{spread}, "
                f"{iterations} iterations, {per_iteration}, RMS {result['rms_px']:.4f} px ({result['status']})"
            )

if __name__ == "__main__":
    main()
