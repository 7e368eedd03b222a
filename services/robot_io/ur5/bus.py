"""The UR5 backend on the bus: each latched or cleared fault on robot/fault, the operator's clear on robot/clear."""

from __future__ import annotations

import logging

from schemas.keys import ROBOT_CLEAR, ROBOT_FAULT
from schemas.messages import ClearFault, RobotFault
from services.bus import Bus, Invalid

log = logging.getLogger("dlo.ur5")


def serve_faults(robot, bus: Bus) -> None:
    """`robot` has `name`, `fault`, `on_fault(listener)` and `clear_fault(unlock) -> (ok, detail)` (UR5Robot)."""
    pub = bus.publisher(ROBOT_FAULT)

    def publish(fault: str, detail: str = "") -> None:
        pub.put(RobotFault(backend=robot.name, fault=fault[:500], detail=detail[:1000]))

    def on_clear(request: ClearFault | Invalid) -> RobotFault:
        if isinstance(request, Invalid):
            return RobotFault(backend=robot.name, fault=robot.fault, detail=f"bad clear request: {request.error}"[:1000])
        log.warning("clear requested by %s%s", request.operator or "an unnamed operator",
                    " (with protective-stop unlock)" if request.unlock_protective_stop else "")
        _, detail = robot.clear_fault(request.unlock_protective_stop)
        return RobotFault(backend=robot.name, fault=robot.fault[:500], detail=detail[:1000])

    robot.on_fault(publish)
    bus.queryable(ROBOT_CLEAR, on_clear)
    if robot.fault:
        publish(robot.fault, "latched at start")
