"""The twin's camera and the vision pipeline against the twin's ground truth."""

from __future__ import annotations

import numpy as np
import pytest

from services.robot_io.twin import TwinConfig, TwinRobot, resolve_one
from services.vision.check import run_check
from services.vision.pipeline import VisionConfig, VisionPipeline
from services.robot_io.twin.camera import TwinCamera


def connected_twin(task: str):
    """A connected twin of the test object, disconnected afterwards (for fixtures: `yield from`)."""
    robot = TwinRobot(TwinConfig(task=task, dlo=resolve_one("test")))
    robot.connect()
    yield robot
    robot.disconnect()


@pytest.fixture
def twin2d():
    yield from connected_twin("2d")


@pytest.mark.parametrize("task, frames, mean_mm, p95_mm", [("2d", 10, 2.0, 5.0), ("3d", 6, 5.0, 10.0)])
def test_vision_meets_its_accuracy_targets_in_the_twin(task, frames, mean_mm, p95_mm):
    result = run_check(task, "test", None, frames, seed=1, progress=False)
    assert result["frames"] == frames and result["valid_frames"] == frames, result
    assert result["mean_error_mm"] <= mean_mm and result["p95_error_mm"] <= p95_mm, result


def test_the_camera_does_not_change_the_physics(twin2d):
    plain = TwinRobot(TwinConfig(task="2d", dlo=resolve_one("test")))
    plain.connect()
    try:
        camera = TwinCamera(twin2d)
        r_dot = np.array([0.03, 0.01, 0.3, -0.02, 0.0, -0.2])
        for _ in range(3):
            camera.render()
            twin2d.send_action(r_dot)
            plain.send_action(r_dot)
        np.testing.assert_array_equal(twin2d.get_state().features, plain.get_state().features)
    finally:
        plain.disconnect()


def test_the_camera_follows_a_reset(twin2d):
    camera = TwinCamera(twin2d)
    pipe = VisionPipeline(VisionConfig(task="2d"))
    camera.render()
    twin2d.reset()  # the twin rebuilds its world: markers, grippers and table are dressed again
    frame = camera.render()
    result = pipe.process(frame, twin2d.get_state().ends_pos)
    assert result.valid, result.reason
    assert np.abs(result.positions - twin2d.get_state().features).max() < 0.003
    assert frame.plane_z_m == pytest.approx(twin2d.config.dlo.diameter_m / 2)
