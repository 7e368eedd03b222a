"""The MuJoCo twin: the PyBullet twin's objects and interface on a second, independent physics engine.

The configuration and the model builder's layout import without MuJoCo; `MujocoTwinRobot` loads it on first use.
"""

from services.robot_io.twin_mujoco.config import MujocoPhysicsConfig, MujocoTwinConfig

__all__ = ["MujocoPhysicsConfig", "MujocoTwinConfig", "MujocoTwinRobot"]


def __getattr__(name: str):
    if name == "MujocoTwinRobot":
        from services.robot_io.twin_mujoco import robot

        return robot.MujocoTwinRobot
    raise AttributeError(name)
