"""The PyBullet twin: a simulated elastic rod held by two velocity-driven grippers (the first backend).

The catalogue and the configuration import without PyBullet; `TwinRobot` loads it on first use.
"""

from services.robot_io.twin.catalogue import DLOParams, resolve_dlo, resolve_one
from services.robot_io.twin.config import HealthLimits, PhysicsConfig, Placement, TwinConfig

__all__ = ["DLOParams", "resolve_dlo", "resolve_one", "HealthLimits", "PhysicsConfig", "Placement", "TwinConfig",
           "Observation", "TwinRobot"]


def __getattr__(name: str):
    if name in ("TwinRobot", "Observation"):
        from services.robot_io.twin import robot

        return getattr(robot, name)
    raise AttributeError(name)
