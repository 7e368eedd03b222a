"""Several cameras: views fused into one set of features, frames of one instant grouped, and calibrations of
several cameras in one file."""

from __future__ import annotations

import numpy as np
import pytest

from schemas.messages import CameraFrame
from services.vision.calibration import Calibration, load_calibration, save_camera
from services.vision.frame_sets import FrameSets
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


def frame_of(camera: str, t_ms: float, seq: int = 0) -> CameraFrame:
    return CameraFrame(seq=seq, camera=camera, width=4, height=4, encoding="png", data_b64="", intrinsics=np.eye(3).tolist(),
                       world_from_camera=np.eye(4).tolist(), capture_ns=int(t_ms * 1e6))


def test_frames_of_two_cameras_go_out_together_once_both_have_one_of_the_same_instant():
    sets = FrameSets(cameras=2, within_s=0.05, give_up_s=0.5)
    assert sets.add(frame_of("side", 0.0)) and sets.wait(0.0) is None  # one camera alone waits for the other
    assert sets.add(frame_of("front", 20.0))  # within 50 ms: the instant is complete
    got = sets.wait(0.0)
    assert [f.camera for f in got.frames] == ["front", "side"] and got.missing == []
    assert sets.wait(0.0) is None  # handed out once
    sets.add(frame_of("front", 100.0))
    sets.add(frame_of("side", 180.0))  # 80 ms apart: not one instant; the side frame waits for its own front one
    assert sets.wait(0.0) is None
    sets.add(frame_of("front", 200.0, seq=2))
    assert [(f.camera, f.seq) for f in sets.wait(0.0).frames] == [("front", 2), ("side", 0)]
    assert not sets.add(frame_of("top", 210.0)) and sets.ignored == {"top": 1}  # a third camera is not taken


def test_a_camera_that_stops_sending_is_left_out_after_the_others_waited_and_named():
    sets = FrameSets(cameras=2, within_s=0.05, give_up_s=0.5)
    sets.add(frame_of("front", 0.0))
    sets.add(frame_of("side", 0.0))
    assert sets.wait(0.0) is not None
    for k in range(1, 7):  # the side camera died: front frames every 100 ms
        sets.add(frame_of("front", 100.0 * k, seq=k))
        got = sets.wait(0.0)
        assert (got is None) == (k < 6), k  # waited from 100 ms to 600 ms: more than 0.5 s
    assert [f.seq for f in got.frames] == [6] and got.missing == [
        "no frame of camera side within 50 ms of the others' for 500 ms"]
    never = FrameSets(cameras=2, give_up_s=0.5)
    never.add(frame_of("front", 0.0))
    never.add(frame_of("front", 600.0))
    assert never.wait(0.0).missing == ["only 1 of 2 cameras send frames (front)"]


def test_named_camera_only_and_one_camera_answers_every_frame():
    sets = FrameSets(cameras=1, names=("side",))
    assert not sets.add(frame_of("front", 0.0))
    assert sets.add(frame_of("side", 0.0)) and sets.wait(0.0).frames[0].camera == "side"
    sets.add(frame_of("side", 100.0, seq=1))
    sets.add(frame_of("side", 200.0, seq=2))  # the loop was slow: the newest instant only, never a queue
    assert [f.seq for f in sets.wait(0.0).frames] == [2]
