"""Drive the ends to given poses, and the end poses a desired shape implies.

Three users: the replay reference of the experiments (the goal's recorded end poses, no shape feedback),
`dlo robot home` (the rig's home pose), and the controller's approach (services/controller/approach.py),
which has only the desired features: `shape_end_poses` places each end one feature gap beyond the first
(last) feature, along the shape's tangent there. Under gravity the equilibrium of a spatial object is
essentially unique for given end poses, so bringing the ends near the ones the goal implies puts the
object back into eq. 13's reach.
Pure NumPy.
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, Field

from schemas.tasks import TaskSpec
from services.core.bounds import axis_limits, bound_velocity
from services.core.kinematics import (quat_conjugate, quat_from_rotvec, quat_multiply, rotvec_from_quat,
                                          task_vector, x_axis)


class PoseServo(BaseModel):
    gain_1_s: float = Field(1.0, gt=0, description="proportional gain on the end pose error, 1/s")
    max_linear_m_s: float = Field(0.05, gt=0, description="bound on every linear axis, m/s")
    max_angular_rad_s: float = Field(0.5, gt=0, description="bound on every angular axis, rad/s")


def servo_velocity(task: TaskSpec, position_error_m: np.ndarray, rotation_error_rad: np.ndarray,
                   cfg: PoseServo) -> np.ndarray:
    """ṙ (n,) = gain × (position errors (2, 3), rotation vectors (2, 3) still to turn through), world frame,
    scaled as a whole into the per-axis bounds (so the ends move in straight lines)."""
    twists = np.zeros((2, 6))
    twists[:, :3] = cfg.gain_1_s * np.asarray(position_error_m, float)
    twists[:, 3:] = cfg.gain_1_s * np.asarray(rotation_error_rad, float)
    r_dot = task_vector(task, twists)
    return bound_velocity(r_dot, axis_limits(task, cfg.max_linear_m_s, cfg.max_angular_rad_s))


def pose_velocity(task: TaskSpec, ends_pos: np.ndarray, ends_quat: np.ndarray, goal_pos: np.ndarray,
                  goal_quat: np.ndarray, cfg: PoseServo) -> np.ndarray:
    """ṙ (n,) toward the given end poses: servo_velocity on the position errors and the rotation vectors of
    the orientation errors (each the shortest rotation)."""
    err = quat_multiply(np.asarray(goal_quat, float), quat_conjugate(np.asarray(ends_quat, float)))
    return servo_velocity(task, np.asarray(goal_pos, float) - np.asarray(ends_pos, float), rotvec_from_quat(err), cfg)


def end_poses_reached(task: TaskSpec, ends_pos: np.ndarray, ends_quat: np.ndarray, goal_pos: np.ndarray,
                      goal_quat: np.ndarray, done_m: float, done_rad: float) -> bool:
    """True when every end the task moves is within `done_m` of its goal position and each component of
    its rotation error is under `done_rad` (a fixed end is not asked to get anywhere)."""
    movable = np.array([bool(axes) for axes in task.end_axes])
    dist = np.linalg.norm(np.asarray(goal_pos, float) - np.asarray(ends_pos, float), axis=1)
    err = quat_multiply(np.asarray(goal_quat, float), quat_conjugate(np.asarray(ends_quat, float)))
    return bool(dist[movable].max() < done_m and np.abs(rotvec_from_quat(err)[movable]).max() < done_rad)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / max(float(np.linalg.norm(v)), 1e-12)


def turn_x_axis(quat: np.ndarray, tangent: np.ndarray) -> np.ndarray:
    """`quat` turned by the smallest rotation that brings its x axis onto `tangent` (the roll about the
    tangent is kept as it is)."""
    x = _unit(x_axis(quat))
    t = _unit(np.asarray(tangent, dtype=float))
    axis = np.cross(x, t)
    angle = float(np.arctan2(np.linalg.norm(axis), float(x @ t)))
    if np.linalg.norm(axis) < 1e-9:
        return np.asarray(quat, dtype=float).copy()
    return quat_multiply(quat_from_rotvec(_unit(axis) * angle), np.asarray(quat, dtype=float))


def shape_end_poses(desired: np.ndarray, ends_quat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """End positions (2, 3) and orientations (2, 4) that a desired shape of all m features implies.

    desired: (m, l) positions of every feature, in order (m ≥ 3), m. The tangent at each end is
    extrapolated from the first (last) two feature gaps; each end is one gap beyond its feature; each
    gripper keeps its current roll (`ends_quat`), turned so that its x axis is that tangent (the object's
    x axis points from end 0 toward end 1)."""
    x = np.zeros((len(desired), 3))
    x[:, : np.shape(desired)[1]] = np.asarray(desired, dtype=float)
    seg = np.diff(x, axis=0)
    h = float(np.linalg.norm(seg, axis=1).mean())
    t0 = _unit(2 * _unit(seg[0]) - _unit(seg[1]))
    t1 = _unit(2 * _unit(seg[-1]) - _unit(seg[-2]))
    pos = np.array([x[0] - h * t0, x[-1] + h * t1])
    quat = np.array([turn_x_axis(ends_quat[0], t0), turn_x_axis(ends_quat[1], t1)])
    return pos, quat
