"""The UR5 frame mapping and the acceleration limit, against hand-worked cases."""

from __future__ import annotations

import numpy as np
import pytest

from schemas.tasks import SPATIAL, TaskSpec, task_spec
from services.core.kinematics import end_twists
from services.robot_io.ur5.frames import (
    end_pose_to_tcp_pose,
    matrix_to_rotvec,
    moving_ends,
    predict_tcp_pose,
    rotvec_to_matrix,
    table_frame_from_points,
    tcp_pose_to_end_pose,
    twist_base_to_table,
    twist_table_to_base,
)
from services.robot_io.ur5.limits import limit_acceleration

# the table turned 90° about the base's z and offset: table x = base y, table y = base -x
TURNED = [0.5, -0.2, 0.1, 0.0, 0.0, np.pi / 2]
# an arm hung from the ceiling: base z points down into the table, table y = base -y
CEILING = [0.3, 0.0, 1.2, np.pi, 0.0, 0.0]


def rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


@pytest.mark.parametrize("rotvec", [[0, 0, 0], [0.3, -0.2, 0.1], [np.pi, 0, 0], [0, np.pi - 1e-7, 0],
                                    [1.0, 1.0, 1.0], [-2.0, 0.5, 1.5]])
def test_rotation_vector_round_trip(rotvec):
    r = rotvec_to_matrix(rotvec)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(rotvec_to_matrix(matrix_to_rotvec(r)), r, atol=1e-9)


def test_rotation_vector_is_axis_times_angle():
    np.testing.assert_allclose(rotvec_to_matrix([0, 0, np.pi / 2]), rz(np.pi / 2), atol=1e-12)
    np.testing.assert_allclose(matrix_to_rotvec(rz(0.7)), [0, 0, 0.7], atol=1e-12)


def test_planar_twist_on_a_turned_and_offset_table():
    # real2d ṙ = (vx, vy, wz) of end 0 in the table frame
    twist = end_twists(task_spec("real2d"), np.array([0.02, -0.01, 0.1]))[0]
    xd = twist_table_to_base(twist, TURNED)
    # table x → base y, table y → base -x: (0.02, -0.01) → (0.01, 0.02); z axes agree
    np.testing.assert_allclose(xd, [0.01, 0.02, 0.0, 0.0, 0.0, 0.1], atol=1e-12)
    # the offset never enters a twist
    np.testing.assert_allclose(twist_table_to_base(twist, [9.0, 9.0, 9.0, *TURNED[3:]]), xd, atol=1e-12)
    np.testing.assert_allclose(twist_base_to_table(xd, TURNED), twist, atol=1e-12)


def test_twist_from_a_ceiling_arm_flips_y_z_and_yaw():
    xd = twist_table_to_base([0.03, 0.02, 0.01, 0.0, 0.0, 0.2], CEILING)
    np.testing.assert_allclose(xd, [0.03, -0.02, -0.01, 0.0, 0.0, -0.2], atol=1e-12)


def test_tcp_pose_to_end_pose_hand_worked():
    # TCP straight down (π about base x) at base (0.5, 0.1, 0.15): 0.3 m along table x, 5 cm up
    pos, quat = tcp_pose_to_end_pose([0.5, 0.1, 0.15, np.pi, 0, 0], TURNED, [np.pi, 0, 0])
    np.testing.assert_allclose(pos, [0.3, 0.0, 0.05], atol=1e-12)
    # tool x along base x = table -y: the end is yawed by -90°
    np.testing.assert_allclose(quat, [0, 0, -np.sin(np.pi / 4), np.cos(np.pi / 4)], atol=1e-12)


@pytest.mark.parametrize("frame", [TURNED, CEILING, [0.1, 0.2, 0.3, 0.4, -0.5, 0.6]])
def test_tcp_pose_round_trip(frame):
    rng = np.random.default_rng(3)
    for _ in range(20):
        pos = rng.uniform(-0.5, 0.5, 3)
        quat = rng.normal(size=4)
        quat /= np.linalg.norm(quat)
        tcp = end_pose_to_tcp_pose(pos, quat, frame, [np.pi, 0, 0])
        back_pos, back_quat = tcp_pose_to_end_pose(tcp, frame, [np.pi, 0, 0])
        np.testing.assert_allclose(back_pos, pos, atol=1e-12)
        assert abs(abs(back_quat @ quat) - 1.0) < 1e-12  # q and -q are the same rotation
        again = end_pose_to_tcp_pose(back_pos, back_quat, frame, [np.pi, 0, 0])
        np.testing.assert_allclose(rotvec_to_matrix(again[3:]), rotvec_to_matrix(tcp[3:]), atol=1e-9)


def test_table_frame_from_three_touched_points():
    # origin, a point 0.3 m along table +x (= base +y), a point on the table's +y side (= base -x)
    pose = table_frame_from_points([0.5, -0.2, 0.1], [0.5, 0.1, 0.1], [0.2, 0.0, 0.1])
    np.testing.assert_allclose(pose, TURNED, atol=1e-12)
    # a slightly sloped third point only tilts z, x stays on the touched axis
    pose = table_frame_from_points([0, 0, 0], [0.4, 0, 0], [0.1, 0.3, 0.003])
    r = rotvec_to_matrix(pose[3:])
    np.testing.assert_allclose(r[:, 0], [1, 0, 0], atol=1e-12)
    assert r[2, 2] > 0.999


def test_table_frame_rejects_bad_points():
    with pytest.raises(ValueError, match="nearly on one line"):
        table_frame_from_points([0, 0, 0], [0.3, 0, 0], [0.6, 0.01, 0])
    with pytest.raises(ValueError, match="at least"):
        table_frame_from_points([0, 0, 0], [0.01, 0, 0], [0, 0.3, 0])


def test_predict_tcp_pose_turns_about_the_tcp():
    pose = predict_tcp_pose([0.4, 0.0, 0.2, 0, 0, 0.1], [0.1, 0, -0.02, 0, 0, 1.0], 0.5)
    np.testing.assert_allclose(pose, [0.45, 0.0, 0.19, 0, 0, 0.6], atol=1e-12)


def test_moving_ends_single_and_two_arm():
    assert moving_ends(task_spec("real2d")) == [0]
    assert moving_ends(task_spec("2d")) == [0, 1]
    assert moving_ends(TaskSpec(name="3d", l=3, end_axes=((), SPATIAL), summary="one 6-DoF arm on end 1")) == [1]


def test_acceleration_limit_speeds_up_slowly_and_stops_at_once():
    task = task_spec("real2d")  # vx, vy (linear), wz (angular)
    out, why = limit_acceleration(task, np.array([0.1, -0.1, 1.0]), np.zeros(3), 0.5, 2.0, 0.1)
    np.testing.assert_allclose(out, [0.05, -0.05, 0.2])
    assert len(why) == 3 and "acceleration limit" in why[0]
    # braking to zero, or part way, is never limited
    out, why = limit_acceleration(task, np.array([0.0, -0.02, 0.0]), np.array([0.08, -0.08, 0.9]), 0.5, 2.0, 0.1)
    np.testing.assert_allclose(out, [0.0, -0.02, 0.0])
    assert why == []
    # a reversal brakes through zero and then accelerates by one step
    out, _ = limit_acceleration(task, np.array([-0.1, 0.1, 0.0]), np.array([0.05, -0.05, 0.0]), 0.5, 2.0, 0.1)
    np.testing.assert_allclose(out, [-0.05, 0.05, 0.0])
