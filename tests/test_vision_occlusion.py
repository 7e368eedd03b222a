"""Every feature through occlusion: the pure steps on hand-worked cases, then drawn and rendered frames with
a marker hidden by the object itself, by a gripper, merged with its neighbour and out of view."""

from __future__ import annotations

import numpy as np
import pybullet as pb
import pytest

from services.vision.check import run_check
from services.core.frames import Frame, decode_frame
from services.vision.occlusion import (PARTIAL, WHOLE, Observations, assign_blobs, clamp_to_ball, fill_hidden,
                                       limit_links, track_through_occlusion)
from services.vision.pipeline import VisionConfig, VisionPipeline
from services.robot_io.twin.camera import TwinCamera
from tests.test_vision_detect import PLANE_Z_M, RADIUS_M, arc_points, camera, draw_markers, ends_of
from tests.test_vision_twin import twin2d  # noqa: F401 - the fixture


def test_a_merged_blob_takes_two_features_and_a_far_blob_none():
    predicted = np.array([[0.0, 0.0], [0.1, 0.0], [0.2, 0.0], [0.3, 0.0]])
    blobs = np.array([[0.005, 0.0], [0.15, 0.0], [0.9, 0.9]])  # feature 0; features 1+2 merged; a red thing far off
    owner = assign_blobs(predicted, blobs, np.array([1, 2, 1]), gate_m=0.06)
    assert owner.tolist() == [0, 1, 1, -1]  # feature 3 has nothing within 6 cm


def test_hidden_features_move_with_the_correction_of_their_neighbours():
    predicted = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0], [4.0, 0.0]])
    measured = predicted + np.array([[0.0, 0.1], [0, 0], [0, 0], [0.0, 0.4], [0, 0]])
    seen = np.array([True, False, False, True, False])
    out = fill_hidden(predicted, measured, seen)
    # corrections 0.1 at feature 0 and 0.4 at feature 3: 0.2 and 0.3 between, 0.4 beyond the last one seen
    np.testing.assert_allclose(out[:, 1], [0.1, 0.2, 0.3, 0.4, 0.4])
    np.testing.assert_allclose(out[:, 0], predicted[:, 0])
    np.testing.assert_allclose(fill_hidden(predicted, measured, np.zeros(5, bool)), predicted)


def test_links_are_shortened_by_their_movable_ends_only():
    # a hidden middle feature predicted off to the side, its links stretched to 1.28: back to links of 1
    x = np.array([[0.0, 0.0], [0.8, 1.0], [1.6, 0.0]])
    out = limit_links(x, np.array([1.0, 1.0]), movable=np.array([False, True, False]), iterations=50)
    np.testing.assert_allclose(out, [[0.0, 0.0], [0.8, 0.6], [1.6, 0.0]], atol=1e-3)
    both = limit_links(np.array([[0.0, 0.0], [3.0, 0.0]]), np.array([1.0]), movable=np.array([True, True]))
    np.testing.assert_allclose(both, [[1.0, 0.0], [2.0, 0.0]])  # half each
    short = np.array([[0.0, 0.0], [0.5, 0.0]])
    np.testing.assert_allclose(limit_links(short, np.array([1.0]), np.array([True, True])), short)  # never stretched


def test_points_are_clamped_into_their_ball():
    out = clamp_to_ball(np.array([[3.0, 4.0], [0.1, 0.0], [9.0, 9.0]]), np.zeros((3, 2)), np.array([1.0, 1.0, np.inf]))
    np.testing.assert_allclose(out, [[0.6, 0.8], [0.1, 0.0], [9.0, 9.0]])


def test_a_cut_marker_keeps_its_feature_near_what_is_seen_and_flags_it():
    truth = np.array([[0.0, 0.0], [0.1, 0.0], [0.2, 0.0]])
    predicted = truth + np.array([0.02, 0.0])  # the prediction is 2 cm off
    obs = Observations(positions=np.array([[0.0, 0.0], [0.104, 0.0], [0.2, 0.0]]), kind=np.array([WHOLE, PARTIAL, WHOLE]),
                       count=np.ones(3, int), slack_m=np.array([0.0, 0.005, 0.0]), confidence=np.array([1.0, 0.5, 1.0]))
    out = track_through_occlusion(predicted, obs, gate_m=0.04, longest_link_m=np.full(2, 0.11),
                                  predicted_age=np.array([0, 3, 0]))
    assert out.predicted.tolist() == [False, True, False]
    np.testing.assert_allclose(out.positions[[0, 2]], truth[[0, 2]])
    assert np.linalg.norm(out.positions[1] - truth[1]) <= 0.0041  # within the cut marker's slack of what is seen
    assert out.confidence[1] == pytest.approx(0.5 * 0.5 * 0.8 ** 3)  # blob 0.5 × predicted 0.5 × age decay


def frame(img: np.ndarray) -> Frame:
    return Frame(bgr=img, camera=camera(), plane_z_m=PLANE_Z_M)


def tracking(pts: np.ndarray, rng) -> VisionPipeline:
    pipe = VisionPipeline(VisionConfig(task="2d", marker_radius_m=RADIUS_M))
    first = pipe.process(frame(draw_markers(camera(), pts, rng)), ends_of(pts))
    assert first.valid and not first.predicted.any()
    return pipe


