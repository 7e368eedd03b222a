"""Wall time of the 100-case 2D run of `ours` with 2 workers (`dlo eval`): target ≤ 10 minutes.

By default: the wall time recorded by the committed full run (results/control-2d-ours/summary.json),
and a fresh measurement on the first --cases goals of results/goals-2d.json, projected to 100 cases
(worker start-up counted once). --cases 100 measures the whole run. The machine is shared: figures are noisy.

    .venv/bin/python bench/bench_experiment.py [--cases 10] [--workers 2]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from common import DLO_COMMAND, ROOT, verdict

TARGET_S = 600.0
GOALS = ROOT / "results" / "goals-2d.json"
FULL_RUN = ROOT / "results" / "control-2d-ours" / "summary.json"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--cases", type=int, default=10)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    met = True
    if FULL_RUN.exists():
        s = json.loads(FULL_RUN.read_text())
        met = s["wall_time_s"] <= TARGET_S
        print(f"committed full run: {s['cases']} cases, {s['workers']} workers: {s['wall_time_s']:.0f} s wall "
              f"({s['wall_time_s'] / TARGET_S:.2f} × the {TARGET_S:.0f} s target): {verdict(met)}")
    if not GOALS.exists():
        print(f"no {GOALS.relative_to(ROOT)}: make it with results/run_all.sh")
        return 0 if met else 1
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        subprocess.run([*DLO_COMMAND, "eval", "--task", "2d", "--method", "ours",
                        "--goals", str(GOALS), "--out", out, "--cases", str(args.cases), "--workers",
                        str(args.workers), "--quiet"], cwd=ROOT, check=True)
        wall = time.perf_counter() - t0
        per_case = sum(json.loads(line)["wall_s"] for line in open(Path(out) / "cases.jsonl")) / args.cases
    startup = max(0.0, wall - per_case * args.cases / args.workers)
    projected = startup + per_case * 100 / args.workers
    fresh_met = projected <= TARGET_S
    print(f"now: {args.cases} cases in {wall:.1f} s wall ({per_case:.2f} s per case in a worker, start-up "
          f"{startup:.1f} s); projected 100 cases on {args.workers} workers: {projected:.0f} s "
          f"({projected / TARGET_S:.2f} × target): {verdict(fresh_met)}")
    return 0 if (met and fresh_met) else 1


if __name__ == "__main__":
    sys.exit(main())
