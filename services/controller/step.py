"""One control tick of a goal, the same for the bus service and the in-process eval harness.

    stepper = GoalStepper(task_spec("2d"), cfg, goal)          # per goal (a ValidGoal)
    request = stepper.request(sample, goal_id)                  # Δx and the last transition, for the estimator
    r_dot = stepper.command(sample, jacobian, elapsed_s)        # start phase, then eq. 13; bounded
    stepper.accept(sample)                                      # the command went out: next transition from here
    stepper.forget()                                            # a gap (the loop held): no transition across it

A step the robot refused (it applied zero velocity for a non-zero command: the twin undoes a step that
would bend a joint or tear an end off past its limit) blocks the refused direction for a while: eq. 13's
ṙ loses its component along it and backs off a little, so the loop slides along the limit instead of
repeating the refused command forever (the state did not change, so eq. 13 would).

No I/O: the service reads messages into a `Sample` and queries the estimator on the bus; the harness
builds the Sample from the twin and calls the estimator in process.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from schemas.messages import JacobianRequest, Transition
from schemas.tasks import TaskSpec
from services.controller.config import ControllerConfig
from services.controller.control_law import bound_velocity
from services.controller.scoring import target_error
from services.controller.start_phase import ChordPose, goal_chord_pose, start_velocity
from services.controller.validation import ValidGoal


@dataclass(frozen=True)
class Sample:
    """What the controller knows at one tick."""

    positions: np.ndarray      # (m, l) all features, m
    ends_pos: np.ndarray       # (2, 3) m
    ends_quat: np.ndarray      # (2, 4) x y z w
    r_dot_applied: np.ndarray  # (n,) the velocity applied during the step that led here
    time_s: float              # when the features were taken (sim time on the twin), s
    step: int | None = None    # twin step of the features (lockstep), if known
    state_step: int | None = None  # twin step of the robot state, if known


def transition(prev: Sample | None, cur: Sample, period_s: float) -> Transition | None:
    """What happened over the last step: ẋ by finite difference of the features, ṙ as applied.

    None when there is no contiguous previous sample: a step was missed, the state is not of the
    features' step, or the time between them is not about one period."""
    if prev is None:
        return None
    if prev.step is not None and cur.step is not None and (cur.step != prev.step + 1 or cur.state_step != cur.step):
        return None
    dt = cur.time_s - prev.time_s
    if not 0.5 * period_s <= dt <= 1.5 * period_s or prev.positions.shape != cur.positions.shape:
        return None
    x_dot = (cur.positions - prev.positions) / dt
    return Transition(x_dot=x_dot.tolist(), r_dot=cur.r_dot_applied.tolist(), dt_s=dt)


def refused(command: np.ndarray | None, applied: np.ndarray) -> bool:
    """True when a non-zero command came back as exactly zero applied velocity."""
    return command is not None and bool(np.any(command != 0)) and not np.any(applied)


def avoid_blocked(r_dot: np.ndarray, blocked: list[np.ndarray], limits: np.ndarray, back_off: float) -> np.ndarray:
    """ṙ without its components along the blocked unit directions (in ṙ/limits coordinates, made
    orthonormal here), moving `back_off` × its size away from them instead; then within the limits."""
    if not blocked:
        return r_dot
    u = r_dot / limits
    size = float(np.linalg.norm(u))
    rows: list[np.ndarray] = []
    for d in blocked:  # Gram-Schmidt, keeping each direction's sense
        v = d - sum((b @ d) * b for b in rows)
        if np.linalg.norm(v) > 1e-9:
            rows.append(v / np.linalg.norm(v))
    basis = np.array(rows)
    into = basis @ u
    u = u - basis.T @ np.maximum(into, 0.0) - back_off * size * basis.T @ (into > 0)
    return bound_velocity(u * limits, limits)


class GoalStepper:
    """The per-goal decisions: what to ask the estimator, what to command, when the start phase ends."""

    def __init__(self, task: TaskSpec, cfg: ControllerConfig, goal: ValidGoal, m: int | None = None):
        self.task, self.cfg, self.goal = task, cfg, goal
        self.bounds = cfg.law.limits(task)
        self.prev: Sample | None = None
        self.last_command: np.ndarray | None = None
        self.blocked: list[tuple[np.ndarray, float]] = []   # (unit direction in ṙ/limits, blocked until s)
        self.refusals = 0
        self.start_target: ChordPose | None = None
        self.in_start = bool(cfg.start.enabled and task.l == 2)
        if self.in_start:
            self.start_target = goal_chord_pose(goal.desired, goal.targets, m or max(goal.targets) + 1,
                                                cfg.start.max_end_angle_rad)
            self.in_start = self.start_target is not None

    def task_error(self, sample: Sample) -> np.ndarray:
        """Δxᶜ (|C|, l), m."""
        return target_error(sample.positions, self.goal.desired, self.goal.targets)

    def request(self, sample: Sample, goal_id: str) -> JacobianRequest:
        """The estimator query of this tick: state, task error and the transition that led here."""
        delta = self.task_error(sample)
        near = self.cfg.online_below_m is None or float(np.linalg.norm(delta)) < self.cfg.online_below_m
        return JacobianRequest(task=self.task.name, goal_id=goal_id, positions=sample.positions.tolist(),
                               ends_pos=sample.ends_pos.tolist(), ends_quat=sample.ends_quat.tolist(),
                               targets=self.goal.targets, task_error=delta.tolist(),
                               transition=transition(self.prev, sample, self.cfg.period_s),
                               online=self.cfg.online and near)

    def command(self, sample: Sample, jacobian: np.ndarray, elapsed_s: float) -> np.ndarray:
        """ṙ (n,): the start-phase motion while it lasts, then eq. 13 on Ĵᶜ; ValueError from the law."""
        r_dot = None
        if self.in_start:
            if elapsed_s < self.cfg.start.max_duration_s - 1e-9:
                r_dot = start_velocity(self.task, sample.ends_pos, sample.ends_quat, self.start_target, self.cfg.start)
            if r_dot is not None:
                r_dot = np.clip(r_dot, -self.bounds, self.bounds)
            else:
                self.in_start = False
        if r_dot is None:
            r_dot = self.cfg.law.command(self.task, jacobian, self.task_error(sample))
        r_dot = self._avoid_refused(sample, r_dot, elapsed_s)
        self.last_command = r_dot
        return r_dot

    def _avoid_refused(self, sample: Sample, r_dot: np.ndarray, elapsed_s: float) -> np.ndarray:
        cfg = self.cfg.refusals
        if not cfg.enabled:
            return r_dot
        if refused(self.last_command, sample.r_dot_applied):
            self.refusals += 1
            d = self.last_command / self.bounds
            self.blocked = (self.blocked + [(d / np.linalg.norm(d), elapsed_s + cfg.block_s)])[-(self.task.n - 1):]
        self.blocked = [(d, until) for d, until in self.blocked if until > elapsed_s + 1e-9]
        return avoid_blocked(r_dot, [d for d, _ in self.blocked], self.bounds, cfg.back_off)

    def accept(self, sample: Sample) -> None:
        self.prev = sample

    def forget(self) -> None:
        self.prev = None
        self.last_command = None

