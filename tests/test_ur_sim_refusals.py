"""What the arm would refuse is refused before ur-rtde moves it: the UR5 backend asks the controller
(isPoseWithinSafetyLimits, through the installed ur-rtde, of a `dlo ur-sim` stand-in) about the pose its
command leads to, and a pose out of reach, beyond a joint limit or across a safety plane gets no speedL:
the command is zero, with the reason, and the stand-in's arm stays still."""

from __future__ import annotations

import time

import numpy as np
import pytest

from schemas.tasks import task_spec
from services.core.rig_limits import RigLimits
from services.robot_io.ur5.backend import UR5Robot
from services.robot_io.ur5.config import ArmFrame, FixedEnd, TableFile, UR5Config
from services.ur_sim.config import HOME_Q_RAD, SafetyPlane, UrSimConfig
from services.ur_sim.kinematics import MODELS, forward
from ur_sim_stand_in import StandIn

UR5E = MODELS["UR5e"]
STRETCHED_Q = [0.0, -0.3, 0.35, -1.62, -1.57, 0.0]  # the TCP 0.91 m out, a centimetre from the end of its reach


def case(name: str) -> tuple[UrSimConfig, np.ndarray, list[float]]:
    """(stand-in config, its start TCP pose, the command ṙ of real2d: vx, vy, wz in the table = base frame)."""
    home = forward(UR5E, np.array(HOME_Q_RAD))
    if name == "out of reach":
        tcp = forward(UR5E, np.array(STRETCHED_Q))
        tcp[0] -= 0.01
        return UrSimConfig(), tcp, [-0.05, 0.0, 0.0]  # outward
    if name == "joint limit":
        q5 = HOME_Q_RAD[5]
        cfg = UrSimConfig(joint_min_rad=[-7, -7, -7, -7, -7, q5 - 0.02], joint_max_rad=[7, 7, 7, 7, 7, q5 + 0.5])
        # the tool points down: turning it about +z turns wrist 3 back, 0.045 rad in 0.3 s at the 0.15 rad/s the
        # acceleration limit lets through in the first cycle
        return cfg, home, [0.0, 0.0, 0.5]
    wall = SafetyPlane(name="wall", normal=[1.0, 0.0, 0.0], offset_m=float(home[0]) - 0.01)
    return UrSimConfig(safety_planes=[SafetyPlane(name="floor"), wall]), home, [-0.05, 0.0, 0.0]  # into the wall


@pytest.mark.parametrize("name", ["out of reach", "joint limit", "safety plane"])
def test_what_the_arm_would_refuse_is_not_sent(tmp_path, name):
    cfg, tcp, r_dot = case(name)
    (tmp_path / "sim.json").write_text(cfg.model_dump_json())
    sim = StandIn("--config", str(tmp_path / "sim.json"), "--tcp-pose", *map(str, tcp))
    robot = None
    try:
        start = sim.status()["tcp_pose"]
        np.testing.assert_allclose(start, tcp, atol=1e-5)
        fixed = FixedEnd(end=1, pos_m=[float(tcp[0]) + 0.25, float(tcp[1]), float(tcp[2])])
        config = UR5Config(hosts=[sim.host], table=TableFile(arms=[ArmFrame()], fixed_ends=[fixed]),
                           limits=RigLimits(workspace_min_m=(-1.2, -1.2, 0.0), workspace_max_m=(1.2, 1.2, 1.0)))
        robot = UR5Robot(config, task_spec("real2d"))
        robot.connect()
        for _ in range(3):
            applied = robot.send_action(np.array(r_dot), 0.1)
            assert not np.any(applied.r_dot), applied
            assert any("outside the robot's safety limits" in r for r in applied.reasons), applied.reasons
            time.sleep(0.1)
        status = sim.status()
        assert not status["moving"] and status["started_moving_mono_s"] is None  # it never moved
        assert status["safety_mode"] == "NORMAL" and status["program_running"] and not robot.fault
        np.testing.assert_allclose(status["tcp_pose"], start, atol=1e-9)
        # the same command turned back is fine: the refusal is about where this one leads
        applied = robot.send_action(-np.array(r_dot), 0.1)
        assert np.any(applied.r_dot) and not any("safety limits" in r for r in applied.reasons), applied
    finally:
        if robot is not None:
            robot.disconnect()
        sim.close()
