"""Re-run the first cases of committed runs from their recorded commands and compare the final errors with
the committed cases.jsonl to the last digit.

    .venv/bin/python results/rerun_check.py results/control-2d-wls results/control-3d-wls --cases 2
    .venv/bin/python results/rerun_check.py results/control-2d-sac --cases 2 --workers 2   # another --workers

Prints one line per case (committed, re-run, same or not) and exits 1 when any case differs.
"""

from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def rerun_args(command: str, out: Path, cases: int, workers: int | None) -> list[str]:
    """The recorded `dlo eval ...` with --out, --cases (and --workers) replaced."""
    args = shlex.split(command)[2:]  # after "dlo eval"
    kept, skip = [], False
    for a in args:
        if skip:
            skip = False
            continue
        if a in ("--out", "--cases") or (a == "--workers" and workers is not None):
            skip = True
            continue
        kept.append(a)
    return ["eval", *kept, "--cases", str(cases), "--out", str(out),
            *(["--workers", str(workers)] if workers is not None else [])]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("runs", nargs="+", type=Path)
    p.add_argument("--cases", type=int, default=2, help="the first N cases [2]")
    p.add_argument("--workers", type=int, default=None, help="run with this --workers instead of the recorded one")
    a = p.parse_args()
    differ = 0
    for run in a.runs:
        summary = json.loads((run / "summary.json").read_text())
        committed = {c["index"]: c for c in map(json.loads, (run / "cases.jsonl").read_text().splitlines())}
        with tempfile.TemporaryDirectory() as tmp:
            args = rerun_args(summary["command"], Path(tmp) / "out", a.cases, a.workers)
            subprocess.run([sys.executable, "-m", "services.cli", *args], cwd=ROOT, check=True)
            again = [json.loads(line) for line in (Path(tmp) / "out" / "cases.jsonl").read_text().splitlines()]
        for case in again:
            old = committed[case["index"]]["final_error_m"]
            same = old == case["final_error_m"]
            differ += not same
            print(f"{run.name} case {case['index']}: committed {old!r}, re-run {case['final_error_m']!r} "
                  f"{'same' if same else 'DIFFERENT'}")
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
