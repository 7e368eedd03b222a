"""`dlo train`, `dlo model eval`, `dlo models build`, `dlo estimator`, `dlo offline-eval`."""

from __future__ import annotations

import json
import shlex
import subprocess
import sys
from pathlib import Path

import click
import numpy as np

from schemas.tasks import TASKS
from services.flags import given_fields
from services.core.choices import DEFAULT_PHYSICS
from services.options import bus_options, physics_option, realtime_option
from services.processes import DLO_COMMAND
from services.realtime import Realtime

TASK = click.Choice(sorted(TASKS))


mcap_paths = click.Path(exists=True, path_type=Path)


def _load_data(task: str | None, data_path: Path | None, mcap: tuple[Path, ...], rig: str):
    """Samples of a `dlo collect` file, of recordings (their logged transitions), or of both; ClickException
    when neither is given or they do not fit."""
    from services.estimator.recorded import recorded_samples
    from services.estimator.samples import concatenated, load_samples

    if data_path is None and not mcap:
        raise click.UsageError("give --data FILE or --mcap/--from-mcap PATH")
    parts = []
    if data_path is not None:
        parts.append(load_samples(data_path))
        task = task or parts[0].task
    if mcap:
        if task is None:
            raise click.UsageError("--task is needed to read transitions from recordings")
        try:
            parts.append(recorded_samples(mcap, task, rig))
        except ValueError as e:
            raise click.ClickException(str(e)) from None
    try:
        return concatenated(parts)
    except ValueError as e:
        raise click.ClickException(str(e)) from None


@click.command()
@click.option("--data", "data_path", type=click.Path(exists=True, dir_okay=False, path_type=Path), default=None,
              help="Training set written by `dlo collect`.")
@click.option("--from-mcap", "mcap", type=mcap_paths, multiple=True,
              help="Recordings (a .mcap or a directory; repeat for more) whose logged transitions are training data: "
                   "a rig's own motion as offline data (alone or added to --data).")
@click.option("--task", type=TASK, default=None, help="Task of the --from-mcap transitions (default: that of --data).")
@click.option("--rig", envvar="DLO_RIG", default="sim", show_default=True, help="Rig of the recorded keys (env DLO_RIG).")
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), required=True, help="Checkpoint to write (.pt).")
@click.option("--val-data", type=click.Path(exists=True, dir_okay=False, path_type=Path), default=None,
              help="Separate validation set (e.g. held-out objects); default: hold out --val-fraction of --data.")
@click.option("--val-fraction", type=float, default=0.1, show_default=True,
              help="Share of --data held out for validation when --val-data is not given (0: train on all).")
@click.option("--q", type=int, default=256, show_default=True, help="Number of Gaussian units.")
@click.option("--epochs", type=int, default=50, show_default=True)
@click.option("--batch-size", type=int, default=512, show_default=True)
@click.option("--lr", type=float, default=0.01, show_default=True, help="Adam learning rate.")
@click.option("--representation", type=click.Choice(["relative", "absolute"]), default="relative", show_default=True,
              help="relative: φ of eq. 7 (use this); absolute: [x; r], for the ablation only.")
@click.option("--width-scale", type=float, default=10.0, show_default=True,
              help="σ_i = rms distance to centre i × √2 × this (the authors: 10; smaller: narrower units).")
@click.option("--angular-scale", type=click.Choice(["none", "length"]), default="none", show_default=True,
              help="length: learn the angular columns of J per metre of object (scale-equivariant, as the "
                   "journal version); none: the paper's J(φ).")
@click.option("--seed", type=int, default=0, show_default=True, help="Same seed and data: same model.")
@click.option("--threads", type=int, default=1, show_default=True,
              help="torch CPU threads (more than 1 is much slower when the machine is busy).")
