"""Calibration against the renderer's known camera: chessboard views -> intrinsics, a board on the table -> pose."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from services.vision.cli import calibrate

from services.vision.calib_views import (BOARD, SQUARE_M, TABLE_BOARD_ORIGIN_M, TABLE_SQUARE_M,
                                         render_calibration_views, write_views)
from services.vision.calibration import (Calibration, board_on_table, calibrate_intrinsics, pose_from_board,
                                         pose_from_points)
from services.core.camera import backproject_to_plane, look_at


@pytest.fixture(scope="module")
def views():
    return render_calibration_views(n_views=8, seed=0)


def test_chessboard_views_recover_the_renderers_intrinsics(views):
    K, dist, rms, used = calibrate_intrinsics(views.views, BOARD, SQUARE_M, fix_distortion=True)
    truth = views.camera.K
    assert used == 8 and rms < 0.3
    assert abs(K[0, 0] / truth[0, 0] - 1) < 0.003 and abs(K[1, 1] / truth[1, 1] - 1) < 0.003
    assert abs(K[0, 2] - truth[0, 2]) < 1.5 and abs(K[1, 2] - truth[1, 2]) < 1.5
    np.testing.assert_allclose(dist, 0, atol=1e-12)


def test_board_on_the_table_gives_the_camera_pose(views):
    K, dist, *_ = calibrate_intrinsics(views.views, BOARD, SQUARE_M, fix_distortion=True)
    pose, rms = pose_from_board(views.table_view, BOARD, TABLE_SQUARE_M, board_on_table(TABLE_BOARD_ORIGIN_M), K, dist)
    truth = views.camera.world_from_camera
    assert rms < 0.5
    assert np.linalg.norm(pose[:3, 3] - truth[:3, 3]) < 0.005
    angle = np.degrees(np.arccos(np.clip((np.trace(pose[:3, :3].T @ truth[:3, :3]) - 1) / 2, -1, 1)))
    assert angle < 0.2
    # what matters: pixels land on the table where they should (within 1.5 mm over the view)
    px = np.array([[100.0, 80.0], [540.0, 80.0], [320.0, 240.0], [100.0, 400.0], [540.0, 400.0]])
    est = Calibration(width=640, height=480, K=K.tolist(), world_from_camera=pose.tolist()).camera()
    err = np.linalg.norm(backproject_to_plane(est, px, 0.0) - backproject_to_plane(views.camera, px, 0.0), axis=1)
    assert err.max() < 0.0015, err


def test_pose_from_exact_points_is_exact():
    K = np.array([[600.0, 0, 320], [0, 600, 240], [0, 0, 1]])
    truth = look_at(np.array([0.1, -0.4, 1.2]), np.array([0.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]))
    world = np.c_[np.random.default_rng(0).uniform(-0.4, 0.4, (8, 2)), np.zeros(8)]
    cam_from_world = np.linalg.inv(truth)
    pc = world @ cam_from_world[:3, :3].T + cam_from_world[:3, 3]
    pixels = (pc[:, :2] / pc[:, 2:]) * [600, 600] + [320, 240]
    pose, rms = pose_from_points(world, pixels, K)
    assert rms < 1e-6
    np.testing.assert_allclose(pose, truth, atol=1e-6)
    with pytest.raises(ValueError, match="at least 4"):
        pose_from_points(world[:3], pixels[:3], K)


def test_calibrate_command_writes_calib_json(views, tmp_path):
    write_views(views, tmp_path / "views")
    out = tmp_path / "calib.json"
    result = CliRunner().invoke(calibrate, [
        "--images", str(tmp_path / "views" / "view-*.png"), "--board", "9x6", "--square-mm", str(SQUARE_M * 1000),
        "--pose-image", str(tmp_path / "views" / "table.png"), "--pose-square-mm", str(TABLE_SQUARE_M * 1000),
        "--board-origin", ",".join(str(v) for v in TABLE_BOARD_ORIGIN_M), "--plane-z-mm", "4", "--ideal-lens",
        "--out", str(out)])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.output.strip().splitlines()[-1])
    assert summary["views_used"] == 8
    calib = Calibration.load(out)
    assert calib.plane_z_m == pytest.approx(0.004) and (calib.width, calib.height) == (640, 480)
    assert abs(calib.K[0][0] / views.camera.K[0, 0] - 1) < 0.003
    assert np.linalg.norm(np.array(calib.world_from_camera)[:3, 3] - views.camera.world_from_camera[:3, 3]) < 0.005
    bad = CliRunner().invoke(calibrate, [
        "--images", str(tmp_path / "nothing-*.png"), "--pose-points", str(out), "--out", str(tmp_path / "x.json")])
    assert bad.exit_code != 0 and "no images" in bad.output
