"""The pure controller core: eq. 13 with its bounds, the paper's scoring, goal validation."""

from __future__ import annotations

import json

import numpy as np
import pytest

from schemas.messages import GoalShape
from schemas.tasks import task_spec
from services.controller.config import ControlLaw
from services.controller.control_law import clip_norm, control_velocity, robust_pinv
from services.core.bounds import axis_limits, bound_velocity, is_safe_command
from services.controller.scoring import GoalScore, score_trajectory
from services.core.sample import target_error, task_error_norm
from services.controller.validation import (GoalRejected, ObjectLimits, feature_arc_m, goal_id_of, observed_length_m,
                                            parse_goal, validate_goal)

SPEC = task_spec("2d")
LIMITS = axis_limits(SPEC, 0.1, 0.5)


def test_axis_limits_follow_the_task_dof_order():
    assert LIMITS.tolist() == [0.1, 0.1, 0.5, 0.1, 0.1, 0.5]
    assert axis_limits(task_spec("real2d"), 0.05, 0.2).tolist() == [0.05, 0.05, 0.2]


def test_pinv_matches_numpy_on_a_well_conditioned_matrix():
    J = np.random.default_rng(0).normal(size=(16, 6))
    np.testing.assert_allclose(robust_pinv(J), np.linalg.pinv(J), atol=1e-12)


def test_pinv_by_hand_on_a_diagonal_matrix():
    J = np.diag([2.0, 0.5, 1e-9])  # the last direction is numerically singular: dropped, not inverted to 1e9
    np.testing.assert_allclose(robust_pinv(J), np.diag([0.5, 2.0, 0.0]))
    # damped least squares: σ / (σ² + λ²)
    np.testing.assert_allclose(robust_pinv(np.diag([1.0]), damping=1.0), [[0.5]])
    assert np.all(robust_pinv(np.zeros((4, 3))) == 0)


def test_error_clip_and_velocity_bound_keep_the_direction():
    v = np.array([3.0, 4.0])
    np.testing.assert_allclose(clip_norm(v, 1.0), [0.6, 0.8])
    np.testing.assert_allclose(clip_norm(v, 10.0), v)
    r = np.array([0.2, -0.05, 0.1, 0.0, 0.0, -2.0])  # angular axis 5 is 4× over its 0.5 rad/s bound
    b = bound_velocity(r, LIMITS)
    np.testing.assert_allclose(b, r / 4.0)
    assert is_safe_command(b, LIMITS) and not is_safe_command(r, LIMITS)


def test_bounds_always_hold_whatever_the_jacobian_and_error():
    rng = np.random.default_rng(1)
    for trial in range(300):
        J = rng.normal(scale=10.0 ** rng.uniform(-6, 3), size=(16, 6))
        if trial % 3 == 0:  # rank-deficient: repeated and zero columns
            J[:, 3] = J[:, 0]
            J[:, 4] = 0.0
        if trial % 5 == 0:  # nearly singular
            U, s, Vt = np.linalg.svd(J, full_matrices=False)
            s[-1] = s[0] * 1e-14
            J = (U * s) @ Vt
        dx = rng.normal(scale=10.0 ** rng.uniform(-4, 1), size=(8, 2))
        r = control_velocity(J, dx, LIMITS)
        assert is_safe_command(r, LIMITS), (trial, r)


def test_singular_and_zero_jacobians_give_a_bounded_command():
    dx = np.full((8, 2), 0.3)
    assert np.all(control_velocity(np.zeros((16, 6)), dx, LIMITS) == 0)
    J = np.zeros((16, 6))
    J[0, 0] = 1e-12  # tiny but non-zero: a plain pinv would ask for 1e11 m/s
    r = control_velocity(J, dx, LIMITS)
    assert is_safe_command(r, LIMITS) and abs(r[0]) <= 0.1
    with pytest.raises(ValueError):
        control_velocity(np.full((16, 6), np.nan), dx, LIMITS)
    with pytest.raises(ValueError):
        control_velocity(np.ones((14, 6)), dx, LIMITS)


def test_sign_and_gain_of_eq_13_by_hand():
    # one feature, x = r (J = I): ṙ = −α Δx, small enough to stay inside the bounds
    J = np.eye(2)
    r = control_velocity(J, np.array([[0.1, -0.1]]), np.array([1.0, 1.0]), alpha=0.3)
    np.testing.assert_allclose(r, [-0.03, 0.03])
    # an error over the 0.2 m clip acts as if it were 0.2 m long, same direction
    r = control_velocity(J, np.array([[3.0, -4.0]]), np.array([1.0, 1.0]), alpha=0.3)
    np.testing.assert_allclose(r, [-0.3 * 0.12, 0.3 * 0.16])


