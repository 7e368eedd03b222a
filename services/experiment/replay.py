"""The replay reference: drive the ends to the goal's recorded end poses, with no shape feedback.

The goal was made by moving the ends from the straight start and letting the object settle; reaching the
same end poses by another path reproduces the shape only if the object's equilibrium there is unique.
On a planar object it often is not (bistability), so replay measures how much of a task the end poses
alone decide. Pure NumPy.
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, Field

from schemas.tasks import TaskSpec
from services.controller.control_law import axis_limits, bound_velocity
from services.robot_io.kinematics import quat_conjugate, quat_multiply, rotvec_from_quat, task_vector


class ReplayConfig(BaseModel):
    gain_1_s: float = Field(1.0, gt=0, description="proportional gain on the end pose error, 1/s")
    max_linear_m_s: float = Field(0.05, gt=0, description="bound on every linear axis, m/s")
    max_angular_rad_s: float = Field(0.5, gt=0, description="bound on every angular axis, rad/s")


def replay_velocity(task: TaskSpec, ends_pos: np.ndarray, ends_quat: np.ndarray, goal_pos: np.ndarray,
                    goal_quat: np.ndarray, cfg: ReplayConfig) -> np.ndarray:
    """ṙ (n,) toward the goal's end poses: gain × (position error, rotation vector of the orientation
    error), world frame, scaled as a whole into the per-axis bounds (so the ends move in straight lines)."""
    twists = np.zeros((2, 6))
    twists[:, :3] = cfg.gain_1_s * (np.asarray(goal_pos, float) - np.asarray(ends_pos, float))
    err = quat_multiply(np.asarray(goal_quat, float), quat_conjugate(np.asarray(ends_quat, float)))
    twists[:, 3:] = cfg.gain_1_s * rotvec_from_quat(err)
    r_dot = task_vector(task, twists)
    return bound_velocity(r_dot, axis_limits(task, cfg.max_linear_m_s, cfg.max_angular_rad_s))
