"""UR5Robot on fake arms (tests/ur5_fake.py): mapping, limits, watchdog, deadman, faults, exits, reconnects."""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
import time

import numpy as np
import pytest

import ur5_fake
from conftest import ROOT, wait_until
from schemas.tasks import SPATIAL, TaskSpec, task_spec
from services.core.rig_limits import real_rig
from services.robot_io.ur5.backend import UR5Robot
from services.robot_io.ur5.config import ArmFrame, FixedEnd, TableFile, UR5Config
from services.robot_io.ur5.driver import UR5SetupError
from services.robot_io.ur5.frames import end_pose_to_tcp_pose, twist_table_to_base

TURNED = [0.5, -0.2, 0.1, 0.0, 0.0, np.pi / 2]  # table x = base y, table y = base -x, 0.5 m off
CEILING = [0.3, 0.0, 1.2, np.pi, 0.0, 0.0]
DOWN = [np.pi, 0.0, 0.0]
FAKE = ROOT / "tests" / "ur5_fake.py"  # TCP pointing down: the identity end orientation
_hosts = itertools.count()


def place(arm: ur5_fake.FakeArm, end_pos_table, frame) -> None:
    """Put the fake TCP where the end should be, in the table frame."""
    arm.pose = end_pose_to_tcp_pose(end_pos_table, [0, 0, 0, 1], frame, DOWN)


def make(task="real2d", frames=(TURNED,), **overrides):
    spec = task_spec(task) if isinstance(task, str) else task
    arms = [ur5_fake.FakeArm(f"ur-{next(_hosts)}") for _ in frames]
    fixed = [FixedEnd(end=1, pos_m=[0.3, 0.0, 0.02])] if len(frames) == 1 and not spec.end_axes[1] else []
    cfg = UR5Config(hosts=[a.host for a in arms], table=TableFile(arms=[ArmFrame(base_from_table=f) for f in frames],
                                                                  fixed_ends=fixed), **overrides)
    for arm, frame, x in zip(arms, frames, (0.1, 0.3)):
        place(arm, [x, 0.05, 0.02], frame)
    robot = UR5Robot(cfg, spec, driver=ur5_fake.fake_driver())
    robot.connect()
    return robot, arms


@pytest.fixture
def rigs():
    made = []

    def _make(*args, **kwargs):
        robot, arms = make(*args, **kwargs)
        made.append((robot, arms))
        return robot, arms

    yield _make
    for robot, arms in made:
        robot.disconnect()
        for arm in arms:
            ur5_fake.ARMS.pop(arm.host, None)


def test_speedl_is_the_table_twist_in_the_base_frame(rigs):
    robot, (arm,) = rigs()
    applied = robot.send_action(np.array([0.02, -0.01, 0.1]))
    assert not applied.clipped, applied.reasons
    (xd, acc, t), = arm.args("speedL")
    np.testing.assert_allclose(xd, [0.01, 0.02, 0, 0, 0, 0.1], atol=1e-12)
    assert acc == robot.config.limits.max_linear_acc_m_s2 and t == 0.0
    names = arm.names()
    # the robot is asked about the pose ahead before it moves, and the watchdog is kicked after
    assert names.index("isPoseWithinSafetyLimits") < names.index("speedL") < len(names) - 1
    assert names[names.index("speedL") + 1] == "kickWatchdog"
    (ahead,), = arm.args("isPoseWithinSafetyLimits")
    np.testing.assert_allclose(ahead[:3], arm.pose[:3] + np.array(xd[:3]) * robot.config.safety_lookahead_s)


def test_state_is_the_tcp_pose_in_the_table_frame(rigs):
    robot, (arm,) = rigs()
    arm.pose = np.array([0.5, 0.1, 0.15, np.pi, 0, 0])  # 0.3 m along table x, 5 cm up, yawed -90°
    state = robot.get_state()
    np.testing.assert_allclose(state.ends_pos, [[0.3, 0.0, 0.05], [0.3, 0.0, 0.02]], atol=1e-12)
    np.testing.assert_allclose(state.ends_quat[0], [0, 0, -np.sin(np.pi / 4), np.cos(np.pi / 4)], atol=1e-12)
    np.testing.assert_allclose(state.ends_quat[1], [0, 0, 0, 1])
    assert state.fault == ""


