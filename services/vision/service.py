"""The `dlo vision` service: camera frames in, FeaturePositions(source="vision") out on FEATURES_VISION.

Frames come from the bus (CAMERA_FRAME, newest first: a slow frame is skipped, never queued), a camera
or files. The grasped ends, needed to start the order along the object, come from ROBOT_STATE (or
--ends). Every frame gets an answer: positions with per-feature confidence, or valid=false with the
reason (a missing, merged or cut marker, an ambiguous order, a frame that does not decode, ...).
"""

from __future__ import annotations

import time

import numpy as np

from schemas.keys import CAMERA_FRAME, FEATURES_VISION, ROBOT_STATE
from schemas.messages import CameraFrame, FeaturePositions
from services.bus import BusConfig
from services.bus.lifecycle import Service, run_service
from services.bus.typed import Invalid
from services.vision.calibration import Calibration
from services.vision.frames import Frame, decode_frame
from services.vision.pipeline import VisionConfig, VisionPipeline
from services.vision.sources import SourceSpec, local_frames

SERVICE = "vision"


class VisionShell:
    """Runs the pipeline on each frame and publishes the answer; keeps health in step with it."""

    def __init__(self, svc: Service, config: VisionConfig, calib: Calibration | None = None,
                 ends: np.ndarray | None = None):
        self.svc, self.config, self.calib = svc, config, calib
        self.pipeline = VisionPipeline(config)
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

    def handle_message(self, msg: CameraFrame) -> FeaturePositions:
        try:
            frame = decode_frame(msg)
        except Exception as e:  # noqa: BLE001 - bytes from the network may break a decoder in any way
            return self.refuse(f"camera frame {msg.seq} does not decode: {e}", msg.step, msg.sim_time_s)
        return self.handle(frame)

    def handle(self, frame: Frame) -> FeaturePositions:
        if self.calib is not None:
            if (frame.bgr.shape[1], frame.bgr.shape[0]) != (self.calib.width, self.calib.height):
                return self.refuse(f"frame is {frame.bgr.shape[1]}x{frame.bgr.shape[0]} px but the calibration is for "
                                   f"{self.calib.width}x{self.calib.height}", frame.step, frame.sim_time_s)
            frame.camera, frame.plane_z_m = self.calib.camera(), self.calib.plane_z_m
        try:
            result = self.pipeline.process(frame, self.ends())
        except Exception as e:  # noqa: BLE001 - a bad frame must not take the service down
            self.svc.log.exception("frame %s failed", frame.seq)
            return self.refuse(f"{type(e).__name__}: {e}", frame.step, frame.sim_time_s)
        return self.publish(result.message(self.seq, frame.step, frame.sim_time_s, frame.capture_ns))

    def refuse(self, reason: str, step: int | None = None, sim_time_s: float | None = None) -> FeaturePositions:
        self.pipeline.tracker.miss()
        return self.publish(FeaturePositions(source="vision", seq=self.seq, step=step, sim_time_s=sim_time_s,
                                             positions=[], valid=False, reason=reason[:500]))

    def on_invalid(self, bad: Invalid) -> None:
        self.refuse(f"camera frame rejected: {bad.error}")

    def publish(self, msg: FeaturePositions) -> FeaturePositions:
        self.pub.put(msg)
        self.seq += 1
        self.frames += 1
        self.valid_frames += msg.valid
        health = ("running", "") if msg.valid else ("degraded", msg.reason)
        if health != self.health:
            self.health = health
            self.svc.bus.health(SERVICE, *health)
            if not msg.valid:
                self.svc.log.warning("frames invalid: %s", msg.reason)
            else:
                self.svc.log.info("frames valid again")
        return msg


def run(source: SourceSpec, bus_config: BusConfig, config: VisionConfig, calib: Calibration | None = None,
        ends: np.ndarray | None = None, fps: float = 10.0) -> None:
    if source.kind != "bus" and calib is None:
        raise ValueError(f"a {source.kind} source needs --calib calib.json (from `dlo calibrate`)")
    with run_service(SERVICE, bus_config) as svc:
        shell = VisionShell(svc, config, calib, ends)
        svc.log.info("vision for task %s, %d markers, frames from %s", config.task, config.features, source.kind)
        if source.kind == "bus":
            frames = svc.bus.latest(CAMERA_FRAME, on_invalid=shell.on_invalid)
            seen = 0
            while not svc.stop.is_set():
                msg = frames.wait_for(lambda _: frames.count != seen, 0.5)
                if msg is not None:
                    seen = frames.count
                    shell.handle_message(msg)
        else:
            shell.pub.wait_matched(2.0)  # a replay nobody hears is lost: give subscribers a moment to connect
            period_s = 1.0 / fps
            next_s = time.monotonic()
            for seq, bgr in enumerate(local_frames(source)):
                if svc.stop.is_set():
                    break
                shell.handle(Frame(bgr=bgr, camera=calib.camera(), plane_z_m=calib.plane_z_m, seq=seq,
                                   capture_ns=time.time_ns()))
                next_s += period_s
                svc.wait(max(0.0, next_s - time.monotonic()))
        svc.log.info("%d of %d frames valid", shell.valid_frames, shell.frames)
