"""The paper's scoring: task error, success, task time, final error; and when a running goal ends.

Paper (Results): final task error = distance between the desired and the final shape within the time
budget (30 s); success = final task error under 5 cm; task time = time used to achieve success, here
the first time the error falls under the tolerance. Task error = Euclidean norm of the stacked error of
the target features.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from schemas.paper import TIME_BUDGET_S, TOLERANCE_M


@dataclass(frozen=True)
class Score:
    success: bool
    final_error_m: float | None
    task_time_s: float | None  # first time under the tolerance (None: never)


def score_trajectory(times_s, errors_m, tolerance_m: float = TOLERANCE_M, time_budget_s: float = TIME_BUDGET_S) -> Score:
    """Score a whole run (times from the start of the goal, s; task errors, m), the paper's way.

    Samples after the time budget are ignored; the final error is the last one within the budget.
    """
    t = np.asarray(times_s, dtype=float)
    e = np.asarray(errors_m, dtype=float)
    inside = t <= time_budget_s + 1e-9
    t, e = t[inside], e[inside]
    if e.size == 0:
        return Score(False, None, None)
    under = np.nonzero(e < tolerance_m)[0]
    final = float(e[-1])
    return Score(final < tolerance_m, final, float(t[under[0]]) if under.size else None)


@dataclass
class GoalScore:
    """Scores a goal while it runs and says when it ends.

    stop_when="budget" runs the whole time budget, as the paper scored its cases. stop_when="settled"
    (for an operator) ends with success as soon as the error has stayed under the tolerance for
    `settle_window_s` and moved less than `settle_band_m` in that window; else at the budget.
    """

    tolerance_m: float = TOLERANCE_M
    time_budget_s: float = TIME_BUDGET_S
    stop_when: Literal["settled", "budget"] = "settled"
    settle_window_s: float = 1.0
    settle_band_m: float = 0.002
    first_under_s: float | None = None
    last_error_m: float | None = None
    last_time_s: float = 0.0
    _window: deque = field(default_factory=deque, repr=False)

    def observe(self, time_s: float, error_m: float) -> None:
        """Add the task error measured `time_s` after the goal started."""
        self.last_time_s, self.last_error_m = float(time_s), float(error_m)
        if self.first_under_s is None and error_m < self.tolerance_m:
            self.first_under_s = float(time_s)
        self._window.append((float(time_s), float(error_m)))
        # keep the newest sample at or before the window's start, so the samples span the whole window
        while len(self._window) > 1 and self._window[1][0] <= time_s - self.settle_window_s:
            self._window.popleft()

    @property
    def out_of_time(self) -> bool:
        return self.last_time_s >= self.time_budget_s - 1e-9

    @property
    def settled(self) -> bool:
        if len(self._window) < 2 or self._window[-1][0] - self._window[0][0] < self.settle_window_s:
            return False
        errors = [e for _, e in self._window]
        return max(errors) < self.tolerance_m and max(errors) - min(errors) <= self.settle_band_m

    @property
    def ended(self) -> bool:
        return self.out_of_time or (self.stop_when == "settled" and self.settled)

    @property
    def success(self) -> bool:
        return self.last_error_m is not None and self.last_error_m < self.tolerance_m

    def verdict(self) -> str:
        """Why the goal ended (or how it stands), in words."""
        if self.last_error_m is None:
            return "no task error measured yet"
        err = f"{self.last_error_m * 100:.2f} cm"
        tol = f"{self.tolerance_m * 100:.2f} cm"
        if self.success and not self.out_of_time:
            return f"settled at {err}, under the tolerance of {tol}"
        if self.success:
            return f"final error {err} after the time budget of {self.time_budget_s:g} s, under the tolerance of {tol}"
        return f"time budget of {self.time_budget_s:g} s used up with the error at {err}, not under the tolerance of {tol}"
