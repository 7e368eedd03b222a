"""The control law of the paper (eq. 13), ṙ = −α (Ĵᶜ)⁺ Δxᶜ, with the guards a real loop needs.

Pure functions on NumPy arrays, no I/O: the controller service and the eval harness call these.
"""

from __future__ import annotations

import numpy as np

from services.core.bounds import bound_velocity


def robust_pinv(jacobian: np.ndarray, rcond: float = 1e-3, damping: float = 0.0) -> np.ndarray:
    """Moore-Penrose pseudo-inverse that stays bounded near a singular Ĵ.

    Singular values below `rcond` × the largest are dropped (a rank-deficient Ĵ then acts on the
    directions it can move only); the others are inverted as σ / (σ² + λ²) with λ = `damping`
    (damped least squares; 0 gives the plain pseudo-inverse). An all-zero Ĵ gives an all-zero inverse.
    """
    J = np.asarray(jacobian, dtype=float)
    if J.ndim != 2:
        raise ValueError(f"a Jacobian is a matrix, got shape {J.shape}")
    if not np.all(np.isfinite(J)):
        raise ValueError("the Jacobian has non-finite entries")
    U, s, Vt = np.linalg.svd(J, full_matrices=False)
    if s.size == 0 or s[0] <= 0.0:
        return np.zeros(J.T.shape)
    keep = s > rcond * s[0]
    inv = np.zeros_like(s)
    inv[keep] = s[keep] / (s[keep] ** 2 + damping ** 2)
    return (Vt.T * inv) @ U.T


def clip_norm(v: np.ndarray, max_norm: float) -> np.ndarray:
    """`v` scaled down (direction kept) so that its Euclidean norm is at most `max_norm`."""
    v = np.asarray(v, dtype=float)
    norm = float(np.linalg.norm(v))
    return v * (max_norm / norm) if norm > max_norm else v


def control_velocity(jacobian: np.ndarray, task_error: np.ndarray, limits: np.ndarray, *, alpha: float = 0.3,
                     error_clip_m: float | None = 0.2, rcond: float = 1e-3, damping: float = 0.0) -> np.ndarray:
    """Eq. 13: ṙ = −α (Ĵᶜ)⁺ Δxᶜ, bounded.

    jacobian: Ĵᶜ, (|C|·l, n), rows ordered target by target. task_error: Δxᶜ = xᶜ − xᶜ_desired, (|C|, l)
    or (|C|·l,), m. The stacked error is first clipped to norm `error_clip_m` (None: no clip; as the
    authors' journal code, 0.2 m), and the result is scaled into the per-axis `limits` (n,).
    Raises ValueError on shapes that do not fit or non-finite input, so the caller can hold still and say why.
    """
    J = np.asarray(jacobian, dtype=float)
    dx = np.asarray(task_error, dtype=float).reshape(-1)
    if J.ndim != 2 or J.shape[0] != dx.size:
        raise ValueError(f"Jacobian of shape {J.shape} does not fit a task error of {dx.size} numbers")
    if J.shape[1] != limits.size:
        raise ValueError(f"Jacobian has {J.shape[1]} columns; the task has n = {limits.size}")
    if not np.all(np.isfinite(dx)):
        raise ValueError("the task error has non-finite entries")
    if error_clip_m is not None:
        dx = clip_norm(dx, error_clip_m)
    r_dot = -alpha * (robust_pinv(J, rcond, damping) @ dx)
    return bound_velocity(r_dot, limits)
