"""The start phase: bend a straight planar object toward the goal's branch before eq. 13 takes over.

Lying straight with its ends fully apart, a planar object cannot move sideways: the side it buckles to
is decided in its first second of motion and is hard to undo later (control-findings notes: 2D is
bistable). So, for the first seconds of a goal, the ends are driven to the chord length and the end
angles (relative to the chord) that the desired shape itself implies: an arc buckles to the goal's
side, an S shape starts as an S. Only the desired feature positions are used, not the end poses that
produced them. Pure functions, no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydantic import BaseModel, Field

from schemas.tasks import TaskSpec
from services.core.kinematics import task_vector, yaw_from_quat


class StartPhase(BaseModel):
    """Settings of the start phase (planar tasks; a spatial goal skips it)."""

    enabled: bool = Field(False, description="bend toward the goal's branch before eq. 13 (planar tasks only)")
    max_duration_s: float = Field(3.0, gt=0, description="eq. 13 takes over after this long at the latest, s")
    gain_1_s: float = Field(2.0, gt=0, description="proportional gain on the chord-length and end-angle errors, 1/s")
    max_linear_m_s: float = Field(0.05, gt=0, description="bound on the separation speed of the ends, m/s")
    max_angular_rad_s: float = Field(0.5, gt=0, description="bound on each end's turn rate, rad/s")
    max_end_angle_rad: float = Field(1.2, gt=0, description="end-angle targets are clipped to ± this, rad")
    done_length_m: float = Field(0.01, gt=0, description="chord length within this of its target counts as reached, m")
    done_angle_rad: float = Field(0.1, gt=0, description="end angles within this of their targets count as reached, rad")


@dataclass(frozen=True)
class ChordPose:
    """A planar object's ends described relative to their chord: length, m; end angles, rad (tangent − chord)."""

    length_m: float
    angle0_rad: float
    angle1_rad: float


def wrap_angle(a):
    """Angle(s) wrapped into (−π, π]."""
    return np.pi - np.mod(np.pi - np.asarray(a, dtype=float), 2 * np.pi)


def _heading(v: np.ndarray) -> float:
    return float(np.arctan2(v[1], v[0]))


def goal_chord_pose(desired: np.ndarray, targets: list[int], m: int, max_end_angle_rad: float = 1.2) -> ChordPose | None:
    """The chord pose the desired features imply, or None when they do not say (fewer than the three
    features nearest each end among the targets, or a spatial goal).

    Features sit at arc h·(k+1) (h = L/(m+1)); the tangent angle is extrapolated linearly from the
    first (last) two segments to the end, and each end is placed one segment beyond its feature."""
    by_index = {int(t): np.asarray(p, dtype=float) for t, p in zip(targets, desired)}
    need = [0, 1, 2, m - 3, m - 2, m - 1]
    if m < 4 or any(k not in by_index for k in need) or len(by_index[0]) != 2:
        return None
    x = [by_index[k] for k in range(m) if k in by_index]
    if len(x) != m:  # a gap inside: the segment lengths no longer tell h
        return None
    x = np.asarray(x)
    seg = np.diff(x, axis=0)
    h = float(np.linalg.norm(seg, axis=1).mean())
    a, b = _heading(seg[0]), _heading(seg[1])
    b = a + float(wrap_angle(b - a))
    c, d = _heading(seg[-1]), _heading(seg[-2])
    d = c + float(wrap_angle(d - c))
    tangent0, tangent1 = a - 1.5 * (b - a), c + 1.5 * (c - d)
    mid0, mid1 = a - (b - a), c + (c - d)  # the tangent half a segment from each end
    end0 = x[0] - h * np.array([np.cos(mid0), np.sin(mid0)])
    end1 = x[-1] + h * np.array([np.cos(mid1), np.sin(mid1)])
    chord = end1 - end0
    psi = _heading(chord)
    clip = lambda ang: float(np.clip(wrap_angle(ang - psi), -max_end_angle_rad, max_end_angle_rad))  # noqa: E731
    return ChordPose(float(np.linalg.norm(chord)), clip(tangent0), clip(tangent1))


def current_chord_pose(ends_pos: np.ndarray, ends_quat: np.ndarray) -> ChordPose:
    """The chord pose of the grippers (their x axis is the object's tangent), planar."""
    p = np.asarray(ends_pos, dtype=float)[:, :2]
    chord = p[1] - p[0]
    psi = _heading(chord)
    yaw = yaw_from_quat(np.asarray(ends_quat, dtype=float))
    return ChordPose(float(np.linalg.norm(chord)), float(wrap_angle(yaw[0] - psi)), float(wrap_angle(yaw[1] - psi)))


def start_velocity(task: TaskSpec, ends_pos: np.ndarray, ends_quat: np.ndarray, target: ChordPose,
                   cfg: StartPhase, turning_rad: float | None = None) -> np.ndarray | None:
    """ṙ (n,) that drives the chord pose toward `target`, or None once it is reached.

    The ends move along their chord (symmetrically when both move), each movable end turns toward its
    target angle; an end that cannot move keeps its angle and the other end does the separating.
    `turning_rad`: the object's unwrapped total turning (crossing.turning_rad); given, a movable end
    also turns off any full turn (a loop) the object has wound up, instead of taking the nearest angle."""
    now = current_chord_pose(ends_pos, ends_quat)
    movable = [bool(axes) for axes in task.end_axes]
    if turning_rad is not None:
        now = (ChordPose(now.length_m, now.angle0_rad, now.angle0_rad + turning_rad) if movable[1]
               else ChordPose(now.length_m, now.angle1_rad - turning_rad, now.angle1_rad))
    d_len = target.length_m - now.length_m
    d_ang = np.array([target.angle0_rad - now.angle0_rad, target.angle1_rad - now.angle1_rad])
    reached = abs(d_len) < cfg.done_length_m and all(abs(d) < cfg.done_angle_rad for d, mv in zip(d_ang, movable) if mv)
    if reached:
        return None
    p = np.asarray(ends_pos, dtype=float)
    u = np.zeros(3)
    u[:2] = (p[1, :2] - p[0, :2]) / max(now.length_m, 1e-9)
    rate = float(np.clip(cfg.gain_1_s * d_len, -cfg.max_linear_m_s, cfg.max_linear_m_s))
    twists = np.zeros((2, 6))
    share = np.array(movable, dtype=float) / max(1, sum(movable))
    twists[0, :3] = -share[0] * rate * u
    twists[1, :3] = share[1] * rate * u
    for e in (0, 1):
        if movable[e]:
            twists[e, 5] = float(np.clip(cfg.gain_1_s * d_ang[e], -cfg.max_angular_rad_s, cfg.max_angular_rad_s))
    return task_vector(task, twists)
