"""Configuration of the MuJoCo twin: the same task, object, features, limits and health check as the PyBullet
twin's (services/robot_io/twin/config.py), with MuJoCo's own physics settings."""

from __future__ import annotations

from pydantic import Field, model_validator

from services.robot_io.twin.config import ChainPhysics, TwinConfig


class MujocoPhysicsConfig(ChainPhysics):
    """How the rod is simulated in MuJoCo (PHYSICS.md beside this file says why each setting is what it is)."""

    step_s: float = Field(0.002, gt=0.0, le=0.005,
                          description="physics step, s (1 and 2 ms differ by 0.15 mm mean, 0.5 mm worst over 10 s of "
                                      "random 3D motion of the held-out object)")
    stiffness_damping_s: float = Field(0.02, ge=0.0, le=1.0,
                                       description="β: each joint gets damping β·k (k its bending spring, N·m/rad), "
                                                   "integrated implicitly (implicitfast), s")
    weld_solref_s: float = Field(0.004, gt=0.0, description="time constant of the gripper welds (solref[0]), s; "
                                                            "at least twice the step")
    weld_solimp: tuple[float, float] = Field((0.99, 0.999), description="weld impedance at zero and large violation")
    solver_iterations: int = Field(50, ge=1, le=1000, description="constraint solver iterations per step")


class MujocoTwinConfig(TwinConfig):
    """Everything a MujocoTwinRobot needs; the defaults run the held-out object in 2D. `render_table` has no
    effect (the MuJoCo twin has no camera)."""

    physics: MujocoPhysicsConfig = Field(default_factory=MujocoPhysicsConfig)

    @model_validator(mode="after")
    def _joint_count(self):  # replaces PyBullet's limit on spherical joints: MuJoCo has none
        return self
