"""One control tick of a goal, the same for the bus service and the in-process eval harness.

    stepper = GoalStepper(task_spec("2d"), cfg, goal)          # per goal (a ValidGoal)
    request = stepper.request(sample, goal_id)                  # Δx and the last transition, for the estimator
    r_dot = stepper.command(sample, jacobian, elapsed_s)        # start phase, then eq. 13; bounded
    stepper.accept(sample)                                      # the command went out: next transition from here
    stepper.forget()                                            # a gap (the loop held): no transition across it

A step the robot refused (it applied zero velocity for a non-zero command: the twin undoes a step that
would bend a joint or tear an end off past its limit) blocks the refused direction for a while: eq. 13's
ṙ loses its component along it and backs off a little, so the loop slides along the limit instead of
repeating the refused command forever (the state did not change, so eq. 13 would). With `refusals.in_law`,
eq. 13 is solved again without the blocked directions (as at the object's other limits), so the other
degrees of freedom take over what the blocked one would have done.

No I/O: the service reads messages into a `Sample` (services/core/sample.py) and queries the estimator on the bus; the harness
builds the Sample from the twin and calls the estimator in process.
"""

from __future__ import annotations

import numpy as np

from schemas.messages import JacobianRequest
from schemas.tasks import TaskSpec
from services.controller.config import ControllerConfig
from services.core.bounds import bound_velocity
from services.controller.approach import is_bent, loop_free_yaw_errors
from services.controller.crossing import crossing_targets, side_of_chord, turning_rad
from services.core.sample import Sample, jacobian_request, target_error, task_error_norm
from services.controller.start_phase import ChordPose, goal_chord_pose, start_velocity
from services.controller.limits_in_law import separation_rate_row, within_limits
from services.controller.stuck import stuck_reason
from services.controller.twist import twist_rate_row, unwrapped_twist_rad, untwist_velocity, wrapped_twist_rad
from services.controller.validation import ValidGoal, observed_length_m
from services.core.pose_servo import end_poses_reached, pose_velocity, servo_velocity, shape_end_poses
from services.core.kinematics import yaw_from_quat

