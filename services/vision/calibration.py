"""Camera calibration with OpenCV: intrinsics from chessboard views (calibrateCamera), the camera's pose
in the world from known points on the table (solvePnP), and the calib.json that holds both."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
from pydantic import BaseModel, Field

from services.core.camera import CameraModel

Matrix = list[list[float]]


class Calibration(BaseModel):
    """What `dlo calibrate` writes: enough to turn pixels into table coordinates."""

    width: int = Field(gt=0, description="image width, px")
    height: int = Field(gt=0, description="image height, px")
    K: Matrix = Field(description="3×3 camera matrix, px")
    distortion: list[float] = Field(default_factory=list, description="OpenCV distortion coefficients")
    world_from_camera: Matrix = Field(description="4×4 camera pose in the world (table) frame, OpenCV axes, m")
    plane_z_m: float = Field(0.0, description="world z of the plane the marker centres lie in (2D tasks), m")
    intrinsics_rms_px: float | None = Field(None, description="RMS reprojection error of calibrateCamera, px")
    pose_rms_px: float | None = Field(None, description="RMS reprojection error of the table points after solvePnP, px")
    views_used: int = Field(0, ge=0, description="chessboard views in which the board was found")

    def camera(self) -> CameraModel:
        return CameraModel(K=np.asarray(self.K, float), world_from_camera=np.asarray(self.world_from_camera, float),
                           width=self.width, height=self.height, distortion=np.asarray(self.distortion, float))

    def save(self, path: Path) -> None:
        Path(path).write_text(self.model_dump_json(indent=2) + "\n")

    @classmethod
    def load(cls, path: Path) -> "Calibration":
        return cls.model_validate_json(Path(path).read_text())


class CameraSet(BaseModel):
    """Several calibrated cameras of one rig by name, in one file (`dlo calibrate --camera NAME` adds one)."""

    cameras: dict[str, Calibration] = Field(default_factory=dict, description="calibration of each camera, by name")

    def save(self, path: Path) -> None:
        Path(path).write_text(self.model_dump_json(indent=2) + "\n")

    @classmethod
    def load(cls, path: Path) -> "CameraSet":
        return cls.model_validate_json(Path(path).read_text())

    @classmethod
    def load_named(cls, path: Path) -> "CameraSet":
        """A file of several cameras; ValueError for a file of one camera without a name."""
        text = Path(path).read_text()
        if '"cameras"' not in text:
            raise ValueError(f"{path} holds one camera's calibration without a name; several cameras need a file "
                             f"of named ones (`dlo calibrate --camera NAME --out OTHER.json`)")
        return cls.model_validate_json(text)

    def with_camera(self, name: str, calib: Calibration) -> "CameraSet":
        return CameraSet(cameras={**self.cameras, name: calib})


def load_calibration(path: Path, camera: str | None = None) -> Calibration:
    """One camera's calibration from a calib.json: a single camera's file, or the camera named `camera` of a
    file of several (`camera` may be left out when it holds one)."""
    text = Path(path).read_text()
    if '"cameras"' not in text:
        calib = Calibration.model_validate_json(text)
        if camera is not None:
            raise ValueError(f"{path} holds one camera's calibration, without names; --camera {camera} is not in it")
        return calib
    cams = CameraSet.model_validate_json(text).cameras
    if camera is None and len(cams) == 1:
        return next(iter(cams.values()))
    if camera not in cams:
        raise ValueError(f"{path} holds cameras {sorted(cams)}; say which with --camera" if camera is None else
                         f"no camera {camera!r} in {path} (it holds {sorted(cams)})")
    return cams[camera]


def save_camera(path: Path, name: str, calib: Calibration) -> CameraSet:
    """Add (or replace) camera `name` in the file of several cameras at `path` (made if missing)."""
    path = Path(path)
    current = CameraSet.load_named(path) if path.exists() else CameraSet()
    cams = current.with_camera(name, calib)
    cams.save(path)
    return cams


def board_points(inner_corners: tuple[int, int], square_m: float) -> np.ndarray:
    """Chessboard inner corners (cols·rows, 3) in the board's frame (z = 0), row by row, m."""
    cols, rows = inner_corners
    grid = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2)
    return np.c_[grid * square_m, np.zeros(len(grid))].astype(np.float32)


def find_corners(image: np.ndarray, inner_corners: tuple[int, int]) -> np.ndarray | None:
    """Sub-pixel chessboard corners (N, 2) px, or None when the whole board is not visible."""
    gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    found, corners = cv2.findChessboardCorners(gray, inner_corners, cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
    if not found:
        return None
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)
    return cv2.cornerSubPix(gray, corners, (5, 5), (-1, -1), criteria).reshape(-1, 2)


