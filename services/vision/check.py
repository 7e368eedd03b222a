"""`dlo vision check`: how well vision recovers the twin's ground truth.

The twin moves its grippers as in data collection (services.robot_io.motion.RandomMotion: piecewise-
constant random velocities kept in a safe region); after
every step the camera renders a frame, the frame goes through the bus encoding (JPEG, 16-bit PNG depth)
and the same pipeline the service runs, and the positions are compared with the twin's features.
A swapped order counts as the error it is, and so does a predicted feature (hidden, cut, merged, out
of view) far from the truth; frames published as invalid are counted, not scored.
"""

from __future__ import annotations

import time
from collections import Counter

import numpy as np
from tqdm import tqdm

from schemas.paper import CONTROL_PERIOD_S
from services.core.frames import decode_frame
from services.robot_io.twin.camera import TwinCamera, TwinCameraConfig
from services.vision.fusion import CameraViews
from services.vision.pipeline import VisionConfig


def _kind(reason: str) -> str:
    """The kind of a reason, without its numbers."""
    return reason.split(":")[0].split(" (")[0].split(" at ")[0]


def run_check(task: str = "2d", dlo: str = "test", dlo_seed: int | None = None, frames: int = 50, seed: int = 0,
              camera: TwinCameraConfig | None = None, vision: VisionConfig | None = None,
              progress: bool = True, cameras: int = 1) -> dict:
    """`cameras` 2 (3D): the front camera and CameraSetup.side_for_task's, each with its own pipeline, fused
    (services/vision/fusion.py)."""
    from services.robot_io.motion import RandomMotion
    from services.robot_io.twin import TwinConfig, TwinRobot, resolve_one

    robot = TwinRobot(TwinConfig(task=task, dlo=resolve_one(dlo, dlo_seed)))
    robot.connect()
    try:
        cam = TwinCamera(robot, (camera or TwinCameraConfig(seed=seed)).with_cameras(task, cameras))
        views = CameraViews(vision or VisionConfig(task=task, features=robot.config.features))
        motion = RandomMotion(robot.task, robot.config.dlo.length_m, np.random.default_rng(seed))
        errors, predicted, reasons, predicted_why = [], [], Counter(), Counter()
        render_ms, codec_ms, core_ms = [], [], []
        for k in tqdm(range(frames), desc=f"vision check {task}", disable=not progress, unit="frame"):
            before = robot.get_state()
            if robot.send_action(motion.next(before.ends_pos, before.ends_quat), CONTROL_PERIOD_S).clipped:
                motion.reject()
            t0 = time.perf_counter()
            rendered = cam.render_views(cameras)
            t1 = time.perf_counter()
            decoded = [decode_frame(cam.frame_message(seq=k, step=k, frame=f)) for f in rendered]
            t2 = time.perf_counter()
            state = robot.get_state()
            result = views.process(decoded, ends=state.ends_pos)
            render_ms.append((t1 - t0) * 1e3)
            codec_ms.append((t2 - t1) * 1e3)
            core_ms.append(sum(result.ms.values()))
            if result.valid:
                errors.append(np.linalg.norm(result.positions - state.features, axis=1))
                predicted.append(result.predicted)
                if result.predicted.any():
                    predicted_why[_kind(result.reason)] += 1
            else:
                reasons[_kind(result.reason)] += 1
    finally:
        robot.disconnect()
    err_mm = np.concatenate(errors) * 1e3 if errors else np.array([np.nan])
    flags = np.concatenate(predicted) if predicted else np.zeros(0, bool)
    pred_mm = err_mm[flags] if flags.any() else np.array([np.nan])
    return {
        "task": task, "cameras": cameras, "dlo": robot.config.dlo.name, "diameter_mm": round(robot.config.dlo.diameter_m * 1e3, 1),
        "frames": frames, "valid_frames": len(errors),
        "mean_error_mm": round(float(np.mean(err_mm)), 3), "p95_error_mm": round(float(np.percentile(err_mm, 95)), 3),
        "max_error_mm": round(float(np.max(err_mm)), 3),
        "frames_with_predicted": sum(bool(p.any()) for p in predicted),
        "predicted_features": int(flags.sum()),
        "predicted_mean_error_mm": round(float(np.mean(pred_mm)), 3),
        "predicted_max_error_mm": round(float(np.max(pred_mm)), 3),
        "predicted_because": dict(predicted_why),
        "ms_per_frame": round(float(np.mean(core_ms)), 3),
        "render_ms_per_frame": round(float(np.mean(render_ms)), 1),
        "codec_ms_per_frame": round(float(np.mean(codec_ms)), 2),
        "invalid_reasons": dict(reasons),
    }