def test_speed_and_acceleration_limits(rigs):
    robot, (arm,) = rigs(limits=real_rig().model_copy(update={"max_linear_acc_m_s2": 0.2}))
    seen = [robot.send_action(np.array([1.0, 0.0, -5.0])) for _ in range(4)]
    vx = [a.r_dot[0] for a in seen]
    np.testing.assert_allclose(vx, [0.02, 0.04, 0.05, 0.05])  # +0.2 m/s² × 0.1 s per step, then 0.05 m/s
    # 1.5 rad/s² per step; from the third step the speed limit scales what the acceleration limit let through
    # as a whole (0.06, -0.45 -> 0.05, -0.375): per axis it would have been -0.45, then -0.5
    np.testing.assert_allclose([a.r_dot[2] for a in seen], [-0.15, -0.3, -0.375, -0.375])
    assert all(a.clipped for a in seen)
    assert any("acceleration limit" in r for r in seen[0].reasons)
    assert any("speed limit" in r for r in seen[-1].reasons)
    np.testing.assert_allclose(arm.args("speedL")[-1][0], [0.0, 0.05, 0, 0, 0, -0.375], atol=1e-12)
    # a stop is never slowed down by the acceleration limit
    np.testing.assert_allclose(robot.send_action(np.zeros(3)).r_dot, 0.0)


def test_workspace_box_in_the_table_frame(rigs):
    robot, (arm,) = rigs()
    x_max = robot.config.limits.workspace_max_m[0]
    place(arm, [x_max - 0.006, 0.0, 0.02], TURNED)
    applied = robot.send_action(np.array([0.04, 0.01, 0.0]))  # within the arm's 0.05 m/s tool speed
    # 6 mm left: at most 0.02 m/s, as the arm may keep this speed for the deadman's 0.3 s
    np.testing.assert_allclose(applied.r_dot[:2], [0.02, 0.01], atol=1e-9)
    assert any("workspace" in r for r in applied.reasons)
    place(arm, [x_max + 0.01, 0.0, 0.02], TURNED)  # outside already: may only come back
    assert robot.send_action(np.array([0.05, 0.0, 0.0])).r_dot[0] == 0.0
    assert robot.send_action(np.array([-0.03, 0.0, 0.0])).r_dot[0] == pytest.approx(-0.03)


def test_the_shared_over_stretch_guard_applies(rigs):
    robot, (arm,) = rigs()
    far = 0.3 - robot.limits.max_separation_m + 0.001  # the clamped end is at x = 0.3
    place(arm, [far, 0.0, 0.02], TURNED)
    applied = robot.send_action(np.array([-0.03, 0.0, 0.0]))
    assert applied.r_dot[0] > -0.03 and any("over-stretch" in r for r in applied.reasons)
    assert robot.send_action(np.array([0.03, 0.0, 0.0])).r_dot[0] == pytest.approx(0.03)


def test_an_arm_found_beyond_the_separation_range_is_brought_back_in(rigs):
    robot, (arm,) = rigs(separation_return_m_s=0.02)
    place(arm, [0.3 - robot.limits.max_separation_m - 0.01, 0.0, 0.02], TURNED)  # 1 cm too far from the clamp
    applied = robot.send_action(np.array([0.0, 0.03, 0.0]))  # sideways: separation rate 0 asked
    assert applied.r_dot[:2] == pytest.approx([0.02, 0.03]) and any("over-stretched" in r for r in applied.reasons)
    np.testing.assert_allclose(arm.args("speedL")[-1][0][:3], twist_table_to_base([0.02, 0.03, 0, 0, 0, 0], TURNED)[:3],
                               atol=1e-12)


