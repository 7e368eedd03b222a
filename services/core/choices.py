"""The names a choice may take, each defined once (the CLI's choices and the configs' Literals come from here)."""

from __future__ import annotations

from typing import Literal, get_args

from schemas.base import ClockName, FeatureSource  # below the services: messages carry them too

PhysicsName = Literal["pybullet", "mujoco"]
"""Which engine simulates the twin's object (`--physics`)."""
PHYSICS: tuple[str, ...] = get_args(PhysicsName)
DEFAULT_PHYSICS: PhysicsName = "pybullet"

CLOCKS: tuple[str, ...] = get_args(ClockName)

FEATURE_SOURCES: tuple[str, ...] = get_args(FeatureSource)