def test_merged_markers_still_give_every_feature():
    rng = np.random.default_rng(5)
    pts = arc_points()
    pipe = tracking(pts, rng)
    towards = (pts[4] + np.array([0.014, 0.0, 0.0]) - pts[5]) / 5
    merged = 0
    for k in range(1, 6):  # marker 5 slides onto marker 4 in five frames, until they are one blob
        moved = pts.copy()
        moved[5] = pts[5] + towards * k
        res = pipe.process(frame(draw_markers(camera(), moved, rng)), ends_of(moved))
        assert res.valid, res.reason
        err_mm = np.linalg.norm(res.positions - moved[:, :2], axis=1) * 1000
        if "merged markers" in res.reason:
            merged += 1
            assert res.predicted.tolist() == [False] * 4 + [True, True] + [False] * 2
            assert err_mm[res.predicted].max() <= RADIUS_M * 1000  # within one marker radius of the truth
            msg = res.message(seq=k)
            assert msg.valid and msg.predicted == res.predicted.tolist() and msg.confidence[4] < msg.confidence[0]
        assert err_mm[~res.predicted].max() < 1.5
    assert merged >= 1


def test_a_marker_out_of_view_is_predicted():
    rng = np.random.default_rng(6)
    cam = camera()
    pts = arc_points()
    pipe = tracking(pts, rng)
    for k in range(1, 4):  # the object slides left, 12 mm a frame
        moved = pts + np.array([-0.012 * k, 0.0, 0.0])
        left_edge = cam.project(moved)[0, 0]
        img = draw_markers(cam, moved, rng)
        img[:, : max(int(left_edge + 12), 0)] = 175  # what is left of feature 0's marker is out of the image
        res = pipe.process(frame(img), None)
        assert res.valid, res.reason
        assert res.predicted[0] and not res.predicted[1:].any()
        err_mm = np.linalg.norm(res.positions - moved[:, :2], axis=1) * 1000
        assert err_mm[0] < 3.0 and err_mm[1:].max() < 1.5, err_mm


def test_too_little_in_view_is_refused_not_guessed():
    rng = np.random.default_rng(7)
    pts = arc_points()
    pipe = tracking(pts, rng)
    res = pipe.process(frame(draw_markers(camera(), pts, rng, skip={0, 1, 2, 3, 4})), None)
    assert not res.valid and "too little in view" in res.reason


def test_a_gripper_hiding_a_marker_leaves_the_feature_predicted(twin2d):
    camera_ = TwinCamera(twin2d)
    pipe = VisionPipeline(VisionConfig(task="2d"))
    ends = twin2d.get_state().ends_pos
    assert pipe.process(decode_frame(camera_.frame_message(0)), ends).valid
    # a gripper-grey plate held just above feature 7, next to grasped end 1, hides its marker from the camera
    marker = twin2d.observe().features[7]
    cover = pb.createVisualShape(pb.GEOM_BOX, halfExtents=[0.02, 0.02, 0.002], rgbaColor=[0.55, 0.57, 0.6, 1],
                                 physicsClientId=twin2d.client)
    pb.createMultiBody(baseMass=0, baseVisualShapeIndex=cover, basePosition=(marker + [0, 0, 0.03]).tolist(),
                       physicsClientId=twin2d.client)
    for seq in (1, 2, 3):
        twin2d.send_action(np.array([0.0, 0.01, 0.0, 0.0, 0.01, 0.0]))  # a slow sideways move under the plate
        result = pipe.process(decode_frame(camera_.frame_message(seq)), twin2d.get_state().ends_pos)
        assert result.valid and "missing marker: found 7 of 8" in result.reason
        assert result.predicted.tolist() == [False] * 7 + [True]
        err_mm = np.linalg.norm(result.positions - twin2d.get_state().features, axis=1) * 1000
        assert err_mm[7] < 4.0 and err_mm[:7].max() < 3.0, err_mm
        assert result.confidence[7] == pytest.approx(0.5 * 0.85 ** (seq - 1))  # confidence falls while predicted


@pytest.fixture(scope="module")
def thick_3d() -> dict:
    # random object 9: 28 mm thick, its own cable hides parts of its markers once it swings toward the camera
    return run_check("3d", "test", 9, frames=14, seed=0, progress=False)


def test_the_object_hiding_its_own_markers_in_3d(thick_3d):
    result = thick_3d
    assert result["valid_frames"] == 14, result
    assert result["predicted_features"] > 0 and "partly occluded marker" in result["predicted_because"], result
    assert result["mean_error_mm"] <= 5.0 and result["predicted_max_error_mm"] <= 15.0, result


@pytest.mark.slow
def test_a_second_view_sees_what_the_object_hides_from_the_first(thick_3d):
    one = thick_3d
    two = run_check("3d", "test", 9, frames=14, seed=0, progress=False, cameras=2)
    assert two["cameras"] == 2 and two["valid_frames"] == 14, two
    assert two["predicted_features"] < one["predicted_features"], (one, two)
    assert two["mean_error_mm"] <= 5.0, two
