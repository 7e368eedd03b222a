"""The installed, unmodified ur-rtde (rtde_control, rtde_receive, dashboard_client) against `dlo ur-sim`."""

from __future__ import annotations

import time

import dashboard_client
import numpy as np
import pytest
import rtde_control
import rtde_receive

from conftest import wait_until
from ur_sim_stand_in import StandIn


@pytest.fixture
def sim():
    stand_in = StandIn()
    yield stand_in
    stand_in.close()


@pytest.fixture
def arm(sim):
    """(stand-in, control, receive): ur-rtde connected, its control script running on the stand-in."""
    receive = rtde_receive.RTDEReceiveInterface(sim.host)
    control = rtde_control.RTDEControlInterface(sim.host)
    yield sim, control, receive
    control.stopScript()
    control.disconnect()
    receive.disconnect()


def test_connect_uploads_the_script_and_reads_the_arm(arm):
    sim, control, receive = arm
    assert control.isConnected() and receive.isConnected()
    assert control.isProgramRunning() and sim.status()["program_running"]
    assert receive.getRobotMode() == 7 and receive.getSafetyMode() == 1  # RUNNING, NORMAL
    assert not receive.isProtectiveStopped() and not receive.isEmergencyStopped()
    # UR5e at q = [0, -90, 90, -90, -90, 0] degrees: flange at -(a3 + d5), -d4, d1 - a2 - d6 (DH)
    np.testing.assert_allclose(receive.getActualTCPPose()[:3], [-0.4919, -0.1333, 0.4879], atol=1e-9)
    np.testing.assert_allclose(receive.getActualQ(), [0, -np.pi / 2, np.pi / 2, -np.pi / 2, -np.pi / 2, 0])
    first = receive.getTimestamp()
    assert wait_until(lambda: receive.getTimestamp() >= first + 0.1, 2.0)


def test_speedl_moves_the_tcp_with_its_acceleration_and_speedstop_stops_it(arm):
    sim, control, receive = arm
    start = np.array(receive.getActualTCPPose())
    assert control.speedL([0.05, 0.0, 0.0, 0.0, 0.0, 0.0], 0.5, 0.0)
    assert wait_until(lambda: np.allclose(receive.getActualTCPSpeed()[:3], [0.05, 0, 0], atol=1e-9), 1.0)
    t0 = time.monotonic()
    while time.monotonic() - t0 < 0.4:
        control.kickWatchdog()
        time.sleep(0.02)
    moved = np.array(receive.getActualTCPPose())[:3] - start[:3]
    assert moved[0] > 0.015 and abs(moved[1]) < 1e-3 and abs(moved[2]) < 1e-3
    assert control.speedStop(5.0)  # a "done" command: waits for the script's 2, then clears
    assert wait_until(lambda: sim.status()["tcp_speed_m_s"] == 0.0, 0.5)
    assert wait_until(lambda: not any(receive.getActualTCPSpeed()), 0.5)  # the stream has caught up
    stopped = receive.getActualTCPPose()
    time.sleep(0.1)
    assert receive.getActualTCPPose() == stopped


def test_the_watchdog_stops_the_program_and_the_arm_when_not_kicked(arm):
    sim, control, receive = arm
    assert control.setWatchdog(5.0)
    assert control.speedL([0.0, 0.03, 0.0, 0.0, 0.0, 0.0], 1.0, 0.0)  # the last write to input_int_register_0
    last_write = time.monotonic()
    assert wait_until(lambda: sim.status()["tcp_speed_m_s"] > 0.0, 1.0)
    assert wait_until(lambda: not control.isProgramRunning(), 1.0)
    assert 0.15 < time.monotonic() - last_write < 0.6  # 1 / 5 Hz after the last write
    assert "watchdog" in sim.status()["program_stop_reason"]
    assert wait_until(lambda: not sim.status()["moving"], 0.1)  # braking at 10 m/s² from 0.03 m/s: 3 ms
    assert not control.speedL([0.0, 0.03, 0.0, 0.0, 0.0, 0.0], 1.0, 0.0)  # no program: refused
    assert control.reuploadScript() and wait_until(control.isProgramRunning, 2.0)


