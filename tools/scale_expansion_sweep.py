#!/usr/bin/env python3
"""Sweep scale-expansion settings over rendered pole flights and print, per setting and n_skip:
the distance of the first alarm (at the earlier compared frame, the d of the geometric
threshold) in each approach, how many fall within 25% of the prediction
(n_skip * V / fps) * 1.2 / 0.2, how many reported sides are right / wrong, and the alarms while
moving away (6 seeds) and hovering (3 seeds at 1 m and at 2.5 m). It made the figures quoted
in the docs of `harness/src/pipelines/scale_expansion.rs`.

Approaches: 3 seeds x the camera 0.12 m east or west of the trunk's axis (trunk left or right
of centre: avoid right or left), from 3 m at 1.2 m/s, 10 Hz, 320x240.

Run from the repository root after `cargo build --release`:
    python3 tools/scale_expansion_sweep.py [SETTING ...]
where a SETTING is comma-separated KEY=VALUE pipeline parameters ("" = the defaults), e.g.
    python3 tools/scale_expansion_sweep.py "" "min_keypoints=1,hessian_threshold=100,max_shift_frac=1"
"""

import csv
import json
import subprocess
import sys
import tempfile
from pathlib import Path

UAVFLOW = "target/release/uavflow"


def render(out: Path, *args: str) -> Path:
    subprocess.run([UAVFLOW, "render", "--scene", "pole", "--frames", "25", *args, "--out", str(out)],
                   check=True, capture_output=True)
    return out


def alarms(seq: Path, n_skip: int, setting: list[str], work: Path):
    out = work / "estimate.csv"
    cmd = [UAVFLOW, "estimate", "--pipeline", "scale-expansion", "--param", f"n_skip={n_skip}",
           "--sequence", str(seq), "--out", str(out)]
    for p in setting:
        cmd += ["--param", p]
    subprocess.run(cmd, check=True, capture_output=True)
    frames = json.loads((seq / "truth.json").read_text())["frames"]
    distance = [f["obstacles"][0]["distance_m"] for f in frames]
    return [(distance[int(r["frame"]) - n_skip], r["side"])
            for r in csv.DictReader(out.open()) if r["obstacle"] == "1"]


def main() -> None:
    settings = [a.split(",") if a else [] for a in sys.argv[1:]] or [[]]
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        approaches = [(render(work / f"approach_{seed}_{offset}", f"--lateral-offset={offset}",
                              "--seed", str(seed)), "right" if offset > 0 else "left")
                      for seed in (1, 2, 3) for offset in (0.12, -0.12)]
        away = [render(work / f"away_{seed}", "--speed", "-1.2", "--distance", "1.0", "--seed", str(seed))
                for seed in range(1, 7)]
        hover = [render(work / f"hover_{seed}_{d}", "--speed", "0", "--distance", str(d), "--seed", str(seed))
                 for seed in (1, 2, 3) for d in (1.0, 2.5)]
        for setting in settings:
            for n_skip in (1, 3):
                predicted = n_skip * 1.2 / 10.0 * 1.2 / 0.2
                firsts, right, wrong = [], 0, 0
                for seq, avoid in approaches:
                    found = alarms(seq, n_skip, setting, work)
                    firsts.append(found[0][0] if found else None)
                    right += sum(side == avoid for _, side in found)
                    wrong += sum(side != avoid for _, side in found)
                near = sum(f is not None and abs(f - predicted) <= 0.25 * predicted for f in firsts)
                moving_away = sum(len(alarms(s, n_skip, setting, work)) for s in away)
                hovering = sum(len(alarms(s, n_skip, setting, work)) for s in hover)
                shown = [None if f is None else round(f, 2) for f in firsts]
                print(f"{','.join(setting) or 'defaults'}  n_skip {n_skip}: predicted {predicted:.2f} m; "
                      f"first alarms {shown} ({near}/6 within 25%); sides right {right}, wrong {wrong}; "
                      f"alarms moving away {moving_away}, hovering {hovering}")


if __name__ == "__main__":
    main()
