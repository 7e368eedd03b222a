"""Settings of the controller: the control law's parameters and the loop's timing and staleness bounds."""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import BaseModel, Field

from schemas.paper import CONTROL_PERIOD_S
from schemas.tasks import TaskName, TaskSpec
from services.controller.control_law import control_velocity
from services.core.bounds import axis_limits
from services.controller.approach import Approach
from services.controller.crossing import Crossing
from services.controller.scoring import GoalScore
from services.controller.start_phase import StartPhase
from services.controller.limits_in_law import StretchLimit
from services.controller.stuck import StuckCheck
from services.controller.twist import TwistLimit
from services.core.rig_limits import SafetyLimits, twin_rig
from services.core.choices import ClockName, FeatureSource


class ControlLaw(BaseModel):
    """Eq. 13 with its bounds. Defaults: α of the paper, the 0.2 m error clip of the authors' code."""

    alpha: float = Field(0.3, gt=0, description="control gain α of eq. 13, 1/s")
    max_linear_m_s: float = Field(0.1, gt=0, description="bound on every linear axis of ṙ, m/s")
    max_angular_rad_s: float = Field(0.5, gt=0, description="bound on every angular axis of ṙ, rad/s")
    error_clip_m: float | None = Field(0.2, gt=0, description="the stacked task error is clipped to this norm, m")
    pinv_rcond: float = Field(1e-3, ge=0, lt=1, description="singular values under this × the largest are dropped")
    pinv_damping: float = Field(0.0, ge=0, description="damped least squares λ (0: plain pseudo-inverse)")

    def limits(self, task: TaskSpec) -> np.ndarray:
        """Per-DoF bounds (n,): m/s on linear axes, rad/s on angular ones."""
        return axis_limits(task, self.max_linear_m_s, self.max_angular_rad_s)

    def command(self, task: TaskSpec, jacobian: np.ndarray, task_error: np.ndarray) -> np.ndarray:
        """ṙ (n,) for Ĵᶜ (|C|·l, n) and Δxᶜ (|C|, l); ValueError when they do not fit or are not finite."""
        return control_velocity(jacobian, task_error, self.limits(task), alpha=self.alpha,
                                error_clip_m=self.error_clip_m, rcond=self.pinv_rcond, damping=self.pinv_damping)


class Refusals(BaseModel):
    """What the loop does after a step the robot refused (services/controller/step.py)."""

    enabled: bool = Field(False, description="block refused directions for a while (off: repeat eq. 13 as it comes)")
    block_s: float = Field(2.0, gt=0, description="how long a refused direction stays blocked, s")
    back_off: float = Field(0.2, ge=0, le=1, description="share of |ṙ| spent moving away from a blocked direction")
    in_law: bool = Field(False, description="eq. 13 is solved again without the blocked directions, as at the "
                                            "object's other limits (limits_in_law.py), rather than losing its "
                                            "component along them")


