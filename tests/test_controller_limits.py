"""The object's limits in the law: its twist (measured, followed, bounded, unwound) and the stretch limit,
against hand-worked cases, and a twisted object on the twin measured as the twin's own joints have it."""

from __future__ import annotations

import numpy as np
import pytest

from schemas.messages import GoalShape
from schemas.tasks import task_spec
from services.controller.config import ControllerConfig
from services.controller.control_law import robust_pinv
from services.controller.limits_in_law import null_space, separation_rate_row, within_limits
from services.controller.step import GoalStepper
from services.core.sample import Sample
from services.controller.twist import (TwistLimit, twist_rate_row, unwrapped_twist_rad, untwist_velocity,
                                       wrapped_twist_rad)
from services.controller.validation import ObjectLimits, validate_goal
from services.core.kinematics import end_twists, quat_from_rotvec, quat_from_yaw

SPEC = task_spec("3d")
ENDS = np.array([[-0.3, 0.0, 0.8], [0.3, 0.0, 0.8]])
STRAIGHT = np.stack([np.linspace(-0.24, 0.24, 8), np.zeros(8), np.full(8, 0.8)], axis=1)
LEVEL = np.array([[0, 0, 0, 1.0], [0, 0, 0, 1.0]])


def rolled(roll0: float, roll1: float) -> np.ndarray:
    return np.array([quat_from_rotvec(np.array([roll0, 0, 0])), quat_from_rotvec(np.array([roll1, 0, 0]))])


def test_the_twist_of_a_straight_object_is_end_1s_roll_less_end_0s():
    assert wrapped_twist_rad(STRAIGHT, ENDS, LEVEL) == pytest.approx(0.0, abs=1e-12)
    assert wrapped_twist_rad(STRAIGHT, ENDS, rolled(0.0, 0.7)) == pytest.approx(0.7)
    assert wrapped_twist_rad(STRAIGHT, ENDS, rolled(0.4, 0.0)) == pytest.approx(-0.4)
    assert wrapped_twist_rad(STRAIGHT, ENDS, rolled(0.0, 3.5)) == pytest.approx(3.5 - 2 * np.pi)  # modulo 2π


def test_a_planar_arc_with_its_grippers_along_its_tangents_is_untwisted():
    s = np.linspace(0.1, 0.9, 8)
    arc = np.stack([0.5 * (s - 0.5), 0.15 * np.sin(np.pi * s), np.full(8, 0.8)], axis=1)
    ends = np.array([[-0.25, 0.0, 0.8], [0.25, 0.0, 0.8]])
    # each gripper turned about z onto the arc's tangent at its end (sin'(0) = π·0.15/0.5 per unit x)
    yaw = np.arctan(np.pi * 0.15 / 0.5)
    assert wrapped_twist_rad(arc, ends, quat_from_yaw(np.array([yaw, -yaw]))) == pytest.approx(0.0, abs=0.02)
    # and rolled a quarter turn at end 1, a quarter turn of twist
    q = quat_from_yaw(np.array([yaw, -yaw]))
    q1 = np.array([q[0], _roll_about_own_x(q[1], np.pi / 2)])
    assert wrapped_twist_rad(arc, ends, q1) == pytest.approx(np.pi / 2, abs=0.02)


def _roll_about_own_x(q: np.ndarray, angle: float) -> np.ndarray:
    from services.core.kinematics import quat_multiply

    return quat_multiply(q, quat_from_rotvec(np.array([angle, 0.0, 0.0])))


def test_the_twist_is_followed_past_half_a_turn():
    assert unwrapped_twist_rad(3.0, -3.0) == pytest.approx(2 * np.pi - 3.0)
    assert unwrapped_twist_rad(-3.0, 3.0) == pytest.approx(3.0 - 2 * np.pi)
    assert unwrapped_twist_rad(0.2, 0.3) == pytest.approx(0.3)
    assert unwrapped_twist_rad(7.0, 7.1 - 2 * np.pi) == pytest.approx(7.1)


def test_the_twist_rate_is_end_1s_roll_rate_less_end_0s_and_the_unwinding_lowers_it():
    g = twist_rate_row(SPEC, LEVEL)
    twists = np.zeros((2, 6))
    twists[1, 3] = 0.3      # end 1 rolls about its tangent (+x)
    twists[0, 4] = 0.2      # end 0 turns about y: no roll
    r = np.concatenate([twists[0], twists[1]])
    assert g @ r == pytest.approx(0.3)
    cfg = TwistLimit(gain_1_s=1.0, max_rad_s=0.5)
    u = untwist_velocity(SPEC, LEVEL, 0.6, cfg)
    assert g @ u == pytest.approx(-0.6)                    # dτ/dt = −gain · τ
    assert np.abs(end_twists(SPEC, u)[:, 3]).max() == pytest.approx(0.3)  # half each
    assert g @ untwist_velocity(SPEC, LEVEL, 4.0, cfg) == pytest.approx(-1.0)  # 0.5 rad/s per end at most


