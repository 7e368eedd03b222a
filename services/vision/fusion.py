"""Several camera views of the same instant fused into one set of features. Pure.

Each view has its own pipeline and tracker (services/vision/pipeline.py); a feature seen as a whole
marker in any view is taken from the views that see it, weighted by their confidence; a feature no view
sees is the confidence-weighted mean of the views' predictions, and stays flagged as predicted. A marker
one camera loses behind the object itself is usually in plain sight of a camera beside it.

`CameraViews` is the one way frames become features: `dlo vision` (on the bus), `dlo eval --features vision`
and `dlo vision check` all hand it the frames of one instant, one camera or several.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from services.core.frames import Frame
from services.vision.pipeline import Result, VisionConfig, VisionPipeline


@dataclass(frozen=True)
class Unusable:
    """A camera's frame of this instant that cannot be used (it does not decode, does not fit its calibration)."""

    camera_name: str
    reason: str


def fuse_views(results: list[Result]) -> Result:
    """One Result of the valid views (invalid when none is); the reasons of the views that are not clean,
    in view order."""
    valid = [r for r in results if r.valid]
    reasons = "; ".join(r.reason for r in results if r.reason)
    ms = {k: sum(r.ms.get(k, 0.0) for r in results) for k in {k for r in results for k in r.ms}}
    blobs = sum(r.blobs for r in results)
    if not valid:
        return Result(None, None, reasons or "no view", blobs, ms)
    x = np.stack([r.positions for r in valid])  # (v, m, l)
    conf = np.stack([r.confidence for r in valid])  # (v, m)
    seen = ~np.stack([r.predicted if r.predicted is not None else np.zeros(len(r.positions), bool) for r in valid])
    any_seen = seen.any(axis=0)
    use = np.where(any_seen[None, :], seen, True)  # per feature: the views that see it, else all
    w = np.where(use, np.maximum(conf, 1e-6), 0.0)
    positions = (w[:, :, None] * x).sum(axis=0) / w.sum(axis=0)[:, None]
    confidence = np.where(use, conf, 0.0).max(axis=0)
    return Result(positions, confidence, reasons, blobs, ms, ~any_seen)


class CameraViews:
    """A pipeline per camera, by name (each keeps its own order from frame to frame), and their results fused."""

    def __init__(self, config: VisionConfig):
        self.config = config
        self.pipelines: dict[str, VisionPipeline] = {}

    def process(self, frames: list[Frame | Unusable], ends: np.ndarray | None = None,
                motion_m: np.ndarray | None = None) -> Result:
        """The features of one instant from each camera's frame of it (VisionPipeline.process: `ends`,
        `motion_m`), fused in camera-name order when there are several."""
        results = []
        for frame in sorted(frames, key=lambda f: f.camera_name):
            if frame.camera_name not in self.pipelines:
                self.pipelines[frame.camera_name] = VisionPipeline(self.config)
            pipeline = self.pipelines[frame.camera_name]
            if isinstance(frame, Unusable):
                pipeline.tracker.miss()
                results.append(Result(None, None, frame.reason))
            else:
                results.append(pipeline.process(frame, ends, motion_m))
        return results[0] if len(results) == 1 else fuse_views(results)

    def miss(self) -> None:
        """An instant without usable frames: every camera's prediction runs on (VisionPipeline's tracker.miss)."""
        for pipeline in self.pipelines.values():
            pipeline.tracker.miss()
