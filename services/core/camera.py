"""A pinhole camera with OpenCV conventions (x right, y down, z forward) and the math to go between
pixels and the world frame: projection, back-projection onto a plane (2D tasks) and with depth (3D).

All pure functions of numpy arrays; pixel coordinates follow OpenCV (the centre of pixel (0, 0) is (0, 0)).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np


@dataclass(frozen=True)
class CameraModel:
    """Intrinsics K (3×3, px), distortion (OpenCV order) and the camera's pose in the world (4×4, m)."""

    K: np.ndarray
    world_from_camera: np.ndarray
    width: int
    height: int
    distortion: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def camera_from_world(self) -> np.ndarray:
        return np.linalg.inv(self.world_from_camera)

    @property
    def focal_px(self) -> float:
        return float(0.5 * (self.K[0, 0] + self.K[1, 1]))

    def project(self, points_w: np.ndarray) -> np.ndarray:
        """World points (k, 3) m -> pixels (k, 2), with distortion."""
        return project_points(self, points_w)


def intrinsics_from_fov(width: int, height: int, vertical_fov_deg: float) -> np.ndarray:
    """K of an ideal OpenGL-style camera with square pixels and the given vertical field of view.

    An OpenGL frustum maps the left edge of pixel 0 to NDC -1, so in OpenCV's convention (pixel centres
    at integers) the principal point is half a pixel left of / above the image centre.
    """
    f = 0.5 * height / np.tan(np.radians(vertical_fov_deg) / 2)
    return np.array([[f, 0.0, width / 2 - 0.5], [0.0, f, height / 2 - 0.5], [0.0, 0.0, 1.0]])


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray = np.array([0.0, 0.0, 1.0])) -> np.ndarray:
    """world_from_camera (OpenCV axes) of a camera at `eye` looking at `target`, image 'up' towards `up`."""
    eye, target, up = (np.asarray(v, float) for v in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:  # looking along `up`: pick any perpendicular
        x = np.cross(z, [0.0, 1.0, 0.0] if abs(z[1]) < 0.9 else [1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, y, z])
    T[:3, 3] = eye
    return T


def project_points(cam: CameraModel, points_w: np.ndarray) -> np.ndarray:
    P = np.asarray(points_w, float).reshape(-1, 3)
    T = cam.camera_from_world
    rvec, _ = cv2.Rodrigues(T[:3, :3])
    px, _ = cv2.projectPoints(P, rvec, T[:3, 3], cam.K, cam.distortion if cam.distortion.size else None)
    return px.reshape(-1, 2)


def pixel_rays(cam: CameraModel, pixels: np.ndarray) -> np.ndarray:
    """Unit-depth rays (k, 3) in the camera frame (z = 1) through the pixels (k, 2), distortion removed."""
    px = np.asarray(pixels, float).reshape(-1, 1, 2)
    if cam.distortion.size:
        n = cv2.undistortPoints(px, cam.K, cam.distortion).reshape(-1, 2)
    else:
        Kinv = np.linalg.inv(cam.K)
        n = (np.c_[px.reshape(-1, 2), np.ones(len(px))] @ Kinv.T)[:, :2]
    return np.c_[n, np.ones(len(n))]


def backproject_to_plane(cam: CameraModel, pixels: np.ndarray, plane_z_m: float) -> np.ndarray:
    """World points (k, 3) where the rays through `pixels` meet the horizontal plane z = plane_z_m.

    Rays parallel to the plane or meeting it behind the camera give NaN rows.
    """
    rays_c = pixel_rays(cam, pixels)
    R, o = cam.world_from_camera[:3, :3], cam.world_from_camera[:3, 3]
    d = rays_c @ R.T
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (plane_z_m - o[2]) / d[:, 2]
    s = np.where(np.isfinite(s) & (s > 0), s, np.nan)
    return o + s[:, None] * d


def backproject_with_depth(cam: CameraModel, pixels: np.ndarray, depth_m: np.ndarray) -> np.ndarray:
    """World points (k, 3) at the given depths (k,) along the optical axis (camera z) through `pixels`."""
    rays_c = pixel_rays(cam, pixels) * np.asarray(depth_m, float).reshape(-1, 1)
    T = cam.world_from_camera
    return rays_c @ T[:3, :3].T + T[:3, 3]


def depth_along_axis(cam: CameraModel, points_w: np.ndarray) -> np.ndarray:
    """Depth (camera z, m) of world points (k, 3)."""
    T = cam.camera_from_world
    return (np.asarray(points_w, float).reshape(-1, 3) @ T[:3, :3].T + T[:3, 3])[:, 2]