def test_pose_outside_the_robots_safety_limits_is_not_commanded(rigs):
    robot, (arm,) = rigs()
    robot.send_action(np.array([0.0, -0.02, 0.0]))  # table -y = base +x
    assert arm.velocity[0] == pytest.approx(0.02)
    arm.within_limits = lambda pose: pose[0] < arm.pose[0] + 0.001
    before = arm.count("speedL")
    applied = robot.send_action(np.array([0.0, -0.02, 0.0]))
    assert arm.count("speedL") == before and np.all(arm.velocity == 0.0)
    assert arm.names()[-2:] == ["speedStop", "kickWatchdog"]
    np.testing.assert_allclose(applied.r_dot, 0.0)
    assert any("isPoseWithinSafetyLimits" in r for r in applied.reasons)
    assert robot.send_action(np.array([0.0, 0.02, 0.0])).r_dot[1] == pytest.approx(0.02)  # away from it is fine
    assert robot.fault == ""


@pytest.mark.parametrize("bad", [[np.nan, 0, 0], [0.01, 0.0], [0, np.inf, 0]])
def test_bad_commands_never_reach_the_robot(rigs, bad):
    robot, (arm,) = rigs()
    applied = robot.send_action(np.array(bad))
    np.testing.assert_allclose(applied.r_dot, 0.0)
    assert "command refused" in applied.reasons[0] and arm.count("speedL") == 0


def test_watchdog_set_and_kicked_every_cycle_and_while_idle(rigs):
    robot, (arm,) = rigs()
    assert arm.args("setWatchdog") == [(robot.config.watchdog_min_frequency_hz,)]
    for _ in range(8):
        kicks = arm.count("kickWatchdog")
        robot.send_action(np.array([0.01, 0.0, 0.0]))
        assert arm.count("kickWatchdog") > kicks
        time.sleep(0.1)  # the 10 Hz control period
    idle_from = time.monotonic()
    wait_until(lambda: time.monotonic() - idle_from > 0.8)
    kicks = np.array(arm.times("kickWatchdog"))
    assert np.max(np.diff(kicks)) < 1.0 / robot.config.watchdog_min_frequency_hz
    assert kicks[-1] > idle_from + 0.6  # the monitor keeps it fed once the arm is at rest


def test_deadman_stops_an_arm_left_without_commands(rigs):
    robot, (arm,) = rigs()
    robot.send_action(np.array([0.02, 0.0, 0.0]))
    sent = arm.times("speedL")[-1]
    assert wait_until(lambda: arm.count("speedStop") > 1)  # connect sent the first one
    waited = arm.times("speedStop")[-1] - sent
    assert robot.config.deadman_s - 0.005 <= waited < robot.config.deadman_s + 0.25  # the fake stamps speedL after the backend
    assert np.all(arm.velocity == 0.0) and robot.fault == ""
    assert robot.send_action(np.array([0.02, 0.0, 0.0])).r_dot[0] == pytest.approx(0.02)  # not a fault


def test_protective_stop_mid_motion_latches_until_cleared(rigs):
    robot, (arm,) = rigs()
    faults = []
    robot.on_fault(faults.append)
    for _ in range(3):
        robot.send_action(np.array([0.02, 0.01, 0.0]))
        arm.advance(0.1)
    arm.protective_stop()
    assert wait_until(lambda: robot.fault != "")
    assert "protective stop" in robot.fault and faults == [robot.fault]
    moves = arm.count("speedL")
    for _ in range(3):
        applied = robot.send_action(np.array([0.02, 0.01, 0.0]))
        assert np.all(applied.r_dot == 0) and "dlo robot clear" in applied.reasons[0]
    assert robot.get_state().fault == robot.fault
    ok, why = robot.clear_fault()
    assert not ok and "pendant" in why
    arm.release_protective_stop()  # unlocked on the pendant: still latched here
    robot.send_action(np.array([0.02, 0.01, 0.0]))
    assert arm.count("speedL") == moves and np.all(arm.velocity == 0.0)
    ok, why = robot.clear_fault()
    assert ok, why
    assert "control script restarted" in why and arm.count("reuploadScript") == 1
    assert faults[-1] == "" and robot.get_state().fault == ""
    assert robot.send_action(np.array([0.02, 0.01, 0.0])).r_dot[0] == pytest.approx(0.02)
    assert arm.count("speedL") == moves + 1


def _five_seconds_ago(robot) -> None:
    """As if each arm's protective stop had been seen 5 s earlier than it was (UR's rule on unlocking)."""
    for arm in robot._arms:
        arm.protective_stop_mono_s -= robot.config.unlock_after_s


