"""The twin as a robot: end rotations shape the object and are undone by rotating back, reset, the health
check, several twins in one process, the state it reports."""

from __future__ import annotations

import numpy as np
import pytest

from services.robot_io.twin import DLOParams, HealthLimits, TwinConfig, TwinRobot, resolve_one


def twin(task: str = "2d", **config) -> TwinRobot:
    robot = TwinRobot(TwinConfig(task=task, **config))
    robot.connect()
    return robot


@pytest.mark.parametrize("task, n, yaw_index", [("2d", 6, 2), ("3d", 12, 5), ("real2d", 3, 2)])
def test_rotating_an_end_changes_the_shape_and_rotating_back_restores_it(task, n, yaw_index):
    robot = twin(task)
    inwards = np.zeros(n)
    inwards[0] = 0.05  # end 0 towards end 1: the object can bend
    for _ in range(10):
        robot.send_action(inwards)
    robot.hold(1.0)
    before = robot.get_state().features
    turn = np.zeros(n)
    turn[yaw_index] = 0.5
    for _ in range(6):  # 0.3 rad
        assert not robot.send_action(turn).clipped
    robot.hold(1.0)
    turned = robot.get_state().features
    for _ in range(6):
        robot.send_action(-turn)
    robot.hold(1.0)
    back = robot.get_state()
    robot.disconnect()
    assert np.linalg.norm(turned - before, axis=1).max() > 0.01  # ≥ 1 cm somewhere
    assert np.linalg.norm(back.features - before, axis=1).max() < 5e-4
    assert back.sim_time_s == pytest.approx(1.0 + 1.0 + 0.6 + 1.0 + 0.6 + 1.0)


def test_reset_returns_to_the_straight_start_and_repeats_exactly():
    robot = twin("2d")
    start = robot.get_state()
    length = robot.config.dlo.length_m
    assert np.allclose(start.features[:, 1], 0.0) and np.allclose(np.diff(start.features[:, 0]), length / 9)
    assert np.linalg.norm(start.ends_pos[1] - start.ends_pos[0]) == pytest.approx(length)
    r_dot = np.array([0.04, 0.01, 0.3, -0.03, 0.0, -0.2])
    runs = []
    for _ in range(2):
        for _ in range(15):
            robot.send_action(r_dot)
        runs.append(robot.get_state())
        again = robot.reset()
        assert again.sim_time_s == 0.0
        assert np.array_equal(again.features, start.features) and np.array_equal(again.ends_pos, start.ends_pos)
    robot.disconnect()
    assert np.linalg.norm(runs[0].features - start.features, axis=1).max() > 0.02
    assert np.array_equal(runs[0].features, runs[1].features)


def test_a_step_that_tears_an_end_off_is_undone():
    robot = twin("2d", health=HealthLimits(max_grip_error_m=0.004))
    # at the straight start the object is taut: turning the ends drags the rod off its grippers
    turn = np.array([0.0, 0.0, 1.0, 0.0, 0.0, -1.0])
    for k in range(30):
        before = robot.get_state()
        applied = robot.send_action(turn)
        if robot.last_problem:
            break
        assert not applied.clipped
    else:
        pytest.fail("30 steps of turning a taut object never tore it")
    after = robot.get_state()
    assert robot.last_problem.startswith("end") and "off its gripper" in robot.last_problem
    assert applied.clipped and any("undone" in r for r in applied.reasons)
    assert np.array_equal(applied.r_dot, np.zeros(6))
    assert np.array_equal(after.ends_pos, before.ends_pos) and np.array_equal(after.ends_quat, before.ends_quat)
    assert robot.health_problem() == ""
    assert after.sim_time_s == pytest.approx(before.sim_time_s + 0.1)
    robot.disconnect()


def test_several_twins_live_in_one_process_with_their_own_clients():
    a = twin("2d", dlo=resolve_one("train-0"))
    b = twin("3d", dlo=resolve_one("train-9"))
    assert a.client != b.client
    a.send_action(np.array([0.05, 0, 0, 0, 0, 0]))
    assert b.get_state().features.shape == (8, 3) and a.get_state().features.shape == (8, 2)
    assert a.ends_pos[0, 0] == pytest.approx(-0.2 + 0.005)
    assert b.ends_pos[0, 0] == pytest.approx(-0.5)
    a.disconnect()
    b.disconnect()


def test_configuration_is_checked():
    with pytest.raises(ValueError, match="spherical joints"):
        TwinConfig(task="3d", features=16)
    with pytest.raises(ValueError):
        DLOParams(length_m=-1)
    robot = twin("2d")
    with pytest.raises(ValueError, match="shape"):
        robot.send_action(np.zeros(5))
    with pytest.raises(ValueError, match="NaN"):
        robot.send_action(np.array([np.nan, 0, 0, 0, 0, 0]))
    robot.disconnect()
    with pytest.raises(RuntimeError, match="connect"):
        robot.get_state()
