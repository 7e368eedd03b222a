"""The names a choice may take, each defined once (the CLI's choices and the configs' Literals come from here)."""

from __future__ import annotations

from typing import Literal, get_args

PhysicsName = Literal["pybullet", "mujoco"]
"""Which engine simulates the twin's object (`--physics`)."""
PHYSICS: tuple[str, ...] = get_args(PhysicsName)
DEFAULT_PHYSICS: PhysicsName = "pybullet"

ClockName = Literal["wall", "sim"]
"""wall: real time, robot_io steps on its own 10 Hz schedule; sim: lockstep, one step per command (`--clock`)."""
CLOCKS: tuple[str, ...] = get_args(ClockName)

FeatureSource = Literal["twin", "vision"]
"""Where the controller's features come from: the twin's ground truth or the camera (`--features`)."""
FEATURE_SOURCES: tuple[str, ...] = get_args(FeatureSource)
