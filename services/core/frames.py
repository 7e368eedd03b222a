"""CameraFrame messages to and from images: JPEG/PNG colour, 16-bit PNG depth, K and pose alongside."""

from __future__ import annotations

import base64
from dataclasses import dataclass

import cv2
import numpy as np

from schemas.messages import CameraFrame
from services.core.camera import CameraModel

DEPTH_SCALE_M = 0.0001
"""Depth unit of the frames we publish: 0.1 mm, so uint16 reaches 6.5 m."""


@dataclass
class Frame:
    """A decoded frame: BGR image, optional metric depth (camera z, m; 0 = none) and its camera."""

    bgr: np.ndarray
    camera: CameraModel
    depth_m: np.ndarray | None = None
    plane_z_m: float | None = None
    marker_radius_m: float | None = None
    seq: int = 0
    step: int | None = None
    sim_time_s: float | None = None
    stamp_ns: int | None = None
    capture_ns: int | None = None  # when the camera took it, ns since the Unix epoch
    camera_name: str = "top"  # which camera of the rig (CameraFrame.camera)


def encode_frame(frame: Frame, *, encoding: str = "jpeg", jpeg_quality: int = 90) -> CameraFrame:
    cam = frame.camera
    params = [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality] if encoding == "jpeg" else [cv2.IMWRITE_PNG_COMPRESSION, 1]
    ok, data = cv2.imencode(".jpg" if encoding == "jpeg" else ".png", frame.bgr, params)
    if not ok:
        raise ValueError("the colour image could not be encoded")
    depth_b64 = None
    if frame.depth_m is not None:
        units = np.clip(np.round(np.nan_to_num(frame.depth_m, nan=0.0) / DEPTH_SCALE_M), 0, 65535).astype(np.uint16)
        ok, png = cv2.imencode(".png", units, [cv2.IMWRITE_PNG_COMPRESSION, 1])
        if not ok:
            raise ValueError("the depth image could not be encoded")
        depth_b64 = base64.b64encode(png.tobytes()).decode()
    extra = {"stamp_ns": frame.stamp_ns} if frame.stamp_ns is not None else {}
    return CameraFrame(
        seq=frame.seq, camera=frame.camera_name, width=cam.width, height=cam.height, encoding=encoding,
        data_b64=base64.b64encode(data.tobytes()).decode(), depth_b64=depth_b64, depth_scale_m=DEPTH_SCALE_M,
        intrinsics=cam.K.tolist(), distortion=cam.distortion.tolist(), world_from_camera=cam.world_from_camera.tolist(),
        step=frame.step, sim_time_s=frame.sim_time_s, plane_z_m=frame.plane_z_m,
        marker_radius_m=frame.marker_radius_m, capture_ns=frame.capture_ns, **extra)


def decode_frame(msg: CameraFrame) -> Frame:
    """Images and camera of a CameraFrame; raises ValueError when an image does not decode or fit."""
    bgr = cv2.imdecode(np.frombuffer(base64.b64decode(msg.data_b64), np.uint8), cv2.IMREAD_COLOR)
    if bgr is None or bgr.shape[:2] != (msg.height, msg.width):
        raise ValueError(f"colour image does not decode to {msg.width}x{msg.height}")
    depth = None
    if msg.depth_b64:
        units = cv2.imdecode(np.frombuffer(base64.b64decode(msg.depth_b64), np.uint8), cv2.IMREAD_UNCHANGED)
        if units is None or units.shape != (msg.height, msg.width) or units.dtype != np.uint16:
            raise ValueError(f"depth image is not a {msg.width}x{msg.height} 16-bit image")
        depth = units.astype(np.float32) * np.float32(msg.depth_scale_m)
    cam = CameraModel(K=np.asarray(msg.intrinsics, float), world_from_camera=np.asarray(msg.world_from_camera, float),
                      width=msg.width, height=msg.height, distortion=np.asarray(msg.distortion, float))
    return Frame(bgr=bgr, camera=cam, depth_m=depth, plane_z_m=msg.plane_z_m, marker_radius_m=msg.marker_radius_m,
                 seq=msg.seq, step=msg.step,
                 sim_time_s=msg.sim_time_s, stamp_ns=msg.stamp_ns, capture_ns=msg.capture_ns, camera_name=msg.camera)
