"""Re-run a recording through today's controller and estimator cores and compare their decisions with the
recorded ones, tick by tick (`dlo replay rerun`).

    report = rerun(["runs/rec"], rig="sim")                          # the recorded settings and model
    report = rerun(["runs/rec"], controller_over={"law": {"alpha": 0.5}}, model_path="new.pt")
    report.max_command_diff, report.max_jacobian_diff, report.first_divergence

Open loop: the robot's motion is the recorded one. Every tick the controller recorded (ControllerStatus.inputs:
the state and features it acted on, the goal time, how far it got) is fed, in order, to the goal's core
(services/controller/goal_run.py, started as the controller service starts it: from the settings in the
controller's running health and the goal's validation in its response), and its Jacobian request to a JacobianServer (the estimator
service's core, with the estimator's recorded settings, learning from the recorded transitions as the
service did). The re-run's command and Ĵ are compared with the recorded VelocityCommand (by seq) and
JacobianReply (by tick). Same code, model and settings: no difference, on sim-clock and wall-clock
recordings alike (the goal time is recorded, not re-measured).
"""

from __future__ import annotations

import time
from collections import Counter, defaultdict
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Iterable

import numpy as np
from tqdm import tqdm

from schemas import keys
from schemas.keys import Key
from schemas.messages import (ControllerStatus, EndEffectorState, FeaturePositions, GoalOutcome, GoalResponse,
                              GoalShape, JacobianReply, ServiceHealth, VelocityCommand)
from services.controller.config import ControllerConfig
from services.controller.goal_run import GoalRun, NoCommand, start_goal
from services.core.rig_limits import SafetyLimits
from services.core.pairing import commanded_for
from services.core.sample import sample_of
from services.controller.validation import GoalRejected
from services.recorder.typed import typed_records
from services.tuned import controller_settings, merged

CONTROLLER_HEALTH = Key("health/controller", ServiceHealth, "the controller's health")
ESTIMATOR_HEALTH = Key("health/estimator", ServiceHealth, "the estimator's health")
RERUN_KEYS = (keys.GOAL, keys.GOAL_RESPONSE, keys.GOAL_OUTCOME, keys.CONTROLLER_STATUS, keys.ROBOT_STATE,
              keys.FEATURES_TWIN, keys.FEATURES_VISION, keys.ROBOT_COMMAND, keys.JACOBIAN_REPLY_LOG,
              CONTROLLER_HEALTH, ESTIMATOR_HEALTH)


class NotRerunnable(Exception):
    """The recording lacks what a re-run needs; str(e) says what."""


@dataclass
class GoalRerun:
    """How one goal's re-run compares with its recording."""

    goal_id: str
    ticks: int = 0
    """ticks re-run (recorded ticks that acted on a sample)"""
    commands: int = 0
    """commands compared"""
    max_command_diff: float = 0.0
    """largest |ṙ re-run − ṙ recorded| of any axis, m/s or rad/s"""
    max_jacobian_diff: float = 0.0
    """largest |Ĵ re-run − Ĵ recorded| of any entry, (m/s)/(m/s or rad/s)"""
    stage_mismatches: int = 0
    """ticks whose re-run stage differs from the recorded one"""
    decision_mismatches: int = 0
    """ticks where one side commanded, ended or held and the other did not"""
    first_divergence: dict | None = None
    """the first tick that differs: tick, goal_time_s, what differs and by how much"""
    recorded_outcome: str = ""
    rerun: bool = True
    """False: the goal could not be re-run (its notes say why)"""
    notes: list[str] = field(default_factory=list)

    def differs(self, tick: int, goal_time_s: float, what: str, **detail) -> None:
        if self.first_divergence is None:
            self.first_divergence = {"goal_id": self.goal_id, "tick": tick, "goal_time_s": round(goal_time_s, 6),
                                     "what": what, **detail}


