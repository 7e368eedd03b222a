"""Rendering camera frames of a PyBullet scene: the camera (intrinsics, pose, lighting, sensor noise) and
the things a real scene has (a textured table, coloured spherical markers at the features, grippers).

Everything added here is visual only (no collision shape, no mass), so it never changes the physics of
the client it is added to. Large background planes (table, wall) are not PyBullet bodies but a Backdrop
ray-cast once and z-composited, which keeps a 640×480 frame to about 15 ms instead of about 100 ms. `TwinCamera` (services/robot_io/twin/camera.py) dresses a TwinRobot's client.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import pybullet as pb
from pydantic import BaseModel, Field

from services.core.camera import CameraModel, intrinsics_from_fov, look_at, pixel_rays

MARKER_RGBA = (0.92, 0.08, 0.06, 1.0)
CABLE_RGBA = (0.12, 0.14, 0.18, 1.0)
GRIPPER_RGBA = (0.55, 0.57, 0.6, 1.0)
_GL_FROM_CV = np.diag([1.0, -1.0, -1.0, 1.0])
TINY_SHIFT_PX = (0.5, -0.5)


class CameraSetup(BaseModel):
    """A rendered camera: image size, field of view, where it stands and looks, and how it varies."""

    name: str = Field("top", min_length=1, max_length=50, description="the camera's name on the bus (CameraFrame.camera)")
    width: int = Field(640, ge=16, le=4096, description="px")
    height: int = Field(480, ge=16, le=4096, description="px")
    vertical_fov_deg: float = Field(50.0, gt=1, lt=170, description="vertical field of view, degrees")
    eye_m: tuple[float, float, float] = Field((0.0, -0.2, 1.45), description="camera position in the world, m")
    target_m: tuple[float, float, float] = Field((0.0, 0.0, 0.0), description="point it looks at, m")
    up: tuple[float, float, float] = Field((0.0, 1.0, 0.0), description="world direction that points up in the image")
    near_m: float = Field(0.1, gt=0, description="near clipping plane, m")
    far_m: float = Field(4.0, gt=0, description="far clipping plane, m")
    depth: bool = Field(False, description="also render a depth image (an RGB-D camera)")
    shadows: bool = Field(False, description="cast shadows (about 1.7x slower with the tiny renderer)")
    lighting_variation: float = Field(1.0, ge=0, le=3, description="0: the same light every frame; 1: the default jitter")
    noise_std: float = Field(2.0, ge=0, le=50, description="sensor noise, grey levels (0-255) standard deviation")

    @classmethod
    def for_task(cls, task: str, **overrides) -> "CameraSetup":
        """2D: a camera about 1.45 m above the table, tilted 8 degrees, seeing about 1.35 x 1.0 m of it.
        3D: an RGB-D camera 1.6 m in front of the hanging object, looking slightly down."""
        if task == "3d":
            values = dict(name="front", eye_m=(0.0, -1.6, 1.25), target_m=(0.0, 0.0, 0.8), up=(0.0, 0.0, 1.0),
                          vertical_fov_deg=48.0, depth=True)
        else:
            values = {}
        return cls(**{**values, **overrides})

    @classmethod
    def side_for_task(cls, task: str, **overrides) -> "CameraSetup":
        """A second view for 3D: an RGB-D camera above the front one and a little to the right, looking down
        at the hanging object about 40 degrees steeper, so markers that line up along the front camera's rays
        (the object swinging toward it) stand apart in this one."""
        if task != "3d":
            raise ValueError(f"a second camera view is for the 3d task, not {task}")
        values = dict(name="side", eye_m=(0.35, -0.95, 1.85), target_m=(0.0, 0.0, 0.8), up=(0.0, 0.0, 1.0),
                      vertical_fov_deg=48.0, depth=True)
        return cls(**{**values, **overrides})

    def model(self) -> CameraModel:
        K = intrinsics_from_fov(self.width, self.height, self.vertical_fov_deg)
        # Measured: TinyRenderer images sit half a pixel right of and half a pixel above an ideal
        # OpenGL camera's (rendered sphere centroids against projected centres, ±0.02 px).
        K[0, 2] += TINY_SHIFT_PX[0]
        K[1, 2] += TINY_SHIFT_PX[1]
        return CameraModel(K=K, world_from_camera=look_at(np.array(self.eye_m), np.array(self.target_m), np.array(self.up)),
                           width=self.width, height=self.height)


@dataclass
class Rendered:
    bgr: np.ndarray  # (h, w, 3) uint8
    depth_m: np.ndarray | None  # (h, w) float32, camera z, m; 0 where nothing was hit


@dataclass
class Plane:
    """A flat rectangle of the scene's background (a table top, a wall): centre, in-plane axes, size, look."""

    centre_m: tuple[float, float, float]
    u_axis: tuple[float, float, float]
    v_axis: tuple[float, float, float]  # u × v is the side that faces the camera
    size_m: tuple[float, float]
    texture: np.ndarray  # BGR uint8, spanning the whole rectangle


