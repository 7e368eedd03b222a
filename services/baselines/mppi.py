"""Model predictive path integral control (MPPI, Williams et al. 2017) on a learned forward model: the
controller of the paper's FKM+MPC baseline.

Each tick samples K perturbations of the planned velocity sequence (H steps of Δt), rolls every sequence
out through the forward model x̂[h+1] = x̂[h] + Δt f(x̂[h], ends[h], u[h]) with the end poses integrated
exactly, scores it, and moves the plan toward the exponentially weighted mean of the perturbations; the
first velocity of the plan is the command, and the plan is shifted by one step for the next tick.

    mpc = MPPI(task_spec("2d"), MPPIConfig(), predict=fkm.predict_x_dot, bounds=bounds, seed=0)
    r_dot = mpc.command(positions, ends_pos, ends_quat, desired, targets, separation_m=(0.05, 0.5))

The rollout cost is Σ_h ‖x̂ᶜ[h] − xᶜ_d‖² (m², target features stacked), plus `control_cost` × Σ_h
‖u[h] / bounds‖² × tolerance², plus `separation_penalty_m2` for every step whose ends leave the allowed
separation range. The temperature is a share of the spread of the costs (λ = temperature × (mean S −
min S)), so the same setting works 30 cm and 3 mm from the goal. No I/O: `predict` is any batched
forward model with the signature of `ForwardModel.predict_x_dot`.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
from pydantic import BaseModel, Field

from schemas.paper import CONTROL_PERIOD_S, TOLERANCE_M
from schemas.tasks import TaskSpec
from services.core.kinematics import AXIS_INDEX, integrate_pose

Predict = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], np.ndarray]


class MPPIConfig(BaseModel):
    samples: int = Field(48, ge=2, le=4096, description="K: sampled velocity sequences per tick")
    horizon_steps: int = Field(4, ge=1, le=50, description="H: steps of the plan, each one control period")
    period_s: float = Field(CONTROL_PERIOD_S, gt=0, description="Δt of one step of the plan (the control period), s")
    noise_share: float = Field(0.4, gt=0, description="σ of the perturbation of each DoF, × its velocity bound")
    temperature: float = Field(0.2, gt=0, description="λ as a share of the spread of the costs (mean − min)")
    control_cost: float = Field(0.05, ge=0, description="weight of Σ‖u / bounds‖² × tolerance² in the cost")
    tolerance_m: float = Field(TOLERANCE_M, gt=0, description="scale of the control cost: the success tolerance, m")
    separation_penalty_m2: float = Field(1.0, ge=0, description="cost of a step with the ends outside the "
                                                               "allowed separation range, m²")
    seed: int = Field(0, description="seed of the perturbations (the eval harness seeds each case with (seed, case))")


def dof_to_twist_matrix(task: TaskSpec) -> np.ndarray:
    """(n, 12): ṙ @ this = the two end twists [v ω] stacked (the batched form of kinematics.end_twists)."""
    out = np.zeros((task.n, 12))
    i = 0
    for end, axes in enumerate(task.end_axes):
        for axis in axes:
            out[i, 6 * end + AXIS_INDEX[axis]] = 1.0
            i += 1
    return out


def rollout_costs(predict: Predict, to_twist: np.ndarray, x: np.ndarray, ends_pos: np.ndarray, ends_quat: np.ndarray,
                  u: np.ndarray, desired: np.ndarray, targets: list[int], dt_s: float,
                  separation_m: tuple[float, float] | None, penalty_m2: float) -> np.ndarray:
    """(K,) Σ_h ‖x̂ᶜ[h+1] − xᶜ_d‖² (+ the separation penalty) of the K sequences u (K, H, n) from one state."""
    K, H, _ = u.shape
    xs = np.repeat(x[None], K, axis=0)
    pos = np.repeat(ends_pos[None], K, axis=0)
    quat = np.repeat(ends_quat[None], K, axis=0)
    cost = np.zeros(K)
    for h in range(H):
        xs = xs + dt_s * predict(xs, pos, quat, u[:, h])
        pos, quat = integrate_pose(pos, quat, (u[:, h] @ to_twist).reshape(K, 2, 6), dt_s)
        cost += ((xs[:, targets] - desired) ** 2).reshape(K, -1).sum(axis=1)
        if separation_m is not None:
            d = np.linalg.norm(pos[:, 1] - pos[:, 0], axis=1)
            cost += penalty_m2 * ((d < separation_m[0]) | (d > separation_m[1]))
    return cost


def path_integral_weights(costs: np.ndarray, temperature: float) -> np.ndarray:
    """exp(−(S − min S) / λ) normalised, λ = temperature × (mean S − min S)."""
    spread = float(costs.mean() - costs.min())
    if spread <= 0:
        return np.full(len(costs), 1.0 / len(costs))
    w = np.exp(-(costs - costs.min()) / (temperature * spread))
    return w / w.sum()


class MPPI:
    """One goal's planner: keeps the plan between ticks (make a new one per goal)."""

    def __init__(self, task: TaskSpec, cfg: MPPIConfig, predict: Predict, bounds: np.ndarray, seed=0):
        self.task, self.cfg, self.predict = task, cfg, predict
        self.bounds = np.asarray(bounds, dtype=float)
        self.to_twist = dof_to_twist_matrix(task)
        self.plan = np.zeros((cfg.horizon_steps, task.n))
        self.rng = np.random.default_rng(seed)

    def command(self, positions, ends_pos, ends_quat, desired, targets: list[int],
                separation_m: tuple[float, float] | None = None) -> np.ndarray:
        """ṙ (n,) for this tick, within the bounds; the plan moves on by one step."""
        cfg, K, H = self.cfg, self.cfg.samples, self.cfg.horizon_steps
        noise = self.rng.standard_normal((K, H, self.task.n)) * (cfg.noise_share * self.bounds)
        noise[0] = 0.0                          # the current plan itself
        u = np.clip(self.plan[None] + noise, -self.bounds, self.bounds)
        u[1] = 0.0                              # holding still
        costs = rollout_costs(self.predict, self.to_twist, np.asarray(positions, float), np.asarray(ends_pos, float),
                              np.asarray(ends_quat, float), u, np.asarray(desired, float), list(targets), cfg.period_s,
                              separation_m, cfg.separation_penalty_m2)
        costs += cfg.control_cost * cfg.tolerance_m ** 2 * ((u / self.bounds) ** 2).reshape(K, -1).sum(axis=1)
        w = path_integral_weights(costs, cfg.temperature)
        self.plan = np.clip(np.tensordot(w, u, axes=1), -self.bounds, self.bounds)
        r_dot = self.plan[0].copy()
        self.plan = np.concatenate([self.plan[1:], self.plan[-1:]])
        return r_dot
