"""The safety layer every backend applies before moving: pure functions, no I/O.

    limits = SafetyLimits.for_task("2d", length_m=0.55)
    applied, reasons = apply_safety(task_spec("2d"), r_dot, ends_pos, limits, dt_s=0.1)

In order: the speed limits (ṙ scaled as a whole, its direction kept: per axis, and per end by the norm where
the rig bounds an end's speed), the separation guard (the ends are never driven further apart than the
object allows, nor into each other), the workspace box (an end never leaves it within the step), and last a
common slow-down of the translation should the guard have pushed an axis past its speed limit: the output
never exceeds any of the bounds.
Each change is reported in `reasons`, which the state message carries as `clip_reasons`.
"""

from __future__ import annotations

import numpy as np

from schemas.tasks import ANGULAR_AXES, TaskSpec
from services.core.rig_limits import SafetyLimits
from services.core.kinematics import end_twists, task_vector

def check_command(task: TaskSpec, r_dot) -> np.ndarray:
    """ṙ as a float array, or ValueError saying what is wrong with it (wrong length, NaN, infinite)."""
    arr = np.asarray(r_dot, dtype=float)
    if arr.shape != (task.n,):
        raise ValueError(f"r_dot has shape {arr.shape}; task {task.name} needs ({task.n},)")
    if not np.all(np.isfinite(arr)):
        raise ValueError("r_dot has NaN or infinite entries")
    return arr


def bound_speeds(task: TaskSpec, r_dot: np.ndarray, limits: SafetyLimits) -> tuple[np.ndarray, list[str]]:
    """ṙ scaled by one factor, its direction kept, so that every axis is within its bound (linear m/s,
    angular rad/s) and each end's linear speed within `max_end_speed_m_s` when the rig has one."""
    bound = np.array([limits.max_angular_rad_s if ang else limits.max_linear_m_s for ang in task.angular_mask])
    over = np.abs(r_dot) / bound
    k = int(np.argmax(over))
    factor, why = (1.0 / float(over[k]), f"{task.dof_names[k]} {r_dot[k]:+.3f}") if over[k] > 1.0 + 1e-9 else (1.0, "")
    if limits.max_end_speed_m_s is not None:
        speeds = np.linalg.norm(end_twists(task, r_dot)[:, :3], axis=1)  # m/s, per end, as asked
        e = int(np.argmax(speeds))
        if speeds[e] * factor > limits.max_end_speed_m_s * (1.0 + 1e-9):
            factor, why = limits.max_end_speed_m_s / float(speeds[e]), f"end {e} at {speeds[e]:.3f} m/s"
    if factor == 1.0:  # within, or over by rounding only (a policy's action at its bound): clipped
        out = np.clip(r_dot, -bound, bound)
        return out, [f"{name} {r:+.3f} -> {o:+.3f} (speed limit)" for name, r, o in zip(task.dof_names, r_dot, out)
                     if r != o]
    out = np.clip(r_dot * factor, -bound, bound)  # the clip only removes rounding
    return out, [f"ṙ scaled by {factor:.3f} (speed limit: {why})"]


def clip_workspace(twists: np.ndarray, ends_pos: np.ndarray, limits: SafetyLimits,
                   dt_s: float) -> tuple[np.ndarray, list[str]]:
    """Slow each linear axis so that no end leaves the box by the end of the step."""
    out = twists.copy()
    lo, hi = np.array(limits.workspace_min_m), np.array(limits.workspace_max_m)
    reasons = []
    for end in range(2):
        for axis in range(3):
            v, p = out[end, axis], ends_pos[end, axis]
            if v > 0 and p + v * dt_s > hi[axis]:
                out[end, axis] = max(0.0, (hi[axis] - p) / dt_s)
            elif v < 0 and p + v * dt_s < lo[axis]:
                out[end, axis] = min(0.0, (lo[axis] - p) / dt_s)
            if out[end, axis] != v:
                reasons.append(f"end{end}.{'xyz'[axis]} held at the workspace edge")
    return out, reasons


def _less_separation_rate(twists: np.ndarray, u: np.ndarray, movable: tuple[bool, bool], excess: float) -> np.ndarray:
    """`twists` with the separation rate along the chord direction `u` lowered by `excess` m/s, shared by the
    movable ends."""
    out = twists.copy()
    share = np.array(movable, dtype=float) / sum(movable)
    out[0, :3] += share[0] * excess * u
    out[1, :3] -= share[1] * excess * u
    return out


