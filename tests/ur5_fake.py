"""A fake UR arm behind fakes of ur-rtde's RTDEControlInterface, RTDEReceiveInterface and DashboardClient.

Each fake method has the name, parameters, defaults and annotations of the installed library's
(tests/test_ur5_fake.py compares them with the pybind11 signatures). The arm integrates the last speedL
twist when the test calls `advance(dt)`, has the controller's watchdog, and lets a test trigger
protective and emergency stops or drop the network link.
"""

from __future__ import annotations

import threading
import time

import numpy as np

from services.robot_io.ur5.driver import RtdeDriver
from services.robot_io.ur5.frames import predict_tcp_pose

ARMS: dict[str, "FakeArm"] = {}


class FakeArm:
    def __init__(self, host: str, tcp_pose=(0.4, 0.1, 0.05, np.pi, 0.0, 0.0)):
        self.host = host
        self.pose = np.array(tcp_pose, dtype=float)
        self.velocity = np.zeros(6)
        self.reachable = True
        self.link_up = False
        self.program_running = False
        self.protective_stopped = False
        self.emergency_stopped = False
        self.safety_mode = 1
        self.watchdog_hz: float | None = None
        self.within_limits = lambda pose: True
        self.calls: list[tuple[str, tuple, float]] = []  # (method, args, time.monotonic()), attempts included
        self.lock = threading.Lock()
        ARMS[host] = self

    # what a test does to the arm
    def advance(self, dt_s: float) -> None:
        with self.lock:
            self.pose = predict_tcp_pose(self.pose, self.velocity, dt_s)

    def protective_stop(self) -> None:
        with self.lock:
            self.protective_stopped, self.safety_mode = True, 3
            self.velocity[:] = 0.0
            self.program_running = False

    def release_protective_stop(self) -> None:
        with self.lock:
            self.protective_stopped, self.safety_mode = False, 1

    def drop_link(self, reachable: bool = False) -> None:
        """The network goes; the controller's watchdog then stops the script and the arm."""
        with self.lock:
            self.link_up = False
            self.reachable = reachable
            self.velocity[:] = 0.0
            self.program_running = False

    def names(self) -> list[str]:
        with self.lock:
            return [name for name, _, _ in self.calls]

    def times(self, name: str) -> list[float]:
        with self.lock:
            return [t for n, _, t in self.calls if n == name]

    def args(self, name: str) -> list[tuple]:
        with self.lock:
            return [a for n, a, _ in self.calls if n == name]

    def count(self, name: str) -> int:
        return self.names().count(name)

    # what the interfaces do
    def log(self, name: str, *args) -> None:
        with self.lock:
            self.calls.append((name, args, time.monotonic()))

    def call(self, name: str, *args) -> None:
        """Record the attempt, then fail as the library does when the link is down."""
        self.log(name, *args)
        self.check_link(name)

    def check_link(self, name: str) -> None:
        if not self.link_up:
            raise RuntimeError(f"{name}: RTDE connection to {self.host} is down")


def _arm(hostname: str) -> FakeArm:
    arm = ARMS.get(hostname)
    if arm is None or not arm.reachable:
        raise RuntimeError(f"Error: Could not connect to: {hostname} at 30004, verify the IP")
    arm.link_up = True
    return arm


class FakeControl:
    def __init__(self, hostname: str, frequency: float = -1.0, flags: int = 1, ur_cap_port: int = 50002,
                 rt_priority: int = 0) -> None:
        self.arm = _arm(hostname)
        self.arm.program_running = True

    def speedL(self, xd: list[float], acceleration: float = 0.25, time: float = 0.0) -> bool:
        a = self.arm
        a.call("speedL", list(xd), acceleration, time)
        if not a.program_running or a.protective_stopped or a.emergency_stopped:
            return False
        a.velocity = np.array(xd, dtype=float)
        return True

    def speedStop(self, a: float = 10.0) -> bool:
        self.arm.call("speedStop", a)
        self.arm.velocity[:] = 0.0
        return True

    def stopScript(self) -> None:
        self.arm.call("stopScript")
        self.arm.velocity[:] = 0.0
        self.arm.program_running = False

    def setWatchdog(self, min_frequency: float = 10.0) -> bool:
        self.arm.call("setWatchdog", min_frequency)
        self.arm.watchdog_hz = min_frequency
        return True

    def kickWatchdog(self) -> bool:
        self.arm.call("kickWatchdog")
        return self.arm.program_running

    def isPoseWithinSafetyLimits(self, arg0: list[float]) -> bool:
        self.arm.call("isPoseWithinSafetyLimits", list(arg0))
        return bool(self.arm.within_limits(np.asarray(arg0)))

    def isProgramRunning(self) -> bool:
        self.arm.check_link("isProgramRunning")  # polled all the time: not recorded
        return self.arm.program_running

    def reuploadScript(self) -> bool:
        self.arm.call("reuploadScript")
        self.arm.program_running = not (self.arm.protective_stopped or self.arm.emergency_stopped)
        return self.arm.program_running

    def isConnected(self) -> bool:
        return self.arm.link_up

    def reconnect(self) -> bool:
        self.arm.log("control.reconnect")
        if not self.arm.reachable:
            return False
        self.arm.link_up = True
        self.arm.program_running = True  # ur-rtde uploads its script again
        return True

    def disconnect(self) -> None:
        self.arm.log("disconnect")


