"""`dlo eval`: the paper's shape-control experiment (Table II) on the twin, in process or through the bus."""

from __future__ import annotations

import json
import shlex
import sys
import time
from pathlib import Path

import click

from schemas.tasks import TASKS
from services.experiment.config import METHODS
from services.flags import given
from services.options import check_twin_cameras, check_twin_physics, physics_option, ray_option
from services.tuned import merged
from services.core.choices import FEATURE_SOURCES


def parse_cases(text: str | None, count: int) -> list[int]:
    """'' / None: all; 'N': the first N; 'a-b': a to b inclusive; 'i,j,k': those (mixable: '0-4,9')."""
    if not text:
        return list(range(count))
    if text.isdigit():
        return list(range(min(int(text), count)))
    out: list[int] = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out += list(range(int(a), int(b) + 1)) if b else [int(a)]
    bad = [i for i in out if not 0 <= i < count]
    if bad:
        raise click.BadParameter(f"cases {bad} are not in the goals file (0 to {count - 1})", param_hint="--cases")
    return out


def _set(tree: dict, path: str, value) -> None:
    """tree['a']['b'] = value for path 'a.b' (only when value is not None)."""
    if value is None:
        return
    *parents, leaf = path.split(".")
    for p in parents:
        tree = tree.setdefault(p, {})
    tree[leaf] = value


# (option, EvalConfig path, type, help). Defaults: the config models and services/tuned.py; None here means "keep it".
PARAMETERS = [
    ("--alpha", "controller.law.alpha", float, "gain α of eq. 13, 1/s [0.3]"),
    ("--max-linear-m-s", "controller.law.max_linear_m_s", float, "bound on every linear axis of ṙ, m/s [0.1]"),
    ("--max-angular-rad-s", "controller.law.max_angular_rad_s", float, "bound on every angular axis of ṙ, rad/s [0.5]"),
    ("--error-clip-m", "controller.law.error_clip_m", float, "the stacked error is clipped to this norm, m [0.2]"),
    ("--rcond", "controller.law.pinv_rcond", float, "pseudo-inverse: singular values under rcond × the largest dropped [1e-3]"),
    ("--damping", "controller.law.pinv_damping", float, "damped least squares λ in the pseudo-inverse (0: plain) [planar 0, 3d 0.02]"),
    ("--start-max-s", "controller.start.max_duration_s", float, "longest start phase, s [3]"),
    ("--online-below-m", "controller.online_below_m", float,
     "ours: update online only while the task error is under this, m (inf: always) [planar 0.1, 3d always]"),
    ("--eta1", "online.eta1", float, "ours: η1 of eq. 14 [1e-3]"),
    ("--eta2", "online.eta2", float, "ours: η2 of eq. 14 [planar 50, 3d 200]"),
    ("--hold-off-s", "online.hold_off_s", float, "ours: no online update in the first seconds of motion, s [2]"),
    ("--max-step-gain", "online.max_step_gain", float, "ours: cap on the share of the approximation error one update removes (inf: the paper's plain law) [0.1]"),
    ("--wls-window", "wls.window", int, "wls: transitions in the sliding window [20]"),
    ("--wls-forgetting", "wls.forgetting", float, "wls: weight λ^age of older transitions [0.9]"),
    ("--wls-ridge", "wls.ridge", float, "wls: pull toward the previous estimate, × probe amplitude² [0.1]"),
    ("--wls-probe-steps", "wls.probe_steps", int, "wls: steps of +a then −a per DoF in the initial probe [2]"),
    ("--replay-gain", "replay.gain_1_s", float, "replay: gain on the end pose error, 1/s [1]"),
    ("--mpc-samples", "mpc.samples", int, "fkm-mpc: sampled velocity sequences per tick (K) [48]"),
    ("--mpc-horizon-steps", "mpc.horizon_steps", int, "fkm-mpc: steps of 0.1 s in the plan (H) [4]"),
    ("--mpc-noise-share", "mpc.noise_share", float, "fkm-mpc: σ of the perturbations, × each DoF's bound [0.4]"),
    ("--mpc-temperature", "mpc.temperature", float, "fkm-mpc: λ as a share of the spread of the rollout costs [0.2]"),
    ("--mpc-control-cost", "mpc.control_cost", float, "fkm-mpc: weight of Σ‖u/bounds‖² × tolerance² in the cost [0.05]"),
    ("--mpc-seed", "mpc.seed", int, "fkm-mpc: seed of the perturbations (case i uses (seed, i)) [0]"),
    ("--tolerance-m", "tolerance_m", float, "success: final task error under this, m [0.05]"),
    ("--budget-s", "time_budget_s", float, "control time per case, s of sim time [30]"),
    ("--feature-noise-m", "realism.feature_noise_m", float,
     "realism: std of Gaussian noise on each feature coordinate the loop sees, m (vision measured ~0.0004 in 2D, "
     "~0.0009 in 3D) [0]"),
    ("--actuation-delay-steps", "realism.actuation_delay_steps", int, "realism: commands applied this many steps late [0]"),
    ("--noise-seed", "realism.seed", int, "realism: seed of the feature noise (with the case index) [0]"),
]


