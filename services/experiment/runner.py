"""The in-process episode runner: one goal of a goals file, from the straight start, for the time budget.

Each tick does what the services do in sim clock, with the same code: the twin's state becomes a
`Sample`, the controller's goal core (`start_goal`, `GoalRun`) scores it and builds the estimator request
and the command, and the estimator's `JacobianServer` (the bus service's core) answers the request; only
the bus is left out. With
`features="vision"` the Sample's positions come from the twin's camera through `dlo vision`'s pipeline
(services/experiment/vision_loop.py, the prediction x̂ = x + Ĵ ṙ Δt from the last reply); a frame without
usable features holds the robot for the tick, as the controller does. The score is always the true error.

    cfg = EvalConfig.build("2d", "ours")
    case = run_case(cfg, load_goals("goals.json"), index=0)     # a dict: success, errors, ...
    with WorkerPool(2) as pool:
        cases = run_cases(cfg, "goals.json", range(100), pool)
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from schemas.tasks import task_spec
from services.controller.goal_run import GoalRun, NoCommand, start_goal
from services.controller.scoring import score_trajectory
from services.core.sample import Sample
from services.controller.validation import GoalRejected
from services.experiment.config import END_TO_END, EvalConfig
from services.experiment.realism import DelayLine, seen_features
from services.core.pose_servo import pose_velocity
from services.experiment.vision_loop import VisionLoop, predicted_motion
from services.baselines.wls import WLSJacobian
from services.robot_io.goals import GoalsFile, load_goals
from services.robot_io.parallel import WorkerPool, cached_twin, ordered

_CACHE: dict = {}  # per process: goals files and estimators, reused across the cases a worker runs


def bend_sign(positions: np.ndarray) -> int:
    """Which side of its chord (feature 0 → feature m−1) a planar shape bulges to: +1 left, −1 right, 0 none."""
    x = np.asarray(positions, dtype=float)[:, :2]
    chord = x[-1] - x[0]
    rel = x - x[0]
    area = float(np.sum(chord[0] * rel[:, 1] - chord[1] * rel[:, 0]))
    return int(np.sign(area))


def last_window(times_s: np.ndarray, errors_m: np.ndarray, budget_s: float, window_s: float = 1.0) -> np.ndarray:
    """The errors of the last `window_s` of the budget (the authors' journal scoring uses the last second)."""
    return errors_m[times_s >= budget_s - window_s - 1e-9]


def jacobian_source(cfg: EvalConfig, m: int):
    """What answers the Jacobian requests: the estimator service's core for ours/ours-offline, WLS for wls."""
    if cfg.method == "wls":
        return WLSJacobian(cfg.task, m, cfg.wls)
    if cfg.method == "replay":
        return None
    key = ("estimator", cfg.task, str(cfg.model_path), cfg.online.model_dump_json())
    if key not in _CACHE:
        from services.estimator.adaptive import load_adaptive
        from services.estimator.jacobian_server import JacobianServer

        _CACHE[key] = JacobianServer(load_adaptive(cfg.task, cfg.model_path, cfg.online), reset_on_new_goal=True)
    return _CACHE[key]


def learned_model(cfg: EvalConfig, m: int = 8):
    """fkm-mpc: the biLSTM forward model; sac: the SAC policy (per process, loaded once)."""
    key = ("learned", cfg.task, cfg.method, str(cfg.model_path), m)
    if key not in _CACHE:
        from services.estimator.samples import file_sha256

        if cfg.method == "fkm-mpc":
            from services.estimator.forward_models import load_forward, shipped_fkm_path

            path = cfg.model_path or shipped_fkm_path(cfg.task)
            model = load_forward(path)
            task = model.meta["task"]
        else:
            from services.baselines.sac import load_policy, shipped_policy_path

            path = cfg.model_path or shipped_policy_path(cfg.task)
            model = load_policy(path, m)
            task = model.record["config"]["task"]
        if task != cfg.task:
            raise ValueError(f"{path} is a {cfg.method} model of task {task}, not {cfg.task}")
        model.version = f"{'bilstm' if cfg.method == 'fkm-mpc' else 'sac'}-{task}@{file_sha256(path)[:12]}"
        _CACHE[key] = model
    return _CACHE[key]


def case_controller(cfg: EvalConfig, goal, m: int, length_m: float, index: int):
    """The per-goal controller of an end-to-end method (fkm-mpc: a fresh plan, seeded by the case)."""
    from services.baselines.fkm_mpc import MPCController
    from services.baselines.sac import SACController

    if cfg.method == "fkm-mpc":
        return MPCController(task_spec(cfg.task), learned_model(cfg, m), cfg.mpc, goal, length_m, seed=[cfg.mpc.seed, index])
    return SACController(learned_model(cfg, m), goal, m)


def offline_model(cfg: EvalConfig) -> tuple[int, str]:
    """(training samples, version) of the offline model; (0, "") for methods without one. SAC: the environment
    steps it was trained on (the paper's Table II counts them in the same column)."""
    if cfg.method == "fkm-mpc":
        model = learned_model(cfg)
        return int(model.meta.get("train_samples", 0)), model.version
    if cfg.method == "sac":
        policy = learned_model(cfg)
        return int(policy.record["steps"]), policy.version
    if not cfg.uses_model:
        return 0, ""
    model = jacobian_source(cfg, 8).est.model
    return int(model.meta.get("data", {}).get("samples") or model.meta.get("train_samples") or 0), model.version


def run_case(cfg: EvalConfig, gf: GoalsFile, index: int, goal_id: str | None = None, from_start: bool = True) -> dict:
    """Control goal `index` of `gf` for the time budget; the case as a JSON-ready dict.

    from_start: reset the twin to the straight start first (False: go on from wherever the last case left it)."""
    wall0 = time.perf_counter()
    spec = task_spec(cfg.task)
    if gf.task != cfg.task:
        raise ValueError(f"the goals file is for task {gf.task}, not {cfg.task}")
    goal_id = goal_id or f"case-{index}"
    period = cfg.controller.period_s
    physics = cfg.physics or gf.physics
    if cfg.features == "vision" and physics != "pybullet":
        raise ValueError(f"features=vision renders the PyBullet twin; the {physics} twin has no camera")
    robot = cached_twin(cfg.task, gf.object, gf.m, physics)
    if from_start:
        robot.reset()
    goal_msg = gf.goal_message(index, goal_id=goal_id, tolerance_m=cfg.tolerance_m, time_budget_s=cfg.time_budget_s)
    case: dict = {"index": index, "goal_id": goal_id, "method": cfg.method, "task": cfg.task}
    try:  # as the service starts a goal, held within the twin's limits; scored over the whole budget (the paper's)
        run = start_goal(cfg.controller.model_copy(update={"stop_when": "budget"}), goal_msg, gf.m,
                         gf.object.length_m, robot.limits)
    except GoalRejected as e:
        return {**case, "success": False, "reason": f"goal rejected: {e}", "errors_m": [], "final_error_m": None,
                "task_time_s": None, "wall_s": time.perf_counter() - wall0}
    goal, stepper = run.goal, run.stepper
    goal_rec = gf.goals[index]
    end_to_end = cfg.method in END_TO_END
    source = case_controller(cfg, goal, gf.m, gf.object.length_m, index) if end_to_end else jacobian_source(cfg, gf.m)
    command_s: list[float] = []
    applied = np.zeros(spec.n)
    times, errors = [], []
    counts = {"undone_steps": 0, "clipped_steps": 0, "updates": 0}
    eyes = VisionLoop(robot, cfg.vision) if cfg.features == "vision" else None
    counts.update({"vision_frames": 0, "vision_held_steps": 0, "vision_predicted_frames": 0} if eyes else {})
    feature_err_mm: list[float] = []
    reply_holder: dict = {}
    start_phase_s = probe_end_s = None
    stages: list[tuple[float, str, str]] = []  # (elapsed s, stage entered, why)
    reason = ""
    t0 = robot.sim_time_s
    step = 0
    realism = cfg.realism
    rng = realism.rng(index)
    delay = DelayLine(realism.actuation_delay_steps, spec.n)
    commanded = None  # what the last step applied, out of the delay line: a refusal is judged against it
    while True:
        st = robot.get_state()
        elapsed = round(st.sim_time_s - t0, 9)  # sums of 0.1 s steps: no 4.6999… in the records
        ended = run.observe(elapsed, st.features)  # scored on the true shape
        times.append(elapsed)
        errors.append(run.error_m)
        if ended:
            break
        seen = seen_features(st.features, realism.feature_noise_m, rng)
        if eyes is not None:
            view = eyes.look(st, predicted_motion(reply_holder.get("jacobian"), reply_holder.get("targets", []), gf.m,
                                                  spec.l, applied, period))
            counts["vision_frames"] += 1
            if not view.valid:  # the controller holds: zero velocity for the tick, no transition across it
                counts["vision_held_steps"] += 1
                run.forget()
                commanded = delay.push(np.zeros(spec.n))
                applied = robot.send_action(commanded, period).r_dot
                step += 1
                continue
            counts["vision_predicted_frames"] += bool(view.predicted.any())
            feature_err_mm.append(float(np.linalg.norm(view.positions - st.features, axis=1).mean() * 1e3))
            seen = view.positions
        sample = Sample(positions=seen, ends_pos=st.ends_pos, ends_quat=st.ends_quat, r_dot_applied=applied,
                        time_s=st.sim_time_s, step=step, state_step=step, commanded=commanded)
        tick0 = time.perf_counter()
        try:
            if end_to_end:
                r_dot = source.command(sample)
            else:
                r_dot = _command(cfg, spec, run, source, sample, elapsed, goal_rec, counts, reply_holder)
        except NoCommand as e:  # the service would hold and never step again: the case ends here
            reason = str(e)
            break
        command_s.append(time.perf_counter() - tick0)
        stage = "end-to-end" if end_to_end else stepper.stage  # the learned baselines have none of our stages
        if not stages or stages[-1][1] != stage:
            stages.append((elapsed, stage, stepper.stage_reason))
        if start_phase_s is None and stepper.tracking:
            start_phase_s = elapsed
        if probe_end_s is None and cfg.method == "wls" and source.initialised:
            probe_end_s = elapsed
        commanded = delay.push(r_dot)
        act = robot.send_action(commanded, period)
        applied = act.r_dot
        counts["clipped_steps"] += bool(act.clipped)
        counts["undone_steps"] += any(r.startswith("step undone") for r in act.reasons)
        run.accept(sample)
        step += 1
    t, e = np.array(times), np.array(errors)
    result = score_trajectory(t, e, goal.tolerance_m, goal.time_budget_s)
    last = last_window(t, e, goal.time_budget_s)
    ran_out = bool(t[-1] >= goal.time_budget_s - 1e-9)
    final = st.features
    case.update({
        "success": bool(result.success and ran_out),
        "final_error_m": result.final_error_m,
        "task_time_s": result.task_time_s,
        "initial_error_m": float(e[0]),
        "last_second_mean_m": float(last.mean()) if ran_out else None,
        "last_second_max_m": float(last.max()) if ran_out else None,
        "journal_success": bool(ran_out and last.max() < goal.tolerance_m),
        "same_side": (bend_sign(final) == bend_sign(np.asarray(goal_rec.positions))) if spec.l == 2 else None,
        "start_phase_s": start_phase_s,
        "stages": [[t, name] for t, name, _ in stages],
        "crossed": any(name == "crossing" for _, name, _ in stages),
        "recoveries": stepper.recoveries,
        "refused_steps": stepper.refusals,
        "probe_end_s": probe_end_s,
        **counts,
        "reason": reason or run.score.verdict(),
        "final_positions": np.round(final, 5).tolist(),
        "final_ends_pos": np.round(st.ends_pos, 5).tolist(),
        "period_s": period,
        "command_ms_mean": round(1000 * float(np.mean(command_s)), 3) if command_s else None,
        "command_ms_max": round(1000 * float(np.max(command_s)), 3) if command_s else None,
        "features": cfg.features,
        "vision_mean_error_mm": round(float(np.mean(feature_err_mm)), 3) if feature_err_mm else None,
        "errors_m": [round(float(v), 6) for v in e],
        "wall_s": round(time.perf_counter() - wall0, 3),
    })
    return case


def _command(cfg, spec, run: GoalRun, source, sample: Sample, elapsed: float, goal_rec, counts: dict,
             last_reply: dict | None = None) -> np.ndarray:
    """This tick's ṙ for the method; NoCommand when the loop would have to hold (refused, law error).
    `last_reply` gets the reply's jacobian and targets (for vision's prediction)."""
    if cfg.method == "replay":
        return pose_velocity(spec, sample.ends_pos, sample.ends_quat, np.asarray(goal_rec.ends_pos),
                             np.asarray(goal_rec.ends_quat), cfg.replay)
    reply = source.handle(run.request(sample))
    if reply.ok:
        counts["updates"] = reply.update_count
        if last_reply is not None:
            last_reply.update(jacobian=reply.jacobian, targets=reply.targets)
    r_dot = run.decide(sample, reply, elapsed)
    if cfg.method == "wls" and run.stepper.tracking and not source.initialised:
        probe = source.probe_command()
        if probe is not None:
            return probe
    return r_dot


def cached_goals(path: str | Path) -> GoalsFile:
    key = ("goals", str(Path(path).resolve()))
    if key not in _CACHE:
        _CACHE[key] = load_goals(path)
    return _CACHE[key]


def _case_job(job: tuple) -> dict:
    cfg_json, goals_path, index = job
    import torch

    torch.set_num_threads(1)  # two workers on two cores: one thread each
    return run_case(EvalConfig.model_validate_json(cfg_json), cached_goals(goals_path), index)


def run_sequence(cfg: EvalConfig, goals_path: str | Path, indices: Iterable[int],
                 on_case: Callable[[dict], None] = lambda case: None) -> list[dict]:
    """The cases of `indices` one after another on one object, here, each from wherever the last one left
    it (an operator's session: nobody resets the object between goals); the first from the straight start."""
    gf = cached_goals(goals_path)
    cases = []
    for k, index in enumerate(indices):
        case = {**run_case(cfg, gf, int(index), from_start=k == 0), "sequence_position": k}
        on_case(case)
        cases.append(case)
    return cases


def _sequence_job(job: tuple) -> tuple[int, list[dict]]:
    i, cfg_json, goals_path, indices = job
    import torch

    torch.set_num_threads(1)
    return i, run_sequence(EvalConfig.model_validate_json(cfg_json), goals_path, indices)


def run_sequences(jobs: list[tuple[EvalConfig, Path, Iterable[int]]], pool: WorkerPool) -> list[list[dict]]:
    """Several sequences (config, goals file, indices), each on one object, side by side on `pool`: each
    sequence's cases, in the order of `jobs`."""
    packed = [(i, cfg.model_dump_json(), str(Path(path).resolve()), [int(k) for k in indices])
              for i, (cfg, path, indices) in enumerate(jobs)]
    return ordered(pool.imap(_sequence_job, packed), len(packed))


def run_cases(cfg: EvalConfig, goals_path: str | Path, indices: Iterable[int], pool: WorkerPool | None = None,
              on_case: Callable[[dict], None] = lambda case: None) -> list[dict]:
    """Every case of `indices`, on `pool` (None: here, one after another), ordered by index."""
    jobs = [(cfg.model_dump_json(), str(Path(goals_path).resolve()), int(i)) for i in indices]
    cases = []
    for case in (pool or WorkerPool()).imap(_case_job, jobs):
        on_case(case)
        cases.append(case)
    return sorted(cases, key=lambda c: c["index"])
