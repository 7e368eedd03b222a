"""Speed bounds in a task's DoF order: the bound of each axis, ṙ scaled into them, and the check that a
command keeps to them. Used by the control law, the pose servo and the robot's safety checks. Pure NumPy."""

from __future__ import annotations

import numpy as np

from schemas.tasks import TaskSpec


def axis_limits(task: TaskSpec, max_linear_m_s: float, max_angular_rad_s: float) -> np.ndarray:
    """Per-DoF speed bound (n,), in the task's DoF order: m/s on linear axes, rad/s on angular ones."""
    return np.where(np.array(task.angular_mask, dtype=bool), max_angular_rad_s, max_linear_m_s).astype(float)


def bound_velocity(r_dot: np.ndarray, limits: np.ndarray) -> np.ndarray:
    """Scale the whole ṙ by one factor so every axis is within its limit: the direction is kept."""
    r_dot = np.asarray(r_dot, dtype=float)
    over = np.abs(r_dot) / limits
    worst = float(over.max()) if over.size else 0.0
    if worst <= 1.0:
        return r_dot
    return np.clip(r_dot / worst, -limits, limits)  # the clip only removes rounding: the bound holds exactly


def is_safe_command(r_dot: np.ndarray, limits: np.ndarray) -> bool:
    """True when ṙ has the right length, is finite, and every axis is within its limit."""
    r_dot = np.asarray(r_dot, dtype=float)
    return (r_dot.shape == limits.shape and bool(np.all(np.isfinite(r_dot)))
            and bool(np.all(np.abs(r_dot) <= limits)))