def clip_separation(twists: np.ndarray, ends_pos: np.ndarray, movable: tuple[bool, bool], limits: SafetyLimits,
                    dt_s: float) -> tuple[np.ndarray, list[str]]:
    """Remove the part of the ends' relative velocity along their chord that would leave
    [min_separation_m, max_separation_m] (to first order over the step), shared by the movable ends."""
    chord = ends_pos[1] - ends_pos[0]
    dist = float(np.linalg.norm(chord))
    if dist < 1e-9 or not any(movable):
        return twists, []
    u = chord / dist
    rate = float((twists[1, :3] - twists[0, :3]) @ u)  # d|chord|/dt, m/s
    allowed_hi = max(0.0, (limits.max_separation_m - dist) / dt_s)
    allowed_lo = min(0.0, (limits.min_separation_m - dist) / dt_s)
    new_rate = min(max(rate, allowed_lo), allowed_hi)
    if new_rate == rate:
        return twists, []
    excess = rate - new_rate
    out = _less_separation_rate(twists, u, movable, excess)
    why = "over-stretch" if excess > 0 else "ends too close"
    limit = limits.max_separation_m if excess > 0 else limits.min_separation_m
    return out, [f"{why}: separation rate {rate:+.3f} -> {new_rate:+.3f} m/s at {dist:.3f} m (limit {limit:.3f} m)"]


def translating_ends(task: TaskSpec) -> tuple[bool, bool]:
    """Per end: does the task translate it?"""
    return tuple(any(a not in ANGULAR_AXES for a in axes) for axes in task.end_axes)


def apply_safety(task: TaskSpec, r_dot, ends_pos: np.ndarray, limits: SafetyLimits,
                 dt_s: float) -> tuple[np.ndarray, list[str]]:
    """The velocity to apply for `dt_s` and why it differs from `r_dot` (empty: unchanged).

    Raises ValueError for a command that must not be applied at all (wrong length, non-finite)."""
    r = check_command(task, r_dot)
    r, reasons = bound_speeds(task, r, limits)
    ends_pos = np.asarray(ends_pos, dtype=float)
    twists = end_twists(task, r)
    movable = translating_ends(task)
    twists, why = clip_separation(twists, ends_pos, movable, limits, dt_s)
    reasons += why
    twists, why = clip_workspace(twists, ends_pos, limits, dt_s)  # last: the box is a hard limit
    reasons += why
    if why and clip_separation(twists, ends_pos, movable, limits, dt_s)[1]:
        twists[:, :3] = 0.0  # the box and the separation guard disagree: do not translate at all
        reasons.append("translation stopped: workspace edge and separation limit conflict")
    twists, why = slow_translation(twists, limits)
    return task_vector(task, twists), reasons + why


def restore_separation(twists: np.ndarray, ends_pos: np.ndarray, movable: tuple[bool, bool], limits: SafetyLimits,
                       rate_m_s: float) -> tuple[np.ndarray, list[str]]:
    """Bring ends held further apart than `max_separation_m` back within it at `rate_m_s`, shared by the
    movable ends while they translate (real arms: two speedL that start a few ms apart, or speed changes under an acceleration
    bound, move the ends apart a little even when the separation rate asked for is zero; a taut object
    would be pulled off its grippers by the sum)."""
    chord = ends_pos[1] - ends_pos[0]
    dist = float(np.linalg.norm(chord))
    if dist <= limits.max_separation_m or not any(movable) or not np.any(twists[:, :3]):
        return twists, []  # in range, or not translating: an arm asked to hold still holds still
    u = chord / dist
    rate = float((twists[1, :3] - twists[0, :3]) @ u)
    if rate <= -rate_m_s:
        return twists, []
    out = _less_separation_rate(twists, u, movable, rate + rate_m_s)
    return out, [f"over-stretched: {dist:.3f} m apart (limit {limits.max_separation_m:.3f} m), brought in at "
                 f"{rate_m_s:.3f} m/s"]


def slow_translation(twists: np.ndarray, limits: SafetyLimits) -> tuple[np.ndarray, list[str]]:
    """Scale both ends' translation by one factor so that no linear axis exceeds its bound, nor an end its speed.

    The separation guard moves velocity between axes and can push one past the speed limit; a common factor
    in [0, 1] keeps the direction, so the separation rate and each end's step into the box only shrink and
    what the guards allowed stays allowed."""
    factor = limits.max_linear_m_s / max(float(np.max(np.abs(twists[:, :3]))), 1e-300)
    if limits.max_end_speed_m_s is not None:
        factor = min(factor, limits.max_end_speed_m_s / max(float(np.linalg.norm(twists[:, :3], axis=1).max()), 1e-300))
    if factor >= 1.0:
        return twists, []
    out = twists.copy()
    out[:, :3] *= factor
    return out, [f"translation scaled by {factor:.3f} (speed limit after the separation guard)"]