@dataclass
class RerunReport:
    goals: list[GoalRerun]
    skipped: dict[str, int]
    notes: list[str]
    goal_time_s: float
    """the recorded goals' time, summed (sim time in sim clock), s"""
    wall_s: float
    """how long the re-run took, s"""
    cpu_s: float = 0.0
    """the CPU time it took (one thread), s: on a busy machine a fairer measure of its speed than wall_s"""

    @property
    def ticks(self) -> int:
        return sum(g.ticks for g in self.goals)

    @property
    def max_command_diff(self) -> float:
        return max((g.max_command_diff for g in self.goals), default=0.0)

    @property
    def max_jacobian_diff(self) -> float:
        return max((g.max_jacobian_diff for g in self.goals), default=0.0)

    @property
    def first_divergence(self) -> dict | None:
        return next((g.first_divergence for g in self.goals if g.first_divergence), None)

    @property
    def not_rerun(self) -> int:
        return sum(not g.rerun for g in self.goals)

    @property
    def identical(self) -> bool:
        """Every goal was re-run and nothing differs."""
        return self.first_divergence is None and not self.not_rerun

    def lines(self) -> list[str]:
        """The report for a terminal: one line per goal, then the verdict."""
        out = []
        for g in self.goals:
            line = (f"goal {g.goal_id} ({g.recorded_outcome or 'no outcome'}): {g.ticks} ticks, {g.commands} commands; "
                    f"max |Δṙ| {g.max_command_diff:.3g}, max |ΔĴ| {g.max_jacobian_diff:.3g}")
            if g.stage_mismatches or g.decision_mismatches:
                line += f"; {g.stage_mismatches} ticks in another stage, {g.decision_mismatches} other decisions"
            out.append(line)
            d = g.first_divergence
            if d:
                by = f" by {d['max_abs_diff']:.3g}" if "max_abs_diff" in d else \
                    f" (recorded {d.get('recorded')}, re-run {d.get('rerun')})"
                out.append(f"  first differs at tick {d['tick']} ({d['goal_time_s']:.2f} s into the goal): {d['what']}{by}")
            out.extend(f"  note: {n}" for n in g.notes)
        out.extend(f"note: {n}" for n in self.notes)
        if self.skipped:
            out.append("skipped invalid records: " + ", ".join(f"{t} {n}" for t, n in sorted(self.skipped.items())))
        speed = f", {self.goal_time_s / self.wall_s:.0f}x the recorded goal time" if self.wall_s > 0 and self.goal_time_s else ""
        verdict = "identical to the recording" if self.identical else "differs from the recording"
        if self.not_rerun:
            verdict = f"{self.not_rerun} of {len(self.goals)} goals could not be re-run; the rest " + (
                "differ" if self.first_divergence else "are identical")
        out.append(f"{self.ticks} ticks re-run in {self.wall_s:.2f} s{speed}: {verdict}")
        return out

    def as_json(self) -> dict:
        return {"ticks": self.ticks, "commands": sum(g.commands for g in self.goals),
                "max_command_diff": self.max_command_diff, "max_jacobian_diff": self.max_jacobian_diff,
                "identical": self.identical, "first_divergence": self.first_divergence, "goals_not_rerun": self.not_rerun,
                "goal_time_s": round(self.goal_time_s, 6), "wall_s": round(self.wall_s, 4), "cpu_s": round(self.cpu_s, 4),
                "goals": [asdict(g) for g in self.goals], "skipped": self.skipped, "notes": self.notes}


class _Index:
    """Messages looked up by a number or an id, the one logged nearest in time winning (numbers restart with a
    service, ids repeat)."""

    def __init__(self):
        self._by: dict[int | str, list[tuple[int, object]]] = defaultdict(list)

    def add(self, number: int | str | None, log_time_ns: int, message) -> None:
        if number is not None:
            self._by[number].append((log_time_ns, message))

    def near(self, number: int | str | None, log_time_ns: int):
        found = self._by.get(number) if number is not None else None
        if not found:
            return None
        return min(found, key=lambda entry: abs(entry[0] - log_time_ns))[1]


def _diff(a, b) -> float:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.shape != b.shape:
        return float("inf")
    return float(np.max(np.abs(a - b))) if a.size else 0.0


@dataclass
class _Estimator:
    """A JacobianServer built from the estimator's recorded settings (or overrides)."""

    settings: dict
    server: object
    source: dict | None  # the recorded settings it was built from (the same object until a new health message)


