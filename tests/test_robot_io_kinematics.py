"""Pose arithmetic and the random-motion region, against hand-worked cases."""

from __future__ import annotations

import numpy as np
import pytest

from schemas.tasks import task_spec
from services.core.kinematics import (cross3, end_twists, integrate_pose, quat_from_rotvec, quat_from_yaw,
                                          quat_multiply, rotvec_from_quat, task_vector, x_axis, yaw_from_quat)
from services.robot_io.motion import MotionConfig, RandomMotion, acceptable, region_violation


def test_task_vectors_map_to_end_twists_and_back():
    real2d = task_spec("real2d")
    tw = end_twists(real2d, np.array([0.1, -0.2, 0.3]))
    assert tw[0].tolist() == [0.1, -0.2, 0.0, 0.0, 0.0, 0.3] and not tw[1].any()
    assert task_vector(real2d, tw).tolist() == [0.1, -0.2, 0.3]
    r = np.arange(12.0)
    assert task_vector(task_spec("3d"), end_twists(task_spec("3d"), r)).tolist() == r.tolist()
    with pytest.raises(ValueError):
        end_twists(real2d, np.zeros(6))


def test_quaternions():
    q = quat_from_yaw(np.pi / 2)
    assert x_axis(q) == pytest.approx([0.0, 1.0, 0.0])
    assert yaw_from_quat(quat_multiply(quat_from_yaw(0.3), quat_from_yaw(0.4))) == pytest.approx(0.7)
    v = np.array([0.1, -0.4, 0.25])
    assert rotvec_from_quat(quat_from_rotvec(v)) == pytest.approx(v)
    assert rotvec_from_quat(-quat_from_rotvec(v)) == pytest.approx(v)  # q and -q: the same rotation
    assert quat_from_rotvec(np.zeros(3)) == pytest.approx([0, 0, 0, 1])


def test_integrating_a_constant_twist():
    pos, quat = integrate_pose(np.array([1.0, 2.0, 0.0]), quat_from_yaw(0.3), np.array([0.1, 0, 0, 0, 0, 0.5]), 0.2)
    assert pos == pytest.approx([1.02, 2.0, 0.0]) and yaw_from_quat(quat) == pytest.approx(0.4)
    # world-frame angular velocity: turning about world x tips a yawed frame's x axis out of the plane
    _, q = integrate_pose(np.zeros(3), quat_from_yaw(np.pi / 2), np.array([0, 0, 0, np.pi / 2, 0, 0]), 1.0)
    assert x_axis(q) == pytest.approx([0.0, 0.0, 1.0], abs=1e-12)


def test_the_motion_region():
    spec, cfg = task_spec("2d"), MotionConfig()
    ends, quats = np.array([[-0.25, 0, 0], [0.25, 0, 0.0]]), np.array([[0, 0, 0, 1.0]] * 2)
    v = region_violation(spec, ends, quats, 1.0, cfg)  # 0.5 m apart, tangents along the chord
    assert v == pytest.approx([0.25 - 0.5, 0.5 - 0.9, -1.3, -1.3])
    turned = np.array([quat_from_yaw(1.5), [0, 0, 0, 1.0]])
    assert region_violation(spec, ends, turned, 1.0, cfg)[2] == pytest.approx(0.2)
    # outside the region only motions that lead back in are acceptable
    assert not acceptable(spec, ends, turned, np.array([0, 0, 0.5, 0, 0, 0]), 0.1, 1.0, cfg)
    assert acceptable(spec, ends, turned, np.array([0, 0, -0.5, 0, 0, 0]), 0.1, 1.0, cfg)


def test_random_motion_holds_each_velocity_and_stays_in_bounds():
    spec = task_spec("2d")
    motion = RandomMotion(spec, 1.0, np.random.default_rng(0))
    ends, quats = np.array([[-0.3, 0, 0], [0.3, 0, 0.0]]), np.array([[0, 0, 0, 1.0]] * 2)
    draws = [motion.next(ends, quats) for _ in range(60)]
    changes = sum(not np.array_equal(a, b) for a, b in zip(draws, draws[1:]))
    assert 2 <= changes <= 12  # held 5 to 20 steps each
    assert np.abs(np.array(draws)[:, [0, 1, 3, 4]]).max() <= 0.05
    assert np.abs(np.array(draws)[:, [2, 5]]).max() <= 0.5
    before = motion.next(ends, quats)
    motion.reject()
    assert not np.array_equal(motion.next(ends, quats), before)


def test_cross3_is_np_cross_to_the_bit():
    rng = np.random.default_rng(3)
    a = rng.normal(size=(2000, 3)) * rng.uniform(1e-6, 10, size=(2000, 1))
    b = rng.normal(size=(2000, 3))
    assert all(np.array_equal(cross3(x, y), np.cross(x, y)) for x, y in zip(a, b))
    assert np.array_equal(cross3(np.array([1.0, 0, 0]), np.array([0, 1.0, 0])), [0, 0, 1.0])
