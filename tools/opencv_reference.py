#!/usr/bin/env python3
"""Make the committed OpenCV reference fixtures for the flow-accuracy tests.

Renders a small pair of each scene with the release binary (`uavflow render`), runs OpenCV's
Farneback (box and Gaussian window), pyramidal Lucas-Kanade on goodFeaturesToTrack corners and
DIS (ultrafast, fast, medium) on it, computes the end-point error against the rendered truth,
and writes everything into harness/tests/data/:

    harness/tests/data/<scene>/frame_0000.png   first frame (8-bit gray)
    harness/tests/data/<scene>/frame_0001.png   second frame
    harness/tests/data/<scene>/flow_0000.flo    truth flow, Middlebury .flo (invalid: 1e10)
    harness/tests/data/opencv_reference.json    the numbers, format below

opencv_reference.json:
    {
      "generator": "tools/opencv_reference.py",
      "opencv_version": "5.1.0",
      "epe": "mean (and median) over valid truth pixels of |f - f_gt|; for LK over tracked
              corners, truth at the corner's pixel",
      "scenes": {
        "<scene>": {
          "render": ["--scene", "forest", "--size", "256x192", ...],   # the exact flags
          "width": 256, "height": 192,
          "prev": "<scene>/frame_0000.png", "next": "<scene>/frame_0001.png",
          "truth": "<scene>/flow_0000.flo",
          "methods": {
            "farneback":          {"params": {OpenCV names}, "epe_mean": x, "epe_median": x},
            "farneback-gaussian": {...},
            "lucas-kanade":       {"params": {...}, "epe_mean": x, "epe_median": x,
                                   "points": n, "tracked": n},
            "dis-ultrafast" | "dis-fast" | "dis-medium": {"params": {"preset": ...}, ...}
          }
        }
      }
    }

Parameter names in "params" are the registry's (OpenCV's) names, so a test can build the same
method with `build_flow(name, params)` (the DIS entries carry only `preset`). Tests read these
files and never need OpenCV. Run from the repository root after `cargo build --release`:

    python3 tools/opencv_reference.py [--size 256x192] [--binary target/release/uavflow]
"""

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile

import cv2
import numpy as np

SCENES = {
    # scene: extra render flags (defaults otherwise); 2 frames each.
    "forest": [],
    "city": [],
    "wall": [],
}

FARNEBACK = {"pyr_scale": 0.5, "levels": 3, "winsize": 15, "iterations": 3, "poly_n": 5, "poly_sigma": 1.1}
LK = {"win_size": 21, "max_level": 3, "max_iter": 30, "epsilon": 0.01, "min_eig_threshold": 1e-4,
      "max_corners": 500, "quality_level": 0.3, "min_distance": 7, "block_size": 7}
