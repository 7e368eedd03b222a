"""Detection and back-projection on synthetic images: markers drawn where a known camera sees known points."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from services.core.camera import (CameraModel, backproject_to_plane, backproject_with_depth, depth_along_axis,
                                    intrinsics_from_fov, look_at)
from services.vision.detect import DetectorConfig, detect_blobs
from services.core.frames import Frame, decode_frame, encode_frame
from services.vision.pipeline import VisionConfig, VisionPipeline

RADIUS_M = 0.011
PLANE_Z_M = 0.004
RED_BGR = (30, 25, 215)


def camera(tilt_m: float = -0.25, distortion=()) -> CameraModel:
    K = intrinsics_from_fov(640, 480, 50.0)
    return CameraModel(K=K, world_from_camera=look_at(np.array([0.05, tilt_m, 1.4]), np.array([0.0, 0.0, 0.0]),
                                                      np.array([0.0, 1.0, 0.0])),
                       width=640, height=480, distortion=np.asarray(distortion, float))


def arc_points(m: int = 8, length_m: float = 0.6, bend_rad: float = 1.2) -> np.ndarray:
    """m points spread along a circular arc on the table plane, as features of a bent object."""
    s = np.arange(1, m + 1) / (m + 1) * length_m
    r = length_m / bend_rad
    theta = s / r - bend_rad / 2
    return np.c_[r * np.sin(theta), r * (1 - np.cos(theta)) - 0.1, np.full(m, PLANE_Z_M)]


def draw_markers(cam: CameraModel, points_w: np.ndarray, rng: np.random.Generator, skip=()) -> np.ndarray:
    """A noisy grey table with a red disc of the projected marker size at each point (anti-aliased, sub-pixel)."""
    img = np.clip(rng.normal(175, 6, (cam.height, cam.width, 3)), 0, 255).astype(np.uint8)
    px = cam.project(points_w)
    z = depth_along_axis(cam, points_w)
    for i, ((u, v), depth) in enumerate(zip(px, z)):
        if i in skip:
            continue
        r = cam.focal_px * RADIUS_M / depth
        cv2.circle(img, (int(round(u * 16)), int(round(v * 16))), int(round(r * 16)), RED_BGR, -1, cv2.LINE_AA, shift=4)
    return img


def run(img: np.ndarray, cam: CameraModel, ends: np.ndarray, depth=None, task="2d"):
    pipe = VisionPipeline(VisionConfig(task=task, marker_radius_m=RADIUS_M))
    return pipe.process(Frame(bgr=img, camera=cam, depth_m=depth, plane_z_m=PLANE_Z_M), ends)


def ends_of(points: np.ndarray) -> np.ndarray:
    """Grasped ends a feature spacing beyond the first and last features."""
    return np.stack([2 * points[0] - points[1], 2 * points[-1] - points[-2]])


def test_centroids_of_drawn_markers_are_sub_pixel():
    rng = np.random.default_rng(0)
    cam = camera()
    pts = arc_points()
    blobs = detect_blobs(draw_markers(cam, pts, rng), DetectorConfig())
    truth = cam.project(pts)
    assert len(blobs) == len(pts)
    err = np.linalg.norm(blobs.centroids[:, None] - truth[None], axis=2).min(axis=0)
    assert err.max() < 0.25, err


@pytest.mark.parametrize("distortion", [(), (-0.12, 0.03, 0.001, -0.0005, 0.0)])
def test_known_points_come_back_in_order_on_the_table(distortion):
    rng = np.random.default_rng(1)
    cam = camera(distortion=distortion)
    pts = arc_points()
    res = run(draw_markers(cam, pts, rng), cam, ends_of(pts))
    assert res.valid, res.reason
    err_mm = np.linalg.norm(res.positions - pts[:, :2], axis=1) * 1000
    assert err_mm.max() < 1.0, err_mm
    assert res.confidence.shape == (8,) and np.all(res.confidence > 0.5)
    msg = res.message(seq=3, step=7)
    assert msg.source == "vision" and msg.valid and msg.step == 7 and len(msg.positions[0]) == 2


def test_depth_back_projection_finds_marker_centres():
    rng = np.random.default_rng(2)
    cam = camera(tilt_m=-0.6)
    pts = arc_points() + np.array([0.0, 0.0, 0.25]) * np.linspace(0, 1, 8)[:, None]  # rising out of the table
    img = draw_markers(cam, pts, rng)
    # depth of each sphere's surface: the ray through a pixel meets the sphere one radius before its centre
    depth = np.zeros((cam.height, cam.width), np.float32)
    vs, us = np.mgrid[0:cam.height, 0:cam.width]
    pix = np.c_[us.ravel(), vs.ravel()].astype(float)
    far = backproject_with_depth(cam, pix, np.ones(len(pix)))
    rays = far - cam.world_from_camera[:3, 3]
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    for p in pts:
        o = p - cam.world_from_camera[:3, 3]
        b = rays @ o
        disc = b ** 2 - (o @ o - RADIUS_M ** 2)
        hit = disc > 0
        t = b[hit] - np.sqrt(disc[hit])
        z = depth_along_axis(cam, cam.world_from_camera[:3, 3] + t[:, None] * rays[hit])
        flat = depth.ravel()
        flat[np.flatnonzero(hit)] = z
    res = run(img, cam, ends_of(pts), depth=depth, task="3d")
    assert res.valid, res.reason
    err_mm = np.linalg.norm(res.positions - pts, axis=1) * 1000
    assert err_mm.max() < 2.0, err_mm


@pytest.mark.parametrize("spoil, reason", [
    ("missing", "missing marker"),
    ("occluded", "partly occluded"),
    ("merged", "merged markers"),
    ("extra", "ambiguous"),
    ("border", "image border"),
])
def test_unusable_frames_are_invalid_with_the_reason(spoil, reason):
    rng = np.random.default_rng(3)
    cam = camera()
    pts = arc_points()
    img = draw_markers(cam, pts, rng, skip={4} if spoil == "missing" else ())
    px = cam.project(pts)
    if spoil == "occluded":  # the object crossing over a marker hides most of it
        u, v = px[2]
        cv2.rectangle(img, (int(u - 10), int(v - 10)), (int(u + 10), int(v + 2)), (40, 40, 40), -1)
    elif spoil == "merged":
        moved = pts.copy()
        moved[5] = pts[4] + np.array([0.012, 0.0, 0.0])
        img = draw_markers(cam, moved, rng)
    elif spoil == "extra":
        cv2.circle(img, (600, 60), 4, RED_BGR, -1)  # a red thing of marker size
    elif spoil == "border":
        shifted = pts.copy()
        shifted[0, 0] = backproject_to_plane(cam, np.array([[1.0, 240.0]]), PLANE_Z_M)[0, 0]
        img = draw_markers(cam, shifted, rng)
    res = run(img, cam, ends_of(pts))
    assert not res.valid and res.positions is None
    assert reason in res.reason
    msg = res.message(seq=0)
    assert not msg.valid and msg.positions == [] and reason in msg.reason


def test_frames_survive_the_bus_encoding():
    rng = np.random.default_rng(4)
    cam = camera(distortion=(-0.1, 0.02, 0, 0, 0))
    img = draw_markers(cam, arc_points(), rng)
    depth = rng.uniform(0.5, 3.0, (cam.height, cam.width)).astype(np.float32)
    frame = Frame(bgr=img, camera=cam, depth_m=depth, plane_z_m=PLANE_Z_M, marker_radius_m=RADIUS_M, seq=5, step=9)
    back = decode_frame(encode_frame(frame))
    assert back.seq == 5 and back.step == 9 and back.plane_z_m == PLANE_Z_M and back.marker_radius_m == RADIUS_M
    np.testing.assert_allclose(back.camera.K, cam.K)
    np.testing.assert_allclose(back.camera.world_from_camera, cam.world_from_camera)
    np.testing.assert_allclose(back.camera.distortion, cam.distortion)
    assert np.abs(back.depth_m - depth).max() <= 0.00006
    before, after = (detect_blobs(im, DetectorConfig()).centroids for im in (img, back.bgr))
    assert len(before) == len(after) == 8
    moved = np.linalg.norm(before[:, None] - after[None], axis=2).min(axis=1)
    assert moved.max() < 0.3  # JPEG at quality 90 barely moves a centroid


def test_projection_and_plane_back_projection_invert_each_other():
    cam = camera(distortion=(-0.15, 0.04, 0.001, 0.001, 0.0))
    pts = np.c_[np.random.default_rng(5).uniform(-0.5, 0.5, (20, 2)), np.full(20, PLANE_Z_M)]
    back = backproject_to_plane(cam, cam.project(pts), PLANE_Z_M)
    np.testing.assert_allclose(back, pts, atol=1e-6)
    # a ray that never meets the plane gives NaN, not a point behind the camera
    up = CameraModel(K=cam.K, world_from_camera=look_at(np.array([0, 0, 1.0]), np.array([0, 0, 2.0])), width=640, height=480)
    assert np.isnan(backproject_to_plane(up, np.array([[320.0, 240.0]]), 0.0)).all()
