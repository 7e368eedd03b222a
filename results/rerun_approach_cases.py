"""Re-run, on this checkout, the straight-start cases of committed sweeps that entered the approach (the only
ones a change to the approach can alter: the others never run its code), each from its run's recorded
parameters, and compare success and every tick's recorded error with the committed cases.jsonl.

    .venv/bin/python results/rerun_approach_cases.py results/sweep-2d results/sweep-2d-ood

Prints one line per case and exits 1 when any case differs.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from services.experiment.config import EvalConfig
from services.experiment.runner import run_case
from services.robot_io.goals import load_goals


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("sweeps", nargs="+", type=Path, help="sweep folders (each with runs/ours/obj-<k> and objects/)")
    args = p.parse_args()
    differ = 0
    for sweep in args.sweeps:
        for run in sorted((sweep / "runs" / "ours").glob("obj-*")):
            summary = json.loads((run / "summary.json").read_text())
            if summary.get("sequence"):
                raise SystemExit(f"{run}: a sequence run; its cases depend on the ones before them")
            cfg = EvalConfig.model_validate(summary["parameters"])
            gf = load_goals(sweep / "objects" / run.name / "goals.json")
            for line in (run / "cases.jsonl").read_text().splitlines():
                old = json.loads(line)
                if not any(name == "approach" for _, name in old["stages"]):
                    continue
                new = run_case(cfg, gf, old["index"], goal_id=old["goal_id"])
                # the recorded error of every tick, to the micrometre (the digits cases.jsonl keeps)
                same = new["success"] == old["success"] and new["errors_m"] == old["errors_m"]
                differ += not same
                print(f"{run} case {old['index']:3d}: committed {old['success']!s:5} {old['final_error_m']:.6f} m, "
                      f"re-run {new['success']!s:5} {new['final_error_m']:.6f} m, every tick's error "
                      + ("the same" if same else "DIFFERS"), flush=True)
    return 1 if differ else 0


if __name__ == "__main__":
    raise SystemExit(main())
