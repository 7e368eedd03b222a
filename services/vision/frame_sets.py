"""The frames of several cameras grouped by the instant they show, for `dlo vision --cameras N`.

All cameras publish on the one CAMERA_FRAME key, each frame naming its camera (CameraFrame.camera). The
newest frame of each camera is kept; a set goes out when every camera has a new frame taken within
`within_s` of the newest (the twin renders all its views at one instant: the same capture_ns; cameras
that are not triggered together, within a fraction of a frame period). A camera that sends nothing
while the others wait `give_up_s` is left out of that set, and named, so a dead camera degrades the
answer instead of stopping it. Frames of more cameras than asked for are ignored and counted.
"""

from __future__ import annotations

import threading
from collections import Counter
from dataclasses import dataclass, field

from schemas.messages import CameraFrame


def capture_ns(frame: CameraFrame) -> int:
    """When the frame was taken: its capture time, else its publish time."""
    return frame.capture_ns if frame.capture_ns is not None else frame.stamp_ns


@dataclass
class FrameSet:
    frames: list[CameraFrame]  # one per camera that has a frame of this instant, in camera-name order
    missing: list[str] = field(default_factory=list)  # why each other camera is left out


class FrameSets:
    """Thread-safe: `add` from the bus subscriber, `wait` from the service's loop (newest set only)."""

    def __init__(self, cameras: int = 1, names: tuple[str, ...] = (), within_s: float = 0.05, give_up_s: float = 0.5):
        if cameras < 1 or len(names) > cameras:
            raise ValueError(f"{cameras} cameras cannot be named {list(names)}")
        self.cameras = cameras
        self.names = list(names)  # the cameras taken: given, else the first ones seen
        self.within_ns, self.give_up_ns = int(within_s * 1e9), int(give_up_s * 1e9)
        self.ignored: Counter[str] = Counter()
        self._newest: dict[str, CameraFrame] = {}  # new since the last set went out
        self._waiting_since_ns: int | None = None
        self._ready: FrameSet | None = None
        self._cond = threading.Condition()

    def add(self, frame: CameraFrame) -> bool:
        """Take a frame (False: its camera is not one of those taken, and it is ignored)."""
        with self._cond:
            if frame.camera not in self.names:
                if len(self.names) >= self.cameras:
                    self.ignored[frame.camera] += 1
                    return False
                self.names.append(frame.camera)
            t = capture_ns(frame)
            self._newest[frame.camera] = frame
            if self._waiting_since_ns is None:
                self._waiting_since_ns = t
            now = [n for n in sorted(self._newest) if abs(t - capture_ns(self._newest[n])) <= self.within_ns]
            if len(now) == self.cameras or t - self._waiting_since_ns >= self.give_up_ns:
                self._ready = FrameSet([self._newest[n] for n in now], self._missing(now))
                self._newest.clear()
                self._waiting_since_ns = None
                self._cond.notify_all()
            return True

    def _missing(self, present: list[str]) -> list[str]:
        waited_ms = self.give_up_ns / 1e6
        out = [f"no frame of camera {n} within {self.within_ns / 1e6:.0f} ms of the others' for {waited_ms:.0f} ms"
               for n in self.names if n not in present]
        unseen = self.cameras - len(self.names)
        if unseen:
            out.append(f"only {len(self.names)} of {self.cameras} cameras send frames ({', '.join(self.names)})")
        return out

    def wait(self, timeout_s: float) -> FrameSet | None:
        """The newest set not handed out yet (older ones are skipped, never queued), or None after `timeout_s`."""
        with self._cond:
            if not self._cond.wait_for(lambda: self._ready is not None, timeout_s):
                return None
            ready, self._ready = self._ready, None
            return ready
