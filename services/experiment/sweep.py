"""`dlo sweep`: methods over many objects, a goals file per object, and how success varies across objects.

    out/objects/obj-<k>/goals.json     the object's goals (as `dlo goals make`, seed S + k)
    out/runs/<method>/obj-<k>/         one `dlo eval` run per object and method (cases.jsonl, summary.json, ...)
                                       (--sequence: the object's goals one after another, as `dlo eval --sequence`)
    out/summary.json, table.md, success.png

Resumable: goals files and finished runs are kept, so an interrupted sweep runs only what is missing (a
run cut off half-way starts again). The figures across objects are pure functions of the runs' summaries.
"""

from __future__ import annotations

import json
import shlex
from pathlib import Path
from typing import Callable, Literal

import numpy as np
from pydantic import BaseModel, Field

from schemas.paper import TIME_BUDGET_S
from schemas.tasks import TaskName
from services.core.choices import DEFAULT_PHYSICS, PhysicsName
from services.robot_io.twin.catalogue import HELD_OUT, DLOParams, ood_dlo, random_dlo

ObjectSource = Literal["random", "held-out", "ood"]


class SweepConfig(BaseModel):
    task: TaskName
    objects: int = Field(10, ge=1, description="objects to draw (held-out: at most the catalogue's)")
    goals_per_object: int = Field(100, ge=1)
    methods: list[str] = Field(default_factory=lambda: ["ours"])
    seed: int = Field(0, ge=0, description="objects are drawn with seed·1000 + k, object k's goals with seed + k")
    source: ObjectSource = Field("random", description="random: drawn from the training distribution (never "
                                                        "trained on); held-out: the catalogue's; ood: outside "
                                                        "the training ranges of length, stiffness and curvature")
    workers: int = Field(2, ge=1, le=64)
    physics: PhysicsName = Field(DEFAULT_PHYSICS, description="the twin's engine: the goals are made on it (their "
                                                              "files say so) and every method runs on it")
    time_budget_s: float = Field(TIME_BUDGET_S, gt=0, description="control time per goal, s of sim time (the paper: 30 s)")
    sequence: bool = Field(False, description="run each object's goals one after another, each from where the last "
                                              "one left the object (the first from the straight start), as an "
                                              "operator's session; the objects run side by side on the workers")


def sweep_objects(source: ObjectSource, count: int, seed: int) -> list[DLOParams]:
    """The objects of a sweep, the same for the same arguments."""
    if source == "held-out":
        return list(HELD_OUT[:count])
    draw = random_dlo if source == "random" else ood_dlo
    return [draw(seed * 1000 + k) for k in range(count)]


def interval_across_objects(rates: list[float], confidence: float = 0.95, resamples: int = 10_000) -> tuple[float, float]:
    """Bootstrap percentile interval of the mean of per-object rates (objects resampled with replacement;
    a fixed generator, so the same rates give the same interval)."""
    r = np.asarray(rates, dtype=float)
    if r.size == 1:
        return float(r[0]), float(r[0])
    rng = np.random.default_rng(0)
    means = r[rng.integers(0, r.size, size=(resamples, r.size))].mean(axis=1)
    tail = 100 * (1 - confidence) / 2
    return float(np.percentile(means, tail)), float(np.percentile(means, 100 - tail))


def method_figures(runs: list[dict]) -> dict:
    """One method's figures over its per-object run summaries (each as `dlo eval` writes it)."""
    cases = sum(s["cases"] for s in runs)
    successes = sum(s["successes"] for s in runs)
    weighted = [(s["avg_task_error_cm"], s["successes"]) for s in runs if s["successes"]]
    times = [(s["avg_task_time_s"], s["successes"]) for s in runs if s["successes"]]
    lo, hi = interval_across_objects([s["success_rate"] for s in runs])
    return {
        "cases": cases, "successes": successes, "success_rate": successes / cases if cases else None,
        "success_rate_spread": [lo, hi],
        "avg_task_error_cm": sum(e * n for e, n in weighted) / successes if successes else None,
        "avg_task_time_s": sum(t * n for t, n in times) / successes if successes else None,
        "objects": [{"object": s["object"], "success_rate": s["success_rate"],
                     "avg_task_error_cm": s["avg_task_error_cm"]} for s in runs],
    }


def sweep_table(summary: dict) -> str:
    """Markdown: a row per method."""
    lines = ["| method | success | 95 % interval across objects | avg task error (cm) | avg task time (s) | objects |",
             "|---|---|---|---|---|---|"]
    fmt = lambda v, d: "-" if v is None else f"{v:.{d}f}"  # noqa: E731
    for method, f in summary["methods"].items():
        lo, hi = f["success_rate_spread"]
        lines.append(f"| {method} | {f['successes']}/{f['cases']} | {100 * lo:.1f}-{100 * hi:.1f} % | "
                     f"{fmt(f['avg_task_error_cm'], 3)} | {fmt(f['avg_task_time_s'], 2)} | {len(f['objects'])} |")
    return "\n".join(lines) + "\n"


