"""Configuration of the twin: which task and object, the physics, the safety limits and the health check."""

from __future__ import annotations

from pydantic import BaseModel, Field, model_validator

from schemas.tasks import DEFAULT_FEATURES, TaskName, task_spec
from services.core.rig_limits import RigLimits, SafetyLimits, twin_rig
from services.robot_io.twin.catalogue import DLOParams, resolve_one


MAX_SPATIAL_JOINTS = 31
"""PyBullet returns empty states past about 31 spherical joints (its 128-entry limit on a body's coordinates)."""


class ChainPhysics(BaseModel):
    """What both twins' physics share (this one, and services/robot_io/twin_mujoco's): how the rod is cut into
    links, how explicit springs are kept stable, gravity and the settling at reset."""

    links_per_feature: int = Field(2, ge=1, le=8,
                                   description="joints per gap between features: the rod has "
                                               "links_per_feature·(m+1) joints, so with the default "
                                               "every feature is the centre of a link")
    max_omega_dt: float = Field(0.5, gt=0.0, le=1.0,
                                description="rotational inertia is inflated until the stiffest zig-zag mode has "
                                            "ω·step ≤ this (keeps explicit springs stable; statics unchanged)")
    gravity_m_s2: float = Field(9.81, ge=0.0, description="gravity in 3D, m/s² (2D: none in the table plane)")
    settle_3d_s: float = Field(1.0, ge=0.0, le=10.0, description="3D: let the object sag this long at reset, s")


class PhysicsConfig(ChainPhysics):
    """How the rod is simulated in PyBullet: a chain of capsules with explicit spring torques (twin-physics notes)."""

    step_s: float = Field(0.001, gt=0.0, le=0.005, description="physics step, s (2 ms is too coarse in 3D)")
    stiffness_damping_s: float = Field(0.004, ge=0.0, le=0.1,
                                       description="β: each spring k gets a damper c = β·k, s")
    linear_damping_1_s: float = Field(60.0, ge=0.0, description="PyBullet linear damping of every link, 1/s")
    angular_damping_1_s: float = Field(2.0, ge=0.0, description="PyBullet angular damping of every link, 1/s")
    mass_scale_3d: float = Field(0.1, gt=0.0, le=1.0,
                                 description="3D simulates mass × this under gravity ÷ this: same weight, "
                                             "settles 1/√scale faster")
    solver_iterations: int = Field(10, ge=1, le=200,
                                   description="constraint solver iterations per step (50, the default of "
                                               "PyBullet, is 20 % slower in 3D for the same grip error)")
    grip_max_force_n: float = Field(200.0, gt=0.0, description="force limit of each gripper constraint, N")


class HealthLimits(BaseModel):
    """A step that leaves the object in one of these states is reverted (control-findings notes)."""

    max_grip_error_m: float = Field(0.004, gt=0.0, description="rod end farther than this from its gripper: torn off, m")
    max_joint_bend_rad: float = Field(0.8, gt=0.0, description="any joint bent more than this from rest, rad")


class Placement(BaseModel):
    """Where the straight start lies: centred on (x, y), along +x, ends at height z."""

    center_x_m: float = 0.0
    center_y_m: float = 0.0
    height_3d_m: float = Field(1.0, description="3D: height of both grippers at the start, m")


class TwinConfig(BaseModel):
    """Everything a TwinRobot needs; the defaults run the held-out object in 2D."""

    task: TaskName = "2d"
    dlo: DLOParams = Field(default_factory=lambda: resolve_one("test"))
    features: int = Field(DEFAULT_FEATURES, ge=1, le=64, description="m: features spread evenly, ends excluded")
    physics: PhysicsConfig = Field(default_factory=PhysicsConfig)
    limits: RigLimits | None = Field(None, description="the rig's limits (None: the task's twin rig, "
                                                        "services/core/rig_limits.py)")
    health: HealthLimits = Field(default_factory=HealthLimits)
    placement: Placement = Field(default_factory=Placement)
    render_table: bool = Field(True, description="2D: draw a table plane under the object (for cameras)")

    @model_validator(mode="after")
    def _joint_count(self):
        joints = self.physics.links_per_feature * (self.features + 1)
        if self.spec.l == 3 and joints > MAX_SPATIAL_JOINTS:
            raise ValueError(f"{joints} spherical joints (links_per_feature × (features + 1)); PyBullet handles at "
                             f"most {MAX_SPATIAL_JOINTS}: lower physics.links_per_feature or features")
        return self

    @property
    def joints(self) -> int:
        """Joints of the chain: links_per_feature × (m + 1)."""
        return self.physics.links_per_feature * (self.features + 1)

    @property
    def spec(self):
        return task_spec(self.task)

    def safety_limits(self) -> SafetyLimits:
        return SafetyLimits.of(self.limits or twin_rig(self.task), self.dlo.length_m)
