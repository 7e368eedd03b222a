"""`dlo physics-gap`: one object driven identically in both twins' engines, and how far apart they are."""

from __future__ import annotations

import json
import shlex
import sys
from pathlib import Path

import click

from schemas.paper import CONTROL_PERIOD_S
from schemas.tasks import TASKS
from services.robot_io.options import dlo_options


@click.command("physics-gap")
@click.option("--task", type=click.Choice([t for t in TASKS if t != "real2d"]), default="2d", show_default=True)
@dlo_options(default="test")
@click.option("--seconds", type=click.FloatRange(min=0.1, max=3600), default=60.0, show_default=True,
              help="Length of the end trajectory, s of sim time (10 Hz steps).")
@click.option("--seed", type=click.IntRange(0), default=0, show_default=True, help="Seed of the random end motion.")
@click.option("--model", "model_path", type=click.Path(exists=True, dir_okay=False, path_type=Path), default=None,
              help="RBFN checkpoint whose Ĵ·ṙ is also compared with each engine's ẋ (default: the task's shipped one).")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path), required=True,
              help="Directory for gap.json (summary and time series), gap.md and gap.png.")
def physics_gap(task, dlo, seconds, seed, model_path, out_dir):
    """Drive one object with the same end trajectory in the PyBullet and the MuJoCo twin (the training data's
    random motion) and report how far apart their features are over time, the relative error of each engine's
    J·ṙ (its ẋ) against the other's ẋ, and the shipped offline model's error on each.

    \b
    Examples:
      dlo physics-gap --task 2d --dlo test --seconds 60 --out results/physics-gap-2d
      dlo physics-gap --task 3d --dlo train-4 --seconds 30 --seed 2 --out /tmp/gap-3d
    """
    from services.estimator.model import load_checkpoint, shipped_model_path
    from services.experiment.physics_gap import drive, end_trajectory, gap_report, gap_table, plot_gap
    from services.core.choices import PHYSICS
    from services.robot_io.physics import make_twin

    steps = int(round(seconds / CONTROL_PERIOD_S))
    r_dots = end_trajectory(task, dlo, steps, seed)
    runs = {p: drive(make_twin(p, task, dlo=dlo, render_table=False), r_dots) for p in PHYSICS}
    model = load_checkpoint(model_path or shipped_model_path(task))
    report = gap_report(runs, r_dots, model=model)
    command = shlex.join(["dlo", "physics-gap", *sys.argv[2:]])
    report["summary"].update(task=task, object=dlo.model_dump(), seed=seed, command=command)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "gap.json").write_text(json.dumps(report) + "\n")
    table = gap_table(report)
    (out_dir / "gap.md").write_text(f"# PyBullet against MuJoCo: {dlo.name}, {task}, {seconds:g} s\n\n`{command}`\n\n{table}")
    plot_gap(report, out_dir / "gap.png", f"{task}, {dlo.name}: the same end trajectory in both engines")
    click.echo(table.rstrip())
    click.echo(f"{out_dir}: gap.json, gap.md, gap.png")