@click.option("--quiet", is_flag=True, help="No progress bar.")
def train(data_path, mcap, task, rig, out, val_data, val_fraction, q, epochs, batch_size, lr, representation, width_scale, angular_scale,
          seed, threads, quiet):
    """Train the RBFN Jacobian model (paper §III-B) on collected transitions.

    k-means initialises the centres and widths, then Adam minimises SmoothL1(ẋ − Ĵṙ). Prints the
    training and validation relative error ‖ẋ − Ĵṙ‖ / ‖ẋ‖. The checkpoint loads with
    torch.load(weights_only=True) and records the task, the configuration and the data's name and hash.

    \b
    Examples:
      dlo train --data data/train-2d.npz --out models/rbfn-2d.pt
      dlo train --data data/train-3d.npz --val-data data/test-3d.npz --out models/rbfn-3d.pt --seed 1
      dlo train --from-mcap runs/rec --task 2d --out models/rig-2d.pt          trained on a rig's own runs
    """
    from services.estimator.model import save_checkpoint
    from services.estimator.training import TrainConfig, split, train_rbfn

    cfg = TrainConfig(q=q, epochs=epochs, batch_size=batch_size, lr=lr, representation=representation,
                      width_scale=width_scale, angular_scale=angular_scale, seed=seed,
                      threads=threads, val_fraction=0.0 if val_data else val_fraction)
    samples = _load_data(task, data_path, mcap, rig)
    if val_data:
        from services.estimator.samples import load_samples

        train_set, val_set = samples, load_samples(val_data)
    else:
        train_set, val_set = split(samples, cfg.val_fraction, seed)
    click.echo(f"{samples.source.get('file')}: task {samples.task}, {len(train_set)} training samples"
               + (f", {len(val_set)} validation samples" if val_set is not None else ""))
    model, report = train_rbfn(train_set, cfg, val=val_set, progress=not quiet)
    if val_data:
        model.meta["val_data"] = {k: val_set.source.get(k) for k in ("file", "sha256", "samples")}
    save_checkpoint(model, out)
    click.echo(f"train relative error {report['train']['relative_error']:.1%} ({report['train']['samples']} samples)")
    if report["val"]:
        click.echo(f"validation relative error {report['val']['relative_error']:.1%} ({report['val']['samples']} samples)")
    click.echo(f"trained in {report['train_s']:.1f} s wall, {report['train_cpu_s']:.1f} s CPU (k-means "
               f"{report['kmeans_s']:.1f} s) -> {out} ({model.version})")


@click.command("train-fkm")
@click.option("--data", "data_path", type=click.Path(exists=True, dir_okay=False, path_type=Path), required=True,
              help="Training set written by `dlo collect` (the training objects).")
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), required=True, help="Checkpoint to write (.pt).")
@click.option("--val-data", type=click.Path(exists=True, dir_okay=False, path_type=Path), default=None,
              help="Data to report the 10-step rollout error on (e.g. the held-out object's); never trained on.")
@click.option("--hidden", type=int, default=64, show_default=True,
              help="Width of the biLSTM (both directions together); small keeps the MPC's rollouts fast.")
@click.option("--steps", type=int, default=3000, show_default=True, help="Adam steps.")
@click.option("--batch-size", type=int, default=256, show_default=True)
@click.option("--lr", type=float, default=1e-3, show_default=True, help="Adam learning rate.")
@click.option("--seed", type=int, default=0, show_default=True, help="Same seed and data: same model.")
@click.option("--threads", type=int, default=1, show_default=True, help="torch CPU threads.")
def train_fkm(data_path, out, val_data, hidden, steps, batch_size, lr, seed, threads):
    """Train the biLSTM forward kinematics model of FKM+MPC (after Yan et al. 2020; the paper's baseline):
    ẋ̂ = f(x, end poses, ṙ) along the chain of nodes end 0, features, end 1.

    Prints the training time and, with --val-data, the mean error of 10-step shape rollouts (the paper's
    Fig. 4 measure). The checkpoint loads with torch.load(weights_only=True).

    \b
    Examples:
      dlo collect --task 2d --dlo train --samples-per-dlo 6000 --seed 7 --out data/fkm-train-2d.npz
      dlo train-fkm --data data/fkm-train-2d.npz --val-data data/test-2d.npz --out models/bilstm-2d.pt
    """
    import time

    from services.estimator.forward_models import ForwardConfig, ForwardModel, save_forward
    from services.estimator.offline_eval import rollout_error, rollout_starts
    from services.estimator.samples import load_samples

    samples = load_samples(data_path)
    cfg = ForwardConfig(kind="bilstm", hidden=hidden, steps=steps, batch_size=batch_size, lr=lr, seed=seed, threads=threads)
    click.echo(f"{data_path.name}: task {samples.task}, {len(samples)} training samples")
    t0 = time.perf_counter()
    model = ForwardModel(cfg).fit(samples)
    model.meta["train_s"] = round(time.perf_counter() - t0, 1)
    model.meta["command"] = shlex.join(["dlo", "train-fkm", *sys.argv[2:]])
    if val_data:
        val = load_samples(val_data)
        err = rollout_error(model, val, rollout_starts(val))
        model.meta["val"] = {"file": val.source["file"], "sha256": val.source["sha256"],
                             "rollout_10_mean_m": float(err.mean()), "rollout_10_median_m": float(np.median(err))}
        click.echo(f"10-step rollout error on {val_data.name}: mean {100 * err.mean():.2f} cm, median "
                   f"{100 * np.median(err):.2f} cm ({len(err)} starts)")
    save_forward(model, out)
    click.echo(f"trained in {model.meta['train_s']:.1f} s wall -> {out}")


