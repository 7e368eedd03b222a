"""One camera frame to ordered feature positions: detect, back-project, judge, order; through occlusion,
merges and markers out of view, every feature still, the unseen ones predicted and flagged. No I/O."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from pydantic import BaseModel, Field

from schemas.messages import FeaturePositions
from schemas.tasks import DEFAULT_FEATURES, task_spec
from services.core.camera import CameraModel, backproject_to_plane, backproject_with_depth, depth_along_axis, pixel_rays
from services.vision.detect import Blobs, DetectorConfig, Judgement, detect_blobs, judge_blobs, merged_count
from services.core.frames import Frame
from services.vision.occlusion import MERGED, PARTIAL, WHOLE, Observations
from services.vision.track import FeatureTracker, TrackerConfig

DEFAULT_MARKER_RADIUS_M = 0.011
MERGED_MIN_RATIO = 1.2
"""A blob judged merged (or concave) is taken as two or more markers only above this multiple of a marker's area."""


class VisionConfig(BaseModel):
    task: str = Field("2d", description="2d / real2d: positions on the table plane (x, y); 3d: x, y, z from depth")
    features: int = Field(DEFAULT_FEATURES, ge=1, le=64, description="m, the number of markers on the object")
    marker_radius_m: float | None = Field(None, gt=0, description="radius of a (spherical) marker, m; None: from the "
                                                                   "frame (the twin says), else 11 mm")
    plane_z_m: float | None = Field(None, description="2D: world z of the marker centres; None: from the frame/calibration, m")
    depth_window_px: int = Field(1, ge=0, le=5, description="3D: half-size of the window the depth is read in, px")
    detector: DetectorConfig = Field(default_factory=DetectorConfig)
    tracker: TrackerConfig = Field(default_factory=TrackerConfig)


@dataclass
class Result:
    """Feature positions of one frame, or the reason the frame is unusable."""

    positions: np.ndarray | None  # (m, l) m, ordered from end 0
    confidence: np.ndarray | None  # (m,)
    reason: str = ""  # invalid: why; valid: "" or what hid markers (then some features are predicted)
    blobs: int = 0
    ms: dict[str, float] = field(default_factory=dict)
    predicted: np.ndarray | None = None  # (m,) bool: not seen as a whole marker in this frame

    @property
    def valid(self) -> bool:
        return self.positions is not None

    def message(self, seq: int, step: int | None = None, sim_time_s: float | None = None,
                capture_ns: int | None = None) -> FeaturePositions:
        if not self.valid:
            return FeaturePositions(source="vision", seq=seq, step=step, sim_time_s=sim_time_s, capture_ns=capture_ns,
                                    positions=[], valid=False, reason=self.reason[:500])
        predicted = np.zeros(len(self.positions), bool) if self.predicted is None else self.predicted
        return FeaturePositions(source="vision", seq=seq, step=step, sim_time_s=sim_time_s, capture_ns=capture_ns,
                                positions=self.positions.tolist(), confidence=self.confidence.tolist(),
                                predicted=predicted.tolist())


def marker_centres(blobs: Blobs, frame: Frame, plane_z_m: float, radius_m: float, window_px: int) -> np.ndarray:
    """World positions (k, 3) of the marker centres seen as `blobs`; NaN rows where that is unknown.

    With a depth image: the depth of the marker's surface at its centroid, pushed one radius further
    along the ray. Without: the ray through the centroid meets the plane of the marker centres.
    """
    cam = frame.camera
    if frame.depth_m is None:
        return backproject_to_plane(cam, blobs.centroids, plane_z_m)
    h, w = frame.depth_m.shape
    surface = np.full(len(blobs), np.nan)
    for i, (u, v) in enumerate(np.rint(blobs.centroids).astype(int)):
        patch = frame.depth_m[max(v - window_px, 0):min(v + window_px + 1, h), max(u - window_px, 0):min(u + window_px + 1, w)]
        good = patch[patch > 0]
        if good.size:
            surface[i] = np.median(good)
    on_surface = backproject_with_depth(cam, blobs.centroids, surface)
    rays = pixel_rays(cam, blobs.centroids) @ cam.world_from_camera[:3, :3].T
    return on_surface + radius_m * rays / np.linalg.norm(rays, axis=1, keepdims=True)


def nearest_surface_centres(blobs: Blobs, frame: Frame, radius_m: float, percentile: float = 10.0) -> np.ndarray:
    """3D, for cut or merged markers: the nearest marker-coloured surface of each blob (a low percentile of
    the depth over its mask, not at its centroid, which may fall on what hides it), pushed one radius
    along the ray through the centroid; NaN rows where the blob has no depth."""
    cam, depth = frame.camera, frame.depth_m
    surface = np.full(len(blobs), np.nan)
    for i, ((x, y, w, h), mask) in enumerate(zip(blobs.boxes, blobs.masks)):
        d = depth[y:y + h, x:x + w][mask > 0]
        d = d[d > 0]
        if d.size:
            surface[i] = np.percentile(d, percentile)
    rays = pixel_rays(cam, blobs.centroids) @ cam.world_from_camera[:3, :3].T
    return (backproject_with_depth(cam, blobs.centroids, surface)
            + radius_m * rays / np.linalg.norm(rays, axis=1, keepdims=True))


