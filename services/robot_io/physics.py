"""Which engine simulates the twin's object: the one name for the choice (`--physics`) and the class each means.

    twin_class("mujoco")(MujocoTwinConfig(task="3d"))     # both classes are TwinRobots with the same interface

Imports neither engine until a class is asked for.
"""

from __future__ import annotations

import importlib

from services.core.choices import DEFAULT_PHYSICS, PHYSICS

_TWINS = {"pybullet": "services.robot_io.twin.robot:TwinRobot",
          "mujoco": "services.robot_io.twin_mujoco.robot:MujocoTwinRobot"}


def twin_class(physics: str = DEFAULT_PHYSICS):
    """The TwinRobot subclass of `physics` (its `config_class` beside it); ValueError for an unknown name."""
    try:
        module, attr = _TWINS[physics].split(":")
    except KeyError:
        raise ValueError(f"unknown physics {physics!r}; choose one of {', '.join(PHYSICS)}") from None
    return getattr(importlib.import_module(module), attr)


def make_twin(physics: str, task: str, **config):
    """A twin of `physics` built from its config class with `task` and the given fields (not yet connected)."""
    cls = twin_class(physics)
    return cls(cls.config_class(task=task, **config))
