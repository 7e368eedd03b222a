"""Stuck detection: has the task error stopped falling far from the goal?

Eq. 13 converges exponentially (with α = 0.3 the error falls by a quarter each second), so an error
that has not fallen by `min_drop` of itself within `window_s` while still above the tolerance means the
object is caught: in a local minimum, on the wrong branch, or pressed against the bend limit with the
loop chattering. Pure functions on the error trajectory, no I/O.
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, Field


class StuckCheck(BaseModel):
    """When eq. 13 counts as stuck, and how often the controller tries to recover from it."""

    enabled: bool = Field(False, description="try a recovery when the error stops falling far from the goal")
    window_s: float = Field(4.0, gt=0, description="the error must fall within this long, s")
    min_drop: float = Field(0.1, gt=0, lt=1, description="by at least this share of its earlier best")
    above_tolerance: float = Field(1.0, gt=0, description="only while the error is over this × the goal's tolerance")
    max_recoveries: int = Field(2, ge=0, description="recoveries per goal; after that eq. 13 runs to the end")
    min_time_left_s: float = Field(0.0, ge=0, description="no recovery starts with less than this of the goal's "
                                                          "budget left (it could only leave the object further away), s")


def stalled(times_s: np.ndarray, errors_m: np.ndarray, window_s: float, min_drop: float) -> bool:
    """True when the best error of the last `window_s` is not `min_drop` below the best error before it.

    times_s, errors_m: the trajectory since eq. 13 (re)started, oldest first, s and m. False until it
    spans more than one window."""
    t = np.asarray(times_s, dtype=float)
    e = np.asarray(errors_m, dtype=float)
    if t.size < 2 or t[-1] - t[0] <= window_s:
        return False
    recent = t > t[-1] - window_s
    return bool(e[recent].min() > (1.0 - min_drop) * e[~recent].min())


def stuck_reason(times_s, errors_m, tolerance_m: float, cfg: StuckCheck) -> str:
    """Why eq. 13 counts as stuck ("" when it does not)."""
    e = np.asarray(errors_m, dtype=float)
    if not cfg.enabled or e.size == 0 or e[-1] <= cfg.above_tolerance * tolerance_m:
        return ""
    if not stalled(times_s, e, cfg.window_s, cfg.min_drop):
        return ""
    return (f"the task error ({e[-1] * 100:.1f} cm) has not fallen {cfg.min_drop:.0%} in {cfg.window_s:g} s, "
            f"far from the tolerance of {tolerance_m * 100:g} cm")