class Backdrop:
    """Large background planes, ray-cast once per camera and shaded per frame as TinyRenderer shades
    (albedo × (ambient + diffuse · max(n·l, 0) · light colour)). TinyRenderer spends ~8 ms per 10 % of
    the image it fills (a full-frame table: ~90 ms of a ~100 ms frame); compositing costs ~2 ms."""

    def __init__(self, camera: CameraModel, planes: list[Plane]):
        h, w = camera.height, camera.width
        vs, us = np.mgrid[0:h, 0:w]
        rays_c = pixel_rays(camera, np.c_[us.ravel(), vs.ravel()].astype(float))
        R, eye = camera.world_from_camera[:3, :3], camera.world_from_camera[:3, 3]
        dirs = rays_c @ R.T  # world directions with camera-z length 1, so the ray parameter is the depth
        depth = np.full(h * w, np.inf)
        self.layers: list[tuple[np.ndarray, np.ndarray]] = []  # (albedo BGR uint8 (h, w, 3), normal) per plane
        owner = np.full(h * w, -1)
        colours = []
        for i, plane in enumerate(planes):
            c, u, v = (np.asarray(a, float) for a in (plane.centre_m, plane.u_axis, plane.v_axis))
            n = np.cross(u, v)
            with np.errstate(divide="ignore", invalid="ignore"):
                t = ((c - eye) @ n) / (dirs @ n)
            hit_w = eye + t[:, None] * dirs
            a, b = (hit_w - c) @ u / plane.size_m[0] + 0.5, (hit_w - c) @ v / plane.size_m[1] + 0.5
            hit = (t > 0) & (t < depth) & (a >= 0) & (a <= 1) & (b >= 0) & (b <= 1)
            th, tw = plane.texture.shape[:2]
            map_x = np.nan_to_num(a * (tw - 1)).astype(np.float32).reshape(h, w)
            map_y = np.nan_to_num((1 - b) * (th - 1)).astype(np.float32).reshape(h, w)
            colours.append(cv2.remap(plane.texture, map_x, map_y, cv2.INTER_LINEAR))
            depth[hit] = t[hit]
            owner[hit] = i
        for i, plane in enumerate(planes):
            mine = (owner == i).reshape(h, w)
            albedo = np.where(mine[:, :, None], colours[i], 0).astype(np.uint8)
            self.layers.append((albedo, np.cross(plane.u_axis, plane.v_axis)))
        self.depth_m = depth.reshape(h, w).astype(np.float32)

    def zbuffer(self, near_m: float, far_m: float) -> np.ndarray:
        """The backdrop's depth as an OpenGL depth buffer (what getCameraImage returns), 1 where nothing."""
        with np.errstate(divide="ignore"):
            z = (far_m - far_m * near_m / self.depth_m) / (far_m - near_m)
        return np.where(np.isfinite(self.depth_m), z, 1.0).astype(np.float32)

    def shade(self, light_dir: np.ndarray, ambient: float, diffuse: float, light_rgb: np.ndarray) -> np.ndarray:
        """The background lit by this frame's light: BGR uint8 (h, w, 3)."""
        l = np.asarray(light_dir, float) / np.linalg.norm(light_dir)
        out = None
        for albedo, normal in self.layers:
            factor = ambient + diffuse * max(float(np.dot(normal, l)), 0.0) * np.asarray(light_rgb, float)[::-1]
            lit = cv2.multiply(albedo, (*factor.tolist(), 0.0), dtype=cv2.CV_8U)
            out = lit if out is None else cv2.add(out, lit)
        return out


