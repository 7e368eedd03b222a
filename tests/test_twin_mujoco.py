"""The MuJoCo twin (services/robot_io/twin_mujoco): hand-checkable behaviour, its statics against the independent
elastica (tests/elastica.py), the parameter mapping, determinism and divergence as a fault."""

from __future__ import annotations

import numpy as np
import pytest

from services.core.kinematics import x_axis
from services.robot_io.twin import DLOParams, resolve_one
from services.robot_io.twin_mujoco import MujocoTwinConfig, MujocoTwinRobot
from services.robot_io.twin_mujoco.model import cable_layout, cable_moduli, section_radii
from elastica import solve

STRAIGHT = DLOParams(length_m=0.6)  # no rest curvature, uniform stiffness


def twin(task: str = "2d", **config) -> MujocoTwinRobot:
    robot = MujocoTwinRobot(MujocoTwinConfig(task=task, **config))
    robot.connect()
    return robot


@pytest.mark.parametrize("task", ["2d", "3d"])
def test_a_straight_object_held_still_stays_straight_with_features_at_their_arc_length_spacing(task):
    robot = twin(task, dlo=STRAIGHT) if task == "2d" else twin(task, dlo=STRAIGHT, physics={"gravity_m_s2": 0.0})
    robot.hold(1.0)
    obs = robot.observe()
    start = robot.ends_pos[0]
    expected = start + np.outer(robot.feature_s_m, [1.0, 0.0, 0.0])
    assert np.abs(obs.features - expected).max() < 2e-4  # 0.2 mm: the welds' compliance
    assert obs.grip_error_m.max() < 1e-4


def test_a_hanging_object_sags_down_and_more_when_the_ends_come_closer():
    robot = twin("3d", dlo=STRAIGHT)
    height = robot.ends_pos[0, 2]
    at_start = robot.observe().features[:, 2]
    inwards = np.zeros(12)
    inwards[[0, 6]] = 0.05, -0.05
    for _ in range(10):
        robot.send_action(inwards)
    robot.hold(1.0)
    closer = robot.observe().features[:, 2]
    assert (at_start < height).all() and (closer < height).all()  # down, not up: gravity's sign
    assert height - closer.min() > 0.1  # 10 cm closer: a real sag
    assert closer.min() < at_start.min() - 0.05


