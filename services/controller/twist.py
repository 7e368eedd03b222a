"""The object's twist, seen from the end poses and the features, and how the controller keeps it bounded.

A spatial object held at both ends stores twist: each gripper's roll about the object's tangent winds it,
and nothing in the features shows it directly. Goals run one after another carry it from goal to goal;
eq. 13 winds it further wherever Ĵ finds a roll useful, until the object is twisted far beyond anything
its training data held and the error stops falling. The twist is measured by carrying end 0's frame
along the centre line (ends and features) by parallel transport to end 1: the angle between the
carried normal and end 1's own is the twist modulo 2π, which `unwrapped_twist_rad` follows tick by tick.
(On the twin it agrees with the sum of the joints' twist to about 0.05 rad.)

Twist changes with the grippers' rolls as dτ/dt = ω₁·t₁ − ω₀·t₀ (tₑ: end e's tangent, its x axis),
so `twist_rate_row` is that row of ṙ, which the law keeps from growing past `max_rad`, and
`untwist_velocity` rolls the ends against it during the approach. Pure NumPy.
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, Field

from schemas.tasks import TaskSpec
from services.core.kinematics import cross3, task_vector, x_axis, y_axis


class TwistLimit(BaseModel):
    """How the controller bounds a spatial object's twist."""

    enabled: bool = Field(False, description="3D: follow the object's twist, keep eq. 13 from winding it past "
                                             "max_rad and unwind it during the approach")
    max_rad: float = Field(2.5, gt=0, lt=np.pi, description="eq. 13 never winds the object past this twist, rad "
                                                             "(under π, so a goal's first reading is unambiguous)")
    gain_1_s: float = Field(1.0, gt=0, description="approach: the ends roll against the twist at this × the twist, rad/s")
    max_rad_s: float = Field(0.5, gt=0, description="approach: ... at most this fast per end, rad/s")
    done_rad: float = Field(0.5, gt=0, description="approach: it ends only once the twist is within this, rad")


def _unit(v: np.ndarray) -> np.ndarray:
    return v / max(float(np.linalg.norm(v)), 1e-12)


def _transport(v: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """`v` turned by the smallest rotation that takes unit vector `a` onto unit vector `b` (Rodrigues)."""
    axis = cross3(a, b)
    s = float(np.linalg.norm(axis))
    if s < 1e-12:
        return v
    k = axis / s
    c = float(a @ b)
    return v * c + cross3(k, v) * s + k * float(k @ v) * (1.0 - c)


def wrapped_twist_rad(positions: np.ndarray, ends_pos: np.ndarray, ends_quat: np.ndarray) -> float:
    """The object's twist modulo 2π, in (−π, π], rad: end 0's normal (y axis) carried by parallel transport
    along end 0, the features and end 1, against end 1's normal, measured about end 1's tangent.

    positions (m, 3) features, m; ends_pos (2, 3) m; ends_quat (2, 4) x y z w."""
    pts = np.vstack([ends_pos[0], np.asarray(positions, dtype=float), ends_pos[1]])
    tangents = [_unit(x_axis(ends_quat[0]))] + [_unit(d) for d in np.diff(pts, axis=0)] + [_unit(x_axis(ends_quat[1]))]
    normal = y_axis(ends_quat[0])
    for a, b in zip(tangents[:-1], tangents[1:]):
        normal = _transport(normal, a, b)
    t1, y1 = tangents[-1], y_axis(ends_quat[1])
    normal = normal - t1 * float(t1 @ normal)
    return float(np.arctan2(float(cross3(normal, y1) @ t1), float(normal @ y1)))


def unwrapped_twist_rad(previous_rad: float, wrapped_rad: float) -> float:
    """The twist nearest `previous_rad` whose value modulo 2π is `wrapped_rad` (it changes little per tick), rad."""
    return previous_rad + float((wrapped_rad - previous_rad + np.pi) % (2 * np.pi) - np.pi)


def twist_rate_row(task: TaskSpec, ends_quat: np.ndarray) -> np.ndarray:
    """The row g (n,) with dτ/dt = g · ṙ: end 1's roll rate about its tangent minus end 0's."""
    twists = np.zeros((2, 6))
    twists[0, 3:] = -_unit(x_axis(ends_quat[0]))
    twists[1, 3:] = _unit(x_axis(ends_quat[1]))
    return task_vector(task, twists)


def untwist_velocity(task: TaskSpec, ends_quat: np.ndarray, twist_rad: float, cfg: TwistLimit) -> np.ndarray:
    """ṙ (n,) that rolls each end about its tangent against the twist, half the unwinding each."""
    rate = float(np.clip(cfg.gain_1_s * twist_rad / 2, -cfg.max_rad_s, cfg.max_rad_s))
    return -rate * twist_rate_row(task, ends_quat)
