"""Dry run (shadow mode): RTDE interfaces that reach no robot, log every motion call, and read the TCP
pose off the twin that plays the object. Same method names and signatures as ur-rtde (checked by a test),
so the backend runs exactly its real code path.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Callable

log = logging.getLogger("dlo.ur5.dry-run")


def _fmt(values) -> str:
    return "[" + ", ".join(f"{v:+.4f}" for v in values) + "]"


class ShadowControl:
    """Logs the motion it is asked for; the robot it does not reach is always connected and within limits."""

    def __init__(self, host: str):
        self.host = host

    def speedL(self, xd: list[float], acceleration: float = 0.25, time: float = 0.0) -> bool:
        log.info("dry-run %s speedL(xd=%s, acceleration=%.3f, time=%.3f)", self.host, _fmt(xd), acceleration, time)
        return True

    def speedStop(self, a: float = 10.0) -> bool:
        log.info("dry-run %s speedStop(a=%.3f)", self.host, a)
        return True

    def stopScript(self) -> None:
        log.info("dry-run %s stopScript()", self.host)

    def setWatchdog(self, min_frequency: float = 10.0) -> bool:
        log.info("dry-run %s setWatchdog(min_frequency=%.1f)", self.host, min_frequency)
        return True

    def kickWatchdog(self) -> bool:
        return True

    def isPoseWithinSafetyLimits(self, arg0: list[float]) -> bool:
        return True  # no controller to ask; the shared workspace box still applies

    def isProgramRunning(self) -> bool:
        return True

    def reuploadScript(self) -> bool:
        return True

    def isConnected(self) -> bool:
        return True

    def reconnect(self) -> bool:
        return True

    def disconnect(self) -> None:
        log.info("dry-run %s disconnect()", self.host)


class ShadowReceive:
    def __init__(self, host: str, tcp_pose: Callable[[], list[float]]):
        self.host = host
        self._tcp_pose = tcp_pose

    def getActualTCPPose(self) -> list[float]:
        return list(self._tcp_pose())

    def isProtectiveStopped(self) -> bool:
        return False

    def isEmergencyStopped(self) -> bool:
        return False

    def getSafetyMode(self) -> int:
        return 1  # NORMAL

    def getRuntimeState(self) -> int:
        return 2  # PLAYING

    def isConnected(self) -> bool:
        return True

    def reconnect(self) -> bool:
        return True

    def disconnect(self) -> None:
        pass


@dataclass
class ShadowDriver:
    """The dry-run counterpart of RtdeDriver: `tcp_pose(host)` gives the twin's end pose as a UR TCP pose."""

    tcp_pose: Callable[[str], list[float]]

    def open_control(self, host: str, frequency_hz: float) -> ShadowControl:
        return ShadowControl(host)

    def open(self, host: str, frequency_hz: float, timeout_s: float) -> tuple[ShadowControl, ShadowReceive]:
        return ShadowControl(host), ShadowReceive(host, lambda: self.tcp_pose(host))

    def unlock_protective_stop(self, host: str, timeout_s: float) -> None:
        log.info("dry-run %s: nothing to unlock", host)
