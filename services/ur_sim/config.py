"""Configuration of the UR controller stand-in: which arm, its limits and safety planes, its controller."""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field

from schemas.base import Finite, Vec3

JointVector = Annotated[list[Finite], Field(min_length=6, max_length=6)]
# a TCP pointing down, 0.49 m in front of the base at the height of the shoulder: well inside the reach
HOME_Q_RAD = [0.0, -math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, 0.0]


class SafetyPlane(BaseModel):
    """The TCP must stay on the side the normal points to: normal · p ≥ offset_m (base frame)."""

    model_config = ConfigDict(extra="forbid")

    name: str = "plane"
    normal: Vec3 = Field(default_factory=lambda: [0.0, 0.0, 1.0], description="unit normal, base frame")
    offset_m: Finite = Field(0.0, description="distance of the plane from the base origin along the normal, m")


class UrSimConfig(BaseModel):
    """One UR arm and its controller as ur-rtde sees them. Defaults: a UR5e on PolyScope 5.11 (e-Series: RTDE at
    500 Hz), UR's joint ranges and speeds, a 1.5 m/s tool speed limit and a safety plane at the base's floor."""

    model_config = ConfigDict(extra="forbid")

    model: Literal["UR5e", "UR5"] = Field("UR5e", description="the arm's kinematics (UR's DH parameters)")
    controller: Literal["e-series", "cb3"] = Field(
        "e-series", description="e-series: controller 5.11, RTDE at 500 Hz; cb3: controller 3.15, 125 Hz")
    serial_number: str = Field("20235500001", description="what `get serial number` answers (digits)")
    initial_q_rad: JointVector = Field(default_factory=lambda: list(HOME_Q_RAD), description="joint angles at start, rad")
    joint_min_rad: JointVector = Field(default_factory=lambda: [-2 * math.pi] * 6, description="joint position limits, rad")
    joint_max_rad: JointVector = Field(default_factory=lambda: [2 * math.pi] * 6, description="joint position limits, rad")
    max_joint_speed_rad_s: JointVector = Field(default_factory=lambda: [math.pi] * 6,
                                               description="joint speed limits (UR5e: 180 °/s), rad/s")
    tool_speed_limit_m_s: Annotated[float, Field(gt=0)] = Field(1.5, description="safety limit on the TCP speed, m/s")
    safety_planes: list[SafetyPlane] = Field(default_factory=lambda: [SafetyPlane(name="floor")],
                                             description="planes the TCP must not cross (a protective stop)")
    program_stop_deceleration_m_s2: Annotated[float, Field(gt=0)] = Field(
        10.0, description="how fast the arm brakes when its program stops (watchdog, stop script), m/s²")
    unlock_after_s: Annotated[float, Field(ge=0)] = Field(
        5.0, description="the dashboard refuses `unlock protective stop` this soon after the stop, s (UR: 5)")

    @property
    def version(self) -> tuple[int, int, int, int]:
        """The controller version RTDE reports (major, minor, bugfix, build)."""
        return (5, 11, 6, 1300) if self.controller == "e-series" else (3, 15, 8, 106339)

    @property
    def frequency_hz(self) -> float:
        """The controller's RTDE rate."""
        return 500.0 if self.controller == "e-series" else 125.0
