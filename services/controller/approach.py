"""The approach: drive the ends to the poses the goal's shape implies, then let eq. 13 finish.

An operator's goal may lie far from where the last one left the object: eq. 13, with its error clipped,
closes a large distance slowly and can settle in a local minimum on the way. The ends are instead driven
straight to the poses the desired features imply (services/core/pose_servo.shape_end_poses). In 3D
under gravity that puts the object near the goal's shape; a planar object keeps the side of its chord
it bulges to while its ends move (it is only brought across by the crossing manoeuvre), so the approach
follows the crossing, or starts a goal whose object is already bent to the goal's side.

In the plane each end's heading is an angle, not a rotation: the shortest turn to the goal's heading can
wind the object one full turn (a loop) away from the goal's shape, which no later stage sees (the tangents
at the ends are right, the features are not). The planar approach therefore turns the ends by
`loop_free_yaw_errors`, which keep the object's total turning (crossing.turning_rad) equal to the goal's.
Pure functions.
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, Field

from schemas.tasks import TaskSpec
from services.core.bounds import axis_limits
from services.core.pose_servo import PoseServo
from services.controller.start_phase import wrap_angle


class Approach(BaseModel):
    """Settings of the approach to the end poses a goal's shape implies."""

    enabled: bool = Field(False, description="planar tasks: approach instead of the start phase once the object is bent "
                                             "to the goal's side (3D recovers this way whether or not)")
    servo: PoseServo = Field(default_factory=PoseServo, description="how the ends are driven")
    max_s: float = Field(8.0, gt=0, description="the approach ends after this long at the latest, s (planar: plus "
                                                "the time an end takes to turn past a half turn at the servo's bound)")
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


def loop_free_yaw_errors(yaw_now_rad: np.ndarray, yaw_goal_rad: np.ndarray, turning_now_rad: float,
                         turning_goal_rad: float, movable: list[bool]) -> np.ndarray:
    """How far each end (2,) turns about z toward its goal heading, rad, so that the object's total turning
    ends at the goal's: each is its nearest turn plus whole turns, and end 1's minus end 0's is the turning
    the object still lacks. The whole turns go to the movable ends, shared so the larger turn is smallest."""
    nearest = wrap_angle(np.asarray(yaw_goal_rad, dtype=float) - np.asarray(yaw_now_rad, dtype=float))
    lack = turning_goal_rad - turning_now_rad
    turns = int(round((lack - (nearest[1] - nearest[0])) / (2 * np.pi)))
    if not movable[0]:
        options = [turns]
    elif not movable[1]:
        options = [0]
    else:
        options = range(min(0, turns), max(0, turns) + 1)
    # end 1 turns `a` whole turns further, end 0 (turns − a) back
    errs = [nearest + 2 * np.pi * np.array([a - turns, a]) for a in options]
    return min(errs, key=lambda e: float(np.abs(e).max()))