class ControllerConfig(BaseModel):
    task: TaskName = "2d"
    clock: ClockName = Field(
        "wall", description="wall: real time, 10 Hz; sim: lockstep with the twin, one 0.1 s step per command")
    period_s: float = Field(CONTROL_PERIOD_S, gt=0, description="control period, s (the paper: 10 Hz)")
    law: ControlLaw = Field(default_factory=ControlLaw)
    features_source: FeatureSource = Field("twin", description="which feature key to follow")
    online: bool = Field(True, description="ask the estimator to apply the online update (eq. 14) each tick")
    online_below_m: float | None = Field(
        None, gt=0, description="ask for the online update only while the task error is under this, m (None: "
                                "always): far from the goal a planar object's path is bistable and an update can "
                                "flip its branch, while near it the local model decides the final precision")
    start: StartPhase = Field(default_factory=StartPhase,
                              description="planar tasks: bend toward the goal's branch before eq. 13 (off by default)")
    crossing: Crossing = Field(default_factory=Crossing,
                               description="planar tasks: snap the object to the goal's side of its chord first (off by default)")
    approach: Approach = Field(default_factory=Approach,
                               description="drive the ends to the poses the goal's shape implies (planar: off by default)")
    stuck: StuckCheck = Field(default_factory=StuckCheck,
                              description="recover when eq. 13 stops making progress far from the goal (off by default)")
    refusals: Refusals = Field(default_factory=Refusals, description="after a refused step (off by default)")
    stretch: StretchLimit = Field(default_factory=StretchLimit,
                                  description="eq. 13 solved without stretching at the rig's largest end separation (off by default)")
    twist: TwistLimit = Field(default_factory=TwistLimit,
                              description="3D: the object's twist followed, bounded and unwound (off by default)")
    stop_when: Literal["settled", "budget"] = Field(
        "settled", description="settled: a goal succeeds once its error settled under the tolerance; "
                               "budget: it always runs its whole time budget, as the paper scored")
    settle_window_s: float = Field(1.0, gt=0, description="how long the error must stay under the tolerance, s")
    settle_band_m: float = Field(0.001, gt=0, description="how little it may move in that window to count as settled, m")
    stale_after_s: float = Field(0.35, gt=0, description="wall clock: state or features older than this stop the motion, s")
    features_wait_s: float = Field(0.02, ge=0, description="wall clock: wait this long for the features of a new state's step, s")
    estimator_timeout_s: float | None = Field(
        None, gt=0, description="a Jacobian query unanswered after this stops the motion, s (None: 0.05 wall, 1.0 sim)")
    push_wait_s: float = Field(
        0.01, ge=0, description="wait this long for the estimator's push of the tick's very request before querying "
                                "it, s (0: always query); only while pushes arrive (services/estimator/pusher.py)")
    lockstep_timeout_s: float = Field(2.0, gt=0, description="sim clock: how long to wait for the state of a command, s")
    give_up_after_s: float = Field(10.0, gt=0, description="a goal that cannot act for this long (wall time) fails, s")
    dlo_length_m: float | None = Field(
        None, gt=0, description="object length for goal validation, m (None: estimated from the observed shape)")
    workspace_min_m: tuple[float, float, float] | None = Field(
        None, description="box the desired feature positions must lie in, low corner, m (None: the task's default)")
    workspace_max_m: tuple[float, float, float] | None = Field(None, description="high corner of that box, m")
    features_m: int = Field(8, ge=1, description="features expected before any has been seen")
    goals_per_s: float = Field(5.0, gt=0, description="goals (valid or not) taken per second, on average ...")
    goals_burst: int = Field(10, ge=1, description="... and at most this many at once: a flood is rejected, with why")

    def workspace(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """The workspace box (low, high), m: the rig's (services/core/rig_limits.py) unless set here."""
        rig = twin_rig(self.task)
        return self.workspace_min_m or rig.workspace_min_m, self.workspace_max_m or rig.workspace_max_m

    def separation_m(self, length_m: float) -> tuple[float, float]:
        """(closest, furthest) the rig lets the ends be for an object of `length_m`, m."""
        return twin_rig(self.task).separation_m(length_m)

    def goal_score(self, tolerance_m: float, time_budget_s: float) -> GoalScore:
        """The running score of a goal under these settings (it says when the goal ends)."""
        return GoalScore(tolerance_m=tolerance_m, time_budget_s=time_budget_s, stop_when=self.stop_when,
                         settle_window_s=self.settle_window_s, settle_band_m=self.settle_band_m)

    @property
    def query_timeout_s(self) -> float:
        if self.estimator_timeout_s is not None:
            return self.estimator_timeout_s
        return 0.05 if self.clock == "wall" else 1.0


def within_robot(cfg: ControllerConfig, limits: SafetyLimits | None) -> ControllerConfig:
    """`cfg` held within what the robot's safety layer bounds (robot_io announces it): the law's and the
    approach's speed bounds no faster than the robot's, so the direction of motion survives the robot's own
    limits, and, unless `cfg` sets a workspace, the robot's box for goals. None (not known): `cfg` itself."""
    if limits is None:
        return cfg

    def slower(bounds):
        return bounds.model_copy(update={"max_linear_m_s": min(bounds.max_linear_m_s, limits.max_linear_m_s),
                                         "max_angular_rad_s": min(bounds.max_angular_rad_s, limits.max_angular_rad_s)})
    update = {"law": slower(cfg.law), "approach": cfg.approach.model_copy(update={"servo": slower(cfg.approach.servo)})}
    if cfg.workspace_min_m is None and cfg.workspace_max_m is None:
        update |= {"workspace_min_m": limits.workspace_min_m, "workspace_max_m": limits.workspace_max_m}
    return cfg.model_copy(update=update)