def test_drives_a_known_linear_system_to_its_goal():
    rng = np.random.default_rng(2)
    J = rng.normal(scale=0.5, size=(16, 6))
    x = rng.normal(scale=0.2, size=16)
    goal = x + 0.1 * J @ rng.normal(size=6) * 10  # reachable: in the range of J
    law = ControlLaw(alpha=1.0)
    errors = []
    for _ in range(400):
        dx = (x - goal).reshape(8, 2)
        errors.append(task_error_norm(dx))
        r = law.command(SPEC, J, dx)
        assert is_safe_command(r, LIMITS)
        x = x + 0.1 * J @ r  # the plant: exactly the linear model
    assert errors[0] > 0.1
    assert errors[-1] < 1e-4 * errors[0]
    assert all(b <= a + 1e-12 for a, b in zip(errors, errors[1:]))  # monotone: V̇ ≤ 0


def test_unreachable_goal_converges_to_the_least_squares_shape():
    J = np.zeros((4, 1))
    J[:, 0] = [1.0, 0.0, 0.0, 0.0]  # only the first coordinate can move
    x, goal = np.zeros(4), np.array([0.05, 0.02, 0.0, 0.0])
    for _ in range(500):
        x = x + 0.1 * J @ control_velocity(J, (x - goal).reshape(2, 2), np.array([0.1]), alpha=1.0)
    np.testing.assert_allclose(x, [0.05, 0, 0, 0], atol=1e-6)


# -- scoring ---------------------------------------------------------------------------------------------------

def test_task_error_is_the_norm_of_the_stacked_target_error():
    x = np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 0.0]])
    delta = target_error(x, [[1.0, 4.0], [2.0, 0.0]], [1, 2])
    np.testing.assert_allclose(delta, [[0.0, -3.0], [0.0, 0.0]])
    assert task_error_norm(delta) == pytest.approx(3.0)
    assert task_error_norm(target_error(x, [[3.0, 4.0]], [0])) == pytest.approx(5.0)


def test_score_trajectory_the_papers_way():
    s = score_trajectory([0, 1, 2, 3], [0.3, 0.1, 0.04, 0.03])
    assert s.success and s.task_time_s == 2 and s.final_error_m == pytest.approx(0.03)
    dipped = score_trajectory([0, 1, 2], [0.3, 0.04, 0.06])  # under, then out again: final error decides
    assert not dipped.success and dipped.task_time_s == 1 and dipped.final_error_m == pytest.approx(0.06)
    late = score_trajectory([0, 10, 31], [0.3, 0.2, 0.01], time_budget_s=30)  # success after the budget does not count
    assert not late.success and late.task_time_s is None and late.final_error_m == pytest.approx(0.2)
    assert score_trajectory([], []).final_error_m is None


def test_goal_score_ends_when_settled_or_out_of_time():
    s = GoalScore(tolerance_m=0.05, time_budget_s=30, settle_window_s=1.0, settle_band_m=0.002)
    for k in range(11):
        s.observe(k * 0.1, 0.3 - 0.02 * k)  # 0.30 → 0.10: far
        assert not s.ended
    for k in range(11, 30):
        s.observe(k * 0.1, 0.010)
    assert s.ended and s.success and s.first_under_s == pytest.approx(1.1)
    assert "settled" in s.verdict()

    paper = GoalScore(tolerance_m=0.05, time_budget_s=3.0, stop_when="budget")
    for k in range(31):
        paper.observe(k * 0.1, 0.01)
        assert paper.ended == (k == 30)
    assert paper.success

    stuck = GoalScore(tolerance_m=0.05, time_budget_s=2.0)
    for k in range(21):
        stuck.observe(k * 0.1, 0.2)
    assert stuck.ended and not stuck.success and stuck.first_under_s is None
    assert "used up" in stuck.verdict()


def test_goal_score_settles_on_jittery_wall_clock_ticks():
    rng = np.random.default_rng(3)
    s = GoalScore(tolerance_m=0.05, time_budget_s=30, settle_window_s=1.0)
    t = 0.0
    for _ in range(40):
        t += 0.1 + rng.uniform(-0.02, 0.02)  # never exactly 1 s between any two samples
        s.observe(t, 0.01)
        if s.ended:
            break
    assert s.ended and s.success and 1.0 <= s.last_time_s <= 1.3


