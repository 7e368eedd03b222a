"""The one interface every robot_io backend implements (the PyBullet twin, a UR5 through RTDE).

Shaped after LeRobot's `Robot`: a handful of methods, a config class beside each backend, and
`send_action` returns what was actually applied after safety clipping.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from pydantic import BaseModel

from schemas.paper import CONTROL_PERIOD_S
from schemas.tasks import TaskSpec
from services.core.rig_limits import SafetyLimits


@dataclass
class RobotState:
    """Poses of the two grasped ends in the world (table) frame."""

    ends_pos: np.ndarray  # (2, 3) m
    ends_quat: np.ndarray  # (2, 4) x y z w
    features: np.ndarray | None = None  # (m, l) m: ground truth, only where a backend knows it (the twin)
    sim_time_s: float | None = None  # simulated time, s (the twin)
    fault: str = ""  # non-empty: stopped and latched until cleared


@dataclass
class AppliedAction:
    """The velocity a backend really applied, after its safety layer."""

    r_dot: np.ndarray  # (n,) m/s and rad/s, task DoF order
    clipped: bool = False
    reasons: list[str] = field(default_factory=list)


class Robot(abc.ABC):
    """A pair of grasped ends driven by velocity: ṙ in the task's DoF order (schemas.tasks)."""

    config_class: type[BaseModel]
    name: str
    limits: SafetyLimits  # what its safety layer bounds (robot_io announces it in its health)

    def __init__(self, config: BaseModel, task: TaskSpec):
        self.config = config
        self.task = task

    @property
    @abc.abstractmethod
    def is_connected(self) -> bool: ...

    @abc.abstractmethod
    def connect(self) -> None:
        """Open the connection (or build the simulation); raise with a reason a person can act on."""

    @abc.abstractmethod
    def get_state(self) -> RobotState: ...

    @property
    def fault(self) -> str:
        """The latched fault ('' when none): nothing moves until it is cleared."""
        return ""

    def on_fault(self, listener: Callable[[str], None]) -> None:
        """Call `listener(fault)` when a fault latches and `listener("")` when it is cleared (a backend
        that never faults, like the twin, never calls it)."""

    @abc.abstractmethod
    def send_action(self, r_dot: np.ndarray, duration_s: float = CONTROL_PERIOD_S) -> AppliedAction:
        """Apply ṙ for `duration_s` (the twin steps its physics by that much; a UR streams it as speedL)."""

    @abc.abstractmethod
    def stop(self) -> None:
        """Bring the ends to rest now."""

    @abc.abstractmethod
    def disconnect(self) -> None: ...

    def home_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """End positions (2, 3), m, and orientations (2, 4), x y z w, of the rig's home, world frame;
        ValueError with the reason when the rig has none."""
        raise ValueError(f"the {self.name} backend has no home pose")

    def reset_object(self) -> RobotState:
        """Put the object back to its start at once; NotImplementedError with the reason where that is impossible."""
        raise NotImplementedError(f"the {self.name} backend holds a real object, which software cannot reset: "
                                  "`dlo robot home` drives the ends home, then straighten the object by hand")