def observations(judged: Judgement, centres_w: np.ndarray, frame: Frame, radius_m: float, l: int) -> Observations:
    """The frame's markers as the occlusion tracker takes them: whole, cut (with how far off its centre may
    be: r·(1 − visible fraction)) or merged (standing for 2+ markers, within (k − 1)·r in 2D; unbounded in
    3D, where the hidden one may be anywhere behind); blobs without a position are left out."""
    markers = judged.markers
    merged = judged.merged & (judged.ratio > MERGED_MIN_RATIO)  # a concave blob of one marker's area is one cut marker
    kind = np.where(merged, MERGED, np.where(judged.cut | judged.merged, PARTIAL, WHOLE))
    count = np.where(merged, merged_count(judged.ratio), 1)
    centres = np.asarray(centres_w, float).copy()
    if frame.depth_m is not None and (kind != WHOLE).any():
        odd = kind != WHOLE
        centres[odd] = nearest_surface_centres(markers.select(odd), frame, radius_m)
    slack = np.where(kind == PARTIAL, radius_m * (1 - np.clip(judged.ratio, 0, 1)),
                     np.where(kind == MERGED, (count - 1) * radius_m if frame.depth_m is None else np.inf, 0.0))
    ok = ~np.isnan(centres).any(axis=1)
    return Observations(centres[ok][:, :l], kind[ok], count[ok], slack[ok], judged.confidence[ok])


def expected_marker_area_px(cam: CameraModel, centres_w: np.ndarray, radius_m: float) -> np.ndarray:
    z = depth_along_axis(cam, np.nan_to_num(centres_w, nan=0.0))
    return np.pi * (cam.focal_px * radius_m / np.maximum(z, 1e-6)) ** 2


class VisionPipeline:
    """Keeps the order between frames; call `process` with every frame, in order."""

    def __init__(self, config: VisionConfig | None = None):
        self.config = config or VisionConfig()
        self.l = task_spec(self.config.task).l
        self.tracker = FeatureTracker(self.config.features, self.config.tracker)

    def process(self, frame: Frame, ends: np.ndarray | None = None, motion_m: np.ndarray | None = None) -> Result:
        """`ends`: world positions (2, 3) of the grasped ends, or (1, 3) of end 0 only: needed to start (and
        restart) the order along the object; in between, frames follow the previous order. `motion_m` (m, l):
        the features' expected motion since the last frame (Ĵ ṙ Δt) when the caller knows it, else the tracker
        predicts with each feature's last velocity."""
        cfg = self.config
        t0 = time.perf_counter()
        blobs = detect_blobs(frame.bgr, cfg.detector)
        t1 = time.perf_counter()
        plane_z = cfg.plane_z_m if cfg.plane_z_m is not None else frame.plane_z_m
        if self.l == 3 and frame.depth_m is None:
            return self._invalid("a 3D task needs depth images", blobs, t0, t1)
        if frame.depth_m is None and plane_z is None:
            return self._invalid("no marker plane height (frame without plane_z_m and no --calib)", blobs, t0, t1)
        radius = cfg.marker_radius_m or frame.marker_radius_m or DEFAULT_MARKER_RADIUS_M
        centres = marker_centres(blobs, frame, plane_z, radius, cfg.depth_window_px)
        judged = judge_blobs(blobs, expected_marker_area_px(frame.camera, centres, radius), cfg.features, cfg.detector)
        centres = centres[judged.keep]
        tracker = self.tracker
        why = judged.reason or ("no depth at a marker" if np.isnan(centres).any() else "")
        if not why:
            points = centres[:, : self.l]
            ordered = tracker.update(points, ends, motion_m, miss_on_failure=tracker.positions is None)
            if ordered.index is not None:
                margin_factor = np.clip(ordered.margin_m / max(4 * cfg.tracker.min_margin_m, 1e-9), 0.0, 1.0)
                confidence = judged.confidence[ordered.index] * margin_factor
                return Result(points[ordered.index], confidence, "", len(blobs), self._ms(t0, t1),
                              np.zeros(cfg.features, bool))
            why = ordered.reason
        if tracker.positions is None:
            return self._invalid(why, blobs, t0, t1)
        out = tracker.follow(observations(judged, centres, frame, radius, self.l), motion_m)
        if isinstance(out, str):
            return Result(None, None, f"{out} ({why})", len(blobs), self._ms(t0, t1))
        return Result(out.positions, out.confidence, why, len(blobs), self._ms(t0, t1), out.predicted)

    @staticmethod
    def _ms(t0: float, t1: float) -> dict[str, float]:
        return {"detect": (t1 - t0) * 1e3, "locate": (time.perf_counter() - t1) * 1e3}

    def _invalid(self, reason: str, blobs: Blobs, t0: float, t1: float) -> Result:
        self.tracker.miss()
        return Result(None, None, reason, len(blobs), self._ms(t0, t1))