DIS_PRESETS = {"ultrafast": cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST,
               "fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
               "medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM}


def read_flo(path):
    with open(path, "rb") as f:
        magic = np.frombuffer(f.read(4), np.float32)[0]
        assert abs(magic - 202021.25) < 1e-3, path
        w, h = np.frombuffer(f.read(8), np.int32)
        data = np.frombuffer(f.read(), np.float32).reshape(h, w, 2)
    valid = np.all(np.isfinite(data), axis=2) & np.all(np.abs(data) < 1e9, axis=2)
    return data, valid


def dense_epe(flow, truth, valid):
    e = np.hypot(flow[..., 0] - truth[..., 0], flow[..., 1] - truth[..., 1])[valid]
    return float(e.mean()), float(np.median(e))


def farneback(prev, nxt, gaussian):
    flags = cv2.OPTFLOW_FARNEBACK_GAUSSIAN if gaussian else 0
    p = FARNEBACK
    return cv2.calcOpticalFlowFarneback(prev, nxt, None, p["pyr_scale"], p["levels"], p["winsize"],
                                        p["iterations"], p["poly_n"], p["poly_sigma"], flags)


def lucas_kanade(prev, nxt, truth, valid):
    p = LK
    corners = cv2.goodFeaturesToTrack(prev, p["max_corners"], p["quality_level"], p["min_distance"],
                                      blockSize=p["block_size"])
    if corners is None:
        return {"points": 0, "tracked": 0, "epe_mean": None, "epe_median": None}
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, p["max_iter"], p["epsilon"])
    moved, status, _err = cv2.calcOpticalFlowPyrLK(prev, nxt, corners, None, winSize=(p["win_size"],) * 2,
                                                   maxLevel=p["max_level"], criteria=crit,
                                                   minEigThreshold=p["min_eig_threshold"])
    errors = []
    for c, m, s in zip(corners.reshape(-1, 2), moved.reshape(-1, 2), status.reshape(-1)):
        x, y = int(round(c[0])), int(round(c[1]))
        if s and valid[y, x]:
            d = m - c
            errors.append(float(np.hypot(d[0] - truth[y, x, 0], d[1] - truth[y, x, 1])))
    e = np.array(errors)
    return {"points": int(len(corners)), "tracked": int(len(e)),
            "epe_mean": float(e.mean()) if len(e) else None,
            "epe_median": float(np.median(e)) if len(e) else None}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--size", default="256x192")
    ap.add_argument("--binary", default="target/release/uavflow")
    ap.add_argument("--out", default="harness/tests/data")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    os.makedirs(args.out, exist_ok=True)
    result = {
        "generator": "tools/opencv_reference.py",
        "opencv_version": cv2.__version__,
        "epe": "mean and median over valid truth pixels of |f - f_gt|; for lucas-kanade over tracked "
               "corners with valid truth, truth at the corner's (rounded) pixel",
        "scenes": {},
    }
    for scene, extra in SCENES.items():
        flags = ["--scene", scene, "--size", args.size, "--frames", "2", "--seed", "7"] + extra
        with tempfile.TemporaryDirectory() as tmp:
            subprocess.run([args.binary, "render", *flags, "--out", tmp], check=True,
                           stdout=subprocess.DEVNULL)
            dst = os.path.join(args.out, scene)
            os.makedirs(dst, exist_ok=True)
            for name in ["frame_0000.png", "frame_0001.png", "flow_0000.flo"]:
                shutil.copy(os.path.join(tmp, name), os.path.join(dst, name))
        prev = cv2.imread(os.path.join(dst, "frame_0000.png"), cv2.IMREAD_GRAYSCALE)
        nxt = cv2.imread(os.path.join(dst, "frame_0001.png"), cv2.IMREAD_GRAYSCALE)
        truth, valid = read_flo(os.path.join(dst, "flow_0000.flo"))
        methods = {}
        for gaussian in (False, True):
            m, med = dense_epe(farneback(prev, nxt, gaussian), truth, valid)
            params = dict(FARNEBACK, gaussian=gaussian)
            methods["farneback-gaussian" if gaussian else "farneback"] = {
                "params": params, "epe_mean": m, "epe_median": med}
        methods["lucas-kanade"] = dict(lucas_kanade(prev, nxt, truth, valid), params=LK)
        for name, preset in DIS_PRESETS.items():
            dis = cv2.DISOpticalFlow_create(preset)
            m, med = dense_epe(dis.calc(prev, nxt, None), truth, valid)
            methods[f"dis-{name}"] = {"params": {"preset": name}, "epe_mean": m, "epe_median": med}
        h, w = prev.shape
        result["scenes"][scene] = {
            "render": flags, "width": int(w), "height": int(h),
            "prev": f"{scene}/frame_0000.png", "next": f"{scene}/frame_0001.png",
            "truth": f"{scene}/flow_0000.flo",
            "truth_mean_magnitude": float(np.hypot(truth[..., 0], truth[..., 1])[valid].mean()),
            "methods": methods,
        }
        print(scene, {k: round(v["epe_mean"], 4) if v["epe_mean"] is not None else None
                      for k, v in methods.items()})
    with open(os.path.join(args.out, "opencv_reference.json"), "w") as f:
        json.dump(result, f, indent=2)
        f.write("\n")


if __name__ == "__main__":
    sys.exit(main())