def calibrate_intrinsics(images: list[np.ndarray], inner_corners: tuple[int, int], square_m: float,
                         *, fix_distortion: bool = False) -> tuple[np.ndarray, np.ndarray, float, int]:
    """K, distortion, RMS reprojection error (px) and the number of views used, from chessboard images.

    `fix_distortion`: assume an ideal lens (no distortion terms), e.g. for a rendered camera.
    """
    if not images:
        raise ValueError("no calibration images")
    h, w = images[0].shape[:2]
    obj, img = [], []
    for im in images:
        if im.shape[:2] != (h, w):
            raise ValueError(f"calibration images differ in size: {im.shape[1]}x{im.shape[0]} vs {w}x{h}")
        corners = find_corners(im, inner_corners)
        if corners is not None:
            obj.append(board_points(inner_corners, square_m))
            img.append(corners.astype(np.float32))
    if len(img) < 3:
        raise ValueError(f"the {inner_corners[0]}x{inner_corners[1]} board was found in {len(img)} of "
                         f"{len(images)} images; need at least 3 views")
    flags = 0
    if fix_distortion:
        flags = (cv2.CALIB_FIX_K1 | cv2.CALIB_FIX_K2 | cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST)
    rms, K, dist, _, _ = cv2.calibrateCamera(obj, img, (w, h), None, None, flags=flags)
    return K, dist.ravel(), float(rms), len(img)


def pose_from_points(world_points: np.ndarray, pixels: np.ndarray, K: np.ndarray,
                     distortion: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """world_from_camera (4×4) from ≥ 4 known world points and where they appear (px); and the RMS (px)."""
    P = np.asarray(world_points, np.float64).reshape(-1, 3)
    px = np.asarray(pixels, np.float64).reshape(-1, 2)
    if len(P) < 4 or len(P) != len(px):
        raise ValueError(f"need at least 4 world points with one pixel each (got {len(P)} and {len(px)})")
    dist = None if distortion is None or len(distortion) == 0 else np.asarray(distortion, np.float64)
    ok, rvec, tvec = cv2.solvePnP(P, px, K, dist, flags=cv2.SOLVEPNP_ITERATIVE if len(P) >= 6 else cv2.SOLVEPNP_SQPNP)
    if not ok:
        raise ValueError("solvePnP found no camera pose for these points")
    rvec, tvec = cv2.solvePnPRefineLM(P, px, K, dist, rvec, tvec)
    reproj, _ = cv2.projectPoints(P, rvec, tvec, K, dist)
    rms = float(np.sqrt(np.mean(np.sum((reproj.reshape(-1, 2) - px) ** 2, axis=1))))
    camera_from_world = np.eye(4)
    camera_from_world[:3, :3] = cv2.Rodrigues(rvec)[0]
    camera_from_world[:3, 3] = tvec.ravel()
    return np.linalg.inv(camera_from_world), rms


def board_on_table(origin_m, yaw_rad: float = 0.0) -> np.ndarray:
    """world_from_board (4×4) of a board lying flat on the table, printed side up, first inner corner at
    `origin_m`, its rows along the direction `yaw_rad` from world x."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    T = np.eye(4)
    T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1.0]]
    T[:3, 3] = origin_m
    return T


def _first_square_black(gray: np.ndarray, corners: np.ndarray, cols: int) -> bool:
    """Is the square diagonally outside the first corner darker than the board's corners on average?"""
    outside = corners[0] - 0.5 * (corners[1] - corners[0]) - 0.5 * (corners[cols] - corners[0])
    h, w = gray.shape
    u, v = np.clip(np.rint(outside).astype(int), 0, [w - 1, h - 1])
    at = np.clip(np.rint(corners).astype(int), 0, [w - 1, h - 1])
    return gray[v, u] < np.mean(gray[at[:, 1], at[:, 0]])


def pose_from_board(image: np.ndarray, inner_corners: tuple[int, int], square_m: float, world_from_board: np.ndarray,
                    K: np.ndarray, distortion: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """world_from_camera from one view of a chessboard at a known pose, and the RMS (px).

    OpenCV may number the corners from any board corner, mirrored or not. The board's first square is
    black (that tells the ends of a row apart) and the camera must be on the printed side (that tells a
    mirror image from the board), which leaves one numbering."""
    gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    corners = find_corners(gray, inner_corners)
    if corners is None:
        raise ValueError(f"no {inner_corners[0]}x{inner_corners[1]} chessboard in the pose image")
    cols, rows = inner_corners
    grid = corners.reshape(rows, cols, 2)
    obj = board_points(inner_corners, square_m)
    for candidate in (grid, grid[::-1], grid[:, ::-1], grid[::-1, ::-1]):
        px = candidate.reshape(-1, 2)
        if not _first_square_black(gray, px, cols):
            continue
        board_from_camera, rms = pose_from_points(obj, px, K, distortion)
        if board_from_camera[2, 3] > 0:  # camera above the printed side
            return world_from_board @ board_from_camera, rms
    raise ValueError("could not tell which way the chessboard lies (is its first square black?)")


def load_points_file(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """A JSON file {"world": [[x, y, z], ...] (m), "pixels": [[u, v], ...] (px)} of table points."""
    data = json.loads(Path(path).read_text())
    try:
        return np.asarray(data["world"], float).reshape(-1, 3), np.asarray(data["pixels"], float).reshape(-1, 2)
    except (KeyError, ValueError) as e:
        raise ValueError(f"{path}: expected {{'world': [[x, y, z], ...], 'pixels': [[u, v], ...]}} ({e})") from None