def parameter_options(func):
    for opt, path, typ, text in reversed(PARAMETERS):
        func = click.option(opt, path.replace(".", "__"), type=typ, default=None, help=text)(func)
    return func


@click.command("eval")
@click.option("--task", type=click.Choice(list(TASKS)), required=True)
@click.option("--method", type=click.Choice(list(METHODS)), required=True,
              help="ours: offline RBFN + online update (eq. 13-14); ours-offline: without the update; wls: online "
                   "weighted least squares after Lagneau et al. 2020; fkm-mpc: MPPI on the learned biLSTM forward "
                   "model; sac: the SAC policy trained on the environment (`dlo train-sac`); replay: drive the ends "
                   "to the goal's end poses.")
@click.option("--goals", "goals_path", type=click.Path(exists=True, dir_okay=False, path_type=Path), required=True,
              help="Goals file from `dlo goals make` (it names the object).")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path), required=True,
              help="Directory for cases.jsonl, summary.json, table.md, errors.png (while it runs: cases.partial.jsonl, "
                   "each case as it ends).")
@click.option("--cases", "cases_text", default=None, help="Subset: N (the first N), a-b, or i,j,k. Default: all.")
@click.option("--workers", type=click.IntRange(1, 64), default=2, show_default=True, help="Spawned processes.")
@ray_option
@click.option("--sequence", is_flag=True,
              help="Run the cases one after another on one object, each from where the last one ended (an operator's "
                   "session: no reset between goals); the first from the straight start. One process: --workers is "
                   "not used.")
@click.option("--via-bus", is_flag=True,
              help="Run through the real services on sim clock (router, robot-io, estimator, controller), one case "
                   "after the other; ours and ours-offline only.")
@click.option("--features", "features_source", type=click.Choice(FEATURE_SOURCES), default="twin", show_default=True,
              help="What the controller sees: the twin's ground truth, or the twin's camera through dlo vision's "
                   "pipeline (in process; through occlusion its features are partly predicted). Scored on the truth.")
@physics_option(None, "the goals file's")
@click.option("--cameras", type=click.IntRange(1, 2), default=None,
              help="--features vision, 3d: 2 adds a second RGB-D view from above, fused with the front one [1].")
@click.option("--model", "model_path", type=click.Path(exists=True, dir_okay=False, path_type=Path), default=None,
              help="The method's learned model: RBFN checkpoint (ours, ours-offline), biLSTM forward model "
                   "(fkm-mpc, `dlo train-fkm`), SAC policy (sac, `dlo train-sac`). Default: the shipped one of the task.")
@click.option("--start-phase/--no-start-phase", default=None,
              help="Bend toward the goal's branch before eq. 13 [on for planar tasks].")
@click.option("--crossing/--no-crossing", default=None,
              help="Snap a planar object to the goal's side of its chord before the start phase [on for planar tasks].")
@click.option("--approach/--no-approach", default=None,
              help="Planar: drive the ends to the poses the goal's shape implies when the object is bent to the "
                   "goal's side, instead of the start phase [on for planar tasks].")
