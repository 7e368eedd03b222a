"""An independent planar elastica in NumPy, for the twin's statics tests.

The rod (inextensible, unshearable) lies in a plane with coordinates (a, b); a uniform load of
`weight_n_m` N/m acts along -b (gravity when b is the height). It is cut into K straight segments of
length h whose angles φ_i are the unknowns; both ends are clamped (position and tangent angle).
Energy: Σ EI/(2·gap)·(Δφ − κ₀·gap)² over the K+1 joints between neighbouring segment centres (and the
clamps, half a segment away), plus the weight Σ w·h·b_i. The equilibrium is a stationary point of the
energy under the two closure constraints Σ h·(cos φ_i, sin φ_i) = end1 − end0 (Newton on the KKT system),
and it is stable when the energy's Hessian is positive definite on the constraints' tangent space.
The solver is seeded with a guess of the shape: with several equilibria (a planar rod is bistable) the
seed only picks the branch; the answer is the nearby equilibrium of the continuum model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Equilibrium:
    s: np.ndarray  # (K+1,) arc length of the segment ends, m
    points: np.ndarray  # (K+1, 2) centre line (a, b), m
    stable: bool
    residual: float

    def at(self, s_m: np.ndarray) -> np.ndarray:
        """Centre-line points (k, 2) at arc lengths s_m."""
        return np.stack([np.interp(s_m, self.s, self.points[:, 0]), np.interp(s_m, self.s, self.points[:, 1])], 1)


def solve(start, end, L, ei, kappa0, guess_angle, weight_n_m=0.0, segments=240, iterations=100) -> Equilibrium:
    """Equilibrium between clamps start = (a0, b0, θ0) and end = (a1, b1, θ1).

    ei(s), kappa0(s): bending stiffness N·m² and rest curvature 1/m along s; guess_angle(s): a guess of the
    tangent angle, rad."""
    K, h = segments, L / segments
    centres = (np.arange(K) + 0.5) * h
    joints_s = np.concatenate([[0.0], (np.arange(1, K)) * h, [L]])
    gaps = np.concatenate([[h / 2], np.full(K - 1, h), [h / 2]])
    k = ei(joints_s) / gaps  # joint stiffness, N·m/rad
    rest = kappa0(joints_s) * gaps  # rest angle change across each joint, rad
    c_weight = weight_n_m * h * h * (K - np.arange(K) - 0.5)  # weight energy = Σ c_i sin φ_i + const
    chord = np.array([end[0] - start[0], end[1] - start[1]])
    phi = np.asarray(guess_angle(centres), dtype=float).copy()
    lam = np.zeros(2)

    def gradient_parts(phi):
        ext = np.concatenate([[start[2]], phi, [end[2]]])
        torque = k * (np.diff(ext) - rest)  # (K+1,)
        grad = torque[:-1] - torque[1:] + c_weight * np.cos(phi)
        cons = h * np.array([np.cos(phi).sum(), np.sin(phi).sum()]) - chord
        jac = h * np.stack([-np.sin(phi), np.cos(phi)])  # (2, K)
        return grad, cons, jac

    def hessian(phi, lam):
        main = k[:-1] + k[1:] - c_weight * np.sin(phi) - lam[0] * h * np.cos(phi) - lam[1] * h * np.sin(phi)
        H = np.diag(main)
        off = -k[1:-1]
        H[np.arange(K - 1), np.arange(1, K)] = off
        H[np.arange(1, K), np.arange(K - 1)] = off
        return H

    def merit(phi, lam):
        grad, cons, jac = gradient_parts(phi)
        return np.linalg.norm(np.concatenate([(grad + jac.T @ lam) / k.max(), cons / h]))

    for _ in range(iterations):
        grad, cons, jac = gradient_parts(phi)
        current = merit(phi, lam)
        if current < 1e-12:
            break
        H = hessian(phi, lam)
        kkt = np.block([[H, jac.T], [jac, np.zeros((2, 2))]])
        step = np.linalg.solve(kkt, -np.concatenate([grad + jac.T @ lam, cons]))
        alpha = 1.0
        while alpha > 1e-6 and merit(phi + alpha * step[:K], lam + alpha * step[K:]) >= current:
            alpha /= 2
        phi, lam = phi + alpha * step[:K], lam + alpha * step[K:]
    grad, cons, jac = gradient_parts(phi)
    # stability: the Hessian on the null space of the constraint Jacobian
    _, _, vt = np.linalg.svd(jac)
    null = vt[2:].T
    reduced = null.T @ hessian(phi, lam) @ null
    stable = bool(np.linalg.eigvalsh(reduced).min() > 0)
    pts = np.concatenate([[start[:2]], start[:2] + np.cumsum(h * np.stack([np.cos(phi), np.sin(phi)], 1), 0)])
    return Equilibrium(np.arange(K + 1) * h, pts, stable, merit(phi, lam))