def test_an_unlock_is_refused_within_five_seconds_of_the_stop_then_unlocks_and_clears(rigs):
    robot, (arm,) = rigs()
    arm.protective_stop()
    assert wait_until(lambda: robot.fault != "")
    ok, why = robot.unlock_protective_stop("alice")
    assert not ok and "again in" in why and "5 s after the stop" in why
    assert "dashboard.unlockProtectiveStop" not in arm.names() and "protective stop" in robot.fault
    _five_seconds_ago(robot)
    ok, why = robot.unlock_protective_stop("alice")
    assert ok, why
    assert "dashboard.unlockProtectiveStop" in arm.names() and "unlocked by alice" in why and robot.fault == ""


def test_the_operators_clear_never_unlocks_a_protective_stop(rigs):
    robot, (arm,) = rigs()
    arm.protective_stop()
    assert wait_until(lambda: robot.fault != "")
    _five_seconds_ago(robot)
    ok, why = robot.clear_fault()
    assert not ok and "dlo robot unlock" in why and "dashboard.unlockProtectiveStop" not in arm.names()


def test_emergency_stop_cannot_be_cleared_from_software(rigs):
    robot, (arm,) = rigs()
    arm.emergency_stopped, arm.safety_mode = True, 7
    assert wait_until(lambda: "emergency stop" in robot.fault)
    ok, why = robot.clear_fault()
    assert not ok and "release the button" in why and robot.fault
    ok, why = robot.unlock_protective_stop("alice")
    assert not ok and "no arm is protective-stopped" in why and robot.fault


def _stopped_then_script_stopped(arm) -> bool:
    names = arm.names()
    return "stopScript" in names and "speedStop" in names[:names.index("stopScript")]


def test_disconnect_stops_then_stops_the_script(rigs):
    robot, (arm,) = rigs()
    robot.send_action(np.array([0.02, 0.0, 0.0]))
    robot.disconnect()
    assert arm.names()[-3:] == ["speedStop", "stopScript", "disconnect"] and not robot.is_connected
    robot.disconnect()  # twice is harmless
    assert arm.names()[-3:] == ["speedStop", "stopScript", "disconnect"]


def test_an_exception_while_commanding_stops_everything_and_latches(rigs, monkeypatch):
    robot, arms = rigs("2d", frames=(TURNED, CEILING))
    robot.send_action(np.array([0.01, 0, 0, 0.01, 0, 0]))

    def broken(xd, acceleration=0.25, time=0.0):
        raise RuntimeError("RTDE control script is not running!")

    monkeypatch.setattr(ur5_fake.FakeControl, "speedL", lambda self, *a, **k: broken(*a, **k))
    applied = robot.send_action(np.array([0.01, 0, 0, 0.01, 0, 0]))
    assert np.all(applied.r_dot == 0) and "commanding the robot failed" in robot.fault
    for arm in arms:
        assert _stopped_then_script_stopped(arm)


def test_two_arms_each_get_their_own_twist_and_stop_together(rigs):
    robot, (a0, a1) = rigs("2d", frames=(TURNED, CEILING))
    r_dot = np.array([0.02, -0.01, 0.1, 0.03, 0.02, 0.12])  # end 0 then end 1: vx vy wz
    robot.send_action(r_dot)
    np.testing.assert_allclose(a0.args("speedL")[-1][0], [0.01, 0.02, 0, 0, 0, 0.1], atol=1e-12)
    np.testing.assert_allclose(a1.args("speedL")[-1][0], [0.03, -0.02, 0, 0, 0, -0.12], atol=1e-12)
    a1.protective_stop()
    assert wait_until(lambda: robot.fault != "")
    names = a0.names()
    assert "speedStop" in names[len(names) - names[::-1].index("speedL"):]  # the healthy arm stopped too
    assert np.all(a0.velocity == 0.0)


def test_six_dof_single_arm(rigs):
    spec = TaskSpec(name="3d", l=3, end_axes=(SPATIAL, ()), summary="one arm, 6 DoF")
    robot, (arm,) = rigs(spec, frames=(CEILING,))
    twist = np.array([0.01, 0.02, -0.01, 0.1, -0.05, 0.12])
    robot.send_action(twist)
    np.testing.assert_allclose(arm.args("speedL")[-1][0], twist_table_to_base(twist, CEILING), atol=1e-12)
    np.testing.assert_allclose(arm.args("speedL")[-1][0], [0.01, -0.02, 0.01, 0.1, 0.05, -0.12], atol=1e-12)