@click.group()
def model():
    """Inspect and evaluate trained models."""


@model.command("eval")
@click.option("--task", type=TASK, required=True)
@click.option("--model", "model_path", type=click.Path(exists=True, dir_okay=False, path_type=Path), default=None,
              help="Checkpoint; default: the shipped model of the task.")
@click.option("--data", "data_path", type=click.Path(exists=True, dir_okay=False, path_type=Path), default=None,
              help="Test set written by `dlo collect`.")
@click.option("--mcap", type=mcap_paths, multiple=True,
              help="Recordings (a .mcap or a directory; repeat for more) whose logged transitions are the test set.")
@click.option("--rig", envvar="DLO_RIG", default="sim", show_default=True, help="Rig of the recorded keys (env DLO_RIG).")
@click.option("--translate-m", type=float, default=0.0, show_default=True,
              help="Move the whole test scene by this much along each axis first (the paper's +0.2 m test).")
@click.option("--floor-m-s", type=float, default=1e-3, show_default=True,
              help="Samples with ‖ẋ‖ below this are left out (their relative error is meaningless).")
def model_eval(task, model_path, data_path, mcap, rig, translate_m, floor_m_s):
    """Relative error ‖ẋ − Ĵṙ‖ / ‖ẋ‖ of a model on a dataset, as one JSON line.

    \b
    Examples:
      dlo model eval --task 2d --data data/test-2d.npz
      dlo model eval --task 3d --model models/rbfn-3d.pt --data data/test-3d.npz --translate-m 0.2
      dlo model eval --task 2d --mcap runs/rec          on the transitions the rig made in a recorded run
    """
    from services.estimator.model import load_checkpoint, shipped_model_path
    from services.estimator.training import evaluate

    path = model_path or shipped_model_path(task)
    m = load_checkpoint(path)
    if m.task != task:
        raise click.ClickException(f"{path} is a model of task {m.task}, not {task}")
    samples = _load_data(task, data_path, mcap, rig)
    if samples.task != task:
        raise click.ClickException(f"{data_path} holds task {samples.task}, not {task}")
    if translate_m:
        samples = samples.translated(translate_m)
    result = evaluate(m, samples, floor_m_s)
    click.echo(json.dumps({**result, "task": task, "model": str(path), "model_version": m.version,
                           "data": samples.source.get("file"), "translate_m": translate_m}))


@click.group()
def models():
    """The models that ship in the package (services/estimator/models/)."""


# How the shipped models are trained, beyond the defaults (chosen by leave-one-object-out validation on the
# training objects; see services/estimator/models/README.md).
SHIPPED_TRAINING: dict[str, tuple[str, ...]] = {
    "2d": ("--angular-scale", "length"),
    "3d": ("--angular-scale", "length", "--width-scale", "3"),
    "real2d": ("--angular-scale", "length"),
}


def _dlo(*args: str) -> None:
    click.echo("$ dlo " + " ".join(args))
    subprocess.run([*DLO_COMMAND, *args], check=True)


