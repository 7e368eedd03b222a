"""Configuration of the UR5 backend and the table file (`table.json`) that ties each arm to the table."""

from __future__ import annotations

import math
from datetime import datetime, timezone
from pathlib import Path
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field

from schemas.base import Finite, Quat, Vec3
from schemas.tasks import TaskName
from services.core.rig_limits import RigLimits, real_rig
from services.robot_io.twin.config import TwinConfig

Pose = Annotated[list[Finite], Field(min_length=6, max_length=6,
                                     description="x y z in m, then a rotation vector rx ry rz in rad")]


class ArmFrame(BaseModel):
    """Where the table lies for one arm: T_base_table, the table frame's pose in the arm's base frame."""

    model_config = ConfigDict(extra="forbid")

    base_from_table: Pose = Field(default_factory=lambda: [0.0] * 6)
    touched_points_base_m: dict[str, Vec3] = Field(
        default_factory=dict, description="the TCP points it was computed from (origin, x_axis, xy_plane), base frame, m")
    recorded_at: str = Field("", description="ISO time it was recorded")


class FixedEnd(BaseModel):
    """An end of the object clamped to the table (real2d: end 1), in the table frame."""

    model_config = ConfigDict(extra="forbid")

    end: Annotated[int, Field(ge=0, le=1)]
    pos_m: Vec3
    quat_xyzw: Quat = Field(default_factory=lambda: [0.0, 0.0, 0.0, 1.0])


class TableFile(BaseModel):
    """`table.json`: arm i holds the i-th driven end of the task (end order); clamped ends listed apart."""

    model_config = ConfigDict(extra="forbid")

    arms: list[ArmFrame] = Field(default_factory=list, max_length=2)
    fixed_ends: list[FixedEnd] = Field(default_factory=list, max_length=2)

    @classmethod
    def load(cls, path: Path) -> "TableFile":
        try:
            return cls.model_validate_json(Path(path).read_text())
        except FileNotFoundError:
            raise ValueError(f"table frame file {path} does not exist; record it with `dlo robot table-frame`") from None

    def save(self, path: Path) -> None:
        Path(path).write_text(self.model_dump_json(indent=2) + "\n")

    def with_arm(self, index: int, frame: ArmFrame) -> "TableFile":
        arms = list(self.arms) + [ArmFrame() for _ in range(index + 1 - len(self.arms))]
        arms[index] = frame
        return self.model_copy(update={"arms": arms})

    def with_fixed_end(self, fixed: FixedEnd) -> "TableFile":
        others = [f for f in self.fixed_ends if f.end != fixed.end]
        return self.model_copy(update={"fixed_ends": sorted([*others, fixed], key=lambda f: f.end)})


def now_iso() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


class UR5Config(BaseModel):
    """One UR arm per driven end, reached over RTDE (ur-rtde), with the limits a real arm needs.

    `limits` are the rig's (services/core/rig_limits.py: per-axis speeds and accelerations, the workspace box in
    the table frame, the separation range as a share of `object_length_m`); the numbers after them are what
    only a real arm needs on top.
    """

    model_config = ConfigDict(extra="forbid")  # a mistyped safety setting must not pass silently

    task: TaskName | None = Field(None, description="the task, when given it must match the robot's")
    hosts: list[str] = Field(default_factory=list, max_length=2, description="IP or name of each arm, in end order")
    table: TableFile = Field(default_factory=TableFile, description="the table frame of each arm (table.json)")
    dry_run: bool = Field(False, description="connect to nothing: log each speedL it would send, the twin plays the object")
    twin_object: bool = Field(False, description="the arms move (stand-ins of `dlo ur-sim`), the twin plays the object: "
                                                 "its ends follow the arms' measured end poses every cycle, its "
                                                 "features are the ground truth")
    twin: TwinConfig | None = Field(None, description="dry run or twin_object: the twin that plays the object (None: "
                                                      "the task's default)")
    limits: RigLimits = Field(default_factory=real_rig, description="speeds, accelerations, workspace (table "
                              "frame) and separation range of the rig")
    object_length_m: Annotated[float, Field(gt=0, le=5.0)] = Field(
        0.55, description="the held object's length, m: the ends stay within the rig's separation range of it "
                          "(a dry run uses its twin's object instead)")
    home_ends_pos_m: list[Vec3] | None = Field(None, min_length=2, max_length=2,
                                               description="`dlo robot home`: end 0 and end 1 positions, table frame, m "
                                                           "(a fixed end: its clamp position); None: no home")
    home_ends_quat_xyzw: list[Quat] | None = Field(None, min_length=2, max_length=2,
                                                   description="their orientations, table frame (None: level, along +x)")
    tcp_from_end_rotvec: Vec3 = Field(default_factory=lambda: [math.pi, 0.0, 0.0],
                                      description="R_tcp_end as a rotation vector, rad: turns the TCP frame into the end frame")
    separation_return_m_s: Annotated[float, Field(gt=0, le=0.1)] = Field(
        0.02, description="ends found further apart than the rig's separation range are brought back within it "
                          "at this rate, m/s (a taut object held by two arms)")
    stop_deceleration_m_s2: Annotated[float, Field(gt=0, le=20.0)] = Field(5.0, description="speedStop deceleration, m/s²")
    deadman_s: Annotated[float, Field(gt=0, le=2.0)] = Field(0.3, description="no command for this long → speedStop, s")
    watchdog_min_frequency_hz: Annotated[float, Field(gt=0, le=100)] = Field(
        5.0, description="RTDE watchdog: the robot stops its script when not kicked this often, Hz")
    safety_lookahead_s: Annotated[float, Field(gt=0, le=2.0)] = Field(
        0.3, description="isPoseWithinSafetyLimits is asked about the pose this far ahead along the command, s")
    monitor_period_s: Annotated[float, Field(gt=0, le=0.1)] = Field(
        0.02, description="how often the monitor checks the deadman, faults and the connection, s")
    connect_timeout_s: Annotated[float, Field(gt=0, le=30)] = Field(2.0, description="TCP reachability check at start, s")
    reconnect_initial_backoff_s: Annotated[float, Field(gt=0)] = Field(0.5, description="first wait before reconnecting, s")
    reconnect_max_backoff_s: Annotated[float, Field(gt=0)] = Field(8.0, description="the wait doubles up to this, s")
    unlock_wait_s: Annotated[float, Field(gt=0, le=30)] = Field(
        3.0, description="after a dashboard unlock, how long to wait for the protective stop to go, s")
    unlock_after_s: float = Field(5.0, ge=5.0, description="an unlock is refused until this long after the "
                                                            "protective stop, s (UR's rule: 5 s at the least)")
    rtde_frequency_hz: float = Field(-1.0, description="RTDE update rate; -1: the robot's own (500 Hz e-series, 125 Hz CB3)")