class _Rerun:
    def __init__(self, controller_over: dict, model_path: Path | None, online_over: dict):
        self.controller_over, self.model_path, self.online_over = controller_over, model_path, online_over
        self.notes: list[str] = []
        self.controller_settings: dict | None = None
        self.estimator_settings: dict | None = None
        self._estimator: _Estimator | None = None

    # -- the cores, built as the services build them --------------------------------------------------------

    def controller_config(self, task: str) -> ControllerConfig:
        if self.controller_settings is None:
            base = {**controller_settings(task), "task": task}
            note = "no controller settings recorded (a recording older than ServiceHealth.settings): the task's reported settings"
            if note not in self.notes:
                self.notes.append(note)
        else:
            base = self.controller_settings
        return ControllerConfig.model_validate(merged(base, self.controller_over))

    def estimator(self, task: str):
        from services.estimator.adaptive import OnlineConfig, load_adaptive
        from services.estimator.jacobian_server import JacobianServer
        from services.tuned import online_settings

        if self._estimator is not None and self._estimator.source is self.estimator_settings:
            return self._estimator.server
        recorded = dict(self.estimator_settings or {})
        if not recorded:
            recorded = {"task": task, "online": online_settings(task), "reset_on_new_goal": True}
            note = "no estimator settings recorded: the task's reported online settings and its shipped model"
            if note not in self.notes:
                self.notes.append(note)
        settings = {**recorded, "online": merged(recorded.get("online", {}), self.online_over),
                    "model_path": str(self.model_path) if self.model_path else recorded.get("model_path")}
        if self._estimator is None or self._estimator.settings != settings:
            path = settings["model_path"]
            if path and not Path(path).exists():
                self.notes.append(f"the recorded model {path} is not here: the shipped model of task {task}")
                path = None
            est = load_adaptive(task, path, OnlineConfig.model_validate(settings["online"]))
            version = recorded.get("model_version")
            if version and not self.model_path and est.version != version:
                self.notes.append(f"the recording used model {version}; re-running with {est.version}")
            self._estimator = _Estimator(settings, JacobianServer(est, bool(settings.get("reset_on_new_goal", True))),
                                         self.estimator_settings)
        self._estimator.source = self.estimator_settings  # the same settings again (a restart): the same server
        return self._estimator.server


def rerun(paths: Iterable[str | Path], rig: str = keys.DEFAULT_RIG, controller_over: dict | None = None,
          model_path: Path | None = None, online_over: dict | None = None) -> RerunReport:
    """Re-run every goal recorded in `paths`; `controller_over` (ControllerConfig fields), `model_path` and
    `online_over` (the estimator's OnlineConfig fields) replace the recorded settings. NotRerunnable when the
    recording has no tick inputs (recorded before ControllerStatus.inputs existed)."""
    import torch

    torch.set_num_threads(1)  # as the estimator service: the same BLAS path, the same bits
    wall0, cpu0 = time.perf_counter(), time.process_time()
    skipped: Counter[str] = Counter()
    records = list(typed_records(paths, rig, RERUN_KEYS, skipped))
    states, commands, replies, shapes = _Index(), _Index(), _Index(), _Index()
    features = {keys.FEATURES_TWIN.suffix: _Index(), keys.FEATURES_VISION.suffix: _Index()}
    for r in records:
        msg = r.message
        if isinstance(msg, EndEffectorState):
            states.add(msg.seq, r.log_time_ns, msg)
        elif isinstance(msg, FeaturePositions):
            features[r.key.suffix].add(msg.seq, r.log_time_ns, msg)
        elif isinstance(msg, VelocityCommand):
            commands.add(msg.seq, r.log_time_ns, msg)
        elif isinstance(msg, JacobianReply):
            replies.add(msg.tick, r.log_time_ns, msg)
        elif isinstance(msg, GoalShape):  # looked up by id: the recorder may log the answer before the goal
            shapes.add(msg.goal_id, r.log_time_ns, msg)
    if not any(isinstance(r.message, ControllerStatus) and r.message.inputs is not None for r in records):
        raise NotRerunnable(f"no controller tick on rig {rig} in this recording says what it computed from "
                            "(ControllerStatus.inputs): it was recorded before dlo recorded tick inputs, no goal ran, "
                            "or its rig is another (--rig)")
    run = _Rerun(controller_over or {}, model_path, online_over or {})
    goals: list[GoalRerun] = []
    current: tuple[GoalRerun, GoalRun] | None = None
    task = next((r.message.task for r in records if isinstance(r.message, (EndEffectorState, VelocityCommand))), None)
    goal_time_s = 0.0
    last_goal_time_s = 0.0
    for r in tqdm(records, desc="rerun", unit="msg", disable=None, leave=False):  # a bar on terminals only
        msg = r.message
        if isinstance(msg, ServiceHealth):
            if msg.state == "running" and msg.settings is not None:
                if r.key is CONTROLLER_HEALTH:
                    run.controller_settings = msg.settings
                    task = msg.settings.get("task", task)
                else:
                    run.estimator_settings = msg.settings
        elif isinstance(msg, GoalResponse) and msg.accepted:
            goal_time_s += last_goal_time_s
            last_goal_time_s = 0.0
            current = _start_goal(run, msg, shapes.near(msg.goal_id, r.log_time_ns), task, goals)
        elif isinstance(msg, GoalOutcome):
            if current is not None and current[0].goal_id == msg.goal_id:
                current[0].recorded_outcome = msg.result or ("succeeded" if msg.success else "failed")
                current = None
        elif isinstance(msg, ControllerStatus) and current is not None and msg.goal_id == current[0].goal_id:
            if msg.inputs is not None:
                last_goal_time_s = max(last_goal_time_s, msg.inputs.goal_time_s)
            _tick(run, current, msg, r.log_time_ns, states, features, commands, replies)
    goal_time_s += last_goal_time_s
    return RerunReport(goals, dict(skipped), run.notes, goal_time_s, time.perf_counter() - wall0,
                       time.process_time() - cpu0)


