"""The stand-in's pure parts: UR5e kinematics, the arm model's motion and stops, the control script's register
handshake and the RTDE package formats, against hand-worked cases."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from services.ur_sim import rtde
from services.ur_sim.arm import SAFETY_NORMAL, SAFETY_PROTECTIVE_STOP, ArmModel
from services.ur_sim.config import HOME_Q_RAD, SafetyPlane, UrSimConfig
from services.ur_sim.kinematics import MODELS, forward, inverse, jacobian
from services.ur_sim.script import DONE, READY, ControlScript

UR5E = MODELS["UR5e"]
DT = 0.002


def test_forward_kinematics_at_home_is_the_dh_sum():
    pose = forward(UR5E, np.array(HOME_Q_RAD))
    # shoulder -90°, elbow +90°: the upper arm points up, the forearm back along -x, the wrist down
    np.testing.assert_allclose(pose[:3], [-(0.3922 + 0.0997), -0.1333, 0.1625 + 0.425 - 0.0996], atol=1e-12)


def test_jacobian_matches_finite_differences_of_the_position():
    q = np.array([0.3, -1.2, 1.4, -1.6, -1.5, 0.4])
    jac = jacobian(UR5E, q)
    for i in range(6):
        dq = np.zeros(6)
        dq[i] = 1e-7
        np.testing.assert_allclose((forward(UR5E, q + dq)[:3] - forward(UR5E, q)[:3]) / 1e-7, jac[:3, i], atol=1e-5)


def test_inverse_kinematics_returns_to_the_pose_and_refuses_what_is_out_of_reach():
    q_true = np.array([0.2, -1.3, 1.5, -1.7, -1.6, 0.1])
    target = forward(UR5E, q_true)
    q = inverse(UR5E, target, np.array(HOME_Q_RAD))
    np.testing.assert_allclose(forward(UR5E, q), target, atol=1e-5)
    assert inverse(UR5E, np.array([1.2, 0.0, 0.3, np.pi, 0.0, 0.0]), np.array(HOME_Q_RAD)) is None  # 1.2 m > reach


def run(arm: ArmModel, seconds: float) -> None:
    for _ in range(round(seconds / DT)):
        arm.step(DT)


def test_speedl_ramps_with_its_acceleration_then_holds_the_speed():
    arm = ArmModel(UrSimConfig())
    x0 = arm.tcp_pose[0]
    arm.speedl(np.array([0.05, 0, 0, 0, 0, 0]), 0.5)
    run(arm, 0.05)
    assert arm.tcp_speed_m_s == pytest.approx(0.025, abs=1e-9)  # 0.5 m/s² × 0.05 s
    run(arm, 0.95)
    # 0.1 s of ramp covers half of what full speed would: 0.05 × 1.0 − 0.05 × 0.1 / 2
    assert arm.tcp_pose[0] - x0 == pytest.approx(0.0475, abs=1e-5)
    arm.stopl(5.0)
    run(arm, 0.01)
    assert arm.tcp_speed_m_s == 0.0


def test_crossing_the_floor_plane_is_a_protective_stop_where_it_happened():
    cfg = UrSimConfig(safety_planes=[SafetyPlane(name="table", offset_m=0.45)])
    arm = ArmModel(cfg)  # TCP at z = 0.4879
    arm.speedl(np.array([0, 0, -0.1, 0, 0, 0]), 1.0)
    run(arm, 1.0)
    assert arm.safety_mode == SAFETY_PROTECTIVE_STOP and "table" in arm.stop_reason
    assert arm.tcp_pose[2] >= 0.45 and arm.tcp_speed_m_s == 0.0
    arm.speedl(np.array([0, 0, 0.1, 0, 0, 0]), 1.0)  # nothing moves a stopped arm
    run(arm, 0.1)
    assert arm.tcp_speed_m_s == 0.0


def test_the_tool_speed_limit_and_a_joint_limit_stop_the_arm():
    fast = ArmModel(UrSimConfig(tool_speed_limit_m_s=0.2))
    fast.speedl(np.array([0.3, 0, 0, 0, 0, 0]), 3.0)
    run(fast, 0.2)
    assert fast.safety_mode == SAFETY_PROTECTIVE_STOP and "tool speed" in fast.stop_reason
    limited = ArmModel(UrSimConfig(joint_min_rad=[-7, -7, -7, -7, -7, -0.05], joint_max_rad=[7, 7, 7, 7, 7, 0.05]))
    limited.speedl(np.array([0, 0, 0, 0, 0, 0.5]), 2.0)  # the tool points down: turning about z turns wrist 3
    run(limited, 0.5)
    assert limited.safety_mode == SAFETY_PROTECTIVE_STOP and "joint 5 position" in limited.stop_reason
    assert abs(limited.q[5]) <= 0.05


def test_an_unlock_is_refused_within_five_seconds_of_the_stop():
    arm = ArmModel(UrSimConfig())
    arm.protective_stop("test")
    run(arm, 4.9)
    assert "5s after occurrence" in arm.unlock_protective_stop() and arm.safety_mode == SAFETY_PROTECTIVE_STOP
    run(arm, 0.2)
    assert arm.unlock_protective_stop() == "" and arm.safety_mode == SAFETY_NORMAL


def test_pose_within_safety_limits():
    arm = ArmModel(UrSimConfig(joint_min_rad=[-0.1, -7, -7, -7, -7, -7]))
    assert arm.pose_within_safety_limits(arm.tcp_pose)
    assert not arm.pose_within_safety_limits(arm.tcp_pose - [0, 0, 0.6, 0, 0, 0])  # below the floor
    turned = forward(UR5E, np.array(HOME_Q_RAD) + [-0.5, 0, 0, 0, 0, 0])  # needs joint 0 at -0.5 < -0.1
    assert not arm.pose_within_safety_limits(turned)


def test_the_script_handshake_ready_command_done_clear():
    arm, script = ArmModel(UrSimConfig()), ControlScript()
    in_int, in_double = [0] * 48, [0.0] * 48
    script.start(0, 0.0)
    assert script.out_int[0] == READY
    in_int[0], in_double[:6] = 36, list(arm.tcp_pose)  # isPoseWithinSafetyLimits
    script.cycle(arm, in_int, in_double, 0.002, 10.0)
    assert script.out_int[0] == DONE and script.out_int[1] == 1
    script.cycle(arm, in_int, in_double, 0.004, 10.0)  # not run twice while the client has not cleared
    assert script.out_int[0] == DONE
    in_int[0] = 0
    script.cycle(arm, in_int, in_double, 0.006, 10.0)
    assert script.out_int[0] == READY
    in_int[0], in_double[:8] = 10, [0.01, 0, 0, 0, 0, 0, 1.0, 0.0]  # speedL: realtime, stays ready
    script.cycle(arm, in_int, in_double, 0.008, 10.0)
    assert script.out_int[0] == READY and arm.target_twist[0] == 0.01
    in_int[0] = 255
    script.cycle(arm, in_int, in_double, 0.010, 10.0)
    assert not script.running and arm.target_twist[0] == 0.0


def test_the_watchdog_stops_the_program_one_period_after_the_last_write():
    arm, script = ArmModel(UrSimConfig()), ControlScript()
    in_int, in_double = [0] * 48, [0.0] * 48
    script.start(24, 0.0)  # the upper register range: everything shifted by 24
    in_int[24], in_double[24] = 35, 10.0  # setWatchdog(10 Hz)
    script.cycle(arm, in_int, in_double, 0.0, 10.0)
    assert script.watchdog_hz == 10.0 and script.out_int[24] == DONE
    script.feed(0.05)
    script.cycle(arm, in_int, in_double, 0.149, 10.0)
    assert script.running
    script.cycle(arm, in_int, in_double, 0.151, 10.0)
    assert not script.running and "watchdog" in script.stop_reason


def test_rtde_recipes_pack_and_unpack():
    out = rtde.parse_output_setup(struct.pack(">d", 500.0) + b"timestamp,actual_TCP_pose,runtime_state", 1)
    assert out.types == ("DOUBLE", "VECTOR6D", "UINT32") and out.frequency_hz == 500.0
    data = rtde.pack_outputs(out, {"timestamp": 1.5, "actual_TCP_pose": (1, 2, 3, 4, 5, 6), "runtime_state": 2})
    assert struct.unpack(">HBBd6dI", data) == (len(data), ord("U"), 1, 1.5, 1, 2, 3, 4, 5, 6, 2)
    unknown = rtde.parse_output_setup(struct.pack(">d", 500.0) + b"timestamp,no_such_thing", 1)
    assert not unknown.valid and unknown.types_payload() == b"\x00DOUBLE,NOT_FOUND"
    inputs = rtde.parse_input_setup(b"input_int_register_0,input_double_register_0", 3, in_use=set())
    assert rtde.unpack_inputs(inputs, struct.pack(">Bid", 3, 10, 0.25)) == {
        "input_int_register_0": 10, "input_double_register_0": 0.25}
    taken = rtde.parse_input_setup(b"input_int_register_0", 1, in_use={"input_int_register_0"})
    assert taken.types == ("IN_USE",) and not taken.valid
    buffer = bytearray(rtde.package(ord("V"), b"\x00\x02") + rtde.package(ord("S"))[:2])
    assert rtde.split_packages(buffer) == [(ord("V"), b"\x00\x02")] and len(buffer) == 2


@pytest.mark.parametrize("task", ["real2d", "2d", "3d"])
def test_the_stand_in_rig_holds_the_twins_ends_at_its_start(task):
    from schemas.tasks import task_spec
    from services.robot_io.ur5.frames import moving_ends, tcp_pose_to_end_pose
    from services.robot_io.ur5.stand_in_rig import TCP_FROM_END_ROTVEC, start_pose, table_file, twin_config
    from services.ur_sim.rig import stand_in

    twin = twin_config(task)
    pos, quat = start_pose(twin)
    table = table_file(task, twin)
    for arm, end in enumerate(moving_ends(task_spec(task))):
        config, tcp = stand_in(task, arm, twin)
        model = ArmModel(config)
        model.place(tcp)  # reachable, within the joint limits, above the table plane
        assert model.pose_within_safety_limits(model.tcp_pose)
        end_pos, end_quat = tcp_pose_to_end_pose(model.tcp_pose, table.arms[arm].base_from_table, TCP_FROM_END_ROTVEC)
        np.testing.assert_allclose(end_pos, pos[end], atol=1e-5)
        assert abs(abs(float(np.dot(end_quat, quat[end]))) - 1.0) < 1e-6
    assert [f.end for f in table.fixed_ends] == ([1] if task == "real2d" else [])