@click.option("--recovery/--no-recovery", default=None,
              help="Recover when the error stops falling far from the goal [on].")
@parameter_options
@click.option("--config", "config_path", type=click.Path(exists=True, dir_okay=False, path_type=Path), default=None,
              help="JSON with EvalConfig fields (controller, online, wls, replay, ...), or a run's summary.json (its "
                   "recorded parameters: `rerun_command` in every summary re-runs it so); the flags win.")
@click.option("--resume", is_flag=True,
              help="Keep the cases an interrupted run of this same command left in OUT/cases.partial.jsonl and run only "
                   "the others (each case is independent; not with --sequence). The summary counts the kept ones as "
                   "resumed_cases; its wall time is this run's.")
@click.option("--quiet", is_flag=True, help="No progress bar.")
def eval_command(task, method, goals_path, out_dir, cases_text, workers, ray_address, sequence, via_bus, features_source,
                 physics, cameras,
                 model_path, start_phase,
                 crossing, approach, recovery, config_path, resume, quiet, **params):
    """Control each goal of a goals file from the straight start (--sequence: from where the last goal left
    the object) for 30 s of sim time at 10 Hz, and score it the paper's way (success: final task error under 5 cm; averages over the successful cases).

    The in-process run calls the same controller step, control law and estimator core as the services;
    --via-bus runs the services themselves. Writes one JSON line per case (cases.jsonl), summary.json,
    table.md (the layout of the paper's Table II) and errors.png (task error against time).

    \b
    Examples:
      dlo goals make --task 2d --dlo test --count 100 --seed 1 --out results/goals-2d.json
      dlo eval --task 2d --method ours --goals results/goals-2d.json --out results/control-2d-ours
      dlo eval --task 2d --method wls --goals results/goals-2d.json --out /tmp/wls --cases 10 --wls-window 30
      dlo eval --task 2d --method ours --goals results/goals-2d.json --out /tmp/bus --cases 1 --via-bus
      dlo eval --task 2d --method ours --goals results/goals-2d.json --out /tmp/seq --sequence
      dlo eval --task 3d --method ours-offline --goals goals-3d-mujoco.json --out /tmp/mj   (goals made with --physics mujoco)
      dlo eval --task 3d --method fkm-mpc --goals results/goals-3d.json --out /tmp/mpc --cases 5 --mpc-samples 64
      dlo eval --task 3d --method ours --goals results/goals-3d.json --out /tmp/vis --cases 4 --features vision
      dlo report results/control-*      # one table of every run
    """
    from tqdm import tqdm

    from services.experiment.config import EvalConfig, config_fields
    from services.experiment.report import summarize, write_outputs
    from services.experiment.runner import offline_model, run_cases, run_sequence
    from services.robot_io.goals import load_goals
    from services.robot_io.parallel import WorkerPool

    base = config_fields(json.loads(config_path.read_text())) if config_path else {}
    over: dict = {}
    for opt, path, _, _ in PARAMETERS:
        _set(over, path, params[path.replace(".", "__")])
    _set(over, "controller.crossing.enabled", crossing)
    _set(over, "controller.approach.enabled", approach)
    _set(over, "controller.stuck.enabled", recovery)
    fields = merged(base, over)
    fields.pop("task", None), fields.pop("method", None)
    if given("features_source"):
        fields["features"] = features_source
    features_source = fields.get("features", features_source)
    if physics is not None:
        fields["physics"] = physics
    if cameras is not None:
        if features_source != "vision":
            raise click.BadParameter("--cameras is for --features vision", param_hint="--cameras")
        check_twin_cameras(task, cameras)
        fields["vision"] = merged(fields.get("vision") or {}, {"cameras": cameras})
    if model_path is not None:
        fields["model_path"] = model_path
    try:
        cfg = EvalConfig.build(task, method, start_phase=start_phase, **fields)
    except ValueError as e:
        raise click.BadParameter(str(e)) from None
    gf = load_goals(goals_path)
    if gf.task != task:
        raise click.BadParameter(f"{goals_path} holds {gf.task} goals, not {task}", param_hint="--goals")
    check_twin_physics(cfg.physics or gf.physics, cfg.features == "vision")
    indices = parse_cases(cases_text, len(gf.goals))
    if resume and sequence:
        raise click.BadParameter("--sequence carries each case into the next: it cannot resume", param_hint="--resume")
    out_dir.mkdir(parents=True, exist_ok=True)
    finished = out_dir / "cases.partial.jsonl"  # each case as it ends: an interrupted run keeps what finished
    kept = finished_cases(finished, indices) if resume else []
    finished.write_text("".join(json.dumps(case) + "\n" for case in kept))
    kept_indices = {case["index"] for case in kept}
    todo = [i for i in indices if i not in kept_indices]
    started = time.perf_counter()
    with tqdm(total=len(indices), initial=len(kept), unit="case", desc=f"{task} {method}", disable=quiet) as bar:
        done = {"ok": sum(bool(case["success"]) for case in kept)}

        def on_case(case):
            with open(finished, "a") as f:
                f.write(json.dumps(case) + "\n")
            done["ok"] += bool(case["success"])
            bar.update(1)
            bar.set_postfix(success=f"{done['ok']}/{bar.n}")

        try:
            if via_bus and features_source == "vision":
                raise click.BadParameter("--features vision runs in process; --via-bus takes the controller's own "
                                         "--features", param_hint="--features")
            if sequence and via_bus:
                raise click.BadParameter("--sequence runs in process; --via-bus is not for it", param_hint="--sequence")
            if ray_address and (sequence or via_bus):
                raise click.BadParameter("--sequence and --via-bus run one case after the other here; --ray is for "
                                         "independent cases", param_hint="--ray")
            if not todo:
                cases = []
            elif sequence:
                cases = run_sequence(cfg, goals_path, todo, on_case)
            elif via_bus:
                from services.experiment.bus_runner import run_cases_via_bus

                cases = run_cases_via_bus(cfg, goals_path, todo, on_case, log_dir=out_dir / "logs")
            else:
                with WorkerPool(min(workers, len(todo)), ray_address) as pool:
                    cases = run_cases(cfg, goals_path, todo, pool, on_case)
        except (ValueError, FileNotFoundError) as e:
            raise click.ClickException(str(e)) from None
    cases = sorted(kept + list(cases), key=lambda case: case["index"])
    wall = time.perf_counter() - started
    samples, version = offline_model(cfg)
    summary = summarize(cases, task=task, method=method, offline_samples=samples, model_version=version,
                        tolerance_m=cfg.tolerance_m, time_budget_s=cfg.time_budget_s, via_bus=via_bus,
                        workers=1 if via_bus or sequence else workers, sequence=sequence, wall_time_s=round(wall, 1), goals=str(goals_path),
                        object=gf.object.name, command=shlex.join(["dlo", "eval", *sys.argv[2:]]),
                        rerun_command=rerun_command(task, method, goals_path, cases_text, sequence, via_bus, out_dir),
                        parameters=json.loads(cfg.model_dump_json()), **({"resumed_cases": len(kept)} if resume else {}))
    write_outputs(out_dir, cases, summary)
    finished.unlink(missing_ok=True)
    err, t = summary["avg_task_error_cm"], summary["avg_task_time_s"]
    click.echo(f"{out_dir}: {summary['successes']}/{summary['cases']} succeeded, average task error "
               f"{'-' if err is None else format(err, '.3f')} cm, average task time "
               f"{'-' if t is None else format(t, '.2f')} s, {wall:.0f} s wall")


