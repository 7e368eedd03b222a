"""The estimator's pure functions against hand-worked cases, and the online update on a known stream."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.estimator import core
from services.estimator.adaptive import AdaptiveJacobian, OnlineConfig
from services.estimator.model import RBFNModel
from services.estimator.synthetic import random_states

IDENTITY = [0.0, 0.0, 0.0, 1.0]


def yaw_quat(a: float) -> list[float]:
    return [0.0, 0.0, math.sin(a / 2), math.cos(a / 2)]


def test_phi_hand_worked_2d():
    # one feature at (1, 1) between ends at (0, 0) and (2, 0); end 1 turned by 90 degrees
    phi = core.state_representation(np.array([[1.0, 1.0]]), np.array([[0.0, 0, 0], [2.0, 0, 0]]),
                                    np.array([IDENTITY, yaw_quat(math.pi / 2)]))
    s = 1 / math.sqrt(2)
    expected = [s, s, -s, s,            # x̄_1: unit vectors from p0 and from p1
                1, 0,                   # p̄
                1, 0, 0, 1,             # R0[:2, :2]
                0, -1, 1, 0]            # R1[:2, :2] for yaw 90°
    np.testing.assert_allclose(phi, expected, atol=1e-12)


@pytest.mark.parametrize("task,dim", [("2d", 2 * 8 * 2 + 2 + 8), ("3d", 2 * 8 * 3 + 3 + 18)])
def test_phi_invariant_to_translation_and_uniform_scaling(task, dim):
    rng = np.random.default_rng(3)
    x, p, q = random_states(task, 20, rng)
    l = x.shape[-1]
    phi = core.state_representation(x, p, q)
    assert phi.shape == (20, dim) == (20, core.representation_dim("relative", 8, l))
    offset = np.array([0.7, -1.3, 0.4])
    for scale in (1.0, 0.25, 3.0):
        moved = core.state_representation(scale * x + offset[:l], scale * p + offset, q)
        np.testing.assert_allclose(moved, phi, atol=1e-12)
    # but it does see a change of shape and of orientation
    assert not np.allclose(core.state_representation(x + rng.normal(0, 0.05, x.shape), p, q), phi)
    assert not np.allclose(core.state_representation(x, p, q[:, ::-1]), phi)


def test_absolute_representation_is_not_translation_invariant():
    rng = np.random.default_rng(4)
    x, p, q = random_states("2d", 5, rng)
    a = core.absolute_representation(x, p, q)
    assert a.shape == (5, core.representation_dim("absolute", 8, 2)) == (5, 8 * 2 + 4 + 8)
    np.testing.assert_allclose(a[:, :16], x.reshape(5, -1))
    moved = core.absolute_representation(x + 0.2, p + 0.2, q)
    np.testing.assert_allclose(moved[:, :20] - a[:, :20], 0.2)


def test_orientation_encoding_is_continuous_in_the_quaternion_sign():
    q = np.array([[0.1, -0.3, 0.5, 0.8], [0.0, 0.0, 0.0, 1.0]])
    np.testing.assert_allclose(core.orientation_encoding(q, 3), core.orientation_encoding(-q, 3))
    R = core.quat_to_matrix(q / np.linalg.norm(q, axis=1, keepdims=True))
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), (2, 3, 3)), atol=1e-12)
    np.testing.assert_allclose(core.quat_to_matrix(yaw_quat(0.3))[:2, :2],
                               [[math.cos(0.3), -math.sin(0.3)], [math.sin(0.3), math.cos(0.3)]], atol=1e-12)


def test_rbf_features_hand_worked():
    centres = np.array([[0.0, 0.0], [3.0, 4.0]])
    theta = core.rbf_features(np.array([0.0, 0.0]), centres, np.array([1.0, 5.0]))
    np.testing.assert_allclose(theta, [1.0, math.exp(-1.0)])   # ‖φ − μ_2‖ = 5 = σ_2
    batch = core.rbf_features(np.zeros((4, 2)), centres, np.array([1.0, 5.0]))
    assert batch.shape == (4, 2)


def test_feature_jacobians_use_column_major_vec():
    # m = 1, l = 2, n = 3, q = 1: vec(J) = [0..5] stacks the columns (0, 1), (2, 3), (4, 5)
    W = np.arange(6.0).reshape(1, 6, 1)
    J = core.feature_jacobians(np.array([1.0]), W, l=2)
    np.testing.assert_array_equal(J[0], [[0, 2, 4], [1, 3, 5]])
    # two features, targets picked and stacked in the requested order
    W2 = np.concatenate([W, W + 10], axis=0)
    J2 = core.feature_jacobians(np.array([1.0]), W2, l=2)
    Jc = core.target_jacobian(J2, [1, 0])
    assert Jc.shape == (4, 3)
    np.testing.assert_array_equal(Jc[:2], [[10, 12, 14], [11, 13, 15]])
    np.testing.assert_array_equal(core.predict_feature_velocities(J2, np.array([1.0, 0, 0]))[0], [0, 1])


def test_online_update_hand_worked():
    # m = 1, l = 2, n = 2, q = 2; zero weights so e = ẋ
    W = np.zeros((1, 4, 2))
    theta = np.array([1.0, 0.5])
    r_dot = np.array([1.0, 0.5])
    x_dot = np.array([[1.0, 2.0]])
    a = core.online_update_rates(core.feature_jacobians(theta, W, 2), r_dot, x_dot, np.zeros((1, 2)), [0], 0.0, 1.0)
    np.testing.assert_allclose(a, [[1.0, 2.0, 0.5, 1.0]])      # a[i·l + j] = ṙ_i e_j
    W1 = core.online_update(W, theta, r_dot, x_dot, np.zeros((1, 2)), [0], eta1=0.0, eta2=1.0, dt_s=0.1)
    np.testing.assert_allclose(W1[0], 0.1 * np.outer([1.0, 2.0, 0.5, 1.0], theta))
    # the task-error term alone: g = η1 Δx
    W2 = core.online_update(W, theta, r_dot, np.zeros((1, 2)), np.array([[2.0, 0.0]]), [0], eta1=0.5, eta2=0.0, dt_s=1.0)
    np.testing.assert_allclose(W2[0], np.outer([1.0, 0.0, 0.5, 0.0], theta))
    # features outside C do not change
    W3 = core.online_update(np.zeros((2, 4, 2)), theta, r_dot, np.ones((2, 2)), np.zeros((1, 2)), [1], 0.0, 1.0, 0.1)
    assert not W3[0].any() and W3[1].any()


def test_online_step_never_over_corrects():
    theta = np.ones(4)
    r_dot = np.array([0.1, 0.0])
    # γ = dt η2 ‖θ‖² ‖ṙ‖² = 0.1 · 50 · 4 · 0.01 = 0.2: the full step
    assert core.online_step_s(theta, r_dot, 50.0, 0.1, 1.0) == pytest.approx(0.1)
    # γ = 2 (ten times faster ṙ would give 20): shortened to γ = 1
    assert core.online_step_s(theta, np.array([1 / math.sqrt(2), 0.0]), 50.0, 0.1, 1.0) == pytest.approx(0.01)


def test_transition_guard_scales_with_the_object():
    x_dot = np.full((8, 2), 0.1)            # ‖ẋ‖ = 0.4 m/s
    r_dot = np.array([0.05, 0, 0, 0, 0, 0])
    assert "guard" in core.transition_guard(x_dot, r_dot, 0.5, 0.6)     # limit 0.3 m/s for 0.5 m
    assert core.transition_guard(x_dot, r_dot, 1.0, 0.6) == ""          # limit 0.6 m/s for 1 m
    assert core.transition_guard(x_dot, np.zeros(6), 1.0, 0.6) == "no end motion"
    assert core.transition_guard(np.full((8, 2), np.nan), r_dot, 1.0, 0.6) == "non-finite transition"
    pts = np.array([[1.0, 0.0], [2.0, 0.0]])
    assert core.object_length_estimate(pts, np.array([[0.0, 0, 0], [2.0, 1.0, 0]])) == pytest.approx(3.0)


def test_relative_errors_skip_resting_samples():
    x_dot = np.array([[[1.0, 0.0]], [[0.0, 0.0]], [[0.0, 2.0]]])
    pred = np.array([[[0.5, 0.0]], [[1.0, 0.0]], [[0.0, 2.0]]])
    errs, keep = core.relative_errors(x_dot, pred, floor_m_s=1e-3)
    np.testing.assert_allclose(errs, [0.5, 0.0])
    assert keep.tolist() == [True, False, True]


def _zero_model(task: str, q: int, rng) -> RBFNModel:
    x, p, quat = random_states(task, 400, rng)
    phi = core.state_representation(x, p, quat)
    l = x.shape[-1]
    n = {"2d": 6, "3d": 12}[task]
    return RBFNModel(task=task, representation="relative", centres=phi[rng.choice(len(phi), q, replace=False)],
                     widths=np.full(q, 10.0), weights=np.zeros((8, n * l, q)), meta={"l": l})


@pytest.mark.parametrize("task", ["2d", "3d"])
def test_online_update_reduces_error_on_a_fixed_jacobian_stream(task):
    rng = np.random.default_rng(7)
    model = _zero_model(task, 32, rng)
    est = AdaptiveJacobian(model, OnlineConfig(hold_off_s=0.0, max_speed_per_length_1_s=100.0))
    l, n = est.l, est.n
    J_true = rng.normal(0, 0.5, (8, l, n))
    targets = list(range(8))

    x, p, q = random_states(task, 1000, rng)
    r_dots = rng.normal(0, 0.03, (1000, n))                      # control-like speeds

    def error(i0, i1):
        e = [np.linalg.norm(est.jacobian(x[i], p[i], q[i], targets) @ r_dots[i] - (J_true @ r_dots[i]).ravel())
             / np.linalg.norm(J_true @ r_dots[i]) for i in range(i0, i1)]
        return float(np.mean(e))

    before = error(900, 1000)
    assert before == pytest.approx(1.0)                          # zero weights predict nothing
    for i in range(900):
        assert est.update(x[i], p[i], q[i], targets, J_true @ r_dots[i], r_dots[i], np.zeros((8, l)))
    after = error(900, 1000)
    assert est.update_count == 900
    assert after < 0.35 * before
    est.reset()
    assert est.update_count == 0 and not est.weights.any()
    assert error(900, 1000) == pytest.approx(before)


def test_update_hold_off_and_guards():
    rng = np.random.default_rng(8)
    est = AdaptiveJacobian(_zero_model("2d", 16, rng), OnlineConfig(hold_off_s=0.3))
    x, p, q = random_states("2d", 1, rng)
    args = (x[0], p[0], q[0], list(range(8)))
    x_dot, r_dot, err = np.full((8, 2), 0.01), np.full(6, 0.02), np.zeros((8, 2))
    results = [est.update(*args, x_dot, r_dot, err, dt_s=0.1) for _ in range(5)]
    assert results == [False, False, False, True, True]          # 0.3 s of motion held off
    assert not est.update(*args, x_dot, np.zeros(6), err)       # no motion
    assert est.last_skip_reason == "no end motion"
    assert not est.update(*args, np.full((8, 2), 10.0), r_dot, err)
    assert "guard" in est.last_skip_reason
    with pytest.raises(ValueError):
        est.jacobian(x[0][:5], p[0], q[0], [0])
    with pytest.raises(ValueError):
        est.jacobian(*args[:3], [8])
    off = AdaptiveJacobian(_zero_model("2d", 16, rng), OnlineConfig(enabled=False))
    assert not off.update(*args, x_dot, r_dot, err) and off.last_skip_reason == "online learning disabled"


def test_jacobian_after_update_matches_a_fresh_computation():
    rng = np.random.default_rng(9)
    model = _zero_model("3d", 24, rng)
    model.weights = rng.normal(0, 0.1, model.weights.shape)
    est = AdaptiveJacobian(model, OnlineConfig(hold_off_s=0.0, max_speed_per_length_1_s=100.0))
    x, p, q = random_states("3d", 1, rng)
    targets = [6, 2, 3]
    est.update(x[0], p[0], q[0], targets, rng.normal(0, 0.01, (8, 3)), rng.normal(0, 0.05, 12), np.ones((3, 3)) * 0.1)
    theta = core.rbf_features(core.state_representation(x[0], p[0], q[0]), model.centres, model.widths)
    fresh = core.target_jacobian(core.feature_jacobians(theta, est.weights, 3), targets)
    np.testing.assert_allclose(est.jacobian(x[0], p[0], q[0], targets), fresh, atol=1e-12)
    assert not np.allclose(est.weights, model.weights)          # the model's own arrays stay offline


def test_a_dry_run_computes_the_jacobian_in_full_and_changes_nothing():
    rng = np.random.default_rng(11)
    model = _zero_model("2d", 24, rng)
    model.weights = rng.normal(0, 0.1, model.weights.shape)
    model.meta["angular_scale"] = "length"
    est = AdaptiveJacobian(model, OnlineConfig(hold_off_s=0.0, max_speed_per_length_1_s=100.0))
    x, p, q = random_states("2d", 2, rng)
    targets = [1, 5]
    before = est.jacobian(x[0], p[0], q[0], targets)
    weights = est.weights.copy()
    np.testing.assert_allclose(est.dry_run(x[1], p[1], q[1], targets), est.jacobian(x[1], p[1], q[1], targets), atol=1e-12)
    est.jacobian(x[0], p[0], q[0], targets)
    np.testing.assert_array_equal(est.dry_run(x[0], p[0], q[0], targets), before)
    np.testing.assert_array_equal(est.weights, weights)
    assert est.update_count == 0
    with pytest.raises(ValueError, match="degenerate"):
        est.dry_run(x[0], np.zeros((2, 3)), q[0], targets)


def test_degenerate_states_are_named():
    x = np.array([[0.5, 0.1], [0.7, 0.0]])
    assert core.degenerate_state(x, np.array([[0.0, 0, 0], [1.0, 0, 0]])) == ""
    assert "ends coincide" in core.degenerate_state(x, np.array([[0.3, 0, 0], [0.3, 0, 0]]))
    assert "feature" in core.degenerate_state(x, np.array([[0.7, 0, 0], [1.0, 0, 0]]))


def test_dof_scales_and_length_scaled_jacobians_scale_with_the_object():
    np.testing.assert_allclose(core.dof_scales(0.5, [False, False, True, False, False, True]), [1, 1, 0.5, 1, 1, 0.5])
    np.testing.assert_allclose(core.dof_scales(np.array([1.0, 2.0]), [True, False]), [[1, 1], [2, 1]])
    rng = np.random.default_rng(10)
    model = _zero_model("2d", 24, rng)
    model.weights = rng.normal(0, 0.1, model.weights.shape)
    model.meta["angular_scale"] = "length"
    est = AdaptiveJacobian(model)
    x, p, q = random_states("2d", 1, rng)
    J1 = est.jacobian(x[0], p[0], q[0], range(8))
    J2 = est.jacobian(2 * x[0], 2 * p[0], q[0], range(8))
    angular = np.array([False, False, True, False, False, True])
    np.testing.assert_allclose(J2[:, ~angular], J1[:, ~angular], atol=1e-12)
    np.testing.assert_allclose(J2[:, angular], 2 * J1[:, angular], atol=1e-12)
    np.testing.assert_allclose(model.jacobians(x, p, q)[0].reshape(16, 6), J1, atol=1e-12)


def test_online_update_learns_with_length_scaled_columns():
    rng = np.random.default_rng(11)
    model = _zero_model("2d", 32, rng)
    model.meta["angular_scale"] = "length"
    est = AdaptiveJacobian(model, OnlineConfig(hold_off_s=0.0, max_speed_per_length_1_s=100.0))
    J_true = rng.normal(0, 0.5, (8, 2, 6))
    x, p, q = random_states("2d", 600, rng)
    r_dots = rng.normal(0, 0.03, (600, 6))
    for i in range(500):
        est.update(x[i], p[i], q[i], range(8), J_true @ r_dots[i], r_dots[i], np.zeros((8, 2)))
    errors = [np.linalg.norm(est.jacobian(x[i], p[i], q[i], range(8)) @ r_dots[i] - (J_true @ r_dots[i]).ravel())
              / np.linalg.norm(J_true @ r_dots[i]) for i in range(500, 600)]
    assert np.mean(errors) < 0.35


def test_the_papers_plain_law_survives_the_json_an_eval_sends_its_workers():
    from services.experiment.config import EvalConfig

    cfg = EvalConfig.build("2d", "ours", online={"max_step_gain": float("inf")})
    again = EvalConfig.model_validate_json(cfg.model_dump_json())
    assert again.online.max_step_gain == float("inf")
    assert again == cfg
