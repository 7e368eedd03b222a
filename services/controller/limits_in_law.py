"""Eq. 13 within the object's limits: ṙ solved again in the null space of a limit it would push past.

Near the rig's stretch limit the robot's safety layer zeroes the separation rate of whatever the law asks
(services/robot_io/safety.py): what is left of ṙ is no longer eq. 13's least-squares step, and the loop
presses against the limit while the error creeps back up. Likewise a twist past TwistLimit.max_rad.
Here each such limit is a row g (n,) with the limit's rate = g · ṙ; while it is at its bound and ṙ
pushes on, eq. 13 is solved again on Ĵᶜ N, N = I − G⁺G: the best step the limits allow (every other
row of the solution is unchanged in meaning). Pure NumPy.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
from pydantic import BaseModel, Field

from schemas.tasks import TaskSpec
from services.core.kinematics import task_vector


class StretchLimit(BaseModel):
    """How eq. 13 keeps clear of the rig's largest end separation."""

    enabled: bool = Field(False, description="solve eq. 13 without stretching once the ends are near the rig's "
                                             "largest separation (off: the robot's safety layer clips it)")
    margin_m: float = Field(0.01, ge=0, description="within this of the largest separation the limit holds, m")


def separation_rate_row(task: TaskSpec, ends_pos: np.ndarray) -> np.ndarray:
    """The row g (n,) with d|p₁ − p₀|/dt = g · ṙ."""
    chord = np.asarray(ends_pos[1], dtype=float) - np.asarray(ends_pos[0], dtype=float)
    u = chord / max(float(np.linalg.norm(chord)), 1e-12)
    twists = np.zeros((2, 6))
    twists[0, :3], twists[1, :3] = -u, u
    return task_vector(task, twists)


def null_space(rows: list[np.ndarray], n: int) -> np.ndarray:
    """N (n, n): the projection onto the ṙ that leave every row's rate at zero."""
    if not rows:
        return np.eye(n)
    _, s, Vt = np.linalg.svd(np.array(rows))
    free = Vt[int(np.sum(s > 1e-9 * s[0])):]  # an orthonormal basis of what the rows leave free
    return free.T @ free


def within_limits(solve: Callable[[np.ndarray], np.ndarray], jacobian: np.ndarray,
                  limits: list[tuple[np.ndarray, float]]) -> np.ndarray:
    """ṙ = solve(Ĵ) (eq. 13), solved again on Ĵ N while it pushes on a limit at its bound.

    limits: (g, sign) per limit at its bound, sign +1 when g · ṙ > 0 pushes past it, −1 when g · ṙ < 0 does.
    A limit enters once ṙ pushes on it, and stays; at most one pass per limit. `solve` must drop Ĵ's
    negligible singular values, as the law's pseudo-inverse does with its rcond: Ĵ N has some."""
    n = jacobian.shape[1]
    r_dot = solve(jacobian)
    active: list[np.ndarray] = []
    pending = list(limits)
    for _ in range(len(limits)):
        pushing = [(g, sign) for g, sign in pending if sign * float(g @ r_dot) > 1e-12]
        if not pushing:
            break
        active += [g for g, _ in pushing]
        pending = [(g, sign) for g, sign in pending if not any(g is p for p, _ in pushing)]
        N = null_space(active, n)
        if not N.any():
            return np.zeros(n)  # the limits leave no motion at all
        r_dot = solve(jacobian @ N)
    return r_dot
