"""The `dlo vision` service: camera frames in, FeaturePositions(source="vision") out on FEATURES_VISION.

Frames come from the bus (CAMERA_FRAME, newest first: a slow frame is skipped, never queued), a camera
or files. With `cameras` > 1 the frames of one instant, one per camera (CameraFrame.camera names it),
go through a pipeline each and are fused (services/vision/fusion.py, as `dlo eval --features vision`
does; grouped by services/vision/frame_sets.py). The grasped ends, needed to start the order along the
object, come from ROBOT_STATE (or --ends). Every frame (set) gets an answer: positions with per-feature
confidence, or valid=false with the reason (a missing, merged or cut marker, an ambiguous order, a frame
that does not decode, ...).
"""

from __future__ import annotations

import time

import numpy as np

from schemas.keys import CAMERA_FRAME, FEATURES_VISION, ROBOT_STATE
from schemas.messages import CameraFrame, FeaturePositions
from services.bus import BusConfig
from services.bus.lifecycle import Service, run_service
from services.bus.typed import Invalid
from services.vision.calibration import Calibration, CameraSet
from services.vision.frame_sets import FrameSets
from services.core.frames import Frame, decode_frame
from services.vision.fusion import CameraViews, Unusable
from services.vision.pipeline import VisionConfig
from services.vision.sources import SourceSpec, local_frames

SERVICE = "vision"


class VisionShell:
    """Runs the views' pipelines on each instant's frames and publishes the answer; keeps health in step."""

    def __init__(self, svc: Service, config: VisionConfig, calib: Calibration | CameraSet | None = None,
                 ends: np.ndarray | None = None):
        self.svc, self.config, self.calib = svc, config, calib
        self.views = CameraViews(config)
        self.fixed_ends = ends
        self.robot_state = svc.bus.latest(ROBOT_STATE)
        self.pub = svc.bus.publisher(FEATURES_VISION)
        self.seq = 0
        self.health = ("running", "")
        self.valid_frames = self.frames = 0

    def ends(self) -> np.ndarray | None:
        if self.fixed_ends is not None:
            return self.fixed_ends
        state = self.robot_state.value
        return None if state is None else np.asarray(state.ends_pos, float)

    def handle_messages(self, msgs: list[CameraFrame], missing: list[str] = ()) -> FeaturePositions:
        """The frames of one instant (one per camera); `missing`: why other cameras have none."""
        frames = [self.usable(msg) for msg in msgs]
        frame = next((f for f in frames if isinstance(f, Frame)), None)
        if frame is None:
            return self.refuse("; ".join([f.reason for f in frames] + list(missing)), msgs[0].step, msgs[0].sim_time_s)
        return self.handle(frames, frame, missing)

    def usable(self, msg: CameraFrame) -> Frame | Unusable:
        """The decoded frame with its camera's calibration, or why it cannot be used."""
        try:
            frame = decode_frame(msg)
        except Exception as e:  # noqa: BLE001 - bytes from the network may break a decoder in any way
            return Unusable(msg.camera, f"camera frame {msg.seq} does not decode: {e}")
        calib = self.calib
        if isinstance(calib, CameraSet):
            calib = calib.cameras.get(msg.camera)
            if calib is None:
                return Unusable(msg.camera, f"no calibration of camera {msg.camera!r} in --calib "
                                            f"(it holds {sorted(self.calib.cameras)})")
        if calib is not None:
            if (frame.bgr.shape[1], frame.bgr.shape[0]) != (calib.width, calib.height):
                return Unusable(msg.camera, f"frame is {frame.bgr.shape[1]}x{frame.bgr.shape[0]} px but the "
                                            f"calibration is for {calib.width}x{calib.height}")
            frame.camera, frame.plane_z_m = calib.camera(), calib.plane_z_m
        return frame

    def handle(self, frames: list[Frame | Unusable], frame: Frame, missing: list[str] = ()) -> FeaturePositions:
        """`frame`: the one whose step, times and capture stamp the answer carries."""
        try:
            result = self.views.process(frames, self.ends())
        except Exception as e:  # noqa: BLE001 - a bad frame must not take the service down
            self.svc.log.exception("frame %s failed", frame.seq)
            return self.refuse(f"{type(e).__name__}: {e}", frame.step, frame.sim_time_s)
        if missing and not result.valid:
            result.reason = "; ".join([result.reason, *missing])
        return self.publish(result.message(self.seq, frame.step, frame.sim_time_s, frame.capture_ns), "; ".join(missing))

    def refuse(self, reason: str, step: int | None = None, sim_time_s: float | None = None) -> FeaturePositions:
        self.views.miss()
        return self.publish(FeaturePositions(source="vision", seq=self.seq, step=step, sim_time_s=sim_time_s,
                                             positions=[], valid=False, reason=reason[:500]))

    def on_invalid(self, bad: Invalid) -> None:
        self.refuse(f"camera frame rejected: {bad.error}")

    def publish(self, msg: FeaturePositions, degraded: str = "") -> FeaturePositions:
        """`degraded`: what is wrong though the answer is valid (a camera left out)."""
        self.pub.put(msg)
        self.seq += 1
        self.frames += 1
        self.valid_frames += msg.valid
        health = ("degraded", msg.reason or degraded) if not msg.valid or degraded else ("running", "")
        if health != self.health:
            self.health = health
            self.svc.bus.health(SERVICE, *health)
            if not msg.valid or degraded:
                self.svc.log.warning("frames %s: %s", "valid" if msg.valid else "invalid", health[1])
            else:
                self.svc.log.info("frames valid again")
        return msg


