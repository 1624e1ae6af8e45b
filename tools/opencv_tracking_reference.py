#!/usr/bin/env python3
"""Times OpenCV's trackers on the frames of harness/benches/flow_tracking.rs, single thread.

The frames are the benches' texture (a sum of sinusoids), the second translated by
(1.3, -0.7) px, at 640x480 and 1280x720. Methods and parameters match the bench:
goodFeaturesToTrack(maxCorners=500, qualityLevel=0.3, minDistance=7, blockSize=7) followed by
calcOpticalFlowPyrLK(winSize=(21, 21), maxLevel=3, criteria=(COUNT|EPS, 30, 0.01)), and
DISOpticalFlow presets ultrafast, fast and medium. Prints the median of N runs per method in
milliseconds, and the EPE of each against the known translation.

With --fixtures DIR it instead writes synthetic accuracy fixtures (not committed: the tests use
the rendered scenes of tools/opencv_reference.py; kept for checking new texture cases):
PNG pairs of a band-limited texture (a translation and a zoom, exact analytic motion) and
`opencv_tracking.json` with OpenCV's mean end-point errors against that motion: Lucas-Kanade
on its own Shi-Tomasi corners, DIS ultrafast/fast/medium over pixels 16 from the edge.

Usage: python3 tools/opencv_tracking_reference.py [--repeat N] [--threads T] [--fixtures DIR]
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


WAVES = [(0.21, 0.05, 0.3, 30.0), (-0.07, 0.19, 1.1, 28.0), (0.13, -0.16, 2.0, 22.0),
         (0.45, 0.31, 0.7, 12.0), (-0.38, 0.52, 2.9, 10.0), (0.6, -0.2, 1.7, 8.0)]


def texture(x, y, k=0.5):
    """The test texture of harness/tests/tracking.rs (`pattern`), frequencies times k."""
    return 128.0 + sum(a * np.sin(fx * k * x + fy * k * y + ph) for fx, fy, ph, a in WAVES)


def write_fixtures(directory):
    import os
    os.makedirs(directory, exist_ok=True)
    w, h = 320, 240
    x, y = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    c = ((w - 1) / 2.0, (h - 1) / 2.0)
    s = 1.02
    pairs = [
        ("translation", {"kind": "translation", "u": 1.3, "v": -0.7},
         (x - 1.3, y + 0.7), (np.full_like(x, 1.3), np.full_like(y, -0.7))),
        ("zoom", {"kind": "zoom", "scale": s, "cx": c[0], "cy": c[1]},
         (c[0] + (x - c[0]) / s, c[1] + (y - c[1]) / s), ((s - 1) * (x - c[0]), (s - 1) * (y - c[1]))),
    ]
    out = {"script": "tools/opencv_tracking_reference.py", "opencv": cv2.__version__, "pairs": []}
    for name, motion, (sx, sy), (tu, tv) in pairs:
        prev = np.clip(np.floor(texture(x, y) + 0.5), 0, 255).astype(np.uint8)
        nxt = np.clip(np.floor(texture(sx, sy) + 0.5), 0, 255).astype(np.uint8)
        cv2.imwrite(os.path.join(directory, f"{name}_prev.png"), prev)
        cv2.imwrite(os.path.join(directory, f"{name}_next.png"), nxt)
        p0 = cv2.goodFeaturesToTrack(prev, maxCorners=500, qualityLevel=0.3, minDistance=7, blockSize=7)
        p1, st, _ = cv2.calcOpticalFlowPyrLK(
            prev, nxt, p0, None, winSize=(21, 21), maxLevel=3,
            criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 0.01))
        p0, p1, ok = p0.reshape(-1, 2), p1.reshape(-1, 2), st.ravel() == 1
        xi, yi = p0[:, 0].astype(int), p0[:, 1].astype(int)
        truth = np.stack([tu[yi, xi], tv[yi, xi]], axis=1)
        lk_epe = float(np.mean(np.linalg.norm((p1 - p0 - truth)[ok], axis=1)))
        row = {"name": name, "prev": f"{name}_prev.png", "next": f"{name}_next.png", "motion": motion,
               "lk_points": int(len(p0)), "lk_tracked": int(ok.sum()), "lk_epe": lk_epe}
        for preset_name, preset in [("ultrafast", cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST),
                                    ("fast", cv2.DISOPTICAL_FLOW_PRESET_FAST),
                                    ("medium", cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)]:
            flow = cv2.DISOpticalFlow_create(preset).calc(prev, nxt, None)
            err = np.hypot(flow[..., 0] - tu, flow[..., 1] - tv)[16:-16, 16:-16]
            row[f"dis_{preset_name}_epe"] = float(np.mean(err))
        out["pairs"].append(row)
    with open(os.path.join(directory, "opencv_tracking.json"), "w") as f:
        json.dump(out, f, indent=2)
        f.write("\n")
    print(json.dumps(out, indent=2))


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
    ap.add_argument("--fixtures", help="write the accuracy fixtures into this directory")
    args = ap.parse_args()
    cv2.setNumThreads(args.threads)
    if args.fixtures:
        write_fixtures(args.fixtures)
        return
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