def finished_cases(path: Path, indices: list[int]) -> list[dict]:
    """The cases of `indices` a run has written to its cases.partial.jsonl (none when there is no such file);
    a line cut off by the interruption is left out, to be run again."""
    if not path.exists():
        return []
    wanted, kept = set(indices), {}
    for line in path.read_text().splitlines():
        try:
            case = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(case, dict) and case.get("index") in wanted:
            kept[case["index"]] = case
    return list(kept.values())


def rerun_command(task: str, method: str, goals_path: Path, cases_text: str | None, sequence: bool, via_bus: bool,
                  out_dir: Path) -> str:
    """The command that re-runs a run with the effective settings its summary.json records (--config takes a
    summary), whatever the defaults have become since."""
    return shlex.join(["dlo", "eval", "--task", task, "--method", method, "--goals", str(goals_path),
                       *(["--cases", cases_text] if cases_text else []), *(["--sequence"] if sequence else []),
                       *(["--via-bus"] if via_bus else []), "--config", str(out_dir / "summary.json"), "--quiet",
                       "--out", f"{out_dir}-rerun"])


@click.command("report")
@click.argument("run_dirs", nargs=-1, required=True, type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option("--runs", "per_run", is_flag=True,
              help="One row per directory (task, method, success, errors, last-second success, mirror-side "
                   "finals) instead of the combined table: for ablations, where the method alone does not tell "
                   "runs apart.")
def report_command(run_dirs, per_run):
    """Print the Markdown table of finished `dlo eval` runs (each RUN_DIR holds its summary.json): by default
    the paper's Table II, a row per method and a column group per task, with the paper's own rows below.

    \b
    Examples:
      dlo report results/control-*                  # the README's table
      dlo report --runs results/ablations/*         # a row per ablation
    """
    from services.experiment.report import markdown_table, runs_table

    missing = [str(d) for d in run_dirs if not (d / "summary.json").exists()]
    if missing:
        raise click.BadParameter(f"no summary.json in {', '.join(missing)} (not a finished `dlo eval` run)",
                                 param_hint="RUN_DIRS")
    summaries = {str(d): json.loads((d / "summary.json").read_text()) for d in run_dirs}
    if per_run:
        click.echo(runs_table({Path(d).name: s for d, s in summaries.items()}), nl=False)
        return
    seen: dict[tuple[str, str, bool], str] = {}
    for d, s in summaries.items():
        other = seen.setdefault((s["task"], s["method"], bool(s.get("sequence"))), d)
        if other != d:
            raise click.BadParameter(f"{other} and {d} are both {s['task']} {s['method']}: one row each needs "
                                     f"--runs", param_hint="RUN_DIRS")
    click.echo(markdown_table(list(summaries.values())), nl=False)


@click.command("train-sac")
@click.option("--task", type=click.Choice(list(TASKS)), required=True)
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), required=True, help="Policy file to write (.pt).")
@click.option("--steps", type=click.IntRange(1), default=100_000, show_default=True,
              help="Environment steps (samples) to train on; the paper used 1M.")