@models.command("build")
@click.option("--task", "tasks", type=TASK, multiple=True, help="Task(s) to build; default: 2d, 3d and real2d.")
@click.option("--data-dir", type=click.Path(file_okay=False, path_type=Path), default=Path("data"), show_default=True)
@click.option("--out-dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Where the models go; default: the package's services/estimator/models/.")
@click.option("--samples-per-dlo", type=int, default=3000, show_default=True, help="Per training object.")
@click.option("--test-samples", type=int, default=10_000, show_default=True, help="Of the held-out object.")
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--workers", type=int, default=2, show_default=True)
@click.option("--reuse-data", is_flag=True, help="Skip `dlo collect` for data files that exist already.")
@physics_option()
def models_build(tasks, data_dir, out_dir, samples_per_dlo, test_samples, seed, workers, reuse_data, physics):
    """Rebuild the shipped models: `dlo collect` (training and held-out objects), then `dlo train`.

    With --physics mujoco the data comes from the MuJoCo twin and the files are named <name>-mujoco
    (data/train-2d-mujoco.npz, rbfn-2d-mujoco.pt), so the shipped PyBullet-trained models stay as they are.

    \b
    Examples:
      dlo models build                       # all three tasks (2d takes minutes, 3d longer)
      dlo models build --task 2d --reuse-data
      dlo models build --task 2d --physics mujoco --out-dir results/reverse-2d   trained on MuJoCo's objects
    """
    from services.estimator.model import MODELS_DIR

    out_dir = out_dir or MODELS_DIR
    suffix = "" if physics == DEFAULT_PHYSICS else f"-{physics}"
    for task in tasks or ("2d", "3d", "real2d"):
        files = {}
        for which in ("train", "test"):
            path = data_dir / f"{which}-{task}{suffix}.npz"
            files[which] = path
            if not (reuse_data and path.exists()):
                count = samples_per_dlo if which == "train" else test_samples
                _dlo("collect", "--task", task, "--dlo", which, "--samples-per-dlo", str(count),
                     "--seed", str(seed if which == "train" else seed + 1), "--workers", str(workers),
                     "--physics", physics, "--out", str(path))
        model = out_dir / f"rbfn-{task}{suffix}.pt"
        _dlo("train", "--data", str(files["train"]), "--val-data", str(files["test"]), "--seed", str(seed),
             *SHIPPED_TRAINING[task], "--out", str(model))
        _dlo("model", "eval", "--task", task, "--model", str(model), "--data", str(files["test"]))


@click.command()
@click.option("--task", type=TASK, required=True)
@click.option("--model", "model_path", type=click.Path(exists=True, dir_okay=False, path_type=Path), default=None,
              help="Checkpoint; default: the shipped model of the task.")
