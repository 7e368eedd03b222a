"""The real rig: one UR arm per driven end, over RTDE (ur-rtde), with the safety a real arm needs."""

from services.robot_io.ur5.backend import UR5Robot
from services.robot_io.ur5.config import ArmFrame, FixedEnd, TableFile, UR5Config

__all__ = ["UR5Robot", "UR5Config", "TableFile", "ArmFrame", "FixedEnd"]
