"""What a real arm needs on top of the shared safety layer (services/robot_io/safety.py): acceleration."""

from __future__ import annotations

import numpy as np

from schemas.tasks import TaskSpec


def limit_acceleration(task: TaskSpec, r_dot: np.ndarray, previous: np.ndarray, max_linear_acc_m_s2: float,
                       max_angular_acc_rad_s2: float, dt_s: float) -> tuple[np.ndarray, list[str]]:
    """Per axis, speed up by at most a·dt over one step; slowing towards zero is never limited.

    Each axis may take any value between 0 and its previous one, plus a·dt beyond either: so a reversal
    brakes at once and then accelerates, and a stop is always a stop.
    """
    step = np.array([max_angular_acc_rad_s2 if ang else max_linear_acc_m_s2 for ang in task.angular_mask]) * dt_s
    prev = np.asarray(previous, dtype=float)
    lo = np.minimum(prev, 0.0) - step
    hi = np.maximum(prev, 0.0) + step
    out = np.clip(r_dot, lo, hi)
    reasons = [f"{name} {r:+.3f} -> {o:+.3f} (acceleration limit)"
               for name, r, o in zip(task.dof_names, r_dot, out) if r != o]
    return out, reasons
