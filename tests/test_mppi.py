"""MPPI on a forward model: the path-integral weights, the batched twist map, and control of a known linear system."""

from __future__ import annotations

import numpy as np
import pytest

from schemas.tasks import task_spec
from services.baselines.mppi import MPPI, MPPIConfig, dof_to_twist_matrix, path_integral_weights
from services.core.kinematics import end_twists


def test_weights_are_uniform_for_equal_costs_and_favour_the_cheapest():
    np.testing.assert_allclose(path_integral_weights(np.full(4, 2.0), 0.5), 0.25)
    w = path_integral_weights(np.array([0.0, 1.0, 1.0, 1.0]), 0.1)   # λ = 0.1 × 0.75
    np.testing.assert_allclose(w[1:] / w[0], np.exp(-1 / 0.075))
    assert w.sum() == pytest.approx(1.0)


@pytest.mark.parametrize("task", ["2d", "3d", "real2d"])
def test_the_twist_matrix_is_end_twists_batched(task):
    spec = task_spec(task)
    r = np.random.default_rng(0).normal(size=(5, spec.n))
    np.testing.assert_allclose((r @ dof_to_twist_matrix(spec)).reshape(5, 2, 6), [end_twists(spec, v) for v in r])


def test_it_drives_a_linear_system_to_its_goal():
    spec = task_spec("2d")
    rng = np.random.default_rng(1)
    B = rng.normal(size=(8 * 2, spec.n)) * 0.5                       # ẋ = B ṙ, the same everywhere

    def predict(x, ends_pos, ends_quat, r_dot):
        return (r_dot @ B.T).reshape(x.shape)

    bounds = np.array([0.1, 0.1, 1.0] * 2)
    mpc = MPPI(spec, MPPIConfig(samples=64, horizon_steps=4), predict, bounds, seed=0)
    x = np.zeros((8, 2))
    goal = x + (B @ (rng.uniform(-1, 1, spec.n) * bounds)).reshape(8, 2)   # reachable in about 1 s
    ends_pos, ends_quat = np.array([[-0.2, 0, 0], [0.2, 0, 0]]), np.tile([0, 0, 0, 1.0], (2, 1))
    start = np.linalg.norm(x - goal)
    for _ in range(40):
        r_dot = mpc.command(x, ends_pos, ends_quat, goal, list(range(8)))
        assert np.all(np.abs(r_dot) <= bounds + 1e-12)
        x = x + 0.1 * predict(x[None], None, None, r_dot[None])[0]
    assert np.linalg.norm(x - goal) < 0.15 * start


def test_a_rollout_leaving_the_separation_range_is_avoided():
    spec = task_spec("2d")

    def predict(x, ends_pos, ends_quat, r_dot):     # the features follow end 0's x velocity
        return np.repeat(r_dot[:, None, :1], x.shape[1], axis=1) * np.array([1.0, 0.0])

    bounds = np.array([0.1, 0.1, 1.0] * 2)
    x = np.zeros((8, 2))
    ends_pos, ends_quat = np.array([[-0.2, 0, 0], [0.2, 0, 0]]), np.tile([0, 0, 0, 1.0], (2, 1))
    goal = x - [0.5, 0.0]                           # pulling end 0 toward it stretches the object
    free = MPPI(spec, MPPIConfig(samples=64, horizon_steps=3), predict, bounds, seed=0)
    held = MPPI(spec, MPPIConfig(samples=64, horizon_steps=3), predict, bounds, seed=0)
    pulled = free.command(x, ends_pos, ends_quat, goal, list(range(8)))[0]
    # 0.41 m is the furthest the ends may be apart: 1 cm to go
    careful = held.command(x, ends_pos, ends_quat, goal, list(range(8)), separation_m=(0.05, 0.41))[0]
    assert pulled < -0.045 and careful > pulled + 0.02