def test_kicking_keeps_the_program_running(arm):
    sim, control, receive = arm
    assert control.setWatchdog(5.0)
    for _ in range(40):  # 0.6 s at 15 ms, 3 × the watchdog's period
        assert control.kickWatchdog()
        time.sleep(0.015)
    assert control.isProgramRunning() and sim.status()["watchdog_hz"] == 5.0


def test_is_pose_within_safety_limits_asks_reach_and_the_safety_planes(arm):
    sim, control, receive = arm
    here = receive.getActualTCPPose()
    assert control.isPoseWithinSafetyLimits(here)
    assert not control.isPoseWithinSafetyLimits([here[0] - 1.5, *here[1:]])  # a UR5e reaches 0.85 m
    assert not control.isPoseWithinSafetyLimits([*here[:2], -0.05, *here[3:]])  # under the floor plane
    assert control.isProgramRunning()


def test_a_protective_stop_is_reported_and_unlocked_only_after_five_seconds(arm):
    sim, control, receive = arm
    assert control.speedL([0.02, 0.0, 0.0, 0.0, 0.0, 0.0], 1.0, 0.0)
    assert wait_until(lambda: sim.status()["tcp_speed_m_s"] > 0.0, 1.0)
    sim.fault("protective-stop", "a", "collision")
    assert wait_until(receive.isProtectiveStopped, 0.5)
    assert receive.getSafetyMode() == 3 and sim.status()["tcp_speed_m_s"] == 0.0
    assert wait_until(lambda: not control.isProgramRunning(), 0.5)
    dashboard = dashboard_client.DashboardClient(sim.host)
    dashboard.connect()
    try:
        with pytest.raises(Exception, match="5s after occurrence"):
            dashboard.unlockProtectiveStop()
        assert receive.isProtectiveStopped()
        assert "PROTECTIVE_STOP" in dashboard.safetymode()
    finally:
        dashboard.disconnect()


def test_the_control_interface_refuses_a_robot_in_local_control(sim):
    sim.fault("remote-control", "off")
    with pytest.raises(RuntimeError, match="remote control"):
        rtde_control.RTDEControlInterface(sim.host)
    receive = rtde_receive.RTDEReceiveInterface(sim.host)  # reading needs no remote control
    assert receive.isConnected()
    receive.disconnect()


def test_an_emergency_stop_needs_release_power_on_and_brake_release(arm):
    sim, control, receive = arm
    sim.fault("emergency-stop")
    assert wait_until(receive.isEmergencyStopped, 0.5)
    assert receive.getSafetyMode() == 7 and receive.getRobotMode() == 3  # ROBOT_EMERGENCY_STOP, POWER_OFF
    assert wait_until(lambda: not control.isProgramRunning(), 0.5)
    dashboard = dashboard_client.DashboardClient(sim.host)
    dashboard.connect()
    try:
        dashboard.powerOn()
        assert receive.getRobotMode() == 3  # the button is still pressed
        sim.fault("release-emergency-stop")
        dashboard.powerOn()
        assert wait_until(lambda: receive.getRobotMode() == 5, 0.5)  # IDLE
        dashboard.brakeRelease()
        assert wait_until(lambda: receive.getRobotMode() == 7, 0.5)  # RUNNING
    finally:
        dashboard.disconnect()
    assert control.reuploadScript() and wait_until(control.isProgramRunning, 2.0)


def test_a_cb3_controller_streams_at_125_hz():
    sim = StandIn("--cb3")
    try:
        receive = rtde_receive.RTDEReceiveInterface(sim.host)
        first = receive.getTimestamp()
        assert wait_until(lambda: receive.getTimestamp() > first, 1.0)
        second = receive.getTimestamp()
        assert wait_until(lambda: receive.getTimestamp() > second, 1.0)
        steps = (receive.getTimestamp() - second) / 0.008  # the controller's clock moves in 8 ms cycles
        assert steps >= 1 and steps == pytest.approx(round(steps), abs=1e-6)
        receive.disconnect()
    finally:
        sim.close()
