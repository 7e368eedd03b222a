"""The backends `dlo robot-io --backend NAME` can drive: name -> "module:Class" (imported only when chosen);
the twin's engine is `physics` (services/robot_io/physics.py)."""

from __future__ import annotations

import importlib

from schemas.tasks import task_spec
from services.core.choices import DEFAULT_PHYSICS
from services.robot_io.physics import twin_class
from services.robot_io.robot import Robot

BACKENDS: dict[str, str] = {
    "twin": "services.robot_io.twin:TwinRobot",
    "ur5": "services.robot_io.ur5:UR5Robot",
}


def load_backend(name: str, physics: str = DEFAULT_PHYSICS) -> type[Robot]:
    if name == "twin":
        return twin_class(physics)
    if physics != DEFAULT_PHYSICS:
        raise ValueError(f"--physics {physics} is for the twin; backend {name} drives a real robot")
    try:
        module, attr = BACKENDS[name].split(":")
    except KeyError:
        raise ValueError(f"unknown backend {name!r}; choose one of {', '.join(BACKENDS)}") from None
    return getattr(importlib.import_module(module), attr)


def make_robot(name: str, task: str, physics: str = DEFAULT_PHYSICS, **config) -> Robot:
    """A backend built from its config class with `task` and the given fields (unknown fields are an error);
    `physics` picks the twin's engine."""
    cls = load_backend(name, physics)
    return cls(cls.config_class(task=task, **config), task_spec(task))
