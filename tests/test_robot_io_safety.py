"""The safety layer: speed limits (direction kept), the workspace box, the separation guard, refused commands."""

from __future__ import annotations

import numpy as np
import pytest

from schemas.tasks import task_spec
from services.core.rig_limits import SafetyLimits
from services.robot_io.safety import apply_safety, restore_separation
from services.robot_io.twin import TwinConfig, TwinRobot

TASK2D, REAL2D = task_spec("2d"), task_spec("real2d")
LIMITS = SafetyLimits.for_task("2d", length_m=0.5)  # separation within [0.05, 0.46] m
ENDS = np.array([[-0.2, 0.0, 0.0], [0.2, 0.0, 0.0]])  # 0.4 m apart


def test_a_command_over_a_bound_is_scaled_as_a_whole_and_says_so():
    # per-axis clipping (0.1, -0.02, -1.0, ...) would turn the direction; the worst axis, wz at 2x, halves all
    applied, reasons = apply_safety(TASK2D, [0.3, -0.02, -2.0, 0.0, 0.0, 0.5], ENDS, LIMITS, 0.1)
    assert applied == pytest.approx([0.1, -0.02 / 3, -2.0 / 3, 0.0, 0.0, 0.5 / 3])
    assert len(reasons) == 1 and "end0.vx" in reasons[0] and "scaled by 0.333" in reasons[0]
    untouched, none = apply_safety(TASK2D, [0.01, 0, 0.1, 0, 0, 0], ENDS, LIMITS, 0.1)
    assert none == [] and untouched == pytest.approx([0.01, 0, 0.1, 0, 0, 0])


def test_an_end_stops_at_the_workspace_edge():
    ends = np.array([[-0.1, 0.995, 0.0], [0.1, 0.9, 0.0]])
    applied, reasons = apply_safety(TASK2D, [0.0, 0.1, 0.0, 0.0, -0.1, 0.0], ends, LIMITS, 0.1)
    assert applied[1] == pytest.approx(0.05)  # reaches y = 1.0 exactly at the end of the step
    assert applied[4] == pytest.approx(-0.1)  # the other end's motion is not an issue
    assert any("workspace" in r for r in reasons)
    outside = np.array([[-0.1, 1.2, 0.0], [0.1, 0.9, 0.0]])
    back, _ = apply_safety(TASK2D, [0.0, -0.1, 0.0, 0.0, 0.0, 0.0], outside, LIMITS, 0.1)
    assert back[1] == pytest.approx(-0.1)  # moving back in is allowed


def test_the_ends_are_never_pulled_further_apart_than_the_object_allows():
    # 0.45 m apart, limit 0.46: pulling apart at 0.2 m/s relative is cut to 0.1 m/s, shared by both ends
    ends = np.array([[-0.225, 0.0, 0.0], [0.225, 0.0, 0.0]])
    applied, reasons = apply_safety(TASK2D, [-0.1, 0.0, 0.0, 0.1, 0.0, 0.0], ends, LIMITS, 0.1)
    assert applied[3] - applied[0] == pytest.approx(0.1)
    assert applied[0] == pytest.approx(-0.05) and applied[3] == pytest.approx(0.05)
    assert any("over-stretch" in r for r in reasons)
    # sideways motion and moving closer pass untouched
    applied, reasons = apply_safety(TASK2D, [0.05, 0.05, 0.0, -0.05, 0.0, 0.0], ends, LIMITS, 0.1)
    assert reasons == [] and applied == pytest.approx([0.05, 0.05, 0.0, -0.05, 0.0, 0.0])


def test_with_one_end_fixed_only_the_moving_end_gives_way():
    limits = SafetyLimits.for_task("real2d", length_m=0.5)
    ends = np.array([[-0.2275, 0.0, 0.0], [0.2275, 0.0, 0.0]])  # 0.455 m: 0.05 m/s of separation left
    applied, reasons = apply_safety(REAL2D, [-0.1, 0.03, 0.2], ends, limits, 0.1)
    assert applied == pytest.approx([-0.05, 0.03, 0.2])
    assert reasons


def test_ends_held_too_far_apart_are_brought_back_at_the_given_rate():
    twists = np.zeros((2, 6))
    twists[:, 1] = 0.03  # a sideways move of both ends: separation rate 0
    stretched = np.array([[-0.25, 0.0, 0.0], [0.25, 0.0, 0.0]])  # 0.50 m, limit 0.46
    out, reasons = restore_separation(twists, stretched, (True, True), LIMITS, rate_m_s=0.02)
    assert out[:, 0] == pytest.approx([0.01, -0.01]) and out[:, 1] == pytest.approx([0.03, 0.03])
    assert "brought in at 0.020 m/s" in reasons[0]
    out, _ = restore_separation(twists, stretched, (True, False), LIMITS, rate_m_s=0.02)
    assert out[:, 0] == pytest.approx([0.02, 0.0])  # a fixed end does not give way
    closing = twists.copy()
    closing[0, 0], closing[1, 0] = 0.02, -0.02  # already coming in faster: untouched
    assert restore_separation(closing, stretched, (True, True), LIMITS, 0.02) == (closing, [])
    assert restore_separation(twists, ENDS, (True, True), LIMITS, 0.02) == (twists, [])  # within the range
    still = np.zeros((2, 6))
    still[0, 5] = 0.2  # turning in place only: no translation to correct, the ends stay where they are
    assert restore_separation(still, stretched, (True, True), LIMITS, 0.02) == (still, [])


