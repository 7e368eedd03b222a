"""UR5Robot: the Robot interface on one UR arm per driven end, over RTDE (ur-rtde).

Every control cycle (`send_action`, 10 Hz): check faults → acceleration limit → shared safety (speeds,
workspace box in the table frame, separation; it has the last word) → table twist → base twist → `isPoseWithinSafetyLimits` on
the pose `safety_lookahead_s` ahead → `speedL` → `kickWatchdog`. A monitor thread watches between cycles:
the deadman (no cycle for `deadman_s` → `speedStop`), protective and emergency stops and the connection,
and feeds the watchdog at twice its rate when no cycle did: the deadman stops a stalled control loop,
the robot's watchdog a dead process.

Faults latch: after a protective or emergency stop, a stopped control script, an exception or a lost
connection nothing moves until `clear_fault()` (`dlo robot clear`). A lost connection is retried with
exponential backoff; reconnecting never resumes motion. `disconnect()` (and interpreter exit) sends
`speedStop` then `stopScript` to every arm.
"""

from __future__ import annotations

import atexit
import logging
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from schemas.paper import CONTROL_PERIOD_S
from schemas.tasks import TaskSpec
from services.core.kinematics import end_twists, task_vector
from services.core.pose_servo import PoseServo, pose_velocity
from services.robot_io.robot import AppliedAction, Robot, RobotState
from services.core.rig_limits import SafetyLimits
from services.robot_io.safety import apply_safety, check_command, restore_separation, translating_ends
from services.robot_io.ur5.config import UR5Config
from services.robot_io.ur5.driver import RtdeDriver, UR5SetupError
from services.robot_io.ur5.frames import (
    end_pose_to_tcp_pose,
    moving_ends,
    predict_tcp_pose,
    tcp_pose_to_end_pose,
    twist_table_to_base,
)
from services.robot_io.ur5.limits import limit_acceleration

log = logging.getLogger("dlo.ur5")

SAFETY_MODES = {1: "NORMAL", 2: "REDUCED", 3: "PROTECTIVE_STOP", 4: "RECOVERY", 5: "SAFEGUARD_STOP",
                6: "SYSTEM_EMERGENCY_STOP", 7: "ROBOT_EMERGENCY_STOP", 8: "VIOLATION", 9: "FAULT",
                10: "VALIDATE_JOINT_ID", 11: "UNDEFINED_SAFETY_MODE", 12: "AUTOMATIC_MODE_SAFEGUARD_STOP",
                13: "SYSTEM_THREE_POSITION_ENABLING_STOP"}
MOVING_SAFETY_MODES = (1, 2)
RUNTIME_PLAYING = 2  # RTDE runtime_state of a running program


class ConnectionLost(RuntimeError):
    pass


@dataclass
class Arm:
    """One UR arm holding one end of the object."""

    end: int
    host: str
    base_from_table: np.ndarray  # (6,) pose of the table frame in this arm's base frame
    control: Any = None
    receive: Any = None
    connected: bool = False
    moving: bool = False  # a non-zero speedL was sent and no stop since
    script_stopped: bool = False  # we sent stopScript: nothing to feed until the script runs again
    tcp_pose: np.ndarray = field(default_factory=lambda: np.zeros(6))
    last_kick_mono_s: float = 0.0
    backoff_s: float = 0.0
    next_attempt_mono_s: float = 0.0
    reconnect_attempts: int = 0
    protective_stop_mono_s: float | None = None  # when this arm's protective stop was first seen


