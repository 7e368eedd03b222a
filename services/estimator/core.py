"""The estimator's mathematics (Yu, Zhong, Li, ICRA 2022, eq. 7-14) as pure NumPy functions, no I/O.

Shapes: m features of dimension l (2 or 3), n controlled DoF, q RBF units, d = input dimension.
Every function accepts leading batch dimensions where that is natural (written `...`).

The Jacobian of feature k is J_k (l, n); the paper stores it column-vectorised, vec(J_k) = W_k θ(φ)
(eq. 9), so row i·l + j of W_k (0-based) holds the weights of J_k[j, i]. Weights are kept as one array
W of shape (m, n·l, q).
"""

from __future__ import annotations

import numpy as np


# R = (Σ_ab M[:, a, b] q_a q_b) / ‖q‖²: each entry of the rotation matrix is a quadratic form of (x, y, z, w)
_QUAT_FORMS = np.zeros((9, 4, 4))
for _r, _terms in enumerate([
    [(0, 0, 1), (1, 1, -1), (2, 2, -1), (3, 3, 1)], [(0, 1, 2), (2, 3, -2)], [(0, 2, 2), (1, 3, 2)],
    [(0, 1, 2), (2, 3, 2)], [(0, 0, -1), (1, 1, 1), (2, 2, -1), (3, 3, 1)], [(1, 2, 2), (0, 3, -2)],
    [(0, 2, 2), (1, 3, -2)], [(1, 2, 2), (0, 3, 2)], [(0, 0, -1), (1, 1, -1), (2, 2, 1), (3, 3, 1)],
]):
    for _a, _b, _c in _terms:
        _QUAT_FORMS[_r, _a, _b] = _c
_QUAT_FORMS = _QUAT_FORMS.reshape(9, 16).T.copy()