def plot_sweep(summary: dict, path: Path) -> None:
    """Each object's success rate per method, with the pooled rate and its interval."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = list(summary["methods"])
    fig, ax = plt.subplots(figsize=(1.8 + 1.4 * len(methods), 3.6))
    for i, method in enumerate(methods):
        f = summary["methods"][method]
        rates = [100 * o["success_rate"] for o in f["objects"]]
        ax.scatter(i + np.linspace(-0.15, 0.15, len(rates)), rates, s=14, color="tab:blue", alpha=0.7)
        lo, hi = f["success_rate_spread"]
        ax.errorbar(i + 0.3, 100 * f["success_rate"], yerr=[[100 * (f["success_rate"] - lo)], [100 * (hi - f["success_rate"])]],
                    fmt="o", color="black", capsize=4)
    ax.set_xticks(range(len(methods)), methods)
    ax.set_ylabel("success per object (%)")
    ax.set_title(f"{summary['task']} ({summary.get('physics', 'pybullet')}): {summary['objects']} {summary['source']} objects "
                 f"x {summary['goals_per_object']} goals")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run_sweep(cfg: SweepConfig, out: Path, ray: str | None = None, command: str = "",
              on_run: Callable[[str, str, dict], None] = lambda method, obj, summary: None,
              on_case: Callable[[str, str, dict], None] = lambda method, obj, case: None) -> dict:
    """Every method on every object's goals (skipping what `out` already holds); writes and returns the summary.
    `on_case(method, object, case)` as each case of a run ends (--sequence: as each object's sequence ends),
    `on_run(method, object, summary)` as a run ends or is found done."""
    from services.experiment.runner import run_cases, run_sequences
    from services.provenance import made_with
    from services.robot_io.goals import load_goals, make_goals
    from services.robot_io.parallel import WorkerPool

    out.mkdir(parents=True, exist_ok=True)
    objects = sweep_objects(cfg.source, cfg.objects, cfg.seed)
    runs: dict[tuple[str, int], dict] = {}
    with WorkerPool(cfg.workers, ray) as pool:  # one for the whole sweep: its workers start once
        goals_paths, goal_counts = [], []
        for k, dlo in enumerate(objects):
            goals_path = out / "objects" / f"obj-{k}" / "goals.json"
            if not goals_path.exists():
                goals_path.parent.mkdir(parents=True, exist_ok=True)
                make_goals(cfg.task, dlo, cfg.goals_per_object, seed=cfg.seed + k, pool=pool,
                           physics=cfg.physics).save(goals_path)
            gf = load_goals(goals_path)
            if gf.physics != cfg.physics:
                raise ValueError(f"{goals_path} was made on the {gf.physics} twin, this sweep runs {cfg.physics}: "
                                 "another --out")
            goals_paths.append(goals_path)
            goal_counts.append(len(gf.goals))
        todo = []
        for k, dlo in enumerate(objects):
            for method in cfg.methods:
                done = out / "runs" / method / f"obj-{k}" / "summary.json"
                if done.exists():
                    runs[method, k] = json.loads(done.read_text())
                    on_run(method, dlo.name, runs[method, k])
                else:
                    todo.append((method, k))
        if cfg.sequence:  # each object's sequence is one job: the objects run side by side
            jobs = [(_eval_config(cfg, method), goals_paths[k], range(goal_counts[k])) for method, k in todo]
            for (method, k), cases in zip(todo, run_sequences(jobs, pool)):
                for case in cases:
                    on_case(method, objects[k].name, case)
                runs[method, k] = _write_run(cfg, out, method, k, objects[k], goals_paths[k], cases, command)
                on_run(method, objects[k].name, runs[method, k])
        else:
            for method, k in todo:
                cases = run_cases(_eval_config(cfg, method), goals_paths[k], range(goal_counts[k]), pool,
                                  lambda case, method=method, k=k: on_case(method, objects[k].name, case))
                runs[method, k] = _write_run(cfg, out, method, k, objects[k], goals_paths[k], cases, command)
                on_run(method, objects[k].name, runs[method, k])
    summary = {"task": cfg.task, "source": cfg.source, "objects": len(objects), "goals_per_object": cfg.goals_per_object,
               "seed": cfg.seed, "physics": cfg.physics, "sequence": cfg.sequence, "command": command, "config": cfg.model_dump(),
               "methods": {m: method_figures([runs[m, k] for k in range(len(objects))]) for m in cfg.methods},
               "made_with": made_with()}
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    (out / "table.md").write_text(sweep_table(summary))
    plot_sweep(summary, out / "success.png")
    return summary


def _eval_config(cfg: SweepConfig, method: str):
    from services.experiment.config import EvalConfig

    return EvalConfig.build(cfg.task, method, time_budget_s=cfg.time_budget_s)


def _write_run(cfg: SweepConfig, out: Path, method: str, k: int, dlo: DLOParams, goals_path: Path, cases: list[dict],
               command: str) -> dict:
    """One method's run on object k, written as `dlo eval` writes it (with the command that re-runs it); its summary."""
    from services.experiment.report import summarize, write_outputs
    from services.experiment.runner import offline_model

    run_dir = out / "runs" / method / f"obj-{k}"
    eval_cfg = _eval_config(cfg, method)
    parallel = [] if cfg.sequence else ["--workers", str(cfg.workers)]
    rerun = shlex.join(["dlo", "eval", "--task", cfg.task, "--method", method, "--goals", str(goals_path), *parallel,
                        *(["--sequence"] if cfg.sequence else []), "--budget-s", f"{cfg.time_budget_s:g}", "--quiet",
                        "--out", str(run_dir)])
    samples, version = offline_model(eval_cfg)
    summary = summarize(cases, task=cfg.task, method=method, offline_samples=samples, model_version=version,
                        tolerance_m=eval_cfg.tolerance_m, time_budget_s=eval_cfg.time_budget_s,
                        **({"sequence": True} if cfg.sequence else {}),
                        goals=str(goals_path), object=dlo.name, command=rerun, sweep_command=command,
                        parameters=json.loads(eval_cfg.model_dump_json()))
    write_outputs(run_dir, cases, summary)
    return summary
