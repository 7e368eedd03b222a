"""One goal, from its acceptance to its end: the pure core that the controller service, `dlo eval` and
`dlo replay rerun` all call, each keeping only its own I/O (the bus, the twin in process, a recording).

    run = start_goal(cfg, shape, m, length_m, robot_limits)   # GoalRejected: why the goal cannot run
    each tick, from the tick's Sample at goal time t (s):
        if run.observe(t, sample.positions):                   # scored; True: the goal has ended
            ...
        reply = <the estimator's answer to run.request(sample)>
        r_dot = run.decide(sample, reply, t)                   # NoCommand: hold, and why
        run.accept(sample)                                     # the command went out (run.forget(): a gap)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from schemas.messages import GoalShape, JacobianContext, JacobianReply, JacobianRequest, TickSample
from schemas.tasks import task_spec
from services.controller.config import ControllerConfig, within_robot
from services.controller.scoring import GoalScore
from services.controller.step import GoalStepper
from services.core.sample import Sample, target_error, task_error_norm
from services.controller.validation import ObjectLimits, ValidGoal, validate_goal
from services.core.bounds import is_safe_command
from services.core.rig_limits import SafetyLimits


class NoCommand(Exception):
    """This tick gives no command (the estimator refused, the law failed, the command would be unsafe);
    str(e) says why."""


@dataclass
class GoalRun:
    """A goal under way: its settings (held within the robot's limits), what it was validated against, the
    per-tick decisions and the running score."""

    cfg: ControllerConfig
    limits: ObjectLimits
    goal: ValidGoal
    stepper: GoalStepper
    score: GoalScore
    error_m: float | None = None  # the last error scored, m

    @property
    def ended(self) -> bool:
        return self.score.ended

    def observe(self, time_s: float, positions: np.ndarray) -> bool:
        """Score the shape `positions` (m) at goal time `time_s` (s); True once the goal has ended."""
        self.error_m = task_error_norm(target_error(positions, self.goal.desired, self.goal.targets))
        self.score.observe(time_s, self.error_m)
        return self.score.ended

    def request(self, sample: Sample) -> JacobianRequest:
        """This tick's estimator query."""
        return self.stepper.request(sample, self.goal.goal_id)

    def decide(self, sample: Sample, reply: JacobianReply, time_s: float) -> np.ndarray:
        """ṙ (n,) of this tick from the estimator's reply; NoCommand when there is none to send."""
        if not reply.ok:
            raise NoCommand(f"estimator refused the request: {reply.error}")
        try:
            r_dot = self.stepper.command(sample, np.asarray(reply.jacobian, dtype=float), time_s)
        except ValueError as e:
            raise NoCommand(f"control law: {e}") from None
        if not is_safe_command(r_dot, self.stepper.bounds):
            raise NoCommand("control law produced an unsafe command; holding still")
        return r_dot

    def context(self, **fields) -> JacobianContext:
        """What the next tick will ask besides its state and features (services/estimator/pusher.py builds the
        request from it); `fields`: the JacobianContext fields the caller keeps (seq, next_tick, used_push, ...)."""
        prev = self.stepper.prev
        if prev is not None:
            prev = TickSample(positions=prev.positions.tolist(), ends_pos=prev.ends_pos.tolist(),
                              ends_quat=prev.ends_quat.tolist(), r_dot_applied=prev.r_dot_applied.tolist(),
                              time_s=prev.time_s, step=prev.step, state_step=prev.state_step)
        return JacobianContext(task=self.cfg.task, goal_id=self.goal.goal_id, targets=list(self.goal.targets),
                               desired=self.goal.desired.tolist(), prev=prev, online=self.cfg.online,
                               online_below_m=self.cfg.online_below_m, period_s=self.cfg.period_s,
                               clock=self.cfg.clock, features_source=self.cfg.features_source, **fields)

    def accept(self, sample: Sample) -> None:
        """The command went out: the next transition starts from `sample`."""
        self.stepper.accept(sample)

    def forget(self) -> None:
        """A gap (the loop held): no transition across it."""
        self.stepper.forget()


def start_goal(cfg: ControllerConfig, shape: GoalShape, m: int, length_m: float | None,
               robot: SafetyLimits | None = None) -> GoalRun:
    """The goal `shape` on an object of `m` features and `length_m` (None: not known), held within the
    robot's safety limits `robot` (None: not announced); GoalRejected with the reason when it cannot run."""
    cfg = within_robot(cfg, robot)
    spec = task_spec(cfg.task)
    lo, hi = cfg.workspace()
    limits = ObjectLimits(m=m, l=spec.l, length_m=length_m, workspace_min_m=lo, workspace_max_m=hi)
    valid = validate_goal(shape, limits)
    stepper = GoalStepper(spec, cfg, valid, m=m, length_m=length_m)
    return GoalRun(cfg, limits, valid, stepper, cfg.goal_score(valid.tolerance_m, valid.time_budget_s))
