"""`dlo vision check` on random objects, thick ones included, against the targets of issue 16.

For each object (random objects drawn by seed, 8 to 28 mm thick, and the catalogue's test object) the
twin moves as in data collection and every frame goes through the bus encoding and the vision pipeline,
hidden, cut and merged markers and markers out of view included (their features predicted):

  frames with every feature   >= 95 % of the frames, per object and task
  mean error                  <= 2 mm in 2D, <= 5 mm in 3D, per object, predicted features included
  pipeline time               <= 10 ms per frame (detection + back-projection + ordering/tracking), mean

The objects' seeds (13-24) and the motion seed (1) are not those the tracker was tuned on (objects 1-12,
motion seed 0). Exits 1 when any figure misses its target.

    .venv/bin/python bench/bench_vision_check.py [--frames 40] [--dlo-seeds 13-24] [--tasks 2d,3d]
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from common import verdict
from services.vision.check import run_check

TARGET_FRAMES = 0.95
TARGET_MEAN_MM = {"2d": 2.0, "3d": 5.0}
TARGET_MS = 10.0


def seeds(text: str) -> list[int | None]:
    a, _, b = text.partition("-")
    return list(range(int(a), int(b) + 1)) if b else [int(v) for v in text.split(",")]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--dlo-seeds", default="13-24", help="random objects: a-b or i,j,k")
    ap.add_argument("--tasks", default="2d,3d")
    ap.add_argument("--seed", type=int, default=1, help="motion, lighting and noise draws")
    ap.add_argument("--json", action="store_true", help="also print each object's dlo vision check line")
    args = ap.parse_args()
    met_all = True
    for task in args.tasks.split(","):
        rows, ms = [], []
        for dlo_seed in [None, *seeds(args.dlo_seeds)]:
            r = run_check(task, "test", dlo_seed, args.frames, seed=args.seed, progress=False)
            if args.json:
                print(json.dumps(r))
            share = r["valid_frames"] / r["frames"]
            ok = share >= TARGET_FRAMES and r["mean_error_mm"] <= TARGET_MEAN_MM[task]
            met_all &= ok
            ms.append(r["ms_per_frame"])
            rows.append(f"  {r['dlo']:10s} {r['diameter_mm']:5.1f} mm  {r['valid_frames']:3d}/{r['frames']} frames "
                        f"({share:4.0%})  mean {r['mean_error_mm']:5.2f} mm  p95 {r['p95_error_mm']:5.2f}  "
                        f"predicted {r['predicted_features']:3d} (mean {r['predicted_mean_error_mm']:5.2f} mm)  "
                        f"{r['ms_per_frame']:5.2f} ms  {verdict(ok)}"
                        + (f"  invalid: {r['invalid_reasons']}" if r["invalid_reasons"] else ""))
        mean_ms = float(np.mean(ms))
        met_all &= mean_ms <= TARGET_MS
        print(f"{task}: every feature in >= {TARGET_FRAMES:.0%} of frames, mean error <= {TARGET_MEAN_MM[task]:g} mm:")
        print("\n".join(rows))
        print(f"  pipeline {mean_ms:.2f} ms per frame, target <= {TARGET_MS:g} ms: {verdict(mean_ms <= TARGET_MS)} "
              f"(ratio {mean_ms / TARGET_MS:.2f})")
    return 0 if met_all else 1


if __name__ == "__main__":
    sys.exit(main())
