"""Pairing each feature sample with the robot state of the same instant, on wall clock.

Vision's features describe the moment the camera took the frame (`capture_ns`), which is tens of ms before
they arrive; the newest robot state describes now. A transition built from the newest of each pairs a
shape with end poses and a velocity of a later instant, so ẋ and ṙ do not belong together. Here the
state kept for a feature sample is the one published nearest its capture time, and the sample's time is
that capture time (for ẋ = Δx / Δt). In sim clock (lockstep) the step numbers already pair them.
"""

from __future__ import annotations

import threading
from collections import deque

from schemas.messages import EndEffectorState, FeaturePositions


def capture_time_ns(features: FeaturePositions) -> int:
    """When the features were true: the camera's capture time, else (ground truth) their publish time."""
    return features.capture_ns if features.capture_ns is not None else features.stamp_ns


def nearest_state(states: list[EndEffectorState], t_ns: int, within_ns: int) -> EndEffectorState | None:
    """The state stamped nearest `t_ns`, if one is within `within_ns` of it."""
    best = min(states, key=lambda s: abs(s.stamp_ns - t_ns), default=None)
    return best if best is not None and abs(best.stamp_ns - t_ns) <= within_ns else None


class StateHistory:
    """The robot states of the last `span_s`, thread-safe (filled by a bus subscriber)."""

    def __init__(self, span_s: float = 2.0):
        self.span_ns = int(span_s * 1e9)
        self._states: deque[EndEffectorState] = deque()
        self._lock = threading.Lock()

    def add(self, state: EndEffectorState) -> None:
        with self._lock:
            self._states.append(state)
            while self._states and state.stamp_ns - self._states[0].stamp_ns > self.span_ns:
                self._states.popleft()

    def at(self, t_ns: int, within_s: float) -> EndEffectorState | None:
        with self._lock:
            states = list(self._states)
        return nearest_state(states, t_ns, int(within_s * 1e9))

    def pair(self, features: FeaturePositions, within_s: float) -> tuple[EndEffectorState | None, str]:
        """The state of the features' instant, or why there is none."""
        state = self.at(capture_time_ns(features), within_s)
        if state is None:
            return None, (f"no robot state within {within_s * 1000:.0f} ms of the features' capture time "
                          f"({len(self._states)} states of the last {self.span_ns / 1e9:g} s kept)")
        return state, ""
