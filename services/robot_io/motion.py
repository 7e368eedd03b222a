"""Random end motion for data collection and goal making: piecewise-constant velocities kept in a safe region.

Each component is drawn from U(-1, 1) × (max linear m/s, max angular rad/s) and held for a random
number of steps. A velocity that would take the ends out of the region (separation outside
[min, max] × L, an end's tangent too far from the chord, a 3D gripper tipped too far) is redrawn.
Pure: numbers in, numbers out; the caller steps the robot.
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, Field

from schemas.paper import CONTROL_PERIOD_S
from schemas.tasks import TaskSpec
from services.core.kinematics import end_twists, integrate_pose, x_axis

REDRAWS = 30


class MotionConfig(BaseModel):
    max_linear_m_s: float = Field(0.05, gt=0.0, description="bound of each linear component, m/s")
    max_angular_rad_s: float = Field(0.5, gt=0.0, description="bound of each angular component, rad/s")
    hold_steps: tuple[int, int] = Field((5, 20), description="a velocity is kept for this many steps (inclusive)")
    min_separation_ratio: float = Field(0.25, gt=0.0, lt=1.0, description="ends at least this × L apart")
    max_separation_ratio: float = Field(0.9, gt=0.0, lt=1.0, description="ends at most this × L apart")
    max_tangent_angle_2d_rad: float = Field(1.3, gt=0.0, le=np.pi, description="end tangent vs chord, 2D")
    max_tangent_angle_3d_rad: float = Field(1.2, gt=0.0, le=np.pi, description="end tangent vs chord, 3D")
    max_tilt_3d_rad: float = Field(1.2, gt=0.0, le=np.pi, description="3D: gripper z axis vs world up")


def _angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    cos = np.sum(a * b, axis=-1) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1))
    return np.arccos(np.clip(cos, -1.0, 1.0))


def region_violation(task: TaskSpec, ends_pos: np.ndarray, ends_quat: np.ndarray, length_m: float,
                     cfg: MotionConfig) -> np.ndarray:
    """How far outside the region the ends are, per criterion (≤ 0 everywhere: inside).

    [separation below min, separation above max, tangent 0, tangent 1 (, tilt 0, tilt 1 in 3D)] in m or rad."""
    chord = ends_pos[1] - ends_pos[0]
    dist = float(np.linalg.norm(chord))
    tangents = x_axis(ends_quat)
    limit = cfg.max_tangent_angle_3d_rad if task.l == 3 else cfg.max_tangent_angle_2d_rad
    out = [cfg.min_separation_ratio * length_m - dist, dist - cfg.max_separation_ratio * length_m]
    out += list(_angle(tangents, np.broadcast_to(chord, (2, 3))) - limit)
    if task.l == 3:
        x, y, z, w = ends_quat.T
        z_axis = np.stack([2 * (x * z + y * w), 2 * (y * z - x * w), 1 - 2 * (x * x + y * y)], axis=1)
        out += list(_angle(z_axis, np.array([[0, 0, 1.0]])) - cfg.max_tilt_3d_rad)
    return np.array(out)


def acceptable(task: TaskSpec, ends_pos: np.ndarray, ends_quat: np.ndarray, r_dot: np.ndarray, dt_s: float,
               length_m: float, cfg: MotionConfig) -> bool:
    """True when moving with r_dot for dt_s ends inside the region, or at least gets no further outside."""
    now = region_violation(task, ends_pos, ends_quat, length_m, cfg)
    pos, quat = integrate_pose(ends_pos, ends_quat, end_twists(task, r_dot), dt_s)
    after = region_violation(task, pos, quat, length_m, cfg)
    return bool(np.all((after <= 0) | (after <= now)))


class RandomMotion:
    """The velocity to apply at each step; `reject()` after a step the robot refused forces a new draw."""

    def __init__(self, task: TaskSpec, length_m: float, rng: np.random.Generator, cfg: MotionConfig | None = None):
        self.task, self.length_m, self.rng = task, length_m, rng
        self.cfg = cfg or MotionConfig()
        self.scale = np.where(task.angular_mask, self.cfg.max_angular_rad_s, self.cfg.max_linear_m_s)
        self.r_dot = np.zeros(task.n)
        self.left = 0

    def _draw(self) -> np.ndarray:
        return self.rng.uniform(-1.0, 1.0, self.task.n) * self.scale

    def next(self, ends_pos: np.ndarray, ends_quat: np.ndarray, dt_s: float = CONTROL_PERIOD_S) -> np.ndarray:
        ok = lambda v: acceptable(self.task, ends_pos, ends_quat, v, dt_s, self.length_m, self.cfg)  # noqa: E731
        if self.left <= 0 or not ok(self.r_dot):
            for _ in range(REDRAWS):
                self.r_dot = self._draw()
                if ok(self.r_dot):
                    break
            else:
                self.r_dot = np.zeros(self.task.n)  # cornered: hold still this step, draw again next
            lo, hi = self.cfg.hold_steps
            self.left = int(self.rng.integers(lo, hi + 1))
        self.left -= 1
        return self.r_dot.copy()

    def reject(self) -> None:
        self.left = 0
