"""`dlo eval --via-bus`: the same cases through the real services on sim clock, as separate processes.

A router and `dlo estimator` run for the whole evaluation; each case gets a fresh `dlo robot-io --clock sim`
(the straight start) and a fresh `dlo controller --clock sim --stop-when budget`; the goal goes out on the
bus as any client would send it, and the case is scored from the features robot_io published. Only the
methods the services implement (ours, ours-offline) run this way.
"""

from __future__ import annotations

import os
import subprocess
import tempfile
import threading
import time
from pathlib import Path
from typing import Callable, Iterable

import numpy as np
import zenoh

from schemas import keys
from schemas.messages import EndEffectorState, FeaturePositions, GoalOutcome, GoalResponse, JacobianReply
from services.bus import Bus, BusConfig
from services.bus.inbox import Inbox
from services.controller.scoring import score_trajectory
from services.core.sample import target_error, task_error_norm
from services.estimator.adaptive import OnlineConfig
from services.experiment.config import EvalConfig
from services.experiment.runner import bend_sign, last_window
from services.processes import DLO_COMMAND, free_port, stop_process, wait_for_port
from services.robot_io.goals import GoalsFile, load_goals
from services.robot_io.twin.catalogue import DLOParams, resolve_one

ROOT = Path(__file__).resolve().parents[2]
START_TIMEOUT_S = 60.0


def object_options(obj: DLOParams) -> list[str]:
    """The `--dlo` option that makes robot_io simulate exactly this object (a catalogue name, random-N, ood-N)."""
    try:
        named = resolve_one(obj.name)
    except ValueError:
        named = None
    if named != obj:
        raise ValueError(f"--via-bus needs an object robot_io can name (the catalogue, random-N or ood-N); "
                         f"the goals file holds {obj.name!r} with other parameters")
    return ["--dlo", obj.name]


def estimator_options(cfg: EvalConfig) -> list[str]:
    """`dlo estimator` flags for cfg.online; ValueError for settings that the command cannot take."""
    o, d = cfg.online, OnlineConfig()
    flags = {"eta1": "--eta1", "eta2": "--eta2", "hold_off_s": "--hold-off-s", "max_step_gain": "--max-step-gain"}
    fixed = {k for k in OnlineConfig.model_fields if k not in ("enabled", *flags)}
    differ = sorted(k for k in fixed if getattr(o, k) != getattr(d, k))
    if differ:
        raise ValueError(f"--via-bus: `dlo estimator` has no flag for {', '.join(differ)}")
    args = [a for k, flag in flags.items() for a in (flag, repr(getattr(o, k)))]
    return args + ([] if o.enabled else ["--offline"])


class Stack:
    """The processes of one evaluation and a session on their router."""

    def __init__(self, cfg: EvalConfig, gf: GoalsFile, log_dir: Path):
        self.cfg, self.gf, self.log_dir = cfg, gf, log_dir
        self.port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.procs: dict[str, subprocess.Popen] = {}
        self.robot_args = ["robot-io", "--backend", "twin", "--physics", cfg.physics or gf.physics, "--task", cfg.task, "--clock", "sim",
                           "--feature-count", str(gf.m), *object_options(gf.object)]
        self.controller_config = log_dir / "controller.json"
        self.controller_config.write_text(cfg.controller.model_copy(update={"dlo_length_m": gf.object.length_m})
                                          .model_dump_json())
        self.controller_args = ["controller", "--config", str(self.controller_config)]  # the file holds every setting
        model = ["--model", str(cfg.model_path)] if cfg.model_path else []
        self.estimator_args = ["estimator", "--task", cfg.task, *model, "--state-file", str(log_dir / "estimator.npz"),
                               "--no-resume", *estimator_options(cfg)]

    def spawn(self, name: str, args: list[str]) -> None:
        log = open(self.log_dir / f"{name}.log", "ab")
        env = {**os.environ, "PYTHONUNBUFFERED": "1", "DLO_CONNECT": self.endpoint}
        self.procs[name] = subprocess.Popen([*DLO_COMMAND, *args], cwd=ROOT, env=env,
                                            stdout=log, stderr=subprocess.STDOUT)
        log.close()

    def stop(self, name: str, timeout_s: float = 10.0) -> None:
        proc = self.procs.pop(name, None)
        if proc is not None:
            stop_process(proc, timeout_s)

    def check_alive(self) -> None:
        for name, proc in self.procs.items():
            if proc.poll() is not None:
                raise RuntimeError(f"{name} exited with {proc.returncode}; see {self.log_dir / (name + '.log')}")

    def __enter__(self) -> "Stack":
        self.spawn("router", ["router", "--listen", self.endpoint])
        wait_for_port(self.port, START_TIMEOUT_S)
        self.spawn("estimator", self.estimator_args)
        self.session = zenoh.open(BusConfig(connect=[self.endpoint]).zenoh_config())
        self.bus = Bus(self.session, BusConfig().rig)
        if not self.bus.wait_alive("estimator", START_TIMEOUT_S):
            self.check_alive()
            raise TimeoutError("the estimator did not come up")
        return self

    def __exit__(self, *exc) -> None:
        for name in ("controller", "robot_io", "estimator"):
            self.stop(name)
        self.bus.undeclare_all()
        self.session.close()
        self.stop("router")