def run(source: SourceSpec, bus_config: BusConfig, config: VisionConfig, calib: Calibration | CameraSet | None = None,
        ends: np.ndarray | None = None, fps: float = 10.0, cameras: int = 1, camera_name: str | None = None) -> None:
    """`cameras`: how many cameras' frames of each instant to fuse (bus only); `camera_name`: take only
    that camera's frames (default: the first `cameras` cameras seen)."""
    if source.kind != "bus" and calib is None:
        raise ValueError(f"a {source.kind} source needs --calib calib.json (from `dlo calibrate`)")
    if source.kind != "bus" and cameras > 1:
        raise ValueError(f"--cameras {cameras} fuses the cameras on the bus; a {source.kind} source is one camera")
    if isinstance(calib, CameraSet) and source.kind != "bus":
        raise ValueError("a --calib file of several cameras needs --camera NAME for a local source")
    with run_service(SERVICE, bus_config) as svc:
        shell = VisionShell(svc, config, calib, ends)
        svc.log.info("vision for task %s, %d markers, frames from %s (%d camera%s)", config.task, config.features,
                     source.kind, cameras, "s" if cameras > 1 else "")
        if source.kind == "bus":
            sets = FrameSets(cameras, (camera_name,) if camera_name else ())

            def take(msg: CameraFrame) -> None:
                if not sets.add(msg) and sets.ignored[msg.camera] == 1:  # said once per camera
                    svc.log.warning("ignoring the frames of camera %r: taking %s (--cameras %d)", msg.camera,
                                    ", ".join(sets.names), cameras)

            svc.bus.subscribe(CAMERA_FRAME, take, on_invalid=shell.on_invalid)
            while not svc.stop.is_set():
                got = sets.wait(0.5)
                if got is not None:
                    shell.handle_messages(got.frames, got.missing)
        else:
            shell.pub.wait_matched(2.0)  # a replay nobody hears is lost: give subscribers a moment to connect
            period_s = 1.0 / fps
            next_s = time.monotonic()
            for seq, bgr in enumerate(local_frames(source)):
                if svc.stop.is_set():
                    break
                frame = Frame(bgr=bgr, camera=calib.camera(), plane_z_m=calib.plane_z_m, seq=seq,
                              capture_ns=time.time_ns(), camera_name=camera_name or "top")
                shell.handle([frame], frame)
                next_s += period_s
                svc.wait(max(0.0, next_s - time.monotonic()))
        svc.log.info("%d of %d frames valid", shell.valid_frames, shell.frames)
