"""Rendered chessboard views for trying (and testing) `dlo calibrate` without a camera: the board held
at random poses in front of the twin's camera, and one view of it lying flat on the table at a known
place (for the camera pose). The truth (K, pose) is what the renderer used."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pybullet as pb

from services.core.camera import CameraModel
from services.robot_io.twin.render import Backdrop, CameraSetup, Renderer, add_chessboard, place_bodies, table_plane

BOARD = (9, 6)
SQUARE_M = 0.04
TABLE_SQUARE_M = 0.1  # a large board (1.0 x 0.7 m) on the table: a small one nearly facing the camera leaves
TABLE_BOARD_ORIGIN_M = (-0.4, -0.25, 0.0)  # the tilt ambiguous against the position (±1° at 1.45 m)
TABLE_BOARD_ORIGIN_3D_M = (-0.4, 0.1, 0.0)  # the 3D cameras look at the hanging object: the floor they see is farther


@dataclass
class CalibrationViews:
    views: list[np.ndarray]  # BGR images of the board at random poses
    table_view: np.ndarray  # BGR image of a TABLE_SQUARE_M board lying on the table at table_origin_m, yaw 0
    camera: CameraModel  # the truth
    table_origin_m: tuple[float, float, float] = TABLE_BOARD_ORIGIN_M


def _quat_about(axis: np.ndarray, angle: float) -> list[float]:
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return [*(axis * np.sin(angle / 2)), float(np.cos(angle / 2))]


def supersampled(cam: CameraModel, factor: int) -> CameraModel:
    """The camera of an image rendered `factor` times larger and then averaged down in factor×factor blocks."""
    K = cam.K.copy()
    K[:2, :2] /= factor
    K[:2, 2] = (K[:2, 2] - (factor - 1) / 2) / factor
    return CameraModel(K=K, world_from_camera=cam.world_from_camera, width=cam.width // factor,
                       height=cam.height // factor, distortion=cam.distortion)


def render_calibration_views(n_views: int = 8, seed: int = 0, setup: CameraSetup | None = None,
                             supersample: int = 2, table_origin_m=TABLE_BOARD_ORIGIN_M) -> CalibrationViews:
    """Views at `setup`'s size, each rendered `supersample` times larger and averaged down: a lens and
    a sensor blur edges like that; hard-edged renders put chessboard corners off by up to ~0.3 px."""
    setup = setup or CameraSetup.for_task("2d", noise_std=1.0)
    big = setup.model_copy(update={"width": setup.width * supersample, "height": setup.height * supersample})
    rng = np.random.default_rng(seed)
    c = pb.connect(pb.DIRECT)

    def shoot() -> np.ndarray:
        return cv2.resize(r.render(rng).bgr, (setup.width, setup.height), interpolation=cv2.INTER_AREA)

    try:
        board = add_chessboard(c, BOARD, SQUARE_M)
        r = Renderer(c, big, Backdrop(big.model(), [table_plane(top_z_m=-0.002)]))
        cam = r.camera
        R, eye = cam.world_from_camera[:3, :3], cam.world_from_camera[:3, 3]
        centre_offset = np.array([(BOARD[0] - 1) * SQUARE_M / 2, (BOARD[1] - 1) * SQUARE_M / 2, 0.0])
        views = []
        for _ in range(n_views):
            distance = rng.uniform(0.6, 1.1)
            lateral = rng.uniform([-0.18, -0.12], [0.18, 0.12]) * distance
            centre = eye + R @ np.array([lateral[0], lateral[1], distance])
            # face the camera (board z towards it), then tilt up to ±35° about a random in-plane axis
            toward = R @ np.array([0.0, 0.0, -1.0])
            q_face = _rotation_taking_z_to(toward)
            tilt_axis = np.array([np.cos(a := rng.uniform(0, 2 * np.pi)), np.sin(a), 0.0])
            q_tilt = _quat_about(tilt_axis, np.radians(rng.uniform(15, 35)))
            q_spin = _quat_about([0, 0, 1], rng.uniform(-0.4, 0.4))
            q = pb.multiplyTransforms([0, 0, 0], q_face, [0, 0, 0], pb.multiplyTransforms([0, 0, 0], q_tilt, [0, 0, 0], q_spin)[1])[1]
            origin = centre - np.array(pb.getMatrixFromQuaternion(q)).reshape(3, 3) @ centre_offset
            place_bodies(c, board, origin, q)
            views.append(shoot())
        place_bodies(c, board, (0, 0, -50.0), (0, 0, 0, 1))
        place_bodies(c, add_chessboard(c, BOARD, TABLE_SQUARE_M), table_origin_m, (0, 0, 0, 1))
        table_view = shoot()
    finally:
        pb.disconnect(c)
    return CalibrationViews(views, table_view, supersampled(cam, supersample), tuple(table_origin_m))


def _rotation_taking_z_to(direction: np.ndarray) -> list[float]:
    """A quaternion rotating the board normal (+z, its printed side) onto `direction`."""
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, d)
    if np.linalg.norm(axis) < 1e-9:
        return [0.0, 0.0, 0.0, 1.0] if d[2] > 0 else [1.0, 0.0, 0.0, 0.0]
    return _quat_about(axis, float(np.arccos(np.clip(z @ d, -1, 1))))


def write_views(views: CalibrationViews, out_dir: Path) -> dict:
    """Images and a truth.json into `out_dir`; returns the truth."""
    out_dir.mkdir(parents=True, exist_ok=True)
    for i, img in enumerate(views.views):
        cv2.imwrite(str(out_dir / f"view-{i:02d}.png"), img)
    cv2.imwrite(str(out_dir / "table.png"), views.table_view)
    truth = {"K": views.camera.K.tolist(), "world_from_camera": views.camera.world_from_camera.tolist(),
             "board": list(BOARD), "square_mm": SQUARE_M * 1000, "table_square_mm": TABLE_SQUARE_M * 1000,
             "table_board_origin_m": list(views.table_origin_m)}
    (out_dir / "truth.json").write_text(json.dumps(truth, indent=2) + "\n")
    return truth
