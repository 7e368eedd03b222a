"""Several cameras: views fused into one set of features, and calibrations of several cameras in one file."""

from __future__ import annotations

import numpy as np
import pytest

from services.vision.calibration import Calibration, load_calibration, save_camera
from services.vision.fusion import fuse_views
from services.vision.pipeline import Result


def view(positions, confidence, predicted, reason="") -> Result:
    return Result(np.asarray(positions, float), np.asarray(confidence, float), reason, 3, {"detect": 1.0},
                  np.asarray(predicted, bool))


def test_a_feature_seen_by_one_view_is_taken_from_it_and_one_seen_by_none_stays_predicted():
    front = view([[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [2.0, 0.0, 1.0]], [0.9, 0.5, 0.4], [False, True, True],
                 "partly occluded marker")
    side = view([[0.2, 0.0, 1.0], [1.1, 0.0, 1.0], [2.6, 0.0, 1.0]], [0.3, 0.8, 0.2], [False, False, True])
    fused = fuse_views([front, side])
    assert fused.valid and fused.predicted.tolist() == [False, False, True]
    # 0: both see it, weighted 0.9 : 0.3; 1: only the side sees it; 2: nobody, predictions weighted 0.4 : 0.2
    np.testing.assert_allclose(fused.positions[:, 0], [0.05, 1.1, 2.2])
    np.testing.assert_allclose(fused.confidence, [0.9, 0.8, 0.4])
    assert fused.reason == "partly occluded marker" and fused.ms == {"detect": 2.0}


def test_invalid_views_are_left_out_and_none_valid_is_invalid():
    ok = view([[0.0, 0.0, 1.0]], [0.9], [False])
    bad = Result(None, None, "too little in view to track", 1, {})
    fused = fuse_views([bad, ok])
    assert fused.valid and fused.positions.tolist() == [[0.0, 0.0, 1.0]]
    none = fuse_views([bad, bad])
    assert not none.valid and "too little in view" in none.reason


def calib(x: float) -> Calibration:
    pose = np.eye(4)
    pose[0, 3] = x
    return Calibration(width=640, height=480, K=np.eye(3).tolist(), world_from_camera=pose.tolist())


def test_several_cameras_share_one_file(tmp_path):
    path = tmp_path / "rig.json"
    save_camera(path, "front", calib(1.0))
    assert sorted(save_camera(path, "side", calib(2.0)).cameras) == ["front", "side"]
    save_camera(path, "front", calib(3.0))  # recalibrating one camera keeps the other
    assert load_calibration(path, "front").world_from_camera[0][3] == 3.0
    assert load_calibration(path, "side").world_from_camera[0][3] == 2.0
    with pytest.raises(ValueError, match="say which with --camera"):
        load_calibration(path)
    with pytest.raises(ValueError, match="no camera 'top'"):
        load_calibration(path, "top")
    single = tmp_path / "calib.json"
    calib(4.0).save(single)
    assert load_calibration(single).world_from_camera[0][3] == 4.0  # a file of one camera loads as before
    with pytest.raises(ValueError, match="without a name"):
        save_camera(single, "front", calib(1.0))
