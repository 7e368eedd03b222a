"""How wrong the shipped offline model is on each object of a transfer sweep, in each engine: the same random end
motion (`dlo collect`, the same seed) on PyBullet and on MuJoCo, then `dlo model eval` (relative error
‖ẋ − Ĵṙ‖ / ‖ẋ‖ of the shipped RBFN) on each, and the same error with the online update (eq. 14, the
reported settings, services/tuned.py) learning along the motion: Ĵ of each step from the weights that the steps
before it taught (reset at each episode's start, as at each goal's), which says how much of the model's error
the update can remove on each engine. With --sweep, beside each object its successes per method in that
sweep, so a reader sees whether online updating helps more where the offline model is further off.

    .venv/bin/python results/transfer_model_error.py --task 2d --sweep results/transfer-2d --out results/transfer-2d/model-error
    .venv/bin/python results/transfer_model_error.py --task 3d --sweep results/transfer-3d --out results/transfer-3d/model-error

Writes model-error.jsonl (one `dlo model eval` line per object and engine, with the object and the engine) and
table.md. Resumable: the objects and engines that model-error.jsonl already holds for the same --samples and
--data-seed are kept, so re-running once the sweep has more runs only re-writes the table. The objects are the
sweep's: object k of `dlo sweep --dlo random --seed S` is random-(S·1000 + k).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from services.estimator.adaptive import OnlineConfig, load_adaptive  # noqa: E402
from services.estimator.core import relative_errors  # noqa: E402
from services.estimator.samples import load_samples  # noqa: E402
from services.processes import DLO_COMMAND  # noqa: E402
from services.tuned import online_settings  # noqa: E402

ENGINES = ("pybullet", "mujoco")


def model_error(task: str, dlo: str, physics: str, samples: int, seed: int, scratch: Path) -> dict:
    data = scratch / f"{task}-{dlo}-{physics}.npz"
    subprocess.run([*DLO_COMMAND, "collect", "--task", task, "--dlo", dlo, "--samples-per-dlo", str(samples), "--seed",
                    str(seed), "--physics", physics, "--workers", "1", "--out", str(data)],
                   cwd=ROOT, check=True, capture_output=True)
    out = subprocess.run([*DLO_COMMAND, "model", "eval", "--task", task, "--data", str(data)], cwd=ROOT, check=True,
                         capture_output=True, text=True).stdout
    return {"object": dlo, "physics": physics, **json.loads(out.strip().splitlines()[-1]), **online_error(task, data)}


def online_error(task: str, data: Path, floor_m_s: float = 1e-3) -> dict:
    """Mean and median of ‖ẋ − Ĵṙ‖/‖ẋ‖ over the samples with ‖ẋ‖ > `floor_m_s` (as `dlo model eval`), Ĵ of each
    sample from the weights the update learnt on the samples before it in its episode (the transition into a
    state applied at that state, as the estimator service does)."""
    s = load_samples(data)
    est = load_adaptive(task, None, OnlineConfig(**online_settings(task)))
    m = s.x.shape[1]
    targets, no_error = list(range(m)), np.zeros((m, s.x.shape[2]))
    chained = np.zeros(len(s), dtype=bool)
    chained[s.chained() + 1] = True                     # sample i continues the run of sample i - 1
    predicted = np.empty_like(s.x_dot)
    for i in range(len(s)):
        state = (s.x[i], s.ends_pos[i], s.ends_quat[i])
        if chained[i]:
            est.update(*state, targets, s.x_dot[i - 1], s.r_dot[i - 1], no_error, dt_s=s.dt_s)
        else:
            est.reset()
        predicted[i] = (est.jacobian(*state, targets) @ s.r_dot[i]).reshape(s.x_dot.shape[1:])
    errors, _ = relative_errors(s.x_dot, predicted, floor_m_s)
    return {"online_relative_error": float(np.mean(errors)), "online_median_relative_error": float(np.median(errors)),
            "online_updates_last_episode": est.update_count}


def sweep_successes(sweep: Path, k: int) -> dict[str, str]:
    """Successes per method of object k in the sweep `sweep`, with their average task error ({} when it has none
    yet)."""
    found = {}
    for summary in sorted(sweep.glob(f"runs/*/obj-{k}/summary.json")):
        s = json.loads(summary.read_text())
        found[s["method"]] = f"{s['successes']} ({s['avg_task_error_cm']:.3f} cm)"
    return found


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--task", choices=("2d", "3d"), required=True)
    p.add_argument("--objects", type=int, default=10)
    p.add_argument("--seed", type=int, default=1, help="the sweep's --seed")
    p.add_argument("--samples", type=int, default=3000, help="samples per object and engine")
    p.add_argument("--data-seed", type=int, default=5, help="`dlo collect --seed` of the motion")
    p.add_argument("--sweep", type=Path, help="a transfer sweep's directory: its successes per object beside")
    p.add_argument("--out", type=Path, required=True)
    a = p.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    measured = a.out / "model-error.jsonl"
    kept = {(r["object"], r["physics"]): r for r in map(json.loads, measured.read_text().splitlines())
            if (r.get("samples_collected"), r.get("data_seed")) == (a.samples, a.data_seed)} if measured.exists() else {}
    rows = []
    with tempfile.TemporaryDirectory() as scratch:
        for k in range(a.objects):
            dlo = f"random-{a.seed * 1000 + k}"
            for physics in ENGINES:
                rows.append(kept.get((dlo, physics)) or {
                    **model_error(a.task, dlo, physics, a.samples, a.data_seed, Path(scratch)),
                    "samples_collected": a.samples, "data_seed": a.data_seed})
                measured.write_text("".join(json.dumps(r) + "\n" for r in rows))
                r = rows[-1]
                print(f"{dlo} {physics}: offline mean {r['relative_error']:.3f} (median {r['median_relative_error']:.3f}), "
                      f"online {r['online_relative_error']:.3f} ({r['online_median_relative_error']:.3f})", flush=True)
    methods = sorted({m for k in range(a.objects) for m in (sweep_successes(a.sweep, k) if a.sweep else {})})
    lines = [f"Shipped {a.task} model's relative error ‖ẋ − Ĵṙ‖/‖ẋ‖, {a.samples} samples of random motion per object "
             f"and engine (`dlo collect --seed {a.data_seed}`), mean (median)" +
             (f"; beside, each method's successes in {a.sweep} (MuJoCo) and their average task error" if a.sweep else ""), "",
             "| object | PyBullet offline | PyBullet online | MuJoCo offline | MuJoCo online | MuJoCo − PyBullet "
             "(offline mean) |" + "".join(f" {m} |" for m in methods),
             "|---|---|---|---|---|---|" + "---|" * len(methods)]
    for k in range(a.objects):
        pb, mj = rows[2 * k], rows[2 * k + 1]
        won = sweep_successes(a.sweep, k) if a.sweep else {}
        cells = [f"{r[key]:.1%} ({r[key.replace('relative', 'median_relative', 1)]:.1%})" for r in (pb, mj)
                 for key in ("relative_error", "online_relative_error")]
        lines.append(f"| {pb['object']} | " + " | ".join(cells) + " | "
                     f"{mj['relative_error'] - pb['relative_error']:+.1%} |" +
                     "".join(f" {won.get(m, '')} |" for m in methods))
    (a.out / "table.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