@click.option("--envs", type=click.IntRange(1, 64), default=2, show_default=True,
              help="Environments, each in a spawned process.")
@click.option("--dlo", "dlo_name", default="train", show_default=True,
              help="Objects the episodes draw from (never the held-out one for reported results).")
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--learning-starts", type=click.IntRange(0), default=2000, show_default=True,
              help="Random-action steps before the first update.")
@click.option("--quiet", is_flag=True, help="No progress bar.")
def train_sac_command(task, out, steps, envs, dlo_name, seed, learning_starts, quiet):
    """Train the SAC baseline (stable-baselines3) on the twin's Gymnasium environment
    (`dlo/ShapeControl2D-v0` ...: services/envs): random goals of the training objects, reward −‖Δx‖ / 5 cm,
    30 s episodes. Writes the actor (a few hundred kB) with its training record (steps, wall time).

    \b
    Examples:
      dlo train-sac --task 2d --steps 50000 --out services/baselines/models/sac-2d.pt
      dlo eval --task 2d --method sac --goals results/goals-2d.json --out /tmp/sac --cases 10
    """
    from services.baselines.sac import SACTrainConfig, train_sac

    cfg = SACTrainConfig(task=task, steps=steps, envs=envs, dlo=dlo_name, seed=seed, learning_starts=learning_starts)
    record = train_sac(cfg, out, progress=not quiet, command=shlex.join(["dlo", "train-sac", *sys.argv[2:]]))
    ret = record["last_episodes_mean_return"]
    click.echo(f"{out}: {record['steps']} steps in {record['wall_s']:.0f} s wall, {record['episodes']} episodes, "
               f"mean return of the last episodes {'-' if ret is None else format(ret, '.1f')}")