def test_within_limits_solves_again_in_the_null_space_of_a_limit_it_pushes_on():
    J = np.eye(2)
    dx = np.array([0.1, 0.2])
    solve = lambda A: -robust_pinv(A) @ dx  # noqa: E731  (eq. 13 with α = 1, no bounds)
    g = np.array([-1.0, 0.0])                  # the limit's rate is −ṙ₀: ṙ₀ < 0 pushes past it
    np.testing.assert_allclose(within_limits(solve, J, [(g, 1.0)]), [0.0, -0.2])
    np.testing.assert_allclose(within_limits(solve, J, [(g, -1.0)]), [-0.1, -0.2])  # pulling away: unchanged
    np.testing.assert_allclose(null_space([np.array([1.0, 1.0])], 2), [[0.5, -0.5], [-0.5, 0.5]])
    # two limits that together leave no motion: none
    rows = [(np.array([0.0, -1.0]), 1.0), (np.array([-1.0, -1.0]), 1.0)]
    np.testing.assert_array_equal(within_limits(solve, J, rows), [0.0, 0.0])
    # in 3D, the second limit pushed on only once the first holds: the motion left is along z
    dx3 = np.array([0.1, 0.2, 0.3])
    solve3 = lambda A: -robust_pinv(A) @ dx3  # noqa: E731
    rows = [(np.array([-1.0, 0.0, 0.0]), 1.0), (np.array([2.0, -1.0, 0.0]), 1.0)]
    np.testing.assert_allclose(within_limits(solve3, np.eye(3), rows), [0.0, 0.0, -0.3], atol=1e-12)


def test_the_separation_rate_is_the_ends_relative_speed_along_their_chord():
    g = separation_rate_row(SPEC, ENDS)
    r = np.zeros(12)
    r[6], r[7] = 0.05, 0.3   # end 1 away along the chord (+x) and sideways
    assert g @ r == pytest.approx(0.05)


def _stepper(cfg: ControllerConfig, desired: np.ndarray) -> GoalStepper:
    limits = ObjectLimits(m=8, l=3, length_m=0.6, workspace_min_m=(-1, -1, 0), workspace_max_m=(1, 1, 1.7))
    goal = validate_goal(GoalShape(goal_id="g", targets=list(range(8)), positions=desired.tolist()), limits)
    return GoalStepper(SPEC, cfg, goal, m=8, length_m=0.6)


def _sample(ends_pos: np.ndarray, ends_quat: np.ndarray, t: float = 0.0) -> Sample:
    return Sample(positions=STRAIGHT, ends_pos=ends_pos, ends_quat=ends_quat, r_dot_applied=np.zeros(12), time_s=t)


def test_eq_13_never_winds_the_object_past_the_twist_limit():
    cfg = ControllerConfig(task="3d", twist=TwistLimit(enabled=True, max_rad=1.0))
    desired = STRAIGHT + np.array([0.0, 0.0, -0.05])
    jac = np.zeros((24, 12))
    jac[2::3, 9] = 0.5      # a Ĵ in which end 1's roll lowers every feature: eq. 13 would roll it
    jac[2::3, 2] = 0.2      # ... and end 0 lowering them too
    free = _stepper(ControllerConfig(task="3d"), desired).command(_sample(ENDS, rolled(0, 1.2)), jac, 0.0)
    g = twist_rate_row(SPEC, rolled(0, 1.2))
    assert g @ free < -1e-3 or g @ free > 1e-3       # without the limit it rolls
    stepper = _stepper(cfg, desired)
    r = stepper.command(_sample(ENDS, rolled(0, 1.2)), jac, 0.0)
    assert stepper.twist_rad == pytest.approx(1.2)
    assert np.sign(stepper.twist_rad) * (g @ r) <= 1e-9  # not further
    assert r[2] < 0.0                                    # and still lowers the object with end 0


def test_a_twisted_object_starts_with_the_approach_which_unwinds_it_before_eq_13():
    cfg = ControllerConfig(task="3d", twist=TwistLimit(enabled=True, max_rad=1.0, done_rad=0.3))
    stepper = _stepper(cfg, STRAIGHT)
    jac = np.zeros((24, 12))
    r = stepper.command(_sample(ENDS, rolled(-0.7, 0.7)), jac, 0.0)
    assert stepper.stage == "approach" and "twisted +1.4 rad" in stepper.stage_reason
    assert twist_rate_row(SPEC, rolled(-0.7, 0.7)) @ r < 0        # unwinding
    stepper.command(_sample(ENDS, rolled(-0.1, 0.1), 0.1), jac, 0.1)
    assert stepper.stage == "tracking"                            # untwisted and the ends where the shape needs them


def test_a_far_spatial_goal_starts_with_the_approach_only_when_told_to():
    desired = STRAIGHT + np.array([0.0, 0.3, 0.0])
    for first_above_m, stage in ((None, "tracking"), (0.5, "approach"), (1.0, "tracking")):
        cfg = ControllerConfig(task="3d")
        cfg.approach.first_above_m = first_above_m
        stepper = _stepper(cfg, desired)
        stepper.command(_sample(ENDS, LEVEL), np.zeros((24, 12)), 0.0)
        assert stepper.stage == stage, first_above_m   # the error is 0.3 · √8 = 0.85 m


def test_no_recovery_starts_too_late_in_the_budget_to_finish():
    from services.controller.stuck import StuckCheck

    desired = STRAIGHT + np.array([0.0, 0.3, 0.0])
    for min_left, recovers in ((0.0, True), (30.0, False)):
        cfg = ControllerConfig(task="3d", stuck=StuckCheck(enabled=True, window_s=1.0, min_time_left_s=min_left))
        stepper = _stepper(cfg, desired)
        for k in range(25):  # 2.5 s of an error that never falls
            stepper.command(_sample(ENDS, LEVEL, 0.1 * k), np.zeros((24, 12)), 0.1 * k)
        assert (stepper.recoveries == 1) == recovers