class UR5Robot(Robot):
    config_class = UR5Config
    name = "ur5"

    def __init__(self, config: UR5Config, task: TaskSpec, *, driver: Any = None):
        if config.task is not None and config.task != task.name:
            raise ValueError(f"task {task.name} does not match the config's task {config.task}")
        super().__init__(config, task)
        self.config: UR5Config = config
        self._driver = driver
        self._lock = threading.RLock()
        self._arms: list[Arm] = []
        self._fault = ""
        self._also_seen: set[str] = set()  # further fault reasons seen while latched, logged once each
        self._fault_listeners: list[Callable[[str], None]] = []
        self._pending_notices: list[str] = []  # delivered outside the lock (listeners may do I/O)
        self._prev_r_dot = np.zeros(task.n)
        self._fixed_ends: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self.limits = SafetyLimits.of(config.limits, config.object_length_m)
        self._last_cycle_mono_s: float | None = None
        self._monitor: threading.Thread | None = None
        self._monitor_stop = threading.Event()
        self.twin: Robot | None = None

    # ---- lifecycle -------------------------------------------------------------------------------

    @property
    def is_connected(self) -> bool:
        return bool(self._arms) and all(a.connected for a in self._arms)

    @property
    def fault(self) -> str:
        return self._fault

    def connect(self) -> None:
        cfg, driven = self.config, moving_ends(self.task)
        hosts = cfg.hosts if not cfg.dry_run else (cfg.hosts or [f"arm{i}" for i in range(len(driven))])
        if len(hosts) != len(driven):
            raise UR5SetupError(f"task {self.task.name} drives {len(driven)} end(s): give {len(driven)} --host "
                             f"(got {len(hosts)}: {', '.join(hosts) or 'none'})")
        if not cfg.dry_run:
            if len(cfg.table.arms) < len(driven):
                raise UR5SetupError(f"the table file has {len(cfg.table.arms)} arm frame(s), task {self.task.name} needs "
                                 f"{len(driven)}: record each with `dlo robot table-frame --host HOST --arm I`")
            fixed = {f.end for f in cfg.table.fixed_ends}
            missing = [e for e in range(2) if e not in driven and e not in fixed]
            if missing:
                raise UR5SetupError(f"the table file does not say where the clamped end {missing[0]} is: record it with "
                                 f"`dlo robot table-frame --host HOST --fixed-end {missing[0]}`")
        frames = [np.asarray(cfg.table.arms[i].base_from_table if i < len(cfg.table.arms) else np.zeros(6), float)
                  for i in range(len(driven))]
        self._arms = [Arm(end=e, host=h, base_from_table=f) for e, h, f in zip(driven, hosts, frames)]
        self._fixed_ends = {f.end: (np.asarray(f.pos_m, float), np.asarray(f.quat_xyzw, float))
                            for f in cfg.table.fixed_ends}
        if cfg.dry_run:
            self._driver = self._start_shadow()
        elif cfg.twin_object:
            self._start_twin()
        self._driver = self._driver or RtdeDriver()
        try:
            for arm in self._arms:
                control, arm.receive = self._driver.open(arm.host, cfg.rtde_frequency_hz, cfg.connect_timeout_s)
                arm.control = OneCallAtATime(control)
                arm.connected = True
            # every arm open before any watchdog is set: ur-rtde holds the GIL while it connects (about 0.5 s),
            # so a watchdog set before the next arm's connection would expire unkicked
            for arm in self._arms:
                self._arm_ready(arm)
                arm.tcp_pose = np.asarray(arm.receive.getActualTCPPose(), float)
                log.info("connected to %s (end %d), TCP %s", arm.host, arm.end, np.round(arm.tcp_pose, 4).tolist())
            for arm in self._arms:
                self._check_faults(arm)
        except Exception:
            self._close_all()
            raise
        self._monitor_stop.clear()
        self._monitor = threading.Thread(target=self._monitor_loop, name="ur5-monitor", daemon=True)
        self._monitor.start()
        atexit.register(self.disconnect)

    def disconnect(self) -> None:
        """speedStop then stopScript on every arm, then close the connections (safe to call twice)."""
        self._monitor_stop.set()
        if self._monitor is not None and self._monitor is not threading.current_thread():
            self._monitor.join(timeout=2.0)
        self._monitor = None
        self._close_all()
        if self.twin is not None:
            self.twin.disconnect()
            self.twin = None
        atexit.unregister(self.disconnect)

    def _close_all(self) -> None:
        with self._lock:
            for arm in self._arms:
                if arm.control is not None:
                    self._stop_script(arm)
                    _quietly(arm.control.disconnect)
                if arm.receive is not None:
                    _quietly(arm.receive.disconnect)
                arm.control = arm.receive = None
                arm.connected = arm.moving = False

    def _arm_ready(self, arm: Arm) -> None:
        """At rest and guarded: the watchdog set (kicked every cycle from now on) and a speedStop.

        With no control script running these return False; the fault check that follows reports that."""
        arm.control.setWatchdog(self.config.watchdog_min_frequency_hz)
        arm.control.speedStop(self.config.stop_deceleration_m_s2)
        self._kick(arm)
        arm.moving = arm.script_stopped = False

    def _start_twin(self) -> None:
        """The twin that plays the object (dry run, twin_object); its length sets the separation guard."""
        from services.robot_io.twin import TwinRobot, TwinConfig

        twin_cfg = self.config.twin or TwinConfig(task=self.task.name)
        self.twin = TwinRobot(twin_cfg, self.task)
        self.twin.connect()
        self.limits = SafetyLimits.of(self.config.limits, twin_cfg.dlo.length_m)

    def _start_shadow(self):
        from services.robot_io.ur5.shadow import ShadowDriver

        self._start_twin()
        start = self.twin.get_state()
        self._fixed_ends = {e: (start.ends_pos[e], start.ends_quat[e]) for e in range(2)
                            if e not in moving_ends(self.task)}
        by_host = {a.host: a for a in self._arms}

        def tcp_pose(host: str) -> list[float]:
            arm = by_host[host]
            return end_pose_to_tcp_pose(self.twin.ends_pos[arm.end], self.twin.ends_quat[arm.end], arm.base_from_table,
                                        self.config.tcp_from_end_rotvec).tolist()

        log.warning("dry run: no robot is contacted; each speedL is logged and the twin plays the object")
        return ShadowDriver(tcp_pose)

    # ---- the control cycle -----------------------------------------------------------------------

    def send_action(self, r_dot: np.ndarray, duration_s: float = CONTROL_PERIOD_S) -> AppliedAction:
        with self._lock:
            self._last_cycle_mono_s = time.monotonic()
            applied, reasons = self._cycle(r_dot, duration_s)
        self._deliver_notices()
        if self.twin is not None and self.config.dry_run:
            shadow = self.twin.send_action(applied, duration_s)
            reasons += [r for r in shadow.reasons if r not in reasons]
            applied = shadow.r_dot
        elif self.twin is not None:
            self._twin_follows(duration_s)
        return AppliedAction(np.asarray(applied, float), clipped=bool(reasons), reasons=reasons)

    def _twin_follows(self, duration_s: float) -> None:
        """The twin's ends to the arms' measured end poses over this cycle (the object lags the arms by one)."""
        with self._lock:
            self._read_poses()
            ends_pos, ends_quat = self._end_poses()
        self._deliver_notices()
        follow = PoseServo(gain_1_s=1.0 / duration_s, max_linear_m_s=1.0, max_angular_rad_s=3.0)
        r = pose_velocity(self.task, self.twin.ends_pos, self.twin.ends_quat, ends_pos, ends_quat, follow)
        self.twin.send_action(r, duration_s)

    def _cycle(self, r_dot, duration_s: float) -> tuple[np.ndarray, list[str]]:
        zero = np.zeros(self.task.n)
        if not self._arms:
            return zero, ["not connected"]
        for arm in self._arms:
            if arm.connected:
                self._guarded(arm, self._check_faults)
        if self._fault:
            self._hold()
            return zero, [f"not moving: {self._fault}; clear with `dlo robot clear`"]
        try:
            r = check_command(self.task, r_dot)
        except ValueError as e:  # a command that must not be applied at all
            self._hold()
            return zero, [f"command refused: {e}"]
        r, reasons = limit_acceleration(self.task, r, self._prev_r_dot, self.config.limits.max_linear_acc_m_s2,
                                        self.config.limits.max_angular_acc_rad_s2, duration_s)
        try:
            for arm in self._arms:
                arm.tcp_pose = np.asarray(arm.receive.getActualTCPPose(), float)
        except Exception as e:  # noqa: BLE001 - every failure stops the arms
            self._abort(f"reading the TCP pose failed: {type(e).__name__}: {e}")
            return zero, [self._fault]
        ends_pos, _ = self._end_poses()
        # a real arm keeps its last speedL until the deadman stops it: guard the box and separation that far
        horizon_s = max(duration_s, self.config.deadman_s)
        r, why = apply_safety(self.task, r, ends_pos, self.limits, horizon_s)
        reasons += why
        twists, why = restore_separation(end_twists(self.task, r), ends_pos, translating_ends(self.task), self.limits,
                                         self.config.separation_return_m_s)
        r = task_vector(self.task, twists)
        reasons += why
        twists = end_twists(self.task, r)
        xds = [twist_table_to_base(twists[arm.end], arm.base_from_table) for arm in self._arms]
        try:
            for arm, xd in zip(self._arms, xds):
                if not np.any(xd):  # standing still: nothing to ask (and one round trip less to wait for)
                    continue
                ahead = predict_tcp_pose(arm.tcp_pose, xd, self.config.safety_lookahead_s)
                if not arm.control.isPoseWithinSafetyLimits(ahead.tolist()):
                    self._hold()
                    self._prev_r_dot = zero
                    return zero, reasons + [f"{arm.host}: the pose {self.config.safety_lookahead_s:.2f} s ahead is "
                                            f"outside the robot's safety limits (isPoseWithinSafetyLimits)"]
            for arm, xd in zip(self._arms, xds):
                if not np.any(xd):  # a stop is a speedStop (crisp, at stop_deceleration), idle sends nothing
                    self._stop_arm(arm)
                    continue
                if not arm.control.speedL(xd.tolist(), self.config.limits.max_linear_acc_m_s2, 0.0):
                    raise RuntimeError(f"{arm.host} refused speedL")
                self._kick(arm)
                arm.moving = True
        except Exception as e:  # noqa: BLE001 - every failure stops the arms
            self._abort(f"commanding the robot failed: {type(e).__name__}: {e}")
            return zero, [self._fault]
        self._prev_r_dot = r
        return r, reasons

    def _hold(self) -> None:
        """Not moving this cycle: stop whatever moves, keep the watchdog fed where the link is up."""
        self._prev_r_dot = np.zeros(self.task.n)
        for arm in self._arms:
            if arm.connected:
                self._guarded(arm, self._stop_arm)

    def _stop_arm(self, arm: Arm) -> None:
        if arm.moving:
            arm.control.speedStop(self.config.stop_deceleration_m_s2)
            arm.moving = False
        if not arm.script_stopped:
            self._kick(arm)

    @staticmethod
    def _kick(arm: Arm) -> None:
        arm.control.kickWatchdog()
        arm.last_kick_mono_s = time.monotonic()

    def stop(self) -> None:
        with self._lock:
            self._prev_r_dot = np.zeros(self.task.n)
            for arm in self._arms:
                if arm.connected:
                    self._guarded(arm, lambda a: a.control.speedStop(self.config.stop_deceleration_m_s2))
                    arm.moving = False
        if self.twin is not None:
            self.twin.stop()

    # ---- state -----------------------------------------------------------------------------------

    def _end_poses(self) -> tuple[np.ndarray, np.ndarray]:
        ends_pos = np.zeros((2, 3))
        ends_quat = np.tile([0.0, 0.0, 0.0, 1.0], (2, 1))
        for end, (pos, quat) in self._fixed_ends.items():
            ends_pos[end], ends_quat[end] = pos, quat
        for arm in self._arms:
            ends_pos[arm.end], ends_quat[arm.end] = tcp_pose_to_end_pose(
                arm.tcp_pose, arm.base_from_table, self.config.tcp_from_end_rotvec)
        return ends_pos, ends_quat

    def home_pose(self) -> tuple[np.ndarray, np.ndarray]:
        cfg = self.config
        if cfg.home_ends_pos_m is None:
            raise ValueError("no home pose in the UR5 config: set home_ends_pos_m (table frame, m) in --config")
        quat = cfg.home_ends_quat_xyzw or [[0.0, 0.0, 0.0, 1.0]] * 2
        return np.asarray(cfg.home_ends_pos_m, dtype=float), np.asarray(quat, dtype=float)

    def _read_poses(self) -> None:
        for arm in self._arms:
            if arm.connected:
                self._guarded(arm, lambda a: setattr(a, "tcp_pose", np.asarray(a.receive.getActualTCPPose(), float)))

    def get_state(self) -> RobotState:
        with self._lock:
            self._read_poses()
            ends_pos, ends_quat = self._end_poses()
            fault = self._fault
        if self.twin is not None:
            twin = self.twin.get_state()
            return RobotState(twin.ends_pos, twin.ends_quat, twin.features, twin.sim_time_s, fault=fault or twin.fault)
        return RobotState(ends_pos, ends_quat, fault=fault)

    # ---- faults ----------------------------------------------------------------------------------

    def on_fault(self, listener: Callable[[str], None]) -> None:
        """Call `listener(fault)` when a fault latches, and `listener("")` when it is cleared."""
        self._fault_listeners.append(listener)

    def attach_bus(self, bus) -> None:
        """Publish faults on robot/fault and serve robot/clear (the robot_io service calls this)."""
        from services.robot_io.ur5.bus import serve_faults

        serve_faults(self, bus)

    def _notify(self, fault: str) -> None:
        with self._lock:
            self._pending_notices.append(fault)

    def _deliver_notices(self) -> None:
        with self._lock:
            notices, self._pending_notices = self._pending_notices, []
        for fault in notices:
            for listener in self._fault_listeners:
                try:
                    listener(fault)
                except Exception:  # noqa: BLE001 - a listener never takes the safety path down
                    log.exception("fault listener failed")

    def _latch(self, reason: str) -> None:
        with self._lock:
            if self._fault:
                if reason not in self._also_seen:
                    self._also_seen.add(reason)
                    log.warning("while latched (%s): %s", self._fault, reason)
                return
            self._fault, self._also_seen = reason, set()
            log.error("FAULT latched: %s (nothing moves until `dlo robot clear`)", reason)
            self._hold()
        self._notify(reason)

    def _abort(self, reason: str) -> None:
        """An exception on the motion path: speedStop then stopScript on every arm, and latch."""
        with self._lock:
            for arm in self._arms:
                if arm.connected:
                    self._stop_script(arm)
            self._latch(reason)

    def _stop_script(self, arm: Arm) -> None:
        if not _quietly(arm.control.speedStop, self.config.stop_deceleration_m_s2):
            log.warning("%s: speedStop failed", arm.host)
        _quietly(arm.control.stopScript)
        arm.moving, arm.script_stopped = False, True

    def _check_faults(self, arm: Arm) -> None:
        if not (arm.control.isConnected() and arm.receive.isConnected()):
            raise ConnectionLost("RTDE reports the connection down")
        if arm.receive.isEmergencyStopped():
            self._latch(f"{arm.host}: emergency stop")
        elif arm.receive.isProtectiveStopped():
            if arm.protective_stop_mono_s is None:
                arm.protective_stop_mono_s = time.monotonic()
            self._latch(f"{arm.host}: protective stop")
        else:
            mode = arm.receive.getSafetyMode()
            if mode not in MOVING_SAFETY_MODES:
                self._latch(f"{arm.host}: safety mode {SAFETY_MODES.get(mode, mode)}")
            elif not arm.control.isProgramRunning():
                self._latch(f"{arm.host}: the control script stopped (RTDE watchdog, or stopped on the pendant)")

    def _guarded(self, arm: Arm, action: Callable[[Arm], Any]) -> None:
        """Run RTDE calls on `arm`: a failure is a lost connection, or (the link still up) an abort."""
        try:
            action(arm)
        except Exception as e:  # noqa: BLE001 - whatever the library raises, stop
            why = f"{type(e).__name__}: {e}"
            link_up = not isinstance(e, ConnectionLost) and all(
                _quietly(iface.isConnected) for iface in (arm.control, arm.receive))
            if link_up:
                self._abort(f"{arm.host}: {why}")
            else:
                self._connection_lost(arm, why)

    def _connection_lost(self, arm: Arm, why: str) -> None:
        with self._lock:
            if not arm.connected:
                return
            arm.connected = False
            self._stop_script(arm)  # most likely unheard; tried anyway
            arm.backoff_s = self.config.reconnect_initial_backoff_s
            arm.next_attempt_mono_s = time.monotonic() + arm.backoff_s
            arm.reconnect_attempts = 0
            for other in self._arms:
                if other.connected:
                    self._stop_script(other)
        self._latch(f"{arm.host}: connection lost ({why})")

    def _try_reconnect(self, arm: Arm) -> None:
        """One attempt, outside the lock (it may take seconds); on success the arm is at rest, still latched."""
        arm.reconnect_attempts += 1
        try:
            ok = all(iface.isConnected() or iface.reconnect() for iface in (arm.receive, arm.control))
        except Exception as e:  # noqa: BLE001
            ok, why = False, f"{type(e).__name__}: {e}"
        else:
            why = "reconnect() returned False"
        with self._lock:
            if ok:
                try:
                    self._arm_ready(arm)
                except Exception as e:  # noqa: BLE001
                    ok, why = False, f"{type(e).__name__}: {e}"
            if ok:
                arm.connected = True
                log.warning("%s: reconnected after %d attempt(s); holding still until `dlo robot clear`",
                            arm.host, arm.reconnect_attempts)
                return
            arm.backoff_s = min(arm.backoff_s * 2.0, self.config.reconnect_max_backoff_s)
            arm.next_attempt_mono_s = time.monotonic() + arm.backoff_s
            log.warning("%s: reconnect attempt %d failed (%s); next in %.1f s", arm.host, arm.reconnect_attempts,
                        why, arm.backoff_s)

    def clear_fault(self, done: list[str] | None = None) -> tuple[bool, str]:
        """The operator's clear: (True, what was done) once the arms can move again, else (False, why not);
        `done`: what was done before it, said first.

        Motion resumes only with the next fresh command."""
        done = list(done or [])
        down = self._down()
        if down:
            return False, "; ".join(done + [down])
        try:
            ok, why = self._clear(done)
        except Exception as e:  # noqa: BLE001 - the operator gets the reason, the fault stays latched
            ok, why = False, f"clearing failed: {type(e).__name__}: {e}"
        if not ok:
            return False, "; ".join(done + [why])
        log.warning("fault cleared by the operator (was: %s)", why or "none")
        self._notify("")
        self._deliver_notices()
        return True, "; ".join(done + [f"cleared (was: {why or 'no fault'}); moves again on the next command"])

    def unlock_protective_stop(self, operator: str) -> tuple[bool, str]:
        """Unlock the arms' protective stops through the dashboard server, then clear: (True, what was done),
        else (False, why not). Refused, with nothing sent, until `unlock_after_s` after each stop."""
        down = self._down()
        if down:
            return False, down
        stopped = [arm for arm in self._arms if arm.receive.isProtectiveStopped()]
        if not stopped:
            return False, "no arm is protective-stopped: nothing to unlock (`dlo robot clear` clears other faults)"
        now = time.monotonic()
        for arm in stopped:
            if arm.protective_stop_mono_s is None:  # stopped since the monitor last looked: the stop is now
                arm.protective_stop_mono_s = now
            wait_s = self.config.unlock_after_s - (now - arm.protective_stop_mono_s)
            if wait_s > 0:
                return False, (f"{arm.host} stopped {now - arm.protective_stop_mono_s:.1f} s ago: UR allows an unlock "
                               f"{self.config.unlock_after_s:g} s after the stop; again in {wait_s:.1f} s")
        done = []
        try:
            for arm in stopped:
                self._driver.unlock_protective_stop(arm.host, self.config.connect_timeout_s)
                done.append(f"{arm.host}: protective stop unlocked by {operator}")
                log.warning("%s: protective stop unlocked by %s", arm.host, operator)
                _wait_until(lambda: not arm.receive.isProtectiveStopped(), self.config.unlock_wait_s)
        except Exception as e:  # noqa: BLE001 - the reason goes back; the fault stays latched
            return False, "; ".join(done + [f"unlocking failed: {type(e).__name__}: {e}"])
        return self.clear_fault(done)

    def _down(self) -> str:
        """Why nothing can be cleared now ("" when every arm is connected)."""
        with self._lock:
            down = [a.host for a in self._arms if not a.connected]
        return f"not connected to {', '.join(down)} (reconnecting); clear again once it is back" if down else ""

    def _clear(self, done: list[str]) -> tuple[bool, str]:
        """(True, the fault that was latched) or (False, why it stays); `done` collects what was done."""
        with self._lock:
            for arm in self._arms:
                if arm.receive.isEmergencyStopped():
                    return False, f"{arm.host} is emergency-stopped: release the button, re-enable the arm, clear again"
                if arm.receive.isProtectiveStopped():
                    return False, (f"{arm.host} is still protective-stopped: unlock it on the pendant, or "
                                   f"`dlo robot unlock` (the safety role; UR allows it 5 s after the stop)")
                mode = arm.receive.getSafetyMode()
                if mode not in MOVING_SAFETY_MODES:
                    return False, f"{arm.host} is in safety mode {SAFETY_MODES.get(mode, mode)}: resolve it on the pendant"
            for arm in self._arms:
                if not arm.control.isProgramRunning():
                    if not self._restart_script(arm):
                        return False, (f"{arm.host}: the control script did not start again: put the pendant in "
                                       f"Remote Control mode (and look on it for why it stopped), then clear again")
                    done.append(f"{arm.host}: control script restarted")
                self._arm_ready(arm)
                arm.protective_stop_mono_s = None
            was, self._fault = self._fault, ""
            self._prev_r_dot = np.zeros(self.task.n)
        return True, was

    def _restart_script(self, arm: Arm) -> bool:
        """Upload the control script again and see it run (ur-rtde only sends it; a controller in local mode
        ignores it). If it runs but this interface does not see it (ur-rtde's own reconnect after a cut
        connection leaves a stale state), the control interface is opened anew."""
        if arm.control.reuploadScript() and _wait_until(arm.control.isProgramRunning, self.config.unlock_wait_s):
            return True
        if arm.receive.getRuntimeState() != RUNTIME_PLAYING:  # not running indeed (local mode, a stop): say so
            return False
        _quietly(arm.control.disconnect)
        try:
            arm.control = OneCallAtATime(self._driver.open_control(arm.host, self.config.rtde_frequency_hz))
        except Exception as e:  # noqa: BLE001 - the reason goes to the operator with the refusal
            log.warning("%s: the control interface could not be opened again: %s", arm.host, e)
            return False
        return _wait_until(arm.control.isProgramRunning, self.config.unlock_wait_s)

    # ---- the monitor -----------------------------------------------------------------------------

    def _monitor_loop(self) -> None:
        while not self._monitor_stop.wait(self.config.monitor_period_s):
            try:
                self._monitor_once(time.monotonic())
            except Exception:  # noqa: BLE001 - the monitor must outlive any surprise
                log.exception("monitor step failed")
                self._abort("the safety monitor failed")
            self._deliver_notices()

    def _monitor_once(self, now_s: float) -> None:
        # the watchdog first and outside the backend's lock: while the cycle waits on one arm's answer (it holds
        # the lock), the other arm is still fed; its interface lock keeps the calls to one arm in turn
        for arm in self._arms:
            if (arm.connected and not arm.script_stopped
                    and now_s - arm.last_kick_mono_s > 0.5 / self.config.watchdog_min_frequency_hz):
                self._guarded(arm, self._kick)
        with self._lock:
            stale = self._last_cycle_mono_s is None or now_s - self._last_cycle_mono_s > self.config.deadman_s
            for arm in self._arms:
                if not arm.connected:
                    continue
                self._guarded(arm, self._check_faults)
                if arm.connected and arm.moving and (stale or self._fault):
                    log.warning("deadman: no command for %.2f s, speedStop on %s", self.config.deadman_s, arm.host)
                    self._prev_r_dot = np.zeros(self.task.n)
                    self._guarded(arm, self._stop_arm)
            due = [a for a in self._arms if not a.connected and a.control is not None and now_s >= a.next_attempt_mono_s]
        for arm in due:
            self._try_reconnect(arm)


class OneCallAtATime:
    """An arm's RTDEControlInterface shared by the control cycle and the monitor: ur-rtde's interfaces are not
    thread-safe (a kick in the middle of a command would clear it), so its calls take turns; each arm has its
    own, so a slow answer from one arm never holds up the other's watchdog."""

    def __init__(self, interface: Any):
        self._interface = interface
        self._turn = threading.RLock()

    def __getattr__(self, name: str) -> Any:
        attr = getattr(self._interface, name)
        if not callable(attr):
            return attr

        def in_turn(*args, **kwargs):
            with self._turn:
                return attr(*args, **kwargs)

        in_turn.__name__ = name
        return in_turn


def _quietly(call: Callable, *args) -> bool:
    try:
        result = call(*args)
    except Exception as e:  # noqa: BLE001 - on the way down every step is tried
        log.debug("%s failed: %s", getattr(call, "__name__", call), e)
        return False
    return result is not False


def _wait_until(predicate: Callable[[], bool], timeout_s: float, poll_s: float = 0.05) -> bool:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() >= deadline:
            return False
        time.sleep(poll_s)
    return True