class FakeReceive:
    def __init__(self, hostname: str, frequency: float = -1.0, variables: list[str] = [], verbose: bool = False,
                 use_upper_range_registers: bool = False, rt_priority: int = 0) -> None:
        self.arm = _arm(hostname)

    def getActualTCPPose(self) -> list[float]:
        self.arm.check_link("getActualTCPPose")
        return self.arm.pose.tolist()

    def isProtectiveStopped(self) -> bool:
        return self.arm.protective_stopped

    def isEmergencyStopped(self) -> bool:
        return self.arm.emergency_stopped

    def getSafetyMode(self) -> int:
        return self.arm.safety_mode

    def getRuntimeState(self) -> int:
        return 2 if self.arm.program_running else 1  # PLAYING, STOPPED

    def isConnected(self) -> bool:
        return self.arm.link_up

    def reconnect(self) -> bool:
        self.arm.log("reconnect")  # the backend tries the receive side first
        if not self.arm.reachable:
            return False
        self.arm.link_up = True
        return True

    def disconnect(self) -> None:
        pass


class FakeDashboard:
    def __init__(self, hostname: str, port: int = 29999, verbose: bool = False) -> None:
        self.arm = ARMS[hostname]

    def connect(self, timeout_ms: int = 2000) -> None:
        self.arm.log("dashboard.connect")

    def closeSafetyPopup(self) -> None:
        self.arm.log("dashboard.closeSafetyPopup")

    def unlockProtectiveStop(self) -> None:
        self.arm.log("dashboard.unlockProtectiveStop")
        self.arm.release_protective_stop()

    def disconnect(self) -> None:
        pass


def fake_driver() -> RtdeDriver:
    """The backend's own driver, on the fakes (no TCP pre-check: nothing listens)."""
    return RtdeDriver(FakeControl, FakeReceive, FakeDashboard, precheck_tcp=False)


def main(argv: list[str]) -> None:
    """python tests/ur5_fake.py CALLS_JSON HOST[,HOST] (dlo ARGS... | --raise-while-moving)

    Runs `dlo ARGS` (or a script that raises while the arm moves) in this process with fake arms on the
    given hosts; at exit, after everything else, writes each arm's calls to CALLS_JSON."""
    import atexit
    import json
    from pathlib import Path

    import services.robot_io.ur5.backend as backend

    calls_path, hosts, *rest = argv
    arms = [FakeArm(h) for h in hosts.split(",")]
    atexit.register(lambda: Path(calls_path).write_text(json.dumps({a.host: a.names() for a in arms})))
    backend.RtdeDriver = fake_driver  # UR5Robot makes its default driver through this name
    if rest == ["--raise-while-moving"]:
        from schemas.tasks import task_spec
        from services.robot_io.ur5.config import ArmFrame, FixedEnd, TableFile, UR5Config

        table = TableFile(arms=[ArmFrame()], fixed_ends=[FixedEnd(end=1, pos_m=[0.3, 0.0, 0.0])])
        robot = backend.UR5Robot(UR5Config(hosts=[arms[0].host], table=table), task_spec("real2d"))
        robot.connect()
        robot.send_action(np.array([0.01, 0.0, 0.0]))
        raise RuntimeError("an unexpected error while the arm moves")
    from services.cli import main as dlo

    dlo(rest, prog_name="dlo")


if __name__ == "__main__":
    import sys

    main(sys.argv[1:])
