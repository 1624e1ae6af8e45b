#!/usr/bin/env python3
"""Time OpenCV and uavflow on the same frames, in one run, and print the ratios.

Renders a forest pair at each size with the release binary (or takes --prev/--next), then for
each method times OpenCV single-threaded (cv2.setNumThreads(1)), median of --repeat calls, and
`uavflow flow --method ... --json` (its median_ms: the method's compute time alone, for
Lucas-Kanade corners included, as the OpenCV side times goodFeaturesToTrack +
calcOpticalFlowPyrLK) with RAYON_NUM_THREADS=1 and 2, interleaving the three round by round so
that a shared machine's load drifts hit all three alike, and taking medians over --repeat
rounds. Within a round each side is timed warm: OpenCV after one untimed call, in this one
long-lived process; uavflow, a fresh process per round, after untimed calls in the same process
as its --inner timed calls: at least --warmup of them (default 3) and at least --warmup-s seconds'
worth (default 1, from a calibration run of each method, size and thread count). A process's
first calls pay for the thread pool's start and for filling the buffer pools with fresh memory
(on the VM measured here a first touch of memory costs up to 6 ms per 2 MB, against 0.3 ms for
recently used pages), and on 2 threads the pools take a few calls to hold every plane. On that
VM two of six 2-thread processes timed also ran their first half second or so slow (Farneback
at 1280x720: 40-55 ms a call, then 36 ms), which three calls did not cover.
Prints one line per method and size:

    method size opencv_ms ours_1t_ms ours_2t_ms ours/opencv(1t) speedup(2t/1t)

With --stat min, each round's figure is the fastest of its --inner calls instead of their median,
on both sides (for a machine shared with bursts of other load).

Run from the repository root after `cargo build --release`:
    python3 tools/compare_opencv.py [--repeat 7] [--inner 11] [--warmup 3] [--warmup-s 1]
        [--sizes 640x480,1280x720] [--stat min]
"""

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time

import cv2


def opencv_methods():
    fb = dict(pyr_scale=0.5, levels=3, winsize=15, iterations=3, poly_n=5, poly_sigma=1.1)

    # Dense outputs are passed back in, so OpenCV refills one array as uavflow refills one field
    # (`DenseFlow::compute_into`); without OPTFLOW_USE_INITIAL_FLOW their contents are not read.
    out = {}

    def farneback(a, b):
        out["fb"] = cv2.calcOpticalFlowFarneback(a, b, out.get("fb"), fb["pyr_scale"], fb["levels"], fb["winsize"],
                                                 fb["iterations"], fb["poly_n"], fb["poly_sigma"], 0)

    def lucas_kanade(a, b):
        pts = cv2.goodFeaturesToTrack(a, 500, 0.3, 7, blockSize=7)
        cv2.calcOpticalFlowPyrLK(a, b, pts, None, winSize=(21, 21), maxLevel=3,
                                 criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 0.01))

    dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_FAST)

    def dis_fast(a, b):
        out["dis"] = dis.calc(a, b, out.get("dis"))

    return [
        ("farneback", farneback, []),
        ("lucas-kanade", lucas_kanade, ["--param", "max_corners=500"]),
        ("dis", dis_fast, ["--param", "preset=fast"]),
    ]


def time_opencv(fn, a, b, repeat, stat):
    fn(a, b)  # warm-up, untimed
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn(a, b)
        times.append((time.perf_counter() - t) * 1e3)
    return statistics.median(times) if stat == "median" else min(times)


def time_ours(binary, method, extra, prev, nxt, repeat, threads, out, stat, warmup):
    env = dict(os.environ, RAYON_NUM_THREADS=str(threads))
    cmd = [binary, "flow", "--method", method, *extra, prev, nxt, "--out", out, "--repeat", str(repeat),
           "--warmup", str(warmup), "--json"]
    r = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if r.returncode != 0:
        return None, r.stderr.strip()
    return json.loads(r.stdout)[f"{stat}_ms"], None


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--binary", default="target/release/uavflow")
    ap.add_argument("--repeat", type=int, default=7, help="rounds; the medians are over these")
    ap.add_argument("--inner", type=int, default=11, help="warm calls per round and side")
    ap.add_argument("--warmup", type=int, default=3,
                    help="uavflow's untimed calls per round (its --warmup), at least")
    ap.add_argument("--warmup-s", type=float, default=1.0,
                    help="uavflow's untimed calls per round last at least this long (seconds)")
    ap.add_argument("--sizes", default="640x480,1280x720")
    ap.add_argument("--scene", default="forest")
    ap.add_argument("--methods", default="farneback,lucas-kanade,dis")
    ap.add_argument("--stat", choices=["median", "min"], default="median",
                    help="each round's figure per side: the median or the minimum of its --inner calls "
                         "(min resists a shared machine's bursts; both sides get the same)")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    wanted = set(args.methods.split(","))
    print(f"OpenCV {cv2.__version__}; median over {args.repeat} rounds of each round's {args.stat} of "
          f"{args.inner} calls; uavflow warmed up for at least {args.warmup} calls and {args.warmup_s:g} s "
          f"a round; scene {args.scene}")
    print(f"{'method':<14} {'size':<10} {'opencv_ms':>10} {'ours_1t':>9} {'ours_2t':>9} {'ours/cv':>8} {'2t/1t':>6}")
    with tempfile.TemporaryDirectory() as tmp:
        for size in args.sizes.split(","):
            seq = os.path.join(tmp, size)
            subprocess.run([args.binary, "render", "--scene", args.scene, "--size", size, "--frames", "2",
                            "--seed", "7", "--out", seq], check=True, stdout=subprocess.DEVNULL)
            prev, nxt = os.path.join(seq, "frame_0000.png"), os.path.join(seq, "frame_0001.png")
            a, b = cv2.imread(prev, cv2.IMREAD_GRAYSCALE), cv2.imread(nxt, cv2.IMREAD_GRAYSCALE)
            for name, fn, extra in opencv_methods():
                if name not in wanted:
                    continue
                # Interleave the three timings round by round so that a busy machine's load
                # drifts affect them alike; each round's figure is its own median (or min).
                out = os.path.join(tmp, "out.flo")
                warmup = {}
                for threads in (1, 2):
                    # A call's time from a short run, for the warm-up count.
                    ms, _ = time_ours(args.binary, name, extra, prev, nxt, 3, threads, out, "min", 1)
                    count = math.ceil(args.warmup_s * 1e3 / ms) if ms else 0
                    warmup[threads] = min(max(args.warmup, count), 1000)
                cv_t, one_t, two_t, err = [], [], [], None
                for _ in range(args.repeat):
                    cv_t.append(time_opencv(fn, a, b, args.inner, args.stat))
                    one, err = time_ours(args.binary, name, extra, prev, nxt, args.inner, 1, out, args.stat, warmup[1])
                    two, _ = time_ours(args.binary, name, extra, prev, nxt, args.inner, 2, out, args.stat, warmup[2])
                    if one is None or two is None:
                        break
                    one_t.append(one)
                    two_t.append(two)
                cv_ms = statistics.median(cv_t)
                if not one_t:
                    print(f"{name:<14} {size:<10} {cv_ms:>10.2f}   uavflow failed: {err}")
                    continue
                one, two = statistics.median(one_t), statistics.median(two_t)
                print(f"{name:<14} {size:<10} {cv_ms:>10.2f} {one:>9.2f} {two:>9.2f} {one / cv_ms:>8.2f} "
                      f"{one / two:>6.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