class Renderer:
    """Renders one PyBullet client through a CameraSetup, over an optional Backdrop."""

    NOISE_BANK = 4

    def __init__(self, client: int, setup: CameraSetup, backdrop: Backdrop | None = None):
        self.client, self.setup = client, setup
        self.camera = setup.model()
        gl_from_world = _GL_FROM_CV @ self.camera.camera_from_world
        self._view = gl_from_world.T.reshape(-1).tolist()  # PyBullet wants column-major
        self._proj = pb.computeProjectionMatrixFOV(setup.vertical_fov_deg, setup.width / setup.height,
                                                   setup.near_m, setup.far_m, physicsClientId=client)
        self.backdrop = backdrop
        self._backdrop_z = backdrop.zbuffer(setup.near_m, setup.far_m) if backdrop else None
        # sensor noise: a few fields drawn once, 128-centred, cut at random offsets (drawing each frame: ~10 ms)
        self._noise = []
        if setup.noise_std > 0:
            rng = np.random.default_rng(0)
            shape = (setup.height + 32, setup.width + 32, 3)
            self._noise = [np.clip(rng.normal(128, setup.noise_std, shape), 0, 255).astype(np.uint8)
                           for _ in range(self.NOISE_BANK)]

    def render(self, rng: np.random.Generator | None = None) -> Rendered:
        s = self.setup
        rng = rng or np.random.default_rng()
        v = s.lighting_variation
        direction = np.array([0.4, -0.3, 1.0]) + v * rng.normal(0, 0.25, 3)
        direction[2] = abs(direction[2]) + 0.3
        colour = np.clip(1.0 + v * rng.normal(0, 0.04, 3), 0.8, 1.0)
        ambient = float(np.clip(0.6 + v * rng.normal(0, 0.06), 0.35, 0.85))
        diffuse = float(np.clip(0.4 + v * rng.normal(0, 0.06), 0.2, 0.6))
        _, _, rgba, zbuf, _ = pb.getCameraImage(
            s.width, s.height, self._view, self._proj, renderer=pb.ER_TINY_RENDERER,
            flags=pb.ER_NO_SEGMENTATION_MASK, shadow=int(s.shadows),
            lightDirection=direction.tolist(), lightColor=colour.tolist(),
            lightAmbientCoeff=ambient, lightDiffuseCoeff=diffuse,
            lightSpecularCoeff=float(np.clip(0.05 + v * abs(rng.normal(0, 0.05)), 0.0, 0.3)),
            physicsClientId=self.client)
        rgba = np.asarray(rgba, np.uint8).reshape(s.height, s.width, 4)
        bgr = cv2.cvtColor(rgba, cv2.COLOR_RGBA2BGR)
        z = np.asarray(zbuf, np.float32).reshape(s.height, s.width)
        if self.backdrop is not None:
            behind = cv2.compare(self._backdrop_z, z, cv2.CMP_LT)
            cv2.copyTo(self.backdrop.shade(direction, ambient, diffuse, colour), behind, bgr)
            z = np.minimum(z, self._backdrop_z)
        gain = 1.0 + v * rng.normal(0, 0.04)  # exposure
        if self._noise:
            dy, dx = rng.integers(0, 32, 2)
            noise = self._noise[rng.integers(len(self._noise))][dy:dy + s.height, dx:dx + s.width]
            bgr = cv2.addWeighted(bgr, gain, noise, 1.0, -128.0)
        elif gain != 1.0:
            bgr = cv2.convertScaleAbs(bgr, alpha=gain)
        depth = None
        if s.depth:
            n, f = s.near_m, s.far_m
            depth = np.where(z < 1.0, f * n / (f - (f - n) * z), 0.0).astype(np.float32)
        return Rendered(bgr, depth)


def _visual_body(client: int, shape: int, position=(0.0, 0.0, 0.0), orientation=(0.0, 0.0, 0.0, 1.0)) -> int:
    return pb.createMultiBody(baseMass=0, baseCollisionShapeIndex=-1, baseVisualShapeIndex=shape,
                              basePosition=list(position), baseOrientation=list(orientation), physicsClientId=client)


