"""Vision in the experiment's loop, in process: each tick the twin's camera renders the state, the frame
goes through the bus encoding (JPEG colour, 16-bit PNG depth: what `dlo vision` receives) and through
`dlo vision`'s pipeline, and the controller sees those features instead of the twin's ground truth.

    eyes = VisionLoop(robot, VisionLoopConfig())   # per case, after the twin's reset
    seen = eyes.look(state, motion_m)              # a services.vision.pipeline.Result
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, Field

from services.core.frames import decode_frame
from services.vision.fusion import CameraViews
from services.vision.pipeline import Result, VisionConfig
from services.robot_io.twin.camera import TwinCamera, TwinCameraConfig


class VisionLoopConfig(BaseModel):
    camera: TwinCameraConfig = Field(default_factory=TwinCameraConfig, description="the twin's camera")
    vision: VisionConfig | None = Field(None, description="the pipeline's config; None: the task's defaults")
    cameras: int = Field(1, ge=1, le=2, description="3d: 2 adds the view from above (CameraSetup.side_for_task), "
                                                    "each view its own pipeline, fused")
    bus_encoding: bool = Field(True, description="send each frame through the CameraFrame encoding and back, as "
                                                 "on the bus (False: the rendered images as they are)")


def predicted_motion(jacobian: np.ndarray | None, targets: list[int], m: int, l: int, r_dot: np.ndarray,
                     dt_s: float) -> np.ndarray | None:
    """Ĵ ṙ Δt as (m, l) feature displacements, m: the local model's prediction of the motion over the last
    step (the jacobian's rows are the targets', l per target); None unless every feature is a target."""
    if jacobian is None or sorted(targets) != list(range(m)):
        return None
    J = np.asarray(jacobian, float)
    if J.shape != (m * l, len(r_dot)):
        return None
    moved = (J @ np.asarray(r_dot, float) * dt_s).reshape(len(targets), l)
    out = np.empty((m, l))
    out[np.asarray(targets)] = moved
    return out


class VisionLoop:
    def __init__(self, robot, config: VisionLoopConfig | None = None):
        self.config = cfg = config or VisionLoopConfig()
        self.camera = TwinCamera(robot, cfg.camera.with_cameras(robot.task.name, cfg.cameras))
        vision = cfg.vision or VisionConfig(task=robot.task.name, features=len(robot.feature_s_m))
        self.views = CameraViews(vision)
        self.frames = self.valid = self.with_predicted = 0

    def look(self, state, motion_m: np.ndarray | None = None) -> Result:
        """The features of the twin's current state as vision sees them; `state`: its get_state()."""
        ends = np.asarray(state.ends_pos, float)
        frames = self.camera.render_views(self.config.cameras)
        if self.config.bus_encoding:
            frames = [decode_frame(self.camera.frame_message(seq=self.frames, frame=f)) for f in frames]
        result = self.views.process(frames, ends=ends, motion_m=motion_m)
        self.frames += 1
        self.valid += result.valid
        self.with_predicted += bool(result.valid and result.predicted.any())
        return result
