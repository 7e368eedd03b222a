"""The twin's camera: dresses a TwinRobot's PyBullet world like the paper's rig and renders its frames.

    camera = TwinCamera(robot)                 # robot: a connected TwinRobot
    frame = camera.render()                    # services.core.frames.Frame (BGR, depth in 3D, camera)
    msg = camera.frame_message(seq=0, step=3)  # a CameraFrame for the bus
    msgs = camera.frame_messages(seq=0, step=3)  # one of each camera (extra_cameras), of the same instant

2D: a calibrated RGB camera above the table; 3D: an RGB-D camera in front of the hanging object. The
object gets a cable colour, red spherical markers at its features, a gripper at each end, a textured
table (and a wall behind the hanging object). All of it is visual only: the physics is untouched (the
twin's own visual-only table plane is moved out of sight: the camera draws its table as a backdrop).
The twin rebuilds its world on reset(); the dressing follows (it is redone when the chain changes).
"""

from __future__ import annotations

import time
from typing import Literal

import numpy as np
import pybullet as pb
from pydantic import BaseModel, Field

from schemas.messages import CameraFrame
from services.core.frames import Frame, encode_frame
from services.robot_io.twin.render import CABLE_RGBA, Backdrop, CameraSetup, Grippers, Markers, Renderer, table_plane, wall_plane


class TwinCameraConfig(BaseModel):
    camera: CameraSetup | None = Field(None, description="None: the task's default camera (CameraSetup.for_task)")
    extra_cameras: list[CameraSetup] = Field(default_factory=list, max_length=3,
                                             description="more views of the same scene (render_views), e.g. "
                                                         "CameraSetup.side_for_task('3d')")
    marker_radius_m: float | None = Field(None, gt=0, description="None: 11 mm, or 4 mm more than the object's radius")
    encoding: Literal["jpeg", "png"] = Field("jpeg", description="colour image compression on the bus")
    jpeg_quality: int = Field(90, ge=10, le=100)
    seed: int = Field(0, description="lighting and sensor noise draws")

    def with_cameras(self, task: str, cameras: int) -> "TwinCameraConfig":
        """These cameras, or for `cameras` 2 (3d) the task's camera and the side view (CameraSetup.side_for_task)."""
        if cameras == 1:
            return self
        if cameras != 2:
            raise ValueError(f"the twin renders 1 or 2 cameras, not {cameras}")
        return self.model_copy(update={"extra_cameras": [CameraSetup.side_for_task(task)]})


def _scenery(client: int, exclude: int) -> list[int]:
    """Bodies that are only drawn: static (mass 0) and without collision shapes (moving them moves nothing)."""
    bodies = [pb.getBodyUniqueId(i, physicsClientId=client) for i in range(pb.getNumBodies(physicsClientId=client))]
    return [b for b in bodies if b != exclude and pb.getNumJoints(b, physicsClientId=client) == 0
            and pb.getDynamicsInfo(b, -1, physicsClientId=client)[0] == 0
            and not pb.getCollisionShapeData(b, -1, physicsClientId=client)]


def marker_radius_for(diameter_m: float) -> float:
    """Markers must stand out of the object all round: 11 mm, or 4 mm more than its radius."""
    return max(0.011, diameter_m / 2 + 0.004)


class TwinCamera:
    def __init__(self, robot, config: TwinCameraConfig | None = None):
        self.robot = robot
        self.config = config or TwinCameraConfig()
        self.setup = self.config.camera or CameraSetup.for_task(robot.task.name)
        self.marker_radius_m = self.config.marker_radius_m or marker_radius_for(robot.config.dlo.diameter_m)
        self.rng = np.random.default_rng(self.config.seed)
        planes = [table_plane(3.0, 0.0)] + ([wall_plane()] if robot.task.l == 3 else [])
        self.setups = [self.setup, *self.config.extra_cameras]
        names = [setup.name for setup in self.setups]
        if len(set(names)) != len(names):
            raise ValueError(f"the twin's cameras need distinct names (CameraSetup.name), got {names}")
        self.backdrops = [Backdrop(setup.model(), planes) for setup in self.setups]
        self.backdrop = self.backdrops[0]
        self._dressed_chain = None
        self.renderer: Renderer | None = None
        self.renderers: list[Renderer] = []

    def _dress(self) -> None:
        robot, c = self.robot, self.robot.client
        chain = robot.chain
        if chain is None:
            raise RuntimeError("the twin is not connected")
        if chain is self._dressed_chain:
            return
        for link in range(-1, pb.getNumJoints(chain.body, physicsClientId=c)):
            pb.changeVisualShape(chain.body, link, rgbaColor=list(CABLE_RGBA), physicsClientId=c)
        for body in _scenery(c, exclude=chain.body):
            # the twin's own table plane: replaced by the camera's backdrop (same place, far cheaper to draw)
            pb.resetBasePositionAndOrientation(body, [0, 0, -100.0], [0, 0, 0, 1], physicsClientId=c)
        self.markers = Markers(c, len(robot.feature_s_m), self.marker_radius_m)
        self.grippers = Grippers(c, robot.config.dlo.diameter_m / 2)
        if self.renderer is None or self.renderer.client != c:
            self.renderers = [Renderer(c, setup, backdrop) for setup, backdrop in zip(self.setups, self.backdrops)]
            self.renderer = self.renderers[0]
        self._dressed_chain = chain

    def render(self) -> Frame:
        """A frame of the twin as it is now, with the camera it was taken with."""
        return self.render_views(1)[0]

    def render_views(self, count: int | None = None) -> list[Frame]:
        """A frame of each camera (the first `count`), all of the same instant."""
        self._dress()
        robot = self.robot
        features = robot.observe().features  # (m, 3)
        self.markers.place(features)
        state = robot.get_state()
        self.grippers.place(state.ends_pos, state.ends_quat)
        captured_ns = time.time_ns()  # the twin's shutter: the state drawn is the state now
        plane = float(np.mean(features[:, 2])) if robot.task.l == 2 else None
        frames = []
        for setup, renderer in zip(self.setups, self.renderers[:count]):
            img = renderer.render(self.rng)
            frames.append(Frame(bgr=img.bgr, camera=renderer.camera, depth_m=img.depth_m, plane_z_m=plane,
                                marker_radius_m=self.marker_radius_m, sim_time_s=state.sim_time_s,
                                capture_ns=captured_ns, camera_name=setup.name))
        return frames

    def frame_message(self, seq: int, step: int | None = None, frame: Frame | None = None) -> CameraFrame:
        frame = frame or self.render()
        frame.seq, frame.step = seq, step
        return encode_frame(frame, encoding=self.config.encoding, jpeg_quality=self.config.jpeg_quality)

    def frame_messages(self, seq: int, step: int | None = None) -> list[CameraFrame]:
        """A CameraFrame of every camera, all of the same instant (same capture_ns, step and seq)."""
        return [self.frame_message(seq, step, frame) for frame in self.render_views()]