def quat_to_matrix(quat: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of quaternions (..., 4) given as x y z w (any non-zero norm)."""
    q = np.asarray(quat, dtype=float)
    qq = (q[..., :, None] * q[..., None, :]).reshape(*q.shape[:-1], 16)
    R = (qq @ _QUAT_FORMS) / (qq[..., 0] + qq[..., 5] + qq[..., 10] + qq[..., 15])[..., None]
    return R.reshape(*q.shape[:-1], 3, 3)


def orientation_encoding(ends_quat: np.ndarray, l: int) -> np.ndarray:
    """q0, q1 of eq. 7 as the rotation matrices restricted to the task's l axes, R[:l, :l], flattened.

    (..., 2, 4) xyzw → (..., 2·l·l). The same information as the quaternions, but continuous and
    unique: q and −q are one orientation and give one encoding, so nearby orientations stay nearby
    for the Gaussian units. In 2D (rotation about z) this is [cos, −sin, sin, cos] of each end's yaw.
    """
    R = quat_to_matrix(ends_quat)[..., :l, :l]
    return R.reshape(*R.shape[:-3], 2 * l * l)


def _unit(v: np.ndarray, eps: float = 1e-12) -> np.ndarray:
    return v / np.maximum(np.sqrt((v * v).sum(-1, keepdims=True)), eps)


def state_representation(positions: np.ndarray, ends_pos: np.ndarray, ends_quat: np.ndarray) -> np.ndarray:
    """φ of eq. 7: [x̄_1; …; x̄_m; p̄; q0; q1], invariant to translating and uniformly scaling the scene.

    positions (..., m, l) m; ends_pos (..., 2, 3) m (the first l coordinates are used);
    ends_quat (..., 2, 4) xyzw. x̄_k = [unit(x_k − p0); unit(x_k − p1)], p̄ = unit(p1 − p0).
    Returns (..., 2·m·l + l + 2·l·l).
    """
    x = np.asarray(positions, dtype=float)
    l = x.shape[-1]
    p = np.asarray(ends_pos, dtype=float)[..., :l]
    from_ends = _unit(x[..., None, :, :] - p[..., :, None, :])                # (..., 2, m, l)
    xbar = np.swapaxes(from_ends, -3, -2).reshape(*x.shape[:-2], -1)          # x̄_k = [to0_k; to1_k]
    pbar = _unit(p[..., 1, :] - p[..., 0, :])
    return np.concatenate([xbar, pbar, orientation_encoding(ends_quat, l)], axis=-1)


def degenerate_state(positions: np.ndarray, ends_pos: np.ndarray, min_distance_m: float = 1e-6) -> str:
    """Why φ is undefined for this single state ("" when it is fine): coincident ends, or a feature on an end."""
    x = np.asarray(positions, dtype=float)
    p = np.asarray(ends_pos, dtype=float)[:, : x.shape[-1]]
    if np.sqrt(((p[1] - p[0]) ** 2).sum()) < min_distance_m:
        return "the two ends coincide"
    d = x[None, :, :] - p[:, None, :]
    if np.sqrt((d * d).sum(-1)).min() < min_distance_m:
        return "a feature coincides with an end"
    return ""


def absolute_representation(positions: np.ndarray, ends_pos: np.ndarray, ends_quat: np.ndarray) -> np.ndarray:
    """[x; r] for the ablation of Table I: raw feature positions, end positions and end orientations.

    (..., m, l), (..., 2, 3), (..., 2, 4) → (..., m·l + 2·l + 2·l·l); changes under translation.
    """
    x = np.asarray(positions, dtype=float)
    l = x.shape[-1]
    p = np.asarray(ends_pos, dtype=float)[..., :l]
    return np.concatenate([x.reshape(*x.shape[:-2], -1), p.reshape(*p.shape[:-2], -1),
                           orientation_encoding(ends_quat, l)], axis=-1)


REPRESENTATIONS = {"relative": state_representation, "absolute": absolute_representation}


def representation_dim(kind: str, m: int, l: int) -> int:
    return {"relative": 2 * m * l + l, "absolute": m * l + 2 * l}[kind] + 2 * l * l


def rbf_features(phi: np.ndarray, centres: np.ndarray, widths: np.ndarray,
                 centres_sq: np.ndarray | None = None) -> np.ndarray:
    """θ(φ) of eq. 10: θ_i = exp(−‖φ − μ_i‖² / σ_i²).  phi (..., d), centres (q, d), widths (q,) → (..., q).

    `centres_sq` = (centres²).sum(1) may be passed precomputed.
    """
    phi = np.asarray(phi, dtype=float)
    c2 = (centres * centres).sum(-1) if centres_sq is None else centres_sq
    d2 = (phi * phi).sum(-1, keepdims=True) - 2.0 * (phi @ centres.T) + c2
    return np.exp(-np.maximum(d2, 0.0) / (widths * widths))


def unvec_jacobians(vec: np.ndarray, m: int, l: int) -> np.ndarray:
    """(..., m·n·l) of stacked vec(J_k) (column-major) → J (..., m, l, n)."""
    return np.swapaxes(vec.reshape(*vec.shape[:-1], m, vec.shape[-1] // (m * l), l), -1, -2)


def feature_jacobians(theta: np.ndarray, weights: np.ndarray, l: int) -> np.ndarray:
    """J_k of eq. 9/11 for every feature: vec(J_k) = W_k θ with column-major vec.

    theta (..., q), weights (m, n·l, q) → (..., m, l, n).
    """
    m, nl, q = weights.shape
    return unvec_jacobians(theta @ weights.reshape(m * nl, q).T, m, l)


def target_jacobian(jacobians: np.ndarray, targets) -> np.ndarray:
    """Ĵ^c of eq. 12: the target features' J_k stacked, (..., m, l, n) → (..., |C|·l, n)."""
    J = jacobians[..., list(targets), :, :]
    return J.reshape(*J.shape[:-3], -1, J.shape[-1])


def predict_feature_velocities(jacobians: np.ndarray, r_dot: np.ndarray) -> np.ndarray:
    """ẋ̂_k = J_k ṙ (eq. 5): (..., m, l, n), (..., n) → (..., m, l)."""
    return np.einsum("...kjn,...n->...kj", jacobians, r_dot)


def relative_errors(x_dot: np.ndarray, x_dot_pred: np.ndarray, floor_m_s: float = 1e-3):
    """Per-sample ‖ẋ − Ĵṙ‖ / ‖ẋ‖ (norms over all features stacked), for samples with ‖ẋ‖ > floor_m_s.

    (N, m, l) twice → (errors (N',), mask (N,) of the samples kept).
    """
    x_dot = np.asarray(x_dot, dtype=float)
    norm = np.linalg.norm(x_dot.reshape(len(x_dot), -1), axis=1)
    err = np.linalg.norm((x_dot - x_dot_pred).reshape(len(x_dot), -1), axis=1)
    keep = norm > floor_m_s
    return err[keep] / norm[keep], keep


def object_length_estimate(positions: np.ndarray, ends_pos: np.ndarray):
    """Length of the polyline p0 → x_1 → … → x_m → p1 in m (a lower bound of the object's length).

    (..., m, l), (..., 2, 3) → (...) (a NumPy scalar for one state).
    """
    x = np.asarray(positions, dtype=float)
    p = np.asarray(ends_pos, dtype=float)[..., : x.shape[-1]]
    seg = np.diff(np.concatenate([p[..., :1, :], x, p[..., 1:, :]], axis=-2), axis=-2)
    return np.sqrt((seg * seg).sum(-1)).sum(-1)


def dof_scales(length_m, angular_mask) -> np.ndarray:
    """s with J = J' diag(s): the object length (m) for angular DoF, 1 for linear ones. (...) → (..., n).

    A rotation ω moves a point by ω × its lever arm, so the angular columns of J grow with the object's
    size while φ does not see the size; J' = J diag(s)⁻¹ is as scale-invariant as φ (the journal version
    of the paper scales the rotational columns by the length in the same way).
    """
    mask = np.asarray(angular_mask, dtype=bool)
    return np.where(mask, np.asarray(length_m, dtype=float)[..., None], 1.0)


def transition_guard(x_dot: np.ndarray, r_dot: np.ndarray, object_length_m: float,
                     max_speed_per_length_1_s: float, min_r_dot: float = 1e-9) -> str:
    """Why a transition must not be learned from ("" when it is plausible).

    Skips non-finite data, no end motion (nothing to learn), and feature velocities so fast that they are a
    glitch such as a snap-through rather than the quasi-static response: ‖ẋ‖ (all features stacked, m/s)
    ≥ max_speed_per_length_1_s × object length. The authors' fixed 0.3 m/s for a 0.5 m rod is
    0.6 1/s; scaling with the length keeps long objects' ordinary end rotations from tripping it.
    """
    x_dot = np.asarray(x_dot, dtype=float).reshape(-1)
    r_dot = np.asarray(r_dot, dtype=float).reshape(-1)
    if not (np.isfinite(x_dot).all() and np.isfinite(r_dot).all()):
        return "non-finite transition"
    if np.sqrt(r_dot @ r_dot) < min_r_dot:
        return "no end motion"
    limit = max_speed_per_length_1_s * object_length_m
    speed = float(np.sqrt(x_dot @ x_dot))
    if speed >= limit:
        return f"feature speed {speed:.3f} m/s >= guard {limit:.3f} m/s"
    return ""


def online_update_rates(jacobians: np.ndarray, r_dot: np.ndarray, x_dot: np.ndarray, task_error: np.ndarray,
                        targets, eta1: float, eta2: float) -> np.ndarray:
    """The factor a of eq. 14's rank-one rate dŴ/dt = a θᵀ: a[k, i·l + j] = ṙ_i (η1 Δx_kj + η2 e_kj) for
    k ∈ C (zero for the other features), with e_k = ẋ_k − Ĵ_k ṙ (eq. 12).

    jacobians (m, l, n): Ĵ_k at the transition's θ; r_dot (n,); x_dot (m, l) all features; task_error
    (|C|, l) in the order of `targets` (m, current minus desired). Returns a (m, n·l).
    """
    m, l, n = jacobians.shape
    targets = list(targets)
    e = np.asarray(x_dot, dtype=float)[targets] - jacobians[targets] @ r_dot   # (|C|, l)
    g = eta1 * np.asarray(task_error, dtype=float) + eta2 * e                  # (|C|, l)
    rates = np.zeros((m, n * l))
    rates[targets] = (r_dot[None, :, None] * g[:, None, :]).reshape(len(targets), n * l)
    return rates


def online_step_s(theta: np.ndarray, r_dot: np.ndarray, eta2: float, dt_s: float, max_gain: float) -> float:
    """The integration step for eq. 14, shortened so that the update never over-corrects.

    At a fixed state one step shrinks the approximation error e by the factor 1 − γ with
    γ = dt·η2·‖θ‖²·‖ṙ‖²; γ > 2 would make it grow (the normalised-LMS stability bound). With wide
    units ‖θ‖² ≈ q, so this bites already at ‖ṙ‖ ≈ 0.03. Returns dt·min(1, max_gain / γ).
    """
    gamma = dt_s * eta2 * float(theta @ theta) * float(r_dot @ r_dot)
    return dt_s if gamma <= max_gain else dt_s * max_gain / gamma


def online_update(weights: np.ndarray, theta: np.ndarray, r_dot: np.ndarray, x_dot: np.ndarray,
                  task_error: np.ndarray, targets, eta1: float, eta2: float, dt_s: float) -> np.ndarray:
    """New weights after one explicit-Euler step of eq. 14 over dt_s (as the authors' code):
    Ŵ_kij += dt · ṙ_i θ (η1 Δx_kj + η2 e_kj) for k ∈ C, i ≤ n, j ≤ l.
    weights (m, n·l, q), theta (q,); the rest as `online_update_rates`."""
    l = np.shape(x_dot)[-1]
    a = online_update_rates(feature_jacobians(theta, weights, l), r_dot, x_dot, task_error, targets, eta1, eta2)
    return weights + dt_s * a[:, :, None] * np.asarray(theta)[None, None, :]