def test_the_ends_are_kept_from_running_into_each_other():
    ends = np.array([[-0.03, 0.0, 0.0], [0.03, 0.0, 0.0]])  # 0.06 m, limit 0.05
    applied, reasons = apply_safety(TASK2D, [0.1, 0.0, 0.0, -0.1, 0.0, 0.0], ends, LIMITS, 0.1)
    assert applied[3] - applied[0] == pytest.approx(-0.1)
    assert any("too close" in r for r in reasons)


@pytest.mark.parametrize("bad", [[np.nan, 0, 0, 0, 0, 0], [np.inf, 0, 0, 0, 0, 0], [0.0] * 5])
def test_commands_that_cannot_be_applied_raise(bad):
    with pytest.raises(ValueError):
        apply_safety(TASK2D, bad, ENDS, LIMITS, 0.1)


def test_the_twin_never_lets_the_ends_exceed_the_separation_limit():
    robot = TwinRobot(TwinConfig(task="2d"))
    robot.connect()
    limit = robot.limits.max_separation_m
    apart = np.array([-0.1, 0.02, 0.0, 0.1, 0.0, 0.0])
    for _ in range(5):  # first bring them in a little, then pull
        robot.send_action(-apart)
    seps, clipped = [], []
    for _ in range(20):
        applied = robot.send_action(apart)
        clipped.append(applied.clipped)
        seps.append(np.linalg.norm(robot.ends_pos[1] - robot.ends_pos[0]))
    robot.disconnect()
    assert max(seps) <= limit + 1e-4  # the first-order guard may overshoot by the sideways motion only
    assert clipped[-1] and max(seps) > limit - 0.01


def test_the_separation_guard_never_pushes_an_axis_past_its_speed_limit():
    # one end fixed, the pair already over-stretched along a diagonal chord: removing the stretching part of
    # (-0.1, +0.1) m/s leaves (-0.06, +0.12) m/s, over the 0.1 m/s bound; the output is scaled back within it
    limits = SafetyLimits.for_task("real2d", length_m=0.5)
    ends = np.array([[0.0, 0.0, 0.0], [0.44, 0.22, 0.0]])  # 0.49 m apart, limit 0.46
    applied, reasons = apply_safety(REAL2D, [-0.1, 0.1, 0.0], ends, limits, 0.1)
    assert np.max(np.abs(applied[:2])) <= limits.max_linear_m_s + 1e-12
    chord = (ends[1] - ends[0])[:2] / np.linalg.norm(ends[1] - ends[0])
    assert -applied[:2] @ chord <= 1e-12  # and still not stretching
    assert any("over-stretch" in r for r in reasons)


@pytest.mark.parametrize("seed", range(20))
def test_no_output_exceeds_the_bounds_whatever_comes_in(seed):
    rng = np.random.default_rng(seed)
    for task in (TASK2D, REAL2D, task_spec("3d")):
        limits = SafetyLimits.for_task(task.name, length_m=0.5)
        ends = rng.uniform(-0.3, 0.3, (2, 3)) + [0.0, 0.0, 0.5 if task.l == 3 else 0.0]
        if task.l == 2:
            ends[:, 2] = 0.0
        r_dot = rng.normal(0.0, 0.3, task.n)
        applied, _ = apply_safety(task, r_dot, ends, limits, 0.1)
        bound = np.where(task.angular_mask, limits.max_angular_rad_s, limits.max_linear_m_s)
        assert np.all(np.abs(applied) <= bound + 1e-12), (task.name, r_dot, applied)


def test_where_the_rig_bounds_an_ends_speed_a_diagonal_is_slowed_to_it():
    from services.core.rig_limits import real_rig

    limits = SafetyLimits.of(real_rig(), 0.5)  # 0.05 m/s per axis and per end
    applied, reasons = apply_safety(REAL2D, [0.05, 0.05, 0.0], np.array([[0.0, 0, 0], [0.3, 0, 0]]), limits, 0.1)
    assert np.linalg.norm(applied[:2]) == pytest.approx(0.05) and applied[0] == pytest.approx(applied[1])
    assert "end 0 at 0.071 m/s" in reasons[0]
    within, none = apply_safety(REAL2D, [0.03, 0.03, 0.0], np.array([[0.0, 0, 0], [0.3, 0, 0]]), limits, 0.1)
    assert none == [] and within == pytest.approx([0.03, 0.03, 0.0])
