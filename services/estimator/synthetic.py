"""Transitions from a known smooth Jacobian field J(φ), for tests and benchmarks that need no simulator.

The states are smooth curves between two ends with random end orientations; the field depends only on
φ (eq. 7), so, like a real object's, it does not change when the scene is translated or scaled.
"""

from __future__ import annotations

import numpy as np

from schemas.paper import CONTROL_PERIOD_S
from schemas.tasks import task_spec
from services.estimator import core
from services.estimator.samples import Samples


def random_states(task: str, count: int, rng: np.random.Generator, m: int = 8, length_m: float = 0.6):
    """`count` plausible object states: (positions (N, m, l), ends_pos (N, 2, 3), ends_quat (N, 2, 4))."""
    l = task_spec(task).l
    s = np.arange(1, m + 1) / (m + 1)
    p0 = np.zeros((count, 3))
    p0[:, :l] = rng.uniform(-0.3, 0.3, (count, l))
    direction = rng.normal(size=(count, l))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    chord = rng.uniform(0.4, 0.85, (count, 1)) * length_m
    p1 = p0.copy()
    p1[:, :l] += chord * direction
    normal = rng.normal(size=(count, l))
    normal -= (normal * direction).sum(1, keepdims=True) * direction
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    a1, a2 = rng.uniform(-0.3, 0.3, (2, count, 1)) * length_m
    bend = a1 * np.sin(np.pi * s) + a2 * np.sin(2 * np.pi * s)                  # (N, m)
    positions = (p0[:, None, :l] + (s[None, :, None] * chord[:, :, None]) * direction[:, None, :]
                 + bend[:, :, None] * normal[:, None, :])
    yaw = np.arctan2(direction[:, 1], direction[:, 0])[:, None] + rng.uniform(-0.6, 0.6, (count, 2))
    if l == 2:
        axis = np.tile([0.0, 0.0, 1.0], (count, 2, 1))
        angle = yaw
    else:
        axis = rng.normal(size=(count, 2, 3))
        axis /= np.linalg.norm(axis, axis=2, keepdims=True)
        angle = rng.uniform(0, 1.2, (count, 2))
    quat = np.concatenate([axis * np.sin(angle / 2)[..., None], np.cos(angle / 2)[..., None]], axis=-1)
    return positions, np.stack([p0, p1], axis=1), quat


class JacobianField:
    """J_k(φ) = A_k + Σ_h B_kh tanh(P_h · φ): smooth, bounded, seeded."""

    def __init__(self, task: str, m: int = 8, seed: int = 0, hidden: int = 4, strength: float = 0.5):
        spec = task_spec(task)
        self.l, self.n, self.m = spec.l, spec.n, m
        rng = np.random.default_rng(seed)
        d = core.representation_dim("relative", m, self.l)
        self.A = rng.normal(0, 0.4, (m, self.l, self.n))
        self.B = rng.normal(0, strength / np.sqrt(hidden), (hidden, m, self.l, self.n))
        self.P = rng.normal(0, 1.0 / np.sqrt(d), (hidden, d))

    def __call__(self, positions, ends_pos, ends_quat) -> np.ndarray:
        phi = core.state_representation(positions, ends_pos, ends_quat)
        h = np.tanh(phi @ self.P.T)                                   # (..., hidden)
        return self.A + np.einsum("...h,hkjn->...kjn", h, self.B)


def synthetic_samples(task: str, count: int, seed: int = 0, m: int = 8, noise_m_s: float = 0.0,
                      field: JacobianField | None = None, length_m: float = 0.6, dlo_id: int = 0) -> Samples:
    """`count` transitions ẋ = J(φ) ṙ (+ Gaussian noise) with ṙ of up to 0.05 m/s and 0.5 rad/s per axis."""
    rng = np.random.default_rng(seed)
    spec = task_spec(task)
    field = field or JacobianField(task, m=m, seed=seed)
    positions, ends_pos, ends_quat = random_states(task, count, rng, m, length_m)
    scale = np.where(spec.angular_mask, 0.5, 0.05)
    r_dot = rng.uniform(-1, 1, (count, spec.n)) * scale
    x_dot = core.predict_feature_velocities(field(positions, ends_pos, ends_quat), r_dot)
    x_dot = x_dot + rng.normal(0, noise_m_s, x_dot.shape) if noise_m_s > 0 else x_dot
    return Samples(task=task, x=positions, x_dot=x_dot, r_dot=r_dot, ends_pos=ends_pos, ends_quat=ends_quat,
                   dlo_id=np.full(count, dlo_id), source={"file": f"synthetic-{task}-seed{seed}", "samples": count})


def _axis_angle_quat(omega: np.ndarray, dt_s: float) -> np.ndarray:
    angle = np.linalg.norm(omega) * dt_s
    if angle < 1e-12:
        return np.array([0.0, 0.0, 0.0, 1.0])
    axis = omega / np.linalg.norm(omega)
    return np.concatenate([axis * np.sin(angle / 2), [np.cos(angle / 2)]])


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    (x1, y1, z1, w1), (x2, y2, z2, w2) = a, b
    return np.array([w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2, w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
                     w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2, w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2])


def synthetic_trajectory(task: str, steps: int, field: JacobianField, seed: int = 0, episodes: int = 1,
                         speed_scale: float = 0.3) -> Samples:
    """Runs in which the ends move by ṙ (world-frame axes of the task) and the features by J(φ) ṙ, so that
    consecutive samples chain exactly: x[t+1] = x[t] + dt ẋ[t]. ṙ is piecewise constant (10 steps)."""
    rng = np.random.default_rng(seed)
    spec = task_spec(task)
    dt = CONTROL_PERIOD_S
    scale = np.where(spec.angular_mask, 0.5, 0.05) * speed_scale
    out = {k: [] for k in ("x", "x_dot", "r_dot", "ends_pos", "ends_quat", "episode", "step")}
    for ep in range(episodes):
        x, p, q = (a[0] for a in random_states(task, 1, rng, field.m))
        for t in range(steps):
            if t % 10 == 0:
                r_dot = rng.uniform(-1, 1, spec.n) * scale
            x_dot = field(x, p, q) @ r_dot
            for k, v in zip(("x", "x_dot", "r_dot", "ends_pos", "ends_quat", "episode", "step"),
                            (x, x_dot, r_dot, p, q, ep, t)):
                out[k].append(np.copy(v))
            col = 0
            p, q = p.copy(), q.copy()
            for e, axes in enumerate(spec.end_axes):
                v, w = np.zeros(3), np.zeros(3)
                for a in axes:
                    (v if a[0] == "v" else w)["xyz".index(a[1])] = r_dot[col]
                    col += 1
                p[e] += v * dt
                q[e] = _quat_mul(_axis_angle_quat(w, dt), q[e])
            x = x + dt * x_dot
    arrays = {k: np.array(v) for k, v in out.items()}
    return Samples(task=task, dlo_id=np.zeros(len(arrays["x"]), int), dt_s=dt,
                   source={"file": f"synthetic-trajectory-{task}-seed{seed}", "samples": len(arrays["x"])}, **arrays)
