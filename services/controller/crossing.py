"""Branch crossing: bring a planar object across to the side of its chord that the goal bulges to.

With no gravity in the plane, the equilibrium of a planar object held by its ends is not unique: the
same end poses hold it bulging to the left of its chord or to the right (control-findings notes: 2D is
bistable), and eq. 13, a local law, cannot carry it from one branch to the other. An object left by the
previous goal on the other side of the goal's is therefore snapped through first:

1. stretch: the ends go to `stretch_ratio` × L apart with their tangents along the chord, and any full
   turn the object has wound up (a loop) is unwound, so the object is nearly straight and shallow;
2. flip: both ends turn `flip_angle_rad` toward the goal's side; a shallow arch cannot hold against
   that and snaps through (measured on the twin: 1.0 rad flips it at 0.8-0.9 × L apart, with no joint
   bent near its limit).

The manoeuvre ends as soon as the object is on the goal's side. Only the desired feature positions and
the current ones are used (an operator's goal has no end poses). Pure functions, no I/O.
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, Field

from services.controller.start_phase import ChordPose, wrap_angle
from services.core.kinematics import yaw_from_quat


class Crossing(BaseModel):
    """Settings of the branch crossing (planar tasks)."""

    enabled: bool = Field(False, description="snap a planar object through to the goal's side of its chord first")
    stretch_ratio: float = Field(0.85, gt=0.3, le=0.92, description="end separation during the manoeuvre, × object length")
    flip_angle_rad: float = Field(1.0, gt=0, le=1.5, description="how far both ends turn toward the goal's side, rad")
    min_side_area: float = Field(0.01, gt=0, description="a shape whose signed area between it and its chord is under "
                                                          "this × L² bulges to neither side (an S, a straight line)")
    max_duration_s: float = Field(12.0, gt=0, description="the manoeuvre gives up after this long, s")


def side_of_chord(positions: np.ndarray, length_m: float, min_side_area: float) -> int:
    """Which side of its chord (first feature → last feature) a planar shape bulges to: +1 left, −1 right,
    0 neither (its signed area is under `min_side_area` × L²)."""
    rel = np.asarray(positions, dtype=float)[:, :2]
    rel = rel - rel[0]
    # the polygon closed by the chord, by the shoelace formula: it runs clockwise when the shape lies left
    area = -0.5 * float(np.sum(rel[:-1, 0] * rel[1:, 1] - rel[1:, 0] * rel[:-1, 1]))
    return int(np.sign(area)) if abs(area) >= min_side_area * length_m ** 2 else 0


def turning_rad(ends_pos: np.ndarray, ends_quat: np.ndarray, positions: np.ndarray) -> float:
    """Total turning of the object's tangent from end 0 to end 1, unwrapped, rad (0 for a straight
    object, about ±2π more for each loop). Follows the polygon end 0 → features → end 1, which holds
    while the tangent turns by less than π between neighbours (the twin refuses sharper bends)."""
    p = np.asarray(ends_pos, dtype=float)[:, :2]
    pts = np.vstack([p[0], np.asarray(positions, dtype=float)[:, :2], p[1]])
    yaw0, yaw1 = yaw_from_quat(np.asarray(ends_quat, dtype=float))
    theta = float(yaw0)
    for seg in np.diff(pts, axis=0):
        theta += float(wrap_angle(np.arctan2(seg[1], seg[0]) - theta))
    theta += float(wrap_angle(yaw1 - theta))
    return theta - float(yaw0)


def crossing_targets(goal_side: int, length_m: float, cfg: Crossing) -> list[ChordPose]:
    """The chord poses of the manoeuvre, in order: stretched and straight, then both ends turned toward
    `goal_side` (+1: left of the chord)."""
    c = cfg.stretch_ratio * length_m
    a = goal_side * cfg.flip_angle_rad
    return [ChordPose(c, 0.0, 0.0), ChordPose(c, a, -a)]
