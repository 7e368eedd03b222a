"""Opening the RTDE connections of one arm, with a reason a person can act on when it fails.

`RtdeDriver` takes the interface classes as arguments: the backend runs on the ur-rtde classes, the
tests hand it fakes with the same method names and signatures (tests/ur5_fake.py).
"""

from __future__ import annotations

import socket
from dataclasses import dataclass
from typing import Any

RTDE_PORT = 30004
DASHBOARD_PORT = 29999


class UR5SetupError(RuntimeError):
    """The UR5 backend cannot start; the message says what to do about it."""


class RobotUnreachable(UR5SetupError):
    """No RTDE connection to an arm at start; the message says what to check."""


def unreachable_reason(host: str, error: BaseException) -> str:
    return (f"UR arm at {host} is not reachable over RTDE (port {RTDE_PORT}): {error}. Check that the controller "
            f"is on and booted, the network cable and the IP (--host), that the pendant is in Remote Control "
            f"mode, and that no other program holds the RTDE connection.")


def check_reachable(host: str, port: int, timeout_s: float) -> None:
    """A plain TCP connect with a deadline, so an unroutable host fails in seconds, not minutes."""
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            pass
    except OSError as e:
        raise RobotUnreachable(unreachable_reason(host, e.strerror or type(e).__name__)) from None


@dataclass
class RtdeDriver:
    """Makes (control, receive) interfaces per host and unlocks protective stops via the dashboard."""

    control_class: Any = None
    receive_class: Any = None
    dashboard_class: Any = None
    precheck_tcp: bool = True

    def __post_init__(self):
        if self.control_class is None:
            import dashboard_client
            import rtde_control
            import rtde_receive

            self.control_class = rtde_control.RTDEControlInterface
            self.receive_class = rtde_receive.RTDEReceiveInterface
            self.dashboard_class = dashboard_client.DashboardClient

    def open_receive(self, host: str, frequency_hz: float, timeout_s: float) -> Any:
        """Only the receive interface: reads the arm, can never move it."""
        if self.precheck_tcp:
            check_reachable(host, RTDE_PORT, timeout_s)
        try:
            return self.receive_class(host, frequency_hz)
        except RuntimeError as e:
            raise RobotUnreachable(unreachable_reason(host, e)) from None

    def open(self, host: str, frequency_hz: float, timeout_s: float) -> tuple[Any, Any]:
        receive = self.open_receive(host, frequency_hz, timeout_s)
        try:
            control = self.open_control(host, frequency_hz)
        except RobotUnreachable:
            receive.disconnect()
            raise
        return control, receive

    def open_control(self, host: str, frequency_hz: float) -> Any:
        """The control interface alone (it uploads the control script and waits for it to run)."""
        try:
            return self.control_class(host, frequency_hz)
        except RuntimeError as e:
            raise RobotUnreachable(
                f"UR arm at {host} accepted RTDE but refused the control script: {e}. Put the pendant in Remote "
                f"Control mode, power the arm on and release its brakes, close any popup, then start again.") from None

    def unlock_protective_stop(self, host: str, timeout_s: float) -> None:
        """Ask the dashboard server to unlock a protective stop (UR allows it 5 s after the stop)."""
        dashboard = self.dashboard_class(host)
        dashboard.connect(int(timeout_s * 1000))
        try:
            dashboard.closeSafetyPopup()
            dashboard.unlockProtectiveStop()
        finally:
            dashboard.disconnect()