class CaseRecorder:
    """Collects what one case published: features by step, states, replies, the response and outcome."""

    def __init__(self):
        self.lock = threading.Lock()
        self.features: dict[int, np.ndarray] = {}
        self.states: dict[int, EndEffectorState] = {}
        self.update_count = 0
        self.responses, self.outcomes = Inbox(), Inbox()

    def on_features(self, f: FeaturePositions) -> None:
        if f.step is not None:
            with self.lock:
                self.features[f.step] = np.asarray(f.positions, dtype=float)

    def on_state(self, s: EndEffectorState) -> None:
        if s.step is not None:
            with self.lock:
                self.states[s.step] = s

    def on_reply(self, r: JacobianReply) -> None:
        self.update_count = r.update_count


def run_case_via_bus(stack: Stack, index: int) -> dict:
    """One case through the services; the same fields as the in-process runner's case."""
    cfg, gf = stack.cfg, stack.gf
    wall0 = time.perf_counter()
    rec = CaseRecorder()
    bus = stack.bus
    subs = [bus.subscribe(keys.FEATURES_TWIN, rec.on_features), bus.subscribe(keys.ROBOT_STATE, rec.on_state),
            bus.subscribe(keys.JACOBIAN_REPLY_LOG, rec.on_reply), bus.subscribe(keys.GOAL_RESPONSE, rec.responses.add),
            bus.subscribe(keys.GOAL_OUTCOME, rec.outcomes.add)]
    goal_id = f"case-{index}-{os.getpid()}-{time.time_ns()}"
    try:
        stack.spawn("robot_io", stack.robot_args)
        stack.spawn("controller", stack.controller_args)
        for service in ("robot_io", "controller"):
            if not bus.wait_alive(service, START_TIMEOUT_S):
                stack.check_alive()
                raise TimeoutError(f"{service} did not come up")
        deadline = time.monotonic() + START_TIMEOUT_S
        while 0 not in rec.features and time.monotonic() < deadline:
            stack.check_alive()
            time.sleep(0.05)
        msg = gf.goal_message(index, goal_id=goal_id, tolerance_m=cfg.tolerance_m, time_budget_s=cfg.time_budget_s)
        bus.put(keys.GOAL, msg)
        response: GoalResponse | None = rec.responses.wait(lambda r: r.goal_id == goal_id, START_TIMEOUT_S)
        outcome: GoalOutcome | None = None
        if response is not None and response.accepted:
            while outcome is None:
                stack.check_alive()
                outcome = rec.outcomes.wait(lambda o: o.goal_id == goal_id, 5.0)
    finally:
        stack.stop("controller")
        stack.stop("robot_io")
        for s in subs:
            s.undeclare()
    case = {"index": index, "goal_id": goal_id, "method": cfg.method, "task": cfg.task, "via_bus": True}
    if response is None or not response.accepted:
        return {**case, "success": False, "final_error_m": None, "task_time_s": None, "errors_m": [],
                "reason": f"goal rejected: {response.reason if response else 'no response'}",
                "wall_s": time.perf_counter() - wall0}
    goal_rec = gf.goals[index]
    desired = np.asarray(goal_rec.positions)[goal_rec.targets]
    steps = sorted(rec.features)
    period = cfg.controller.period_s
    t = np.array(steps) * period
    e = np.array([task_error_norm(target_error(rec.features[k], desired, goal_rec.targets)) for k in steps])
    score = score_trajectory(t, e, cfg.tolerance_m, cfg.time_budget_s)
    last = last_window(t, e, cfg.time_budget_s)
    final = rec.features[steps[-1]]
    states = [rec.states[k] for k in steps if k in rec.states]
    return {**case,
            "success": bool(outcome.success), "final_error_m": outcome.final_error_m,
            "task_time_s": outcome.task_time_s, "initial_error_m": float(e[0]),
            "scored_from_features": {"success": score.success, "final_error_m": score.final_error_m,
                                     "task_time_s": score.task_time_s},
            "last_second_mean_m": float(last.mean()), "last_second_max_m": float(last.max()),
            "journal_success": bool(last.max() < cfg.tolerance_m),
            "same_side": (bend_sign(final) == bend_sign(np.asarray(goal_rec.positions))) if final.shape[1] == 2 else None,
            "updates": rec.update_count,
            "clipped_steps": sum(s.clipped for s in states),
            "undone_steps": sum(any(r.startswith("step undone") for r in s.clip_reasons) for s in states),
            "reason": outcome.reason, "final_positions": np.round(final, 5).tolist(),
            "final_ends_pos": np.round(states[-1].ends_pos, 5).tolist() if states else None, "period_s": period,
            "errors_m": [round(float(v), 6) for v in e], "wall_s": round(time.perf_counter() - wall0, 3)}


def run_cases_via_bus(cfg: EvalConfig, goals_path: str | Path, indices: Iterable[int],
                      on_case: Callable[[dict], None] = lambda case: None, log_dir: Path | None = None) -> list[dict]:
    """Every case of `indices`, one after the other, through the services."""
    if not cfg.uses_model:
        raise ValueError(f"--via-bus runs the services, which implement ours and ours-offline, not {cfg.method}")
    gf = load_goals(goals_path)
    with tempfile.TemporaryDirectory(prefix="dlo-eval-bus-") as tmp:
        logs = log_dir or Path(tmp)
        logs.mkdir(parents=True, exist_ok=True)
        cases = []
        with Stack(cfg, gf, logs) as stack:
            for i in indices:
                case = run_case_via_bus(stack, int(i))
                on_case(case)
                cases.append(case)
    return cases

