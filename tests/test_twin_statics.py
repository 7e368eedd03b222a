"""The twin's statics against an independent planar elastica in NumPy (tests/elastica.py).

Tolerance: every feature within 1 % of the object's length of the continuum equilibrium. The chain's
18 joints put the features 0.4 % of L off (2.4 mm at 0.6 m, 4 mm at 1.0 m); the error falls as h²
with the joint spacing h (0.6 mm with 36 joints in 2D), so it is discretisation, not dynamics.
"""

from __future__ import annotations

import numpy as np
import pytest

from services.core.kinematics import x_axis
from services.robot_io.twin import DLOParams, TwinConfig, TwinRobot
from elastica import solve

TOLERANCE_OF_LENGTH = 0.01


def settled_twin(task: str, dlo: DLOParams, r_dot: np.ndarray, steps: int) -> TwinRobot:
    robot = TwinRobot(TwinConfig(task=task, dlo=dlo))
    robot.connect()
    for _ in range(steps):
        assert not robot.send_action(r_dot).clipped
    robot.hold(3.0)
    return robot


def compare(robot: TwinRobot, plane: tuple[int, int], weight_n_m: float) -> tuple[np.ndarray, bool]:
    """Feature errors (m) of the twin against the elastica between the same clamps; and its stability."""
    dlo = robot.config.dlo
    a, b = plane
    ends, quats = robot.ends_pos, robot.ends_quat
    end_angle = np.arctan2(x_axis(quats)[:, b], x_axis(quats)[:, a])
    _, link_quat = robot.chain.link_frames()
    tangent = x_axis(link_quat)
    link_angle = np.unwrap(np.arctan2(tangent[:, b], tangent[:, a]))  # seeds the branch, nothing more
    eq = solve((ends[0, a], ends[0, b], end_angle[0]), (ends[1, a], ends[1, b], end_angle[1]), dlo.length_m,
               dlo.bending_stiffness_at, dlo.rest_curvature_at,
               lambda s: np.interp(s, robot.chain.link_center, link_angle), weight_n_m=weight_n_m)
    assert eq.residual < 1e-9
    twin = robot.observe().features[:, [a, b]]
    robot.disconnect()
    return np.linalg.norm(twin - eq.at(robot.feature_s_m), axis=1), eq.stable


def test_planar_rod_with_rest_curvature_and_stiffness_gradient_matches_elastica():
    dlo = DLOParams(length_m=0.6, rest_curvature_1_m=1.3, rest_curvature_end_1_m=-0.3, stiffness_ratio=2.0)
    robot = settled_twin("2d", dlo, np.array([0.03, 0.0, 0.2, -0.03, 0.01, -0.15]), 20)
    errors, stable = compare(robot, (0, 1), 0.0)
    assert stable
    assert errors.max() < TOLERANCE_OF_LENGTH * dlo.length_m, errors


@pytest.mark.parametrize("length_m, ei, ratio, mu", [(0.6, 0.01, 2.0, 0.05), (1.0, 0.01, 0.5, 0.08)])
def test_hanging_rod_matches_elastica_under_gravity(length_m, ei, ratio, mu):
    dlo = DLOParams(length_m=length_m, bending_stiffness_nm2=ei, stiffness_ratio=ratio, mass_per_length_kg_m=mu)
    r_dot = np.zeros(12)
    r_dot[[0, 6]] = 0.05, -0.05  # ends towards each other
    r_dot[10] = 0.1  # end 1 pitches about y: the shape stays in the x-z plane
    robot = settled_twin("3d", dlo, r_dot, 20)
    sag = robot.ends_pos[0, 2] - robot.observe().features[:, 2].min()
    errors, stable = compare(robot, (0, 2), mu * 9.81)
    assert stable and sag > 0.1 * length_m  # a real sag, not a straight rod
    assert errors.max() < TOLERANCE_OF_LENGTH * length_m, errors
