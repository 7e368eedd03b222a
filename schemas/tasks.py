"""The three manipulation tasks of the paper: which end moves along which axes.

The velocity vector ṙ (n numbers) is the concatenation, end by end, of the axes each moving end is
driven in: linear axes in m/s, angular axes in rad/s, all in the world (table) frame.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, Field

TaskName = Literal["2d", "3d", "real2d"]
Axis = Literal["vx", "vy", "vz", "wx", "wy", "wz"]
LINEAR_AXES = ("vx", "vy", "vz")
ANGULAR_AXES = ("wx", "wy", "wz")


class TaskSpec(BaseModel):
    name: TaskName
    l: int = Field(description="dimension of a feature position (2: table plane x, y; 3: x, y, z)")
    end_axes: tuple[tuple[Axis, ...], tuple[Axis, ...]] = Field(
        description="for end 0 and end 1, the axes it is driven in (empty: the end is fixed)"
    )
    summary: str

    @property
    def n(self) -> int:
        """Number of controlled degrees of freedom, the length of ṙ."""
        return sum(len(a) for a in self.end_axes)

    @property
    def dof_names(self) -> list[str]:
        return [f"end{e}.{a}" for e, axes in enumerate(self.end_axes) for a in axes]

    @property
    def angular_mask(self) -> list[bool]:
        return [a in ANGULAR_AXES for axes in self.end_axes for a in axes]


PLANAR = ("vx", "vy", "wz")
SPATIAL = ("vx", "vy", "vz", "wx", "wy", "wz")

TASKS: dict[str, TaskSpec] = {
    "2d": TaskSpec(name="2d", l=2, end_axes=(PLANAR, PLANAR),
                   summary="object lies on a table; both grippers move in x, y and yaw (n = 6, l = 2)"),
    "3d": TaskSpec(name="3d", l=3, end_axes=(SPATIAL, SPATIAL),
                   summary="object hangs under gravity; both grippers move in 6 DoF (n = 12, l = 3)"),
    "real2d": TaskSpec(name="real2d", l=2, end_axes=(PLANAR, ()),
                       summary="the paper's real rig: end 0 held by the arm in x, y, yaw; end 1 fixed (n = 3, l = 2)"),
}

DEFAULT_FEATURES = 8
"""m: features spread evenly along the object, the grasped ends excluded."""


def task_spec(name: str) -> TaskSpec:
    try:
        return TASKS[name]
    except KeyError:
        raise ValueError(f"unknown task {name!r}; choose one of {', '.join(TASKS)}") from None