def table_texture(size_px: int = 768, seed: int = 0) -> np.ndarray:
    """A light, slightly mottled table top with faint seams every quarter (BGR)."""
    rng = np.random.default_rng(seed)
    base = np.array([196, 204, 208], np.float32)  # a pale grey-beige laminate
    coarse = cv2.resize(rng.normal(0, 6, (16, 16)).astype(np.float32), (size_px, size_px), interpolation=cv2.INTER_CUBIC)
    fine = rng.normal(0, 3, (size_px, size_px)).astype(np.float32)
    img = base[None, None, :] + (coarse + fine)[:, :, None]
    img[:: size_px // 4, :, :] -= 25
    img[:, :: size_px // 4, :] -= 25
    return np.clip(img, 0, 255).astype(np.uint8)


def table_plane(size_m: float = 2.4, top_z_m: float = 0.0) -> Plane:
    return Plane((0.0, 0.0, top_z_m), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (size_m, size_m), table_texture())


def wall_plane(y_m: float = 1.2, width_m: float = 4.0, height_m: float = 3.0) -> Plane:
    """A plain wall facing −y (towards a camera in front of the hanging object)."""
    texture = np.full((8, 8, 3), (194, 204, 199), np.uint8)
    return Plane((0.0, y_m, height_m / 2), (1.0, 0.0, 0.0), (0.0, 0.0, 1.0), (width_m, height_m), texture)


class Markers:
    """m coloured spheres, moved to the feature positions before each render."""

    def __init__(self, client: int, m: int, radius_m: float, rgba=MARKER_RGBA):
        self.client, self.radius_m = client, radius_m
        shape = pb.createVisualShape(pb.GEOM_SPHERE, radius=radius_m, rgbaColor=list(rgba), physicsClientId=client)
        self.bodies = [_visual_body(client, shape, (0.0, 0.0, -10.0)) for _ in range(m)]

    def place(self, positions_w: np.ndarray) -> None:
        for body, p in zip(self.bodies, np.asarray(positions_w, float)):
            pb.resetBasePositionAndOrientation(body, p.tolist(), [0, 0, 0, 1], physicsClientId=self.client)


class Grippers:
    """Two parallel-jaw grippers: two fingers either side of each grasped end and a palm behind it.

    A gripper's x axis is the object's tangent from end 0 towards end 1, so end 0's palm is on its −x side
    and end 1's on its +x side."""

    def __init__(self, client: int, object_radius_m: float, rgba=GRIPPER_RGBA):
        self.client = client
        finger = [0.012, 0.006, 0.015]
        gap = object_radius_m + finger[1]
        self.bodies = []
        for side in (-1.0, 1.0):
            shape = pb.createVisualShapeArray(
                [pb.GEOM_BOX] * 3, halfExtents=[[0.025, 0.03, 0.02], finger, finger],
                visualFramePositions=[[side * 0.035, 0.0, 0.0], [0.0, gap, 0.0], [0.0, -gap, 0.0]],
                physicsClientId=client)
            body = _visual_body(client, shape, (0.0, 0.0, -10.0))
            pb.changeVisualShape(body, -1, rgbaColor=list(rgba), physicsClientId=client)
            self.bodies.append(body)

    def place(self, ends_pos: np.ndarray, ends_quat: np.ndarray) -> None:
        for body, p, q in zip(self.bodies, np.asarray(ends_pos, float), np.asarray(ends_quat, float)):
            pb.resetBasePositionAndOrientation(body, p.tolist(), q.tolist(), physicsClientId=self.client)


def add_chessboard(client: int, inner_corners: tuple[int, int], square_m: float) -> tuple[int, int]:
    """A flat chessboard (white plate, black squares as real geometry, so edges are exact) lying in its own
    x-y plane with its first inner corner at the body origin. Returns (plate body, squares body)."""
    cols, rows = inner_corners[0] + 1, inner_corners[1] + 1
    margin = square_m
    w, h = cols * square_m + 2 * margin, rows * square_m + 2 * margin
    centre = np.array([cols * square_m / 2 - square_m, rows * square_m / 2 - square_m, -0.001])
    plate = pb.createVisualShape(pb.GEOM_BOX, halfExtents=[w / 2, h / 2, 0.001], rgbaColor=[0.95, 0.95, 0.95, 1],
                                 visualFramePosition=centre.tolist(), physicsClientId=client)
    verts, idx = [], []
    for i in range(rows):
        for j in range(cols):
            if (i + j) % 2:
                continue
            x0, y0, k = (j - 1) * square_m, (i - 1) * square_m, len(verts)
            verts += [[x0, y0, 0.0002], [x0 + square_m, y0, 0.0002], [x0 + square_m, y0 + square_m, 0.0002],
                      [x0, y0 + square_m, 0.0002]]
            idx += [k, k + 1, k + 2, k, k + 2, k + 3]
    squares = pb.createVisualShape(pb.GEOM_MESH, vertices=verts, indices=idx, normals=[[0, 0, 1]] * len(verts),
                                   rgbaColor=[0.04, 0.04, 0.04, 1], physicsClientId=client)
    return _visual_body(client, plate), _visual_body(client, squares)


def place_bodies(client: int, bodies, position, orientation) -> None:
    for b in bodies:
        pb.resetBasePositionAndOrientation(b, list(position), list(orientation), physicsClientId=client)