@pytest.mark.parametrize("task, n", [("2d", 6), ("3d", 12)])
def test_the_ends_follow_the_commanded_velocities(task, n):
    robot = twin(task)
    r_dot = np.zeros(n)
    r_dot[0], r_dot[1] = 0.03, 0.02  # end 0: +x and +y (2D), +x and +y (3D)
    r_dot[n // 2 + 1] = -0.02  # end 1: -y
    start = robot.ends_pos
    for _ in range(10):
        assert not robot.send_action(r_dot).clipped
    moved = robot.ends_pos - start
    assert moved[0, :2] == pytest.approx([0.03, 0.02]) and moved[1, :2] == pytest.approx([0.0, -0.02])
    tips = np.array([robot.points_at(np.array([0.0]))[0], robot.points_at(np.array([robot.config.dlo.length_m]))[0]])
    assert np.linalg.norm(tips - robot.ends_pos, axis=1).max() < 1e-3  # the rod's ends are where the grippers are


def test_the_same_motion_gives_the_same_trajectory_bit_for_bit():
    r_dot = np.array([0.04, 0.01, 0.3, -0.03, 0.0, -0.2])

    def run(robot):
        trajectory = []
        for _ in range(15):
            robot.send_action(r_dot)
            trajectory.append(robot.get_state().features.copy())
        return np.array(trajectory)

    first = twin("2d", dlo=resolve_one("train-3"))
    reference = run(first)
    first.reset()
    again = run(first)
    other = run(twin("2d", dlo=resolve_one("train-3")))
    assert np.array_equal(reference, again) and np.array_equal(reference, other)
    assert np.abs(reference[-1] - reference[0]).max() > 0.01  # it moved


def test_the_parameters_map_to_the_cable_plugin_as_written_in_physics_md():
    dlo = DLOParams(diameter_m=0.008, bending_stiffness_nm2=0.011, stiffness_ratio=3.0, twist_ratio=0.77)
    e, g = cable_moduli(dlo)
    r = 0.004
    assert e * np.pi * r ** 4 / 4 == pytest.approx(0.011)  # EI(0) = E·I, I = πr⁴/4
    assert g * np.pi * r ** 4 / 2 == pytest.approx(0.77 * 0.011)  # GJ = G·J, J = πr⁴/2
    layout = cable_layout(dlo, 18)
    radii = section_radii(dlo, layout)
    # body k carries joint k-1's spring: E·π·r_k⁴/4 / h = EI(s_j)/h
    assert e * np.pi * radii[1:] ** 4 / 4 / layout.h_m == pytest.approx(layout.k_bend_nm_rad)
    assert layout.k_bend_nm_rad[-1] / layout.k_bend_nm_rad[0] == pytest.approx(3.0 ** (17 / 18))


def _centre_line_angle(robot: MujocoTwinRobot, a: int, b: int):
    s = np.linspace(0.0, robot.config.dlo.length_m, 200)
    pts = robot.points_at(s)
    angle = np.unwrap(np.arctan2(np.gradient(pts[:, b]), np.gradient(pts[:, a])))
    return lambda q: np.interp(q, s, angle)


def compare_with_elastica(robot: MujocoTwinRobot, plane: tuple[int, int], weight_n_m: float):
    dlo, (a, b) = robot.config.dlo, plane
    ends, quats = robot.ends_pos, robot.ends_quat
    end_angle = np.arctan2(x_axis(quats)[:, b], x_axis(quats)[:, a])
    eq = solve((ends[0, a], ends[0, b], end_angle[0]), (ends[1, a], ends[1, b], end_angle[1]), dlo.length_m,
               dlo.bending_stiffness_at, dlo.rest_curvature_at, _centre_line_angle(robot, a, b), weight_n_m=weight_n_m)
    assert eq.residual < 1e-9
    return np.linalg.norm(robot.observe().features[:, [a, b]] - eq.at(robot.feature_s_m), axis=1), eq.stable


def test_planar_statics_match_the_elastica():
    dlo = DLOParams(length_m=0.6, rest_curvature_1_m=1.3, rest_curvature_end_1_m=-0.3, stiffness_ratio=2.0)
    robot = twin("2d", dlo=dlo)
    for _ in range(20):
        robot.send_action(np.array([0.03, 0.0, 0.2, -0.03, 0.01, -0.15]))
    robot.hold(3.0)
    errors, stable = compare_with_elastica(robot, (0, 1), 0.0)
    assert stable and errors.max() < 0.01 * dlo.length_m, errors


def test_hanging_statics_match_the_elastica():
    dlo = DLOParams(length_m=0.6, bending_stiffness_nm2=0.01, stiffness_ratio=2.0, mass_per_length_kg_m=0.05)
    robot = twin("3d", dlo=dlo)
    r_dot = np.zeros(12)
    r_dot[[0, 6]] = 0.05, -0.05
    r_dot[10] = 0.1  # end 1 pitches about y: the shape stays in the x-z plane
    for _ in range(20):
        robot.send_action(r_dot)
    robot.hold(3.0)
    errors, stable = compare_with_elastica(robot, (0, 2), 0.05 * 9.81)
    assert stable and errors.max() < 0.01 * dlo.length_m, errors


def test_a_diverged_simulation_latches_a_fault_that_reset_clears(caplog, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    robot = twin("2d")
    heard = []
    robot.on_fault(heard.append)
    robot.data.qvel[:] = 1e11  # past MuJoCo's limit: it warns and resets the run itself
    applied = robot.send_action(np.array([0.01, 0, 0, 0, 0, 0]))
    assert "diverged" in robot.fault and heard == [robot.fault]
    assert any("MuJoCo: " in r.getMessage() and "QVEL" in r.getMessage() for r in caplog.records)
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()  # the warning went to the log, not to a file here
    assert not applied.r_dot.any() and any("undone" in r for r in applied.reasons)
    refused = robot.send_action(np.array([0.01, 0, 0, 0, 0, 0]))
    assert not refused.r_dot.any() and "fault latched" in refused.reasons[0]
    state = robot.reset()
    assert robot.fault == "" and heard[-1] == ""
    assert np.allclose(state.features[:, 1], 0.0, atol=1e-6)
