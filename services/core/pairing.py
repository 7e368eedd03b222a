"""Pairing each feature sample with the robot state of the same instant, on wall clock.

Vision's features describe the moment the camera took the frame (`capture_ns`), tens of ms before they
arrive; a robot state the moment robot_io read it (`measured_ns`). A transition built from the newest of
each pairs a shape with end poses and a velocity of a later instant, so ẋ and ṙ do not belong together.
Here the state kept for a feature sample is the one of the same step when the features have one, else the
one measured nearest their capture time, and the sample's time is that capture time (for ẋ = Δx / Δt). In
sim clock (lockstep) the step numbers already pair them.
"""

from __future__ import annotations

import threading
from collections import deque
from typing import Callable

import numpy as np

from schemas.messages import EndEffectorState, FeaturePositions


def capture_time_ns(features: FeaturePositions) -> int:
    """When the features were true: the camera's capture time, else (ground truth) their publish time."""
    return features.capture_ns if features.capture_ns is not None else features.stamp_ns


def measured_time_ns(state: EndEffectorState) -> int:
    """When the state was true: when robot_io read it, else (an older publisher) its publish time."""
    return state.measured_ns if state.measured_ns is not None else state.stamp_ns


def nearest_state(states: list[EndEffectorState], t_ns: int, within_ns: int) -> EndEffectorState | None:
    """The state measured nearest `t_ns`, if one is within `within_ns` of it."""
    best = min(states, key=lambda s: abs(measured_time_ns(s) - t_ns), default=None)
    return best if best is not None and abs(measured_time_ns(best) - t_ns) <= within_ns else None


class StateHistory:
    """The robot states of the last `span_s`, thread-safe (filled by a bus subscriber)."""

    def __init__(self, span_s: float = 2.0):
        self.span_ns = int(span_s * 1e9)
        self._states: deque[EndEffectorState] = deque()
        self._lock = threading.Lock()

    def add(self, state: EndEffectorState) -> None:
        with self._lock:
            self._states.append(state)
            while self._states and measured_time_ns(state) - measured_time_ns(self._states[0]) > self.span_ns:
                self._states.popleft()

    def at(self, t_ns: int, within_s: float) -> EndEffectorState | None:
        with self._lock:
            states = list(self._states)
        return nearest_state(states, t_ns, int(within_s * 1e9))

    def of_step(self, step: int) -> EndEffectorState | None:
        with self._lock:
            return next((s for s in reversed(self._states) if s.step == step), None)

    def pair(self, features: FeaturePositions, within_s: float) -> tuple[EndEffectorState | None, str]:
        """The state of the features' instant, or why there is none: the state of the same step when the
        features have one (the twin's, and vision of the twin's camera), else the one measured nearest their
        capture time."""
        state = self.of_step(features.step) if features.step is not None else None
        state = state or self.at(capture_time_ns(features), within_s)
        if state is None:
            return None, (f"no robot state within {within_s * 1000:.0f} ms of the features' capture time "
                          f"({len(self._states)} states of the last {self.span_ns / 1e9:g} s kept)")
        return state, ""


class SentCommands:
    """The velocities of the last commands sent, by seq: a state says which command its step applied
    (`command_seq`), and that command, not the one sent last, is what the step's applied velocity answers
    (a real arm applies each command after the state it was computed from, sometimes a step later still)."""

    def __init__(self, keep: int = 20):
        self.keep = keep
        self._sent: dict[int, np.ndarray] = {}

    def add(self, seq: int, r_dot: np.ndarray) -> None:
        self._sent[seq] = np.asarray(r_dot, dtype=float)
        if len(self._sent) > self.keep:
            del self._sent[next(iter(self._sent))]  # the oldest: seqs are added in order

    def applied_by(self, state: EndEffectorState) -> np.ndarray:
        return commanded_for(state, self._sent.get)


def commanded_for(state: EndEffectorState, sent: Callable[[int], np.ndarray | None]) -> np.ndarray:
    """What had been commanded for the step that led to `state`, looked up by its command_seq in `sent`: zeros
    when the step applied no command (the deadman held still) or one that is not known."""
    r_dot = sent(state.command_seq) if state.command_seq is not None else None
    return np.asarray(r_dot, dtype=float) if r_dot is not None else np.zeros(len(state.r_dot_applied))
