"""The twin's camera on the bus: robot_io calls `CameraPublisher.after_state` each time it publishes a state,
and a frame of that same state goes out on CAMERA_FRAME when one is due (rate in simulated time, so the
same in wall and lockstep clocks), carrying the step and sim time it shows; with two cameras (3d), a
frame of each, of the same instant, each naming its camera."""

from __future__ import annotations

import logging

from schemas.keys import CAMERA_FRAME
from schemas.messages import CameraFrame
from services.robot_io.twin.camera import TwinCamera, TwinCameraConfig

log = logging.getLogger("dlo.vision.camera")


class CameraPublisher:
    def __init__(self, robot, bus, rate_hz: float = 10.0, config: TwinCameraConfig | None = None, cameras: int = 1):
        if rate_hz <= 0:
            raise ValueError(f"camera rate must be positive, got {rate_hz} Hz")
        self.camera = TwinCamera(robot, (config or TwinCameraConfig()).with_cameras(robot.task.name, cameras))
        self.period_s = 1.0 / rate_hz
        self.pub = bus.publisher(CAMERA_FRAME)  # real-time: a late frame is worth less than the control loop
        self.seq = 0
        self._next_s: float | None = None  # simulated time the next frame is due
        self._last: list[CameraFrame] = []

    def after_state(self, step: int | None, sim_time_s: float) -> bool:
        """Render and publish a frame if one is due at this simulated time; True when one went out."""
        if self._next_s is None or sim_time_s < self._next_s - self.period_s - 1e-9:  # first, or time went back (reset)
            self._next_s = sim_time_s
        if sim_time_s < self._next_s - 1e-9:
            return False
        while self._next_s <= sim_time_s + 1e-9:
            self._next_s += self.period_s
        try:
            self._last = self.camera.frame_messages(self.seq, step)
        except Exception:  # noqa: BLE001 - the camera must never stop robot_io
            log.exception("rendering frame %d failed", self.seq)
            return False
        self.republish()
        self.seq += 1
        return True

    def republish(self) -> None:
        """Send the last frames again (robot_io idling in lockstep republishes its state the same way)."""
        for msg in self._last:
            self.pub.put(msg)
