"""The rig's limits, once: the box the ends and the goal's features stay in, how fast and how hard the ends
may move, and how far apart, as a share of the object's length. The controller checks goals against this
box; the twin's and the UR5's safety layers (services/robot_io/safety.py) bound every command by it.

    rig = twin_rig("3d")                         # the simulated rig of a task
    rig = real_rig()                             # a real arm over a table: slow, a box over the table
    lo, hi = rig.separation_m(length_m=0.55)     # the ends stay this far apart, m
"""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, model_validator

from schemas.base import Finite
from schemas.tasks import task_spec

Corner = tuple[Finite, Finite, Finite]


class RigLimits(BaseModel):
    """All in the table frame (z up, the table plane at `table_z_m`)."""

    model_config = ConfigDict(extra="forbid")  # a mistyped safety setting must not pass silently

    table_z_m: Finite = Field(0.0, description="height of the table plane, m")
    table_clearance_m: Annotated[float, Field(ge=0, le=0.5)] = Field(
        0.0, description="the workspace floor is at least this far above the table, m (a gripper's own height)")
    workspace_min_m: Corner = Field((-1.0, -1.0, 0.0), description="low corner of the box, x y z, m")
    workspace_max_m: Corner = Field((1.0, 1.0, 1.7), description="high corner of the box, x y z, m")
    max_linear_m_s: Annotated[float, Field(gt=0, le=1.0)] = Field(0.1, description="per linear axis, m/s")
    max_angular_rad_s: Annotated[float, Field(gt=0, le=3.2)] = Field(1.0, description="per angular axis, rad/s")
    max_end_speed_m_s: Annotated[float, Field(gt=0, le=1.0)] | None = Field(
        None, description="each end's speed, the norm of its linear velocity (a UR's tool speed), m/s; None: per "
                          "axis only")
    max_linear_acc_m_s2: Annotated[float, Field(gt=0, le=5.0)] = Field(
        0.5, description="per linear axis, m/s² (a real arm; the twin has no inertia to bound)")
    max_angular_acc_rad_s2: Annotated[float, Field(gt=0, le=10.0)] = Field(1.5, description="per angular axis, rad/s²")
    min_separation_ratio: Annotated[float, Field(ge=0, lt=1)] = Field(
        0.1, description="the ends are never driven closer than this × the object's length")
    max_separation_ratio: Annotated[float, Field(gt=0, le=1)] = Field(
        0.92, description="nor further apart than this × its length: the chain cannot stretch, and beyond about "
                          "0.92 it tears off a gripper")

    @model_validator(mode="after")
    def _consistent(self) -> "RigLimits":
        if any(lo >= hi for lo, hi in zip(self.workspace_min_m, self.workspace_max_m)):
            raise ValueError(f"workspace low corner {self.workspace_min_m} is not below its high corner "
                             f"{self.workspace_max_m}")
        if self.workspace_min_m[2] < self.table_z_m + self.table_clearance_m - 1e-12:
            raise ValueError(f"the workspace floor z = {self.workspace_min_m[2]} m is less than "
                             f"{self.table_clearance_m} m above the table plane z = {self.table_z_m} m")
        if self.min_separation_ratio >= self.max_separation_ratio:
            raise ValueError("min_separation_ratio must be below max_separation_ratio")
        return self

    def separation_m(self, length_m: float) -> tuple[float, float]:
        """(closest, furthest) the ends may be driven for an object of `length_m`, m."""
        return self.min_separation_ratio * length_m, self.max_separation_ratio * length_m


def twin_rig(task: str) -> RigLimits:
    """The simulated rig: a 2 m box from the table up (planar tasks lie on the table, 1 m high is plenty)."""
    if task_spec(task).l == 2:
        return RigLimits(workspace_max_m=(1.0, 1.0, 1.0))
    return RigLimits()


def real_rig() -> RigLimits:
    """A real arm over a table: slow, and a box over the table."""
    return RigLimits(max_linear_m_s=0.05, max_angular_rad_s=0.5, max_end_speed_m_s=0.05, table_clearance_m=0.01,
                     workspace_min_m=(-0.5, -0.5, 0.01), workspace_max_m=(0.5, 0.5, 0.4))


class SafetyLimits(BaseModel):
    """What robot_io's safety layer bounds, for one object on one rig (`SafetyLimits.of`); robot_io announces
    it in its health, and the controller keeps its goals and speeds within it."""

    max_linear_m_s: float = Field(gt=0.0, description="per linear axis, m/s")
    max_angular_rad_s: float = Field(gt=0.0, description="per angular axis, rad/s")
    max_end_speed_m_s: float | None = Field(None, gt=0.0, description="each end's linear speed (norm), m/s; None: "
                                                                       "per axis only")
    workspace_min_m: tuple[float, float, float] = Field(description="box corner x y z, m")
    workspace_max_m: tuple[float, float, float] = Field(description="box corner x y z, m")
    max_separation_m: float = Field(gt=0.0, description="ends are never driven further apart, m")
    min_separation_m: float = Field(ge=0.0, description="ends are never driven closer, m")

    @classmethod
    def of(cls, rig: RigLimits, length_m: float) -> "SafetyLimits":
        """The rig's limits for an object of `length_m`: its separation range scaled to that length."""
        closest, furthest = rig.separation_m(length_m)
        return cls(max_linear_m_s=rig.max_linear_m_s, max_angular_rad_s=rig.max_angular_rad_s,
                   max_end_speed_m_s=rig.max_end_speed_m_s, workspace_min_m=rig.workspace_min_m, workspace_max_m=rig.workspace_max_m,
                   max_separation_m=furthest, min_separation_m=closest)

    @classmethod
    def for_task(cls, task: str, length_m: float) -> "SafetyLimits":
        """The twin's limits in `task` for an object of `length_m`."""
        return cls.of(twin_rig(task), length_m)
