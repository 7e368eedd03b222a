"""The approach: drive the ends to the poses the goal's shape implies, then let eq. 13 finish.

An operator's goal may lie far from where the last one left the object: eq. 13, with its error clipped,
closes a large distance slowly and can settle in a local minimum on the way. The ends are instead driven
straight to the poses the desired features imply (services/core/pose_servo.shape_end_poses). In 3D
under gravity that puts the object near the goal's shape; a planar object keeps the side of its chord
it bulges to while its ends move (it is only brought across by the crossing manoeuvre), so the approach
follows the crossing, or starts a goal whose object is already bent to the goal's side. Pure functions.
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, Field

from schemas.tasks import TaskSpec
from services.core.bounds import axis_limits
from services.core.pose_servo import PoseServo


class Approach(BaseModel):
    """Settings of the approach to the end poses a goal's shape implies."""

    enabled: bool = Field(False, description="planar tasks: approach instead of the start phase once the object is bent "
                                             "to the goal's side (3D recovers this way whether or not)")
    servo: PoseServo = Field(default_factory=PoseServo, description="how the ends are driven")
    max_s: float = Field(8.0, gt=0, description="the approach ends after this long at the latest, s")
    done_m: float = Field(0.01, gt=0, description="movable ends within this of their positions, m ...")
    done_rad: float = Field(0.1, gt=0, description="... and of their orientations, rad, end it")
    min_bend: float = Field(0.05, gt=0, description="planar: an object whose features all lie within this × L of its "
                                                     "chord counts as straight, and the start phase bends it instead")
    first_above_m: float | None = Field(None, gt=0, description="3D: a goal whose task error is over this starts with "
                                                                "the approach, m (None: never; eq. 13 from the start)")

    def servo_limits(self, task: TaskSpec):
        """The servo's per-DoF bounds (n,): m/s on linear axes, rad/s on angular ones."""
        return axis_limits(task, self.servo.max_linear_m_s, self.servo.max_angular_rad_s)


def is_bent(positions: np.ndarray, length_m: float, min_bend: float) -> bool:
    """True when some feature lies more than `min_bend` × L off the chord (first → last feature)."""
    x = np.asarray(positions, dtype=float)[:, :2]
    chord = x[-1] - x[0]
    norm = float(np.linalg.norm(chord))
    if norm < 1e-9:
        return True
    rel = x - x[0]
    off = np.abs(chord[0] * rel[:, 1] - chord[1] * rel[:, 0]) / norm
    return bool(off.max() > min_bend * length_m)
