"""`dlo sweep`: the experiment over many objects, with the spread of success across them."""

from __future__ import annotations

import shlex
import sys
import time
from pathlib import Path

import click

from schemas.paper import TIME_BUDGET_S
from schemas.tasks import TASKS
from services.experiment.config import METHODS
from services.options import physics_option, ray_option


@click.command("sweep")
@click.option("--task", type=click.Choice(list(TASKS)), required=True)
@click.option("--objects", type=click.IntRange(1), default=10, show_default=True, help="Objects to draw.")
@click.option("--goals-per-object", type=click.IntRange(1), default=100, show_default=True)
@click.option("--methods", default="ours", show_default=True,
              help=f"Comma-separated, from: {', '.join(METHODS)}.")
@click.option("--seed", type=click.IntRange(0), default=0, show_default=True,
              help="Object k is drawn with seed·1000 + k, its goals made with seed + k.")
@click.option("--dlo", "source", type=click.Choice(["random", "held-out", "ood"]), default="random", show_default=True,
              help="random: new objects from the training distribution; held-out: the catalogue's held-out "
                   "objects; ood: outside the training ranges (length, stiffness, rest curvature).")
@click.option("--workers", type=click.IntRange(1, 64), default=2, show_default=True, help="Spawned processes.")
@click.option("--budget-s", "time_budget_s", type=click.FloatRange(min=0, min_open=True), default=TIME_BUDGET_S, show_default=True,
              help="Control time per goal, s of sim time (the paper: 30 s).")
@click.option("--sequence", is_flag=True,
              help="Run each object's goals one after another, each from where the last one left the object "
                   "(the first from the straight start), as an operator's session; the objects run side by side "
                   "on the workers, and the progress bar moves as each object's sequence ends.")
@ray_option
@physics_option()
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path), required=True,
              help="Directory for the goals, the runs, summary.json, table.md and success.png; an interrupted "
                   "sweep given the same directory runs only what is missing.")
@click.option("--quiet", is_flag=True, help="No progress bar.")
def sweep(task, objects, goals_per_object, methods, seed, source, workers, time_budget_s, sequence, ray_address,
          physics, out_dir, quiet):
    """Draw objects, make goals for each, run every method on them, and report each method's success
    rate with its 95 % interval across objects (bootstrap over objects), average task error and time.

    \b
    Examples:
      dlo sweep --task 2d --objects 10 --goals-per-object 100 --methods ours,ours-offline --seed 1 --out results/sweep-2d
      dlo sweep --task 2d --objects 5 --goals-per-object 20 --dlo ood --methods ours,ours-offline --out /tmp/ood
      dlo sweep --task 3d --objects 2 --goals-per-object 10 --ray local --out /tmp/sweep-3d
      dlo sweep --task 3d --objects 10 --goals-per-object 100 --sequence --seed 1 --out results/sweep-3d-sequence
      dlo sweep --task 3d --objects 10 --goals-per-object 100 --methods ours,ours-offline,wls --physics mujoco --seed 1 --out results/transfer-3d
    """
    from tqdm import tqdm

    from services.experiment.sweep import SweepConfig, run_sweep, sweep_objects

    names = [m.strip() for m in methods.split(",") if m.strip()]
    unknown = [m for m in names if m not in METHODS]
    if unknown or not names:
        raise click.BadParameter(f"unknown method(s) {', '.join(unknown) or '(none given)'}; choose from "
                                 f"{', '.join(METHODS)}", param_hint="--methods")
    cfg = SweepConfig(task=task, objects=objects, goals_per_object=goals_per_object, methods=names, seed=seed,
                      source=source, workers=workers, time_budget_s=time_budget_s, sequence=sequence, physics=physics)
    started = time.perf_counter()
    counted: dict[tuple[str, str], int] = {}  # cases of each run already on the bar
    with tqdm(total=len(sweep_objects(source, objects, seed)) * len(names) * goals_per_object, unit="case",
              desc=f"sweep {task}", disable=quiet) as bar:
        def on_case(method, obj, case):
            counted[method, obj] = counted.get((method, obj), 0) + 1
            bar.update(1)
            bar.set_postfix_str(f"{method} {obj}")

        def on_run(method, obj, summary):  # a run found done adds its cases at once
            bar.update(summary["cases"] - counted.get((method, obj), 0))
            bar.set_postfix_str(f"{method} {obj}: {summary['successes']}/{summary['cases']}")

        summary = run_sweep(cfg, out_dir, ray=ray_address, command=shlex.join(["dlo", "sweep", *sys.argv[2:]]),
                            on_run=on_run, on_case=on_case)
    click.echo((out_dir / "table.md").read_text().rstrip())
    click.echo(f"{out_dir}: {summary['objects']} objects x {goals_per_object} goals, "
               f"{time.perf_counter() - started:.0f} s wall")