_SIDES = {1: "left", -1: "right"}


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
    """The per-goal decisions: what to ask the estimator, what to command, and which stage the goal is in.

    Stages, in order: `crossing` (planar: the object is on the other side of its chord from the goal and
    is snapped through, services/controller/crossing.py), then `approach` (the ends go to the poses the
    goal's shape implies, approach.py; planar: when enabled and the object is bent to the goal's side)
    or `start` (planar: a straight object is bent toward the goal's chord pose, start_phase.py), then
    `tracking` (eq. 13). While tracking, an error that stops falling far from the goal (stuck.py) starts
    `recovering`: in planar tasks the crossing manoeuvre toward the goal's side, then the approach or the
    start phase again; in 3D the approach, then eq. 13 again."""

    def __init__(self, task: TaskSpec, cfg: ControllerConfig, goal: ValidGoal, m: int | None = None,
                 length_m: float | None = None):
        self.task, self.cfg, self.goal = task, cfg, goal
        self.m = m or max(goal.targets) + 1
        self.length_m = length_m
        self.bounds = cfg.law.limits(task)
        self.prev: Sample | None = None
        self.last_command: np.ndarray | None = None
        self.blocked: list[tuple[np.ndarray, float]] = []   # (unit direction in ṙ/limits, blocked until s)
        self.refusals = 0
        self.recoveries = 0
        self.planar = task.l == 2
        self.start_target: ChordPose | None = None
        if cfg.start.enabled and self.planar:
            self.start_target = goal_chord_pose(goal.desired, goal.targets, self.m, cfg.start.max_end_angle_rad)
        self.whole = list(goal.targets) == list(range(self.m))  # a shape of every feature, not a few points
        self.goal_side = 0  # the side of its chord the goal bulges to (planar, whole shapes), known at the first tick
        self.stage = ""
        self.stage_reason = ""
        self.stage_since_s: float | None = None
        self.manoeuvre: list[tuple[ChordPose, bool]] = []  # chord poses to go through, and whether to unwind loops
        self.end_pose_target: tuple[np.ndarray, np.ndarray] | None = None  # of the approach under way
        self.track_times_s: list[float] = []
        self.track_errors_m: list[float] = []
        self.goal_turning_rad = 0.0  # planar: the total turning of the goal's shape between its end poses, rad
        self.approach_until_s: float | None = None  # planar: when the approach under way gives up, s
        self.twist_rad: float | None = None  # 3D, TwistLimit on: the object's twist, followed tick by tick

    @property
    def tracking(self) -> bool:
        """True once eq. 13 drives the goal (False during the manoeuvres before it)."""
        return self.stage == "tracking"

    def task_error(self, sample: Sample) -> np.ndarray:
        """Δxᶜ (|C|, l), m."""
        return target_error(sample.positions, self.goal.desired, self.goal.targets)

    def request(self, sample: Sample, goal_id: str) -> JacobianRequest:
        """The estimator query of this tick: state, task error and the transition that led here."""
        return jacobian_request(self.task.name, goal_id, self.goal.targets, self.goal.desired, self.prev, sample,
                                self.cfg.period_s, self.cfg.online, self.cfg.online_below_m)

    def command(self, sample: Sample, jacobian: np.ndarray, elapsed_s: float) -> np.ndarray:
        """ṙ (n,) of this tick's stage: a manoeuvre or eq. 13 on Ĵᶜ; ValueError from the law."""
        if self.cfg.twist.enabled and not self.planar:
            wrapped = wrapped_twist_rad(sample.positions, sample.ends_pos, sample.ends_quat)
            self.twist_rad = wrapped if self.twist_rad is None else unwrapped_twist_rad(self.twist_rad, wrapped)
        if not self.stage:  # the first tick
            self._begin(sample, elapsed_s)
        self._note_refusal(sample, elapsed_s)
        r_dot = None
        if self.stage == "crossing":
            r_dot = self._manoeuvre(sample, elapsed_s)
        elif self.stage == "recovering":
            r_dot = self._recover(sample, elapsed_s)
        if r_dot is None and self.stage == "approach":
            r_dot = self._approach(sample, elapsed_s)
        if r_dot is None and self.stage == "start":
            r_dot = self._start(sample, elapsed_s)
        if r_dot is None:
            r_dot = self._track(sample, jacobian, elapsed_s)
        if self.cfg.refusals.enabled:
            r_dot = avoid_blocked(r_dot, [d for d, _ in self.blocked], self.bounds, self.cfg.refusals.back_off)
        self.last_command = r_dot
        return r_dot

    # -- stages ------------------------------------------------------------------------------------------------

    def _enter(self, stage: str, elapsed_s: float, reason: str = "") -> None:
        self.stage, self.stage_since_s, self.stage_reason = stage, elapsed_s, reason
        if stage == "tracking":
            self.track_times_s, self.track_errors_m = [], []

    def _length(self, sample: Sample) -> float:
        if self.length_m is None:
            self.length_m = observed_length_m(sample.ends_pos, sample.positions)
        return self.length_m

    def _side(self, positions: np.ndarray, sample: Sample) -> int:
        return side_of_chord(positions, self._length(sample), self.cfg.crossing.min_side_area)

    def _begin(self, sample: Sample, elapsed_s: float) -> None:
        """The first stage, from the goal's shape and the one the object is in."""
        if self.planar and self.whole:
            self.goal_side = self._side(self.goal.desired, sample)
        side = self.goal_side
        if self.planar and self.cfg.crossing.enabled and side and self._side(sample.positions, sample) == -side:
            self._plan_manoeuvre("crossing", sample, elapsed_s, f"the object bulges to the {_SIDES[-side]} of its "
                                                                f"chord, the goal to the {_SIDES[side]}: snapping it through")
            return
        self._after_manoeuvre(sample, elapsed_s)

    def _after_manoeuvre(self, sample: Sample, elapsed_s: float) -> None:
        """The approach when it applies (planar: the object is bent, not straight; 3D: the goal is far, or the
        object twisted past the limit); else the start phase or eq. 13."""
        approach = self.cfg.approach
        if (self.planar and approach.enabled and self.whole
                and is_bent(sample.positions, self._length(sample), approach.min_bend)):
            self._begin_approach(sample, elapsed_s, "the object is bent: driving the ends to the poses the goal's "
                                                    "shape implies", "approach")
        elif not self.planar and self.whole and (why := self._spatial_approach_reason(sample)):
            self._begin_approach(sample, elapsed_s, f"{why}: driving the ends to the poses the goal's shape implies",
                                 "approach")
        else:
            self._enter("start" if self.start_target is not None else "tracking", elapsed_s)

    def _spatial_approach_reason(self, sample: Sample) -> str:
        """Why a spatial goal starts with the approach ("" when it does not)."""
        far = self.cfg.approach.first_above_m
        err = task_error_norm(self.task_error(sample))
        if far is not None and err > far:
            return f"the goal is {err * 100:.0f} cm away (over {far * 100:g} cm)"
        twist = self.cfg.twist
        if twist.enabled and abs(self.twist_rad) > twist.max_rad:
            return f"the object is twisted {self.twist_rad:+.1f} rad (limit {twist.max_rad:g})"
        return ""

    def _begin_approach(self, sample: Sample, elapsed_s: float, reason: str, stage: str) -> None:
        self.end_pose_target = shape_end_poses(self.goal.desired, sample.ends_quat)
        if self.planar:
            self.goal_turning_rad = turning_rad(*self.end_pose_target, self.goal.desired)
            self.approach_until_s = None
        self._enter(stage, elapsed_s, reason)

    def _plan_manoeuvre(self, stage: str, sample: Sample, elapsed_s: float, reason: str) -> None:
        stretch, flip = crossing_targets(self.goal_side, self._length(sample), self.cfg.crossing)
        # no side to snap to: straighten, then the start phase decides
        self.manoeuvre = [(stretch, True), (flip, False)] if self.goal_side else [(stretch, True)]
        self._enter(stage, elapsed_s, reason)

    def _manoeuvre(self, sample: Sample, elapsed_s: float) -> np.ndarray | None:
        """ṙ of the crossing manoeuvre, or None once it is over (the next stage has been entered)."""
        cfg = self.cfg.crossing
        flipped = self.goal_side and len(self.manoeuvre) == 1 and self._side(sample.positions, sample) == self.goal_side
        timed_out = elapsed_s - self.stage_since_s >= cfg.max_duration_s - 1e-9
        while self.manoeuvre and not (flipped or timed_out):
            target, unwind = self.manoeuvre[0]
            turning = turning_rad(sample.ends_pos, sample.ends_quat, sample.positions) if unwind else None
            r_dot = start_velocity(self.task, sample.ends_pos, sample.ends_quat, target, self.cfg.start, turning)
            if r_dot is not None:
                return np.clip(r_dot, -self.bounds, self.bounds)
            self.manoeuvre.pop(0)
        self.manoeuvre = []
        self._after_manoeuvre(sample, elapsed_s)
        return None

    def _start(self, sample: Sample, elapsed_s: float) -> np.ndarray | None:
        r_dot = None
        if elapsed_s - self.stage_since_s < self.cfg.start.max_duration_s - 1e-9:
            r_dot = start_velocity(self.task, sample.ends_pos, sample.ends_quat, self.start_target, self.cfg.start)
        if r_dot is None:
            self._enter("tracking", elapsed_s)
            return None
        return np.clip(r_dot, -self.bounds, self.bounds)

    def _track(self, sample: Sample, jacobian: np.ndarray, elapsed_s: float) -> np.ndarray:
        delta = self.task_error(sample)
        self.track_times_s.append(elapsed_s)
        self.track_errors_m.append(task_error_norm(delta))
        stuck = self.cfg.stuck
        time_left_s = self.goal.time_budget_s - elapsed_s
        if self.recoveries < stuck.max_recoveries and (self.planar or self.whole) and time_left_s >= stuck.min_time_left_s:
            why = stuck_reason(self.track_times_s, self.track_errors_m, self.goal.tolerance_m, stuck)
            if why:
                self.recoveries += 1
                count = f"recovery {self.recoveries} of {stuck.max_recoveries}"
                if self.planar:
                    self._plan_manoeuvre("recovering", sample, elapsed_s,
                                         f"{why}: straightening it and snapping it to the goal's side ({count})")
                else:
                    self._begin_approach(sample, elapsed_s, f"{why}: moving the ends to the poses the goal's "
                                                            f"shape implies ({count})", "recovering")
                r_dot = self._recover(sample, elapsed_s)
                if r_dot is not None:
                    return r_dot
        limits = self._limits_at_bound(sample)
        if self.cfg.refusals.in_law:  # a blocked unit direction d (of ṙ/bounds) is the row d/bounds of ṙ
            limits += [(d / self.bounds, 1.0) for d, _ in self.blocked]
        return within_limits(lambda J: self.cfg.law.command(self.task, J, delta), jacobian, limits)

    def _limits_at_bound(self, sample: Sample) -> list[tuple[np.ndarray, float]]:
        """The object's limits eq. 13 must not push past this tick (services/controller/limits_in_law.py)."""
        at_bound = []
        stretch = self.cfg.stretch
        if stretch.enabled:
            furthest = self.cfg.separation_m(self._length(sample))[1]
            if float(np.linalg.norm(sample.ends_pos[1] - sample.ends_pos[0])) >= furthest - stretch.margin_m:
                at_bound.append((separation_rate_row(self.task, sample.ends_pos), 1.0))
        twist = self.cfg.twist
        if twist.enabled and not self.planar and abs(self.twist_rad) >= twist.max_rad:
            at_bound.append((twist_rate_row(self.task, sample.ends_quat), float(np.sign(self.twist_rad))))
        return at_bound

    def _recover(self, sample: Sample, elapsed_s: float) -> np.ndarray | None:
        """ṙ of the recovery under way, or None once it is over (the next stage has been entered)."""
        if self.planar:
            return self._manoeuvre(sample, elapsed_s)
        return self._approach(sample, elapsed_s)

    def _approach(self, sample: Sample, elapsed_s: float) -> np.ndarray | None:
        """ṙ toward the end poses of the goal's shape, or None once they are reached (eq. 13 from then on)."""
        cfg = self.cfg.approach
        twist = self.cfg.twist
        unwinding = twist.enabled and not self.planar
        if unwinding:  # the roll is the twist's to set: each tick's target keeps the grippers' roll as it is
            self.end_pose_target = shape_end_poses(self.goal.desired, sample.ends_quat)
        pos, quat = self.end_pose_target
        if self.planar:
            return self._planar_approach(sample, elapsed_s, pos, quat)
        untwisted = not unwinding or abs(self.twist_rad) <= twist.done_rad
        if ((untwisted and end_poses_reached(self.task, sample.ends_pos, sample.ends_quat, pos, quat, cfg.done_m,
                                             cfg.done_rad))
                or elapsed_s - self.stage_since_s >= cfg.max_s - 1e-9):
            self._enter("tracking", elapsed_s)
            return None
        r_dot = pose_velocity(self.task, sample.ends_pos, sample.ends_quat, pos, quat, cfg.servo)
        if unwinding:
            r_dot = bound_velocity(r_dot + untwist_velocity(self.task, sample.ends_quat, self.twist_rad, twist),
                                   cfg.servo_limits(self.task))
        return r_dot

    def _planar_approach(self, sample: Sample, elapsed_s: float, pos: np.ndarray, quat: np.ndarray) -> np.ndarray | None:
        """The approach in the plane: the ends turn by loop_free_yaw_errors, so the object's winding ends at the
        goal's (approach.py says why)."""
        cfg = self.cfg.approach
        movable = [bool(axes) for axes in self.task.end_axes]
        yaw_error = loop_free_yaw_errors(yaw_from_quat(sample.ends_quat), yaw_from_quat(quat),
                                         turning_rad(sample.ends_pos, sample.ends_quat, sample.positions),
                                         self.goal_turning_rad, movable)
        if self.approach_until_s is None:  # a turn past a half turn takes the ends longer than max_s allows for
            extra_rad = max(0.0, float(np.abs(yaw_error).max()) - np.pi)
            self.approach_until_s = self.stage_since_s + cfg.max_s + extra_rad / cfg.servo.max_angular_rad_s
        dist = np.linalg.norm(pos - sample.ends_pos, axis=1)
        if ((dist[movable].max() < cfg.done_m and np.abs(yaw_error[movable]).max() < cfg.done_rad)
                or elapsed_s >= self.approach_until_s - 1e-9):
            self._enter("tracking", elapsed_s)
            return None
        turn = np.zeros((2, 3))
        turn[:, 2] = yaw_error
        return servo_velocity(self.task, pos - sample.ends_pos, turn, cfg.servo)

    def _note_refusal(self, sample: Sample, elapsed_s: float) -> None:
        """A step the robot refused blocks its direction for a while (before the tick's stage decides)."""
        cfg = self.cfg.refusals
        if not cfg.enabled:
            return
        commanded = sample.commanded if sample.commanded is not None else self.last_command
        if refused(commanded, sample.r_dot_applied):
            self.refusals += 1
            d = commanded / self.bounds
            self.blocked = (self.blocked + [(d / np.linalg.norm(d), elapsed_s + cfg.block_s)])[-(self.task.n - 1):]
        self.blocked = [(d, until) for d, until in self.blocked if until > elapsed_s + 1e-9]

    def accept(self, sample: Sample) -> None:
        self.prev = sample

    def forget(self) -> None:
        self.prev = None
        self.last_command = None