def _start_goal(run: _Rerun, response: GoalResponse, shape: GoalShape | None, task: str | None,
                goals: list[GoalRerun]):
    goal = GoalRerun(response.goal_id)
    goals.append(goal)
    if shape is None or task is None:
        goal.notes.append("its GoalShape (or the task) was not recorded: not re-run")
        goal.rerun = False
        return None
    robot = SafetyLimits.model_validate(response.robot_limits) if response.robot_limits else None
    cfg = run.controller_config(task)
    m = response.features_m or cfg.features_m
    if response.features_m is None:
        goal.notes.append(f"the response does not say how many features the goal was validated against: {m} assumed")
    try:  # as the controller started it, held within the robot's limits its response recorded
        core = start_goal(cfg, shape, m, response.length_m, robot)
    except GoalRejected as e:
        goal.notes.append(f"today's validation rejects it: {e}")
        goal.differs(0, 0.0, "goal rejected", reason=str(e))
        goal.rerun = False
        return None
    return goal, core


def _tick(run: _Rerun, current, status: ControllerStatus, log_time_ns: int, states: _Index, features: dict,
          commands: _Index, replies: _Index) -> None:
    """One recorded tick, through the GoalRun calls ControllerService._compute makes."""
    goal, core = current
    cfg = core.cfg
    inputs = status.inputs
    if inputs is None:  # a hold before any sample was used
        if status.phase == "holding":
            core.forget()
        return
    state = states.near(inputs.state_seq, log_time_ns)
    feats = features[keys.features_key(cfg.features_source).suffix]
    feats = feats.near(inputs.features_seq, log_time_ns)
    if state is None or feats is None:
        goal.notes.append(f"tick {status.tick}: its {'robot state' if state is None else 'features'} was not recorded")
        core.forget()
        return
    goal.ticks += 1
    t = inputs.goal_time_s
    applied = lambda seq: getattr(commands.near(seq, log_time_ns), "r_dot", None)  # noqa: E731
    sample = sample_of(state, feats, np.asarray(feats.positions, dtype=float), cfg.clock, cfg.period_s,
                       commanded_for(state, applied))
    ended = core.observe(t, sample.positions)
    if ended != (inputs.reached == "scored"):
        goal.decision_mismatches += 1
        goal.differs(status.tick, t, "goal end", recorded=inputs.reached == "scored", rerun=ended)
    if ended:
        return
    request = core.request(sample)
    request.tick = status.tick
    recorded_reply = replies.near(status.tick, log_time_ns)
    # a query the controller gave up on may never have reached the estimator: its reply log says
    if inputs.reached == "commanded" or (inputs.reached == "queried" and recorded_reply is not None):
        reply = run.estimator(cfg.task).handle(request)
        if recorded_reply is not None and recorded_reply.ok and reply.ok:
            d = _diff(reply.jacobian, recorded_reply.jacobian)
            goal.max_jacobian_diff = max(goal.max_jacobian_diff, d)
            if d > 0:
                goal.differs(status.tick, t, "jacobian", max_abs_diff=d)
        if inputs.reached == "commanded":
            try:
                r_dot, why = core.decide(sample, reply, t), ""
            except NoCommand as e:
                r_dot, why = None, str(e)
            recorded = commands.near(inputs.command_seq, log_time_ns)
            if r_dot is None:
                goal.decision_mismatches += 1
                goal.differs(status.tick, t, "command", recorded="commanded", rerun=why)
            elif recorded is not None:
                goal.commands += 1
                d = _diff(r_dot, recorded.r_dot)
                goal.max_command_diff = max(goal.max_command_diff, d)
                if d > 0:
                    goal.differs(status.tick, t, "command", max_abs_diff=d, recorded=list(recorded.r_dot),
                                 rerun=[float(v) for v in r_dot])
            if status.stage and core.stepper.stage != status.stage:
                goal.stage_mismatches += 1
                goal.differs(status.tick, t, "stage", recorded=status.stage, rerun=core.stepper.stage)
    if status.phase == "running":
        core.accept(sample)
    else:
        core.forget()