@click.option("--state-file", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Adapted weights live here (default: $XDG_STATE_HOME/dlo/estimator-<rig>-<task>.npz).")
@click.option("--no-resume", is_flag=True, help="Start from the offline weights even if a state file exists.")
@click.option("--keep-on-new-goal", is_flag=True, help="Do not reset to the offline weights when a new goal starts.")
@click.option("--offline", is_flag=True, help="Never update online (the paper's 'w/o online' ablation).")
@click.option("--eta1", type=float, default=None, help="η1: gain of the task-error term of eq. 14 [1e-3].")
@click.option("--eta2", type=float, default=None,
              help="η2: gain of the approximation-error term [the task's reported setting: planar 50, 3d 200].")
@click.option("--hold-off-s", type=float, default=None,
              help="No update during the first seconds of motion after a reset, s [2].")
@click.option("--max-step-gain", type=float, default=None,
              help="Shorten an update that would remove more than this share of the approximation error at a "
                   "fixed state (inf: the paper's plain law; > 2 diverges) [the reported setting: 0.1].")
@click.option("--save-period-s", type=float, default=10.0, show_default=True)
@click.option("--no-push", is_flag=True, help="Answer only when asked: put no Ĵ ahead of the controller's query.")
@realtime_option
@bus_options
def estimator(task, model_path, state_file, no_resume, keep_on_new_goal, offline, eta1, eta2, hold_off_s,
              max_step_gain, save_period_s, no_push, realtime, bus_config):
    """Serve Jacobians: JacobianRequest -> JacobianReply on dlo/<rig>/estimator/jacobian.

    Learns online from each request's transition (eq. 14), resets on a new goal id, republishes requests
    and replies on dlo/<rig>/estimator/log/{request,reply}, saves the adapted weights periodically and
    on exit, and resumes them on the next start. Unless --no-push, it also builds the controller's next
    request itself (from the controller's dlo/<rig>/estimator/context, the robot state and the features) and
    puts Ĵ of it on dlo/<rig>/estimator/push the moment they arrive; the controller uses it when it asks
    exactly that, and queries otherwise.

    \b
    Examples:
      dlo estimator --task 2d
      dlo estimator --task 3d --model models/rbfn-3d.pt --offline --connect tcp/127.0.0.1:7447
    """
    from services.bus.lifecycle import setup_logging
    from services.estimator.adaptive import OnlineConfig
    from services.estimator.service import EstimatorConfig, serve
    from services.tuned import online_settings

    setup_logging()
    rates = given_fields({"offline": not offline, "eta1": eta1, "eta2": eta2, "hold_off_s": hold_off_s,
                          "max_step_gain": max_step_gain},
                         {"offline": "enabled", "eta1": "eta1", "eta2": "eta2", "hold_off_s": "hold_off_s",
                          "max_step_gain": "max_step_gain"})
    cfg = EstimatorConfig(task=task, model_path=model_path, state_file=state_file, resume=not no_resume,
                          reset_on_new_goal=not keep_on_new_goal, save_period_s=save_period_s, push=not no_push,
                          online=OnlineConfig(**{**online_settings(task), **rates}))
    try:
        serve(cfg, bus_config, realtime=Realtime() if realtime else None)
    except (FileNotFoundError, ValueError) as e:
        raise click.ClickException(str(e)) from None


@click.command("offline-eval")
@click.option("--task", type=TASK, required=True)
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), required=True)
@click.option("--data", "data_path", type=click.Path(exists=True, dir_okay=False, path_type=Path), default=None,
              help="The 10 training objects (default: data/train-<task>.npz).")
@click.option("--test-data", type=click.Path(exists=True, dir_okay=False, path_type=Path), default=None,
              help="Study (a) test runs of one object (default: data/test-<task>.npz).")
@click.option("--single-data", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Study (a) training pool on the same object (default: data/single-<task>.npz; "
                   "collected with `dlo collect` when missing).")
@click.option("--study", type=click.Choice(["all", "samples", "representation"]), default="all", show_default=True)
@click.option("--sizes", default="100,300,1000,3000,10000", show_default=True,
              help="Training-set sizes of study (a), comma separated.")
@click.option("--test-samples", type=int, default=10_000, show_default=True,
              help="Test samples in (a) and per round of (b), at most (the paper: 10 000).")
@click.option("--folds", type=int, default=10, show_default=True, help="Cross-validation rounds of study (b).")
@click.option("--epochs", type=int, default=50, show_default=True, help="RBFN epochs (study (b), and (a) at least).")
@click.option("--steps", type=int, default=3000, show_default=True,
              help="Study (a): least number of gradient steps per model, whatever the training-set size.")
@click.option("--seed", type=int, default=0, show_default=True)
def offline_eval(task, out, data_path, test_data, single_data, study, sizes, test_samples, folds, epochs, steps, seed):
    """The paper's offline studies: (a) 10-step shape prediction error against the amount of training data
    for the RBFN Jacobian model, an MLP and a biLSTM forward model on one object; (b) absolute against
    relative state input, cross-validated over the training objects, with and without a 0.2 m translation
    (Table I). Writes PNG plots, Markdown tables and the raw numbers (JSON) to --out.

    \b
    Examples:
      dlo offline-eval --task 2d --out results/offline-2d/
      dlo offline-eval --task 3d --out results/offline-3d/ --study representation --folds 5
    """
    from services.estimator.offline_eval import run_offline_eval

    run_offline_eval(task, out, data_path=data_path, test_data=test_data, single_data=single_data, study=study,
                     sizes=[int(s) for s in sizes.split(",") if s], test_samples=test_samples, folds=folds,
                     epochs=epochs, seed=seed, steps=steps)
