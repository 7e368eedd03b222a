"""The UR5 backend on the bus: each latched or cleared fault on robot/fault, the operator's clear on robot/clear,
the safety role's protective-stop unlock on robot/unlock (who unlocked goes on robot/fault, so it is recorded)."""

from __future__ import annotations

import logging

from schemas.keys import ROBOT_CLEAR, ROBOT_FAULT, ROBOT_UNLOCK
from schemas.messages import ClearFault, RobotFault, UnlockProtectiveStop
from services.bus import Bus, Invalid

log = logging.getLogger("dlo.ur5")


def serve_faults(robot, bus: Bus) -> None:
    """`robot` has `name`, `fault`, `on_fault(listener)`, `clear_fault() -> (ok, detail)` and
    `unlock_protective_stop(operator) -> (ok, detail)` (UR5Robot)."""
    pub = bus.publisher(ROBOT_FAULT)

    def publish(fault: str, detail: str = "") -> None:
        pub.put(RobotFault(backend=robot.name, fault=fault[:500], detail=detail[:1000]))

    def reply(detail: str) -> RobotFault:
        return RobotFault(backend=robot.name, fault=robot.fault[:500], detail=detail[:1000])

    def on_clear(request: ClearFault | Invalid) -> RobotFault:
        if isinstance(request, Invalid):
            return reply(f"bad clear request: {request.error}")
        log.warning("clear requested by %s", request.operator or "an unnamed operator")
        return reply(robot.clear_fault()[1])

    def on_unlock(request: UnlockProtectiveStop | Invalid) -> RobotFault:
        if isinstance(request, Invalid):
            return reply(f"bad unlock request: {request.error}")
        log.warning("protective-stop unlock requested by %s", request.operator)
        _, detail = robot.unlock_protective_stop(request.operator)
        publish(robot.fault, f"unlock requested by {request.operator}: {detail}")
        return reply(detail)

    robot.on_fault(publish)
    bus.queryable(ROBOT_CLEAR, on_clear)
    bus.queryable(ROBOT_UNLOCK, on_unlock)
    if robot.fault:
        publish(robot.fault, "latched at start")