def test_goal_score_is_not_settled_while_the_error_still_moves():
    s = GoalScore(tolerance_m=0.05, time_budget_s=30, settle_band_m=0.002)
    for k in range(30):
        s.observe(k * 0.1, 0.045 - 0.001 * k)  # under tolerance, but 1 mm per tick still
    assert not s.ended


# -- validation ------------------------------------------------------------------------------------------------

L = 0.5
LIMITS_OBJ = ObjectLimits(m=8, l=2, length_m=L, workspace_min_m=(-1, -1, 0), workspace_max_m=(1, 1, 1))


def straight(m: int = 8, length: float = L, y: float = 0.0) -> list[list[float]]:
    return [[feature_arc_m(k, m, length) - length / 2, y] for k in range(m)]


def test_a_feasible_goal_is_accepted_as_arrays():
    v = validate_goal(GoalShape(goal_id="g", positions=straight(), tolerance_m=0.03), LIMITS_OBJ)
    assert v.targets == list(range(8)) and v.desired.shape == (8, 2) and v.tolerance_m == 0.03
    sub = validate_goal(GoalShape(goal_id="s", positions=straight()[2:4], targets=[2, 3]), LIMITS_OBJ)
    assert sub.targets == [2, 3]


def test_feature_arc_positions_and_observed_length():
    assert feature_arc_m(0, 8, 0.9) == pytest.approx(0.1)
    assert feature_arc_m(7, 8, 0.9) == pytest.approx(0.8)
    ends = np.array([[-L / 2, 0, 0], [L / 2, 0, 0]])
    assert observed_length_m(ends, np.array(straight())) == pytest.approx(L)


def reject(goal: GoalShape | bytes, limits: ObjectLimits = LIMITS_OBJ) -> str:
    with pytest.raises(GoalRejected) as e:
        validate_goal(parse_goal(goal) if isinstance(goal, bytes) else goal, limits)
    return str(e.value)


@pytest.mark.parametrize("case, make, words", [
    ("too few rows", lambda: GoalShape(goal_id="a", positions=straight()[:5]), "5 desired positions for 8 features"),
    ("3D rows on a 2D task", lambda: GoalShape(goal_id="a", positions=[p + [0.0] for p in straight()]), "needs 2"),
    ("unknown target index", lambda: GoalShape(goal_id="a", positions=[[0, 0], [0.1, 0]], targets=[3, 8]),
     "[8] do not exist"),
    ("outside the workspace", lambda: GoalShape(goal_id="a", positions=[[x + 0.9, y] for x, y in straight()]),
     "outside the workspace"),
    ("over-stretching", lambda: GoalShape(goal_id="a", positions=[[0, 0], [0.3, 0]], targets=[0, 1]),
     "over-stretches"),
    ("ends over-stretching", lambda: GoalShape(goal_id="a", positions=straight(),
                                               ends_pos=[[-0.6, 0, 0], [0.6, 0, 0]], ends_quat=[[0, 0, 0, 1]] * 2),
     "end 0 and end 1"),
    ("NaN", lambda: b'{"goal_id": "a", "positions": [[NaN, 0.0]], "targets": [0]}', "finite"),
    ("malformed JSON", lambda: b'{"goal_id": "a", "positions": [[0.1, 0.0]', "Invalid JSON"),
    ("not JSON at all", lambda: b"\xff\x00garbage", "not a valid dlo.GoalShape"),
    ("mismatched targets", lambda: b'{"goal_id": "a", "positions": [[0.1, 0.0]], "targets": [1, 2]}',
     "2 target indices but 1"),
    ("ragged rows", lambda: b'{"goal_id": "a", "positions": [[0.1, 0.0], [0.1, 0, 0]], "targets": [1, 2]}',
     "different lengths"),
])
def test_every_kind_of_bad_goal_is_rejected_with_a_reason(case, make, words):
    assert words in reject(make()), case


def test_goal_id_is_read_from_a_payload_that_does_not_validate():
    assert goal_id_of(json.dumps({"goal_id": "abc", "positions": "x"}).encode()) == "abc"
    assert goal_id_of(b"{broken") == "" and goal_id_of(b"[1, 2]") == ""
