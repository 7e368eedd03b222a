"""`dlo physics-gap`: its measures on hand-worked cases, and the same end trajectory reaching both engines."""

from __future__ import annotations

import json

import numpy as np
from click.testing import CliRunner

from services.cli import main
from services.experiment.physics_gap import end_trajectory, feature_distances, moving, relative_errors
from services.robot_io.twin import resolve_one


def test_the_measures_on_hand_worked_cases():
    xa = np.zeros((2, 3, 2))
    xb = np.zeros((2, 3, 2))
    xb[1, :, 0] = [0.003, 0.004, 0.0]
    assert np.allclose(feature_distances(xa, xb), [[0, 0, 0], [0.003, 0.004, 0.0]])
    actual = np.zeros((1, 2, 2))
    actual[0, 0] = [0.03, 0.04]  # ‖actual‖ = 0.05
    predicted = actual.copy()
    predicted[0, 1] = [0.0, 0.01]  # off by 0.01
    assert np.allclose(relative_errors(predicted, actual), [0.2])
    assert moving(actual).tolist() == [True] and moving(actual * 0.01).tolist() == [False]


def test_the_end_trajectory_is_the_same_for_the_same_seed_and_within_the_rig():
    dlo = resolve_one("test")
    a, b = end_trajectory("3d", dlo, 30, seed=4), end_trajectory("3d", dlo, 30, seed=4)
    assert np.array_equal(a, b) and a.shape == (30, 12) and np.abs(a).max() > 0
    assert not np.array_equal(a, end_trajectory("3d", dlo, 30, seed=5))


def test_physics_gap_drives_both_engines_with_the_same_ends_and_reports(tmp_path):
    out = tmp_path / "gap"
    result = CliRunner().invoke(main, ["physics-gap", "--task", "2d", "--dlo", "train-2", "--seconds", "3",
                                       "--out", str(out)])
    assert result.exit_code == 0, result.output
    report = json.loads((out / "gap.json").read_text())
    s = report["summary"]
    assert s["ends_identical"] and s["steps"] == 30 and len(report["series"]["feature_mean_mm"]) == 31
    assert s["feature_distance_mm"]["at_start_mean"] < 0.5  # both start straight between the same grippers
    assert 0 < s["feature_distance_mm"]["max"] < 50  # not the same engine, but the same object
    assert s["offline_model"]["relative_error"]["mujoco"]["steps"] > 0
    assert (out / "gap.png").stat().st_size > 0 and "physics-gap" in (out / "gap.md").read_text()