def test_dropped_connection_stops_and_reconnects_without_moving(rigs):
    robot, (arm,) = rigs(reconnect_initial_backoff_s=0.05, reconnect_max_backoff_s=0.2)
    robot.send_action(np.array([0.02, 0.0, 0.0]))
    arm.drop_link(reachable=False)
    assert wait_until(lambda: "connection lost" in robot.fault)
    assert not robot.is_connected and _stopped_then_script_stopped(arm)  # tried, though unheard
    assert np.all(robot.send_action(np.array([0.02, 0, 0])).r_dot == 0)
    assert wait_until(lambda: arm.count("reconnect") >= 4)
    gaps = np.diff(arm.times("reconnect"))
    assert gaps[-1] > gaps[0] * 1.5  # backing off
    moves = arm.count("speedL")
    arm.reachable = True
    assert wait_until(lambda: robot.is_connected)
    for _ in range(5):  # a controller still streaming: nothing moves
        assert np.all(robot.send_action(np.array([0.02, 0.0, 0.0])).r_dot == 0)
    assert arm.count("speedL") == moves and np.all(arm.velocity == 0.0)
    assert "connection lost" in robot.fault and arm.args("setWatchdog")[-1] == (robot.config.watchdog_min_frequency_hz,)
    ok, why = robot.clear_fault()
    assert ok, why
    assert robot.send_action(np.array([0.02, 0.0, 0.0])).r_dot[0] == pytest.approx(0.02)


def test_a_protective_stop_at_start_is_latched(rigs):
    arm = ur5_fake.FakeArm("ur-stopped-at-start")
    arm.protective_stopped, arm.safety_mode = True, 3
    cfg = UR5Config(hosts=[arm.host], table=TableFile(arms=[ArmFrame()], fixed_ends=[FixedEnd(end=1, pos_m=[0, 0, 0])]))
    robot = UR5Robot(cfg, task_spec("real2d"), driver=ur5_fake.fake_driver())
    try:
        robot.connect()
        assert "protective stop" in robot.fault
        assert np.all(robot.send_action(np.array([0.01, 0, 0])).r_dot == 0) and arm.count("speedL") == 0
    finally:
        robot.disconnect()
        ur5_fake.ARMS.pop(arm.host)


def test_configuration_errors_say_what_to_do():
    with pytest.raises(UR5SetupError, match="give 1 --host"):
        UR5Robot(UR5Config(), task_spec("real2d")).connect()
    with pytest.raises(UR5SetupError, match="dlo robot table-frame --host HOST --arm"):
        UR5Robot(UR5Config(hosts=["a"]), task_spec("real2d")).connect()
    with pytest.raises(UR5SetupError, match="--fixed-end 1"):
        UR5Robot(UR5Config(hosts=["a"], table=TableFile(arms=[ArmFrame()])), task_spec("real2d")).connect()


def test_an_unhandled_exception_still_stops_then_stops_the_script(tmp_path):
    calls = tmp_path / "calls.json"
    proc = subprocess.run([sys.executable, str(FAKE), str(calls), "ur-crash", "--raise-while-moving"], cwd=ROOT,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1 and "an unexpected error" in proc.stderr
    names = json.loads(calls.read_text())["ur-crash"]
    assert "speedL" in names and names[-3:] == ["speedStop", "stopScript", "disconnect"]


def test_a_failing_unlock_keeps_the_fault_and_says_why(rigs, monkeypatch):
    robot, (arm,) = rigs()
    arm.protective_stop()
    assert wait_until(lambda: robot.fault != "")

    def unreachable(self, timeout_ms=2000):
        raise RuntimeError("Timeout connecting to UR dashboard server.")

    monkeypatch.setattr(ur5_fake.FakeDashboard, "connect", unreachable)
    _five_seconds_ago(robot)
    ok, why = robot.unlock_protective_stop("alice")
    assert not ok and "dashboard" in why and "protective stop" in robot.fault
