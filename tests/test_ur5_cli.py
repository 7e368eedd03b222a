"""`dlo robot table-frame` and `dlo robot clear` (over a real router), on fake arms and the real library."""

from __future__ import annotations

import json
import subprocess
import time

import numpy as np
import pytest
from click.testing import CliRunner

import ur5_fake
from conftest import dlo_process, wait_until
from schemas.keys import ROBOT_FAULT
from schemas.messages import RobotFault
from schemas.tasks import task_spec
from services.robot_io.ur5 import cli as ur5_cli
from services.robot_io.ur5.backend import UR5Robot
from services.robot_io.ur5.config import ArmFrame, FixedEnd, TableFile, UR5Config
from services.robot_io.ur5.frames import end_pose_to_tcp_pose

TURNED = [0.5, -0.2, 0.1, 0.0, 0.0, np.pi / 2]
TOUCHED = {"origin": [0.5, -0.2, 0.1], "x_axis": [0.5, 0.1, 0.1], "xy_plane": [0.2, 0.0, 0.1]}  # gives TURNED


def run(*args, **kwargs):
    return CliRunner().invoke(ur5_cli.robot, list(args), catch_exceptions=False, **kwargs)


def test_table_frame_from_a_points_file_then_the_clamped_end(tmp_path):
    out = tmp_path / "table.json"
    points = tmp_path / "touched.json"
    clamp_tcp = end_pose_to_tcp_pose([0.3, 0.05, 0.0], [0, 0, np.sin(0.2), np.cos(0.2)], TURNED, [np.pi, 0, 0])
    points.write_text(json.dumps({**TOUCHED, "fixed_end_tcp_pose": clamp_tcp.tolist()}))
    result = run("table-frame", "--points", str(points), "--out", str(out))
    assert result.exit_code == 0, result.output
    assert "table x axis = base [0.0, 1.0, 0.0]" in result.output
    table = TableFile.load(out)
    np.testing.assert_allclose(table.arms[0].base_from_table, TURNED, atol=1e-12)
    assert table.arms[0].touched_points_base_m["origin"] == TOUCHED["origin"]
    result = run("table-frame", "--points", str(points), "--fixed-end", "1", "--out", str(out))
    assert result.exit_code == 0, result.output
    table = TableFile.load(out)
    (fixed,) = table.fixed_ends
    assert fixed.end == 1 and len(table.arms) == 1
    np.testing.assert_allclose(fixed.pos_m, [0.3, 0.05, 0.0], atol=1e-12)
    np.testing.assert_allclose(fixed.quat_xyzw, [0, 0, np.sin(0.2), np.cos(0.2)], atol=1e-12)


def test_table_frame_refuses_bad_input(tmp_path):
    points = tmp_path / "p.json"
    points.write_text(json.dumps({**TOUCHED, "xy_plane": [0.5, 0.4, 0.1]}))  # on the x axis
    result = run("table-frame", "--points", str(points), "--out", str(tmp_path / "t.json"))
    assert result.exit_code == 1 and "nearly on one line" in result.output
    result = run("table-frame", "--points", str(points), "--fixed-end", "1", "--out", str(tmp_path / "t.json"))
    assert result.exit_code == 1 and "no frame for arm 0" in result.output
    assert run("table-frame", "--out", str(tmp_path / "t.json")).exit_code == 2  # neither --host nor --points
    assert not (tmp_path / "t.json").exists()


def test_table_frame_by_touching_with_the_tcp(tmp_path, monkeypatch):
    arm = ur5_fake.FakeArm("ur-touch")
    order = iter(TOUCHED.values())

    def operator_jogs(*args, **kwargs):  # the operator moves the arm, then presses Enter
        arm.pose = np.array([*next(order), np.pi, 0.0, 0.0])
        return ""

    monkeypatch.setattr(ur5_cli, "RtdeDriver", ur5_fake.fake_driver)
    monkeypatch.setattr(ur5_cli.click, "prompt", operator_jogs)
    try:
        result = run("table-frame", "--host", arm.host, "--arm", "1", "--out", str(tmp_path / "t.json"))
    finally:
        ur5_fake.ARMS.pop(arm.host)
    assert result.exit_code == 0, result.output
    table = TableFile.load(tmp_path / "t.json")
    np.testing.assert_allclose(table.arms[1].base_from_table, TURNED, atol=1e-12)
    assert arm.count("speedL") == 0 and arm.count("setWatchdog") == 0  # only read, never commanded


def test_table_frame_with_no_robot_exits_fast_with_a_reason(tmp_path):
    t0 = time.monotonic()
    proc = dlo_process("robot", "table-frame", "--host", "127.0.0.1", "--out", str(tmp_path / "t.json"),
                       stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _, err = proc.communicate(timeout=20)
    assert proc.returncode == 1 and time.monotonic() - t0 < 10
    assert "127.0.0.1" in err and "not reachable" in err


@pytest.fixture
def served_robot(bus):
    """A UR5Robot on a fake arm, its faults on the bus (robot/fault, robot/clear)."""
    arm = ur5_fake.FakeArm("ur-bus")
    cfg = UR5Config(hosts=[arm.host], table=TableFile(arms=[ArmFrame()], fixed_ends=[FixedEnd(end=1, pos_m=[0.3, 0, 0])]))
    robot = UR5Robot(cfg, task_spec("real2d"), driver=ur5_fake.fake_driver())
    robot.connect()
    robot.attach_bus(bus)
    yield robot, arm
    robot.disconnect()
    ur5_fake.ARMS.pop(arm.host)


def clear_cli(router, *extra):
    proc = dlo_process("robot", "clear", "--connect", router, "--operator", "tester", *extra,
                       stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    out, err = proc.communicate(timeout=30)
    return proc.returncode, out + err


def test_clear_over_the_bus(router, bus, served_robot):
    robot, arm = served_robot
    faults: list[RobotFault] = []
    bus.subscribe(ROBOT_FAULT, faults.append)  # the robot publishes on this same session
    arm.protective_stop()
    assert wait_until(lambda: faults)
    assert "protective stop" in faults[0].fault and faults[0].backend == "ur5"
    code, text = clear_cli(router)
    assert code == 1 and "still latched" in text and "pendant" in text and robot.fault
    arm.release_protective_stop()
    code, text = clear_cli(router)
    assert code == 0 and "cleared" in text, text
    assert robot.fault == "" and faults[-1].fault == ""
    assert robot.send_action(np.array([0.01, 0.0, 0.0])).r_dot[0] == pytest.approx(0.01)


def test_clear_with_no_robot_io_says_so(router):
    code, text = clear_cli(router, "--wait-s", "0.5")
    assert code == 2 and "no robot_io answers" in text
