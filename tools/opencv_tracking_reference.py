#!/usr/bin/env python3
"""Times OpenCV's trackers on the frames of harness/benches/flow_tracking.rs, single thread.

The frames are the benches' texture (a sum of sinusoids), the second translated by
(1.3, -0.7) px, at 640x480 and 1280x720. Methods and parameters match the bench:
goodFeaturesToTrack(maxCorners=500, qualityLevel=0.3, minDistance=7, blockSize=7) followed by
calcOpticalFlowPyrLK(winSize=(21, 21), maxLevel=3, criteria=(COUNT|EPS, 30, 0.01)), and
DISOpticalFlow presets ultrafast, fast and medium. Prints the median of N runs per method in
milliseconds, and the EPE of each against the known translation.

Usage: python3 tools/opencv_tracking_reference.py [--repeat N] [--threads T]
Needs opencv-python-headless and numpy.
"""

import argparse
import json
import time

import cv2
import numpy as np


def frame(w, h, dx, dy):
    x, y = np.meshgrid(np.arange(w, dtype=np.float64) - dx, np.arange(h, dtype=np.float64) - dy)
    v = (128.0 + 40.0 * np.sin(x * 0.23 + 0.4) * np.cos(y * 0.19) + 30.0 * np.sin(0.051 * x - 0.037 * y)
         + 20.0 * np.cos(0.61 * x + 0.17 * y + 1.0) + 15.0 * np.sin(0.013 * x * np.sqrt(np.maximum(y, 0.0))))
    # Rust's f64::round rounds half away from zero; numpy's rounds half to even (ties are rare).
    return np.clip(np.floor(v + 0.5), 0, 255).astype(np.uint8)


def median_ms(fn, repeat):
    fn()
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t) * 1e3)
    return float(np.median(times))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=30)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    cv2.setNumThreads(args.threads)
    truth = np.array([1.3, -0.7])
    out = []
    for w, h in [(640, 480), (1280, 720)]:
        prev, nxt = frame(w, h, 0.0, 0.0), frame(w, h, 1.3, -0.7)

        def lk():
            p0 = cv2.goodFeaturesToTrack(prev, maxCorners=500, qualityLevel=0.3, minDistance=7, blockSize=7)
            p1, st, err = cv2.calcOpticalFlowPyrLK(
                prev, nxt, p0, None, winSize=(21, 21), maxLevel=3,
                criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 0.01))
            return p0, p1, st

        p0, p1, st = lk()
        ok = st.ravel() == 1
        epe = float(np.mean(np.linalg.norm((p1 - p0).reshape(-1, 2)[ok] - truth, axis=1)))
        out.append({"method": "lucas-kanade", "size": f"{w}x{h}", "median_ms": median_ms(lk, args.repeat),
                    "points": int(len(p0)), "tracked": int(ok.sum()), "epe": epe})
        for name, preset in [("ultrafast", cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST),
                             ("fast", cv2.DISOPTICAL_FLOW_PRESET_FAST),
                             ("medium", cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)]:
            dis = cv2.DISOpticalFlow_create(preset)
            flow = dis.calc(prev, nxt, None)
            epe = float(np.mean(np.linalg.norm(flow[16:-16, 16:-16] - truth, axis=2)))
            out.append({"method": f"dis/{name}", "size": f"{w}x{h}",
                        "median_ms": median_ms(lambda: dis.calc(prev, nxt, None), args.repeat), "epe": epe})
    for row in out:
        print(json.dumps(row))


if __name__ == "__main__":
    main()
