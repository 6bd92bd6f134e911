#!/usr/bin/env python3
"""Time OpenCV (one thread) detecting the targets of the frames that
`cargo bench -p solver --bench detect` wrote with BODYCAP_BENCH_FRAMES=DIR,
with the two pipelines people use, and measure their centroid error against
the truth files written beside the frames.

  fastest: box high-pass + threshold + findContours + per-contour moments
  common:  box high-pass + threshold + connectedComponentsWithStats
           + intensity-weighted centroids

Usage: opencv_detect.py DIR   (prints one line per frame and pipeline)
"""
import glob
import os
import sys
import time

import cv2
import numpy as np

BACKGROUND_HALF_WIDTH_PX = 12  # as bodycap's default detector
THRESHOLD_GREY = 20
REPEATS = 200


def high_pass(image):
    size = 2 * BACKGROUND_HALF_WIDTH_PX + 1
    background = cv2.blur(image, (size, size), borderType=cv2.BORDER_REPLICATE)
    return cv2.subtract(image, background)


def fastest(image):
    hp = high_pass(image)
    _, binary = cv2.threshold(hp, THRESHOLD_GREY, 255, cv2.THRESH_BINARY)
    contours, _ = cv2.findContours(binary, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    centres = []
    for contour in contours:
        m = cv2.moments(contour)
        if m["m00"] > 0:
            centres.append((m["m10"] / m["m00"], m["m01"] / m["m00"]))
    return centres


def common(image):
    hp = high_pass(image)
    _, binary = cv2.threshold(hp, THRESHOLD_GREY, 255, cv2.THRESH_BINARY)
    count, labels, stats, _ = cv2.connectedComponentsWithStats(binary, connectivity=8)
    centres = []
    for k in range(1, count):
        x, y, w, h, area = stats[k]
        if area < 2:
            continue
        # Intensity-weighted centroid over the component's own pixels.
        mask = labels[y : y + h, x : x + w] == k
        weights = hp[y : y + h, x : x + w].astype(np.float64) * mask
        total = weights.sum()
        ys, xs = np.mgrid[y : y + h, x : x + w]
        centres.append(((weights * xs).sum() / total, (weights * ys).sum() / total))
    return centres


def rms(found, truth):
    if not found:
        return float("nan")
    found = np.array(found)
    errors = [np.min(np.sum((found - t) ** 2, axis=1)) for t in truth]
    return float(np.sqrt(np.mean(errors)))


def main():
    cv2.setNumThreads(1)
    directory = sys.argv[1]
    frames = sorted(glob.glob(os.path.join(directory, "spots_*.pgm")))
    if not frames:
        sys.exit(f"no spots_*.pgm in {directory}: run the detect bench with BODYCAP_BENCH_FRAMES")
    for path in frames:
        image = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
        truth = np.loadtxt(path[: -len(".pgm")] + "_truth.txt", ndmin=2)
        for name, pipeline in (("fastest", fastest), ("common", common)):
            pipeline(image)
            best = float("inf")
            for _ in range(REPEATS):
                start = time.perf_counter()
                found = pipeline(image)
                best = min(best, time.perf_counter() - start)
            h, w = image.shape
            print(
                f"opencv {name:8s} {w}x{h}: {best * 1e3:.3f} ms (best of {REPEATS}), "
                f"{len(found)} targets, centroid RMS {rms(found, truth):.4f} px"
            )


if __name__ == "__main__":
    main()
