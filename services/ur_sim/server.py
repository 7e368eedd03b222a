"""The stand-in's shell: UR's servers on one address (dashboard 29999, scripts 30002/30003, RTDE 30004), the
controller loop at the RTDE rate, and a fault port (29998, not UR's) through which tests and
`dlo ur-sim fault` inject protective and emergency stops, a lost remote control, dropped connections or a
frozen controller, and read what the arm does (its TCP speed as the controller measures it)."""

from __future__ import annotations

import json
import logging
import socket
import struct
import threading
import time
from dataclasses import dataclass

import numpy as np

from services.ur_sim import rtde
from services.ur_sim.arm import ROBOT_MODE_IDLE, ROBOT_MODE_POWER_OFF, ROBOT_MODE_RUNNING, SAFETY_NORMAL, ArmModel
from services.ur_sim.config import UrSimConfig
from services.ur_sim.script import ControlScript, is_rtde_control_script, register_offset

log = logging.getLogger("dlo.ur-sim")

DASHBOARD_PORT, RTDE_PORT, FAULT_PORT = 29999, 30004, 29998
# UR's secondary (30002) and realtime (30003) interfaces both take a script; ur-rtde 1.6 sends its own to 30003
SCRIPT_PORTS = (30002, 30003)
ROBOT_MODES = {3: "POWER_OFF", 5: "IDLE", 7: "RUNNING"}
SAFETY_MODES = {1: "NORMAL", 3: "PROTECTIVE_STOP", 7: "ROBOT_EMERGENCY_STOP"}
LOCAL_MODE = "Command is not allowed due to safety reasons. The robot is in local control mode."
MAX_PENDING_BYTES = 1 << 20  # a client this far behind is cut off
_OUT_INT = [f"output_int_register_{i}" for i in range(48)]
_OUT_DOUBLE = [f"output_double_register_{i}" for i in range(48)]


class Connection:
    """One client socket; writes never block the controller loop (what does not fit waits for the next tick)."""

    def __init__(self, sock: socket.socket, kind: str):
        self.sock, self.kind = sock, kind
        self.pending = bytearray()
        self.lock = threading.Lock()
        self.closed = False
        # RTDE only
        self.output: rtde.Recipe | None = None
        self.inputs: dict[int, rtde.Recipe] = {}
        self.started = False
        self.every_n_ticks = 1
        self.owned: set[str] = set()

    def write(self, data: bytes) -> None:
        with self.lock:
            if self.closed:
                return
            self.pending += data
            self._flush()

    def flush(self) -> None:
        with self.lock:
            if not self.closed and self.pending:
                self._flush()

    def _flush(self) -> None:
        try:
            while self.pending:
                sent = self.sock.send(self.pending, socket.MSG_DONTWAIT)
                del self.pending[:sent]
        except BlockingIOError:
            if len(self.pending) > MAX_PENDING_BYTES:
                self._close()
        except OSError:
            self._close()

    def close(self) -> None:
        with self.lock:
            self._close()

    def _close(self) -> None:
        if not self.closed:
            self.closed = True
            try:
                self.sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            self.sock.close()


@dataclass
class Stats:
    """What the controller loop measured: ticks, overruns, data packages sent."""

    started_mono_s: float = 0.0
    ticks: int = 0
    late_ticks: int = 0  # ticks that started more than one period late
    packages: int = 0


class UrSim:
    """A UR controller on `host`: call start(), then close()."""

    def __init__(self, host: str, config: UrSimConfig | None = None, *, fault_port: int = FAULT_PORT):
        self.host, self.config = host, config or UrSimConfig()
        self.fault_port = fault_port
        self.arm = ArmModel(self.config)
        self.script = ControlScript()
        self.remote_control = True
        self.frozen_until_mono_s = 0.0
        self.in_int, self.in_double = [0] * 48, [0.0] * 48
        self.lock = threading.RLock()
        self.connections: list[Connection] = []
        self.stats = Stats()
        self.stopped_moving_mono_s: float | None = None  # when the TCP speed last became zero
        self.started_moving_mono_s: float | None = None
        self._was_moving = False
        self._listeners: list[socket.socket] = []
        self._threads: list[threading.Thread] = []
        self._stop = threading.Event()
        self.period_s = 1.0 / self.config.frequency_hz
        self._values: dict[str, object] = {
            **{name: (0.0,) * 6 if kind == "VECTOR6D" else (0.0,) * 3 if kind == "VECTOR3D" else 0
               for name, kind in rtde.OUTPUT_TYPES.items()},
            "joint_temperatures": (32.0,) * 6, "actual_execution_time": 0.3, "speed_scaling": 1.0,
            "target_speed_fraction": 1.0, "actual_main_voltage": 48.0, "actual_robot_voltage": 48.0,
            "actual_robot_current": 0.5, "actual_joint_voltage": (48.0,) * 6, "actual_tool_accelerometer": (0.0, 0.0, 9.81)}

    # ---- lifecycle ------------------------------------------------------------------------------------

    def start(self) -> "UrSim":
        servers = ((DASHBOARD_PORT, self._serve_dashboard), *((p, self._serve_script) for p in SCRIPT_PORTS),
                   (RTDE_PORT, self._serve_rtde), (self.fault_port, self._serve_faults))
        try:
            for port, handler in servers:
                listener = socket.create_server((self.host, port), reuse_port=False)
                self._listeners.append(listener)
                self._spawn(self._accept, listener, handler, name=f"ur-sim-{port}")
        except OSError as e:
            self.close()
            raise OSError(f"cannot listen on {self.host}:{port} ({e.strerror}): another controller stand-in "
                          f"there? Give each arm its own 127.x.y.z address") from None
        self._spawn(self._loop, name="ur-sim-controller")
        log.info("UR controller stand-in (%s, %s, RTDE at %g Hz) on %s: dashboard %d, scripts %s, RTDE %d, faults %d",
                 self.config.model, self.config.controller, self.config.frequency_hz, self.host,
                 DASHBOARD_PORT, "/".join(map(str, SCRIPT_PORTS)), RTDE_PORT, self.fault_port)
        return self

    def close(self) -> None:
        self._stop.set()
        for listener in self._listeners:
            try:
                listener.shutdown(socket.SHUT_RDWR)  # wakes the thread blocked in accept()
            except OSError:
                pass
            listener.close()
        with self.lock:
            for conn in self.connections:
                conn.close()
        for t in self._threads:
            if t is not threading.current_thread():
                t.join(timeout=2.0)

    def __enter__(self) -> "UrSim":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    def _spawn(self, target, *args, name: str) -> None:
        t = threading.Thread(target=target, args=args, name=name, daemon=True)
        t.start()
        self._threads.append(t)

    def _accept(self, listener: socket.socket, handler) -> None:
        while not self._stop.is_set():
            try:
                sock, _ = listener.accept()
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            except OSError:
                return
            threading.Thread(target=self._run_connection, args=(sock, handler), daemon=True,
                             name=f"{listener.getsockname()[1]}-client").start()

    def _run_connection(self, sock: socket.socket, handler) -> None:
        conn = Connection(sock, handler.__name__)
        with self.lock:
            self.connections.append(conn)
        try:
            handler(conn)
        except OSError:
            pass
        except Exception:  # noqa: BLE001 - a bad client never takes the controller down
            log.exception("%s connection failed", conn.kind)
        finally:
            conn.close()
            with self.lock:
                self.connections.remove(conn)

    def _wait_while_frozen(self) -> None:
        while time.monotonic() < self.frozen_until_mono_s and not self._stop.is_set():
            time.sleep(0.005)

    # ---- the controller loop --------------------------------------------------------------------------

    def _loop(self) -> None:
        self.stats.started_mono_s = next_s = time.monotonic()
        while not self._stop.is_set():
            next_s += self.period_s
            delay = next_s - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            elif delay < -self.period_s:
                self.stats.late_ticks += 1
                if delay < -10 * self.period_s:  # far behind: do not try to catch up
                    next_s = time.monotonic()
            if time.monotonic() < self.frozen_until_mono_s:
                continue
            self.tick()

    def tick(self) -> None:
        """One controller cycle: the program, the arm, then a data package to each started RTDE client."""
        with self.lock:
            self.script.cycle(self.arm, self.in_int, self.in_double, self.arm.time_s,
                              self.config.program_stop_deceleration_m_s2)
            if self.arm.safety_mode != SAFETY_NORMAL or self.arm.robot_mode != ROBOT_MODE_RUNNING:
                self.script.stop(self.arm, self.arm.stop_reason or "robot not running",
                                 self.config.program_stop_deceleration_m_s2)
            self.arm.step(self.period_s)
            moving = bool(np.any(self.arm.twist))  # a stop from outside the loop (a fault) shows here as well
            now = time.monotonic()
            if self._was_moving and not moving:
                self.stopped_moving_mono_s = now
            elif moving and not self._was_moving:
                self.started_moving_mono_s = now
            self._was_moving = moving
            for line in self.script.log:
                log.info("%s: %s", self.host, line)
            self.script.log.clear()
            self.stats.ticks += 1
            values = None
            for conn in self.connections:
                if conn.kind != "_serve_rtde" or not conn.started or conn.output is None:
                    continue
                if self.stats.ticks % conn.every_n_ticks:
                    continue
                values = values or self.output_values()
                conn.write(rtde.pack_outputs(conn.output, values))
                self.stats.packages += 1

    def output_values(self) -> dict[str, object]:
        """Every output variable the stand-in serves, now (one dict, updated in place)."""
        arm, script, values = self.arm, self.script, self._values
        q, qd, pose, twist = tuple(arm.q), tuple(arm.qd), tuple(arm.tcp_pose), tuple(arm.twist)
        values.update({
            "timestamp": arm.time_s, "target_q": q, "actual_q": q, "target_qd": qd, "actual_qd": qd,
            "actual_TCP_pose": pose, "target_TCP_pose": pose, "actual_TCP_speed": twist, "target_TCP_speed": twist,
            "robot_mode": arm.robot_mode, "joint_mode": (253,) * 6 if arm.robot_mode == ROBOT_MODE_RUNNING else (236,) * 6,
            "safety_mode": arm.safety_mode, "safety_status": arm.safety_mode, "runtime_state": script.runtime_state,
            "robot_status_bits": arm.robot_status_bits(script.running), "safety_status_bits": arm.safety_status_bits(),
        })
        values.update(zip(_OUT_INT, script.out_int))
        values.update(zip(_OUT_DOUBLE, script.out_double))
        return values

    # ---- RTDE (30004) ---------------------------------------------------------------------------------

    def _serve_rtde(self, conn: Connection) -> None:
        buffer = bytearray()
        while True:
            data = conn.sock.recv(65536)
            if not data:
                return
            buffer += data
            for kind, payload in rtde.split_packages(buffer):
                self._wait_while_frozen()
                reply = self._rtde_request(conn, kind, payload)
                if reply:
                    conn.write(reply)

    def _rtde_request(self, conn: Connection, kind: int, payload: bytes) -> bytes:
        if kind == rtde.REQUEST_PROTOCOL_VERSION:
            (version,) = struct.unpack_from(">H", payload)
            return rtde.package(kind, bytes([version in (1, 2)]))
        if kind == rtde.GET_URCONTROL_VERSION:
            return rtde.package(kind, struct.pack(">4I", *self.config.version))
        if kind == rtde.SETUP_OUTPUTS:
            recipe = rtde.parse_output_setup(payload, recipe_id=1)
            if recipe.valid:
                conn.output = recipe
                conn.every_n_ticks = max(1, round(self.config.frequency_hz / max(recipe.frequency_hz, 1e-9)))
            else:
                missing = [n for n, t in zip(recipe.names, recipe.types) if t not in rtde.FORMATS]
                log.warning("%s: output recipe refused, not served: %s", self.host, ", ".join(missing))
            return rtde.package(kind, recipe.types_payload())
        if kind == rtde.SETUP_INPUTS:
            with self.lock:
                taken = set().union(*(c.owned for c in self.connections if c is not conn))
                recipe = rtde.parse_input_setup(payload, len(conn.inputs) + 1, taken)
                if recipe.valid:
                    conn.inputs[recipe.recipe_id] = recipe
                    conn.owned |= set(recipe.names)
            return rtde.package(kind, recipe.types_payload())
        if kind == rtde.START:
            conn.started = conn.output is not None or bool(conn.inputs)
            return rtde.package(kind, bytes([conn.started]))
        if kind == rtde.PAUSE:
            conn.started = False
            return rtde.package(kind, bytes([1]))
        if kind == rtde.DATA_PACKAGE:
            recipe = conn.inputs.get(payload[0]) if payload else None
            if recipe is None:
                log.warning("%s: data package for unknown input recipe %s", self.host, payload[:1].hex())
                return b""
            self._write_inputs(rtde.unpack_inputs(recipe, payload))
            return b""
        log.warning("%s: RTDE package type %r not served", self.host, chr(kind))
        return b""

    def _write_inputs(self, values: dict[str, object]) -> None:
        with self.lock:
            for name, value in values.items():
                kind, _, index = name.rpartition("_")
                if kind == "input_int_register":
                    self.in_int[int(index)] = int(value)
                    if int(index) == self.script.offset:
                        self.script.feed(self.arm.time_s)
                elif kind == "input_double_register":
                    self.in_double[int(index)] = float(value)

    # ---- script (30002) -------------------------------------------------------------------------------

    def _serve_script(self, conn: Connection) -> None:
        text = ""
        while True:
            data = conn.sock.recv(65536)
            if not data:
                return
            text += data.decode(errors="replace")
            while "\nend\n" in text or text.startswith("end\n"):
                program, _, text = text.partition("\nend\n")
                self._wait_while_frozen()
                self.run_program(program + "\nend\n")

    def run_program(self, program: str) -> str:
        """Start a program sent to the script port: '' when it runs, else why not (logged)."""
        with self.lock:
            if not self.remote_control:
                why = "the robot is in local control mode: scripts from the network are ignored"
            elif not is_rtde_control_script(program):
                why = "not ur-rtde's control script (the stand-in runs only that program)"
            elif not self.arm.can_move:
                why = (f"robot not ready (robot mode {ROBOT_MODES.get(self.arm.robot_mode)}, "
                       f"safety mode {SAFETY_MODES.get(self.arm.safety_mode)})")
            else:
                self.script.stop(self.arm, "replaced by a new program", self.config.program_stop_deceleration_m_s2)
                self.script.start(register_offset(program), self.arm.time_s)
                return ""
        log.warning("%s: program not started: %s", self.host, why)
        return why

    # ---- dashboard (29999) ----------------------------------------------------------------------------

    def _serve_dashboard(self, conn: Connection) -> None:
        conn.write(b"Connected: Universal Robots Dashboard Server\n")
        for line in _lines(conn):
            self._wait_while_frozen()
            reply = self.dashboard(line)
            conn.write((reply + "\n").encode())
            if reply == "Disconnected":
                return

    def dashboard(self, command: str) -> str:
        """UR's dashboard server: the answer to one command line."""
        version = ".".join(str(v) for v in self.config.version)
        cmd = command.lower()
        with self.lock:
            arm, script = self.arm, self.script
            queries = {
                "polyscopeversion": f"URSoftware {version} (Mar 01 2023)",
                "version": f"Version: {version}",
                "get serial number": self.config.serial_number,
                "get robot model": self.config.model.rstrip("e"),
                "robotmode": f"Robotmode: {ROBOT_MODES[arm.robot_mode]}",
                "safetymode": f"Safetymode: {SAFETY_MODES[arm.safety_mode]}",
                "safetystatus": f"Safetystatus: {SAFETY_MODES[arm.safety_mode]}",
                "is in remote control": "true" if self.remote_control else "false",
                "programstate": "PLAYING rtde_control" if script.running else "STOPPED <unnamed>",
                "running": f"Program running: {'true' if script.running else 'false'}",
                "get loaded program": "No program loaded",
                "isprogramsaved": "true <unnamed>",
                "close popup": "closing popup",
                "quit": "Disconnected",
            }
            if cmd in queries:
                return queries[cmd]
            if cmd.startswith("popup"):
                return "showing popup"
            if cmd.startswith("addtolog"):
                return "Added log message"
            actions = {"power on", "power off", "brake release", "unlock protective stop", "close safety popup",
                       "stop", "play", "pause", "restart safety"}
            if cmd not in actions:
                return f"could not understand: '{command}'"
            if not self.remote_control:
                return LOCAL_MODE
            if cmd == "power on":
                if arm.safety_mode == SAFETY_NORMAL and arm.robot_mode == ROBOT_MODE_POWER_OFF:
                    arm.robot_mode = ROBOT_MODE_IDLE
                return "Powering on"
            if cmd == "power off":
                arm.robot_mode = ROBOT_MODE_POWER_OFF
                return "Powering off"
            if cmd == "brake release":
                if arm.robot_mode == ROBOT_MODE_IDLE:
                    arm.robot_mode = ROBOT_MODE_RUNNING
                return "Brake releasing"
            if cmd == "unlock protective stop":
                refused = arm.unlock_protective_stop()
                if not refused:
                    log.warning("%s: protective stop unlocked", self.host)
                return refused or "Protective stop releasing"
            if cmd == "close safety popup":
                return "closing safety popup"
            if cmd == "stop":
                if not script.running:
                    return "Failed to execute: stop"
                script.stop(arm, "stopped from the dashboard", self.config.program_stop_deceleration_m_s2)
                return "Stopped"
            if cmd == "restart safety":
                return "Restarting safety"
            return f"Failed to execute: {cmd}"  # play / pause: no program loaded on the pendant

    # ---- faults (29998, the stand-in's own) -----------------------------------------------------------

    def _serve_faults(self, conn: Connection) -> None:
        for line in _lines(conn):
            try:
                reply = {"ok": True, **self.fault(*line.split())}
            except (TypeError, ValueError) as e:
                reply = {"ok": False, "error": str(e)}
            conn.write((json.dumps(reply) + "\n").encode())

    def fault(self, command: str = "status", *args: str) -> dict:
        """Inject a fault or read the arm: see FAULTS."""
        with self.lock:
            if command == "protective-stop":
                self.arm.protective_stop(" ".join(args) or "protective stop injected")
            elif command == "emergency-stop":
                self.arm.emergency_stop()
            elif command == "release-emergency-stop":
                self.arm.release_emergency_stop()
            elif command == "remote-control":
                if args not in (("on",), ("off",)):
                    raise ValueError("remote-control on|off")
                self.remote_control = args[0] == "on"
                if not self.remote_control:
                    self.script.stop(self.arm, "the pendant switched to local control",
                                     self.config.program_stop_deceleration_m_s2)
            elif command == "drop-connections":
                for conn in self.connections:
                    if conn.kind in ("_serve_rtde", "_serve_dashboard", "_serve_script") and (
                            not args or conn.kind == f"_serve_{args[0]}"):
                        conn.close()
            elif command == "freeze":
                self.arm.stopl(self.config.program_stop_deceleration_m_s2)
                self.arm.twist[:] = 0.0  # the controller's safety system holds the arm
                self.frozen_until_mono_s = time.monotonic() + float(args[0] if args else 2.0)
            elif command != "status":
                raise ValueError(f"unknown command {command!r}: one of {', '.join(FAULTS)}")
            return self.status()

    def status(self) -> dict:
        with self.lock:
            arm = self.arm
            return {
                "tcp_pose": arm.tcp_pose.tolist(), "tcp_speed_m_s": arm.tcp_speed_m_s, "moving": self._was_moving,
                "q_rad": arm.q.tolist(),
                "robot_mode": ROBOT_MODES[arm.robot_mode], "safety_mode": SAFETY_MODES[arm.safety_mode],
                "stop_reason": arm.stop_reason, "program_running": self.script.running,
                "program_stop_reason": self.script.stop_reason, "watchdog_hz": self.script.watchdog_hz,
                "watchdog_max_gap_s": self.script.watchdog_max_gap_s,
                "remote_control": self.remote_control, "frozen": time.monotonic() < self.frozen_until_mono_s,
                "stopped_moving_mono_s": self.stopped_moving_mono_s,
                "started_moving_mono_s": self.started_moving_mono_s,
                "rtde_clients": sum(c.kind == "_serve_rtde" for c in self.connections),
                "ticks": self.stats.ticks, "late_ticks": self.stats.late_ticks,
                "rate_hz": self.stats.ticks / max(time.monotonic() - self.stats.started_mono_s, 1e-9),
            }


def _lines(conn: Connection):
    """The text lines a client sends, stripped, until it closes."""
    buffer = b""
    while True:
        data = conn.sock.recv(4096)
        if not data:
            return
        buffer += data
        while b"\n" in buffer:
            line, buffer = buffer.split(b"\n", 1)
            yield line.decode(errors="replace").strip()


FAULTS = {
    "status": "the arm and controller as JSON (TCP pose and speed, modes, program, clients, loop rate)",
    "protective-stop": "a protective stop, as a collision would (REASON...: what the pendant shows)",
    "emergency-stop": "the emergency stop button pressed: power off, program stopped",
    "release-emergency-stop": "the button pulled out (then `power on` and `brake release` on the dashboard)",
    "remote-control": "on|off: the pendant's remote/local switch; off stops the program and refuses scripts",
    "drop-connections": "[rtde|dashboard|script]: the controller cuts its client connections",
    "freeze": "SECONDS: the controller stops answering and sending (the arm held still)",
}


def send_fault(host: str, command: str, *args: str, port: int = FAULT_PORT, timeout_s: float = 5.0) -> dict:
    """Ask the stand-in on `host` (its fault port) and return its JSON answer."""
    with socket.create_connection((host, port), timeout=timeout_s) as sock:
        sock.sendall((" ".join((command, *args)) + "\n").encode())
        data = b""
        while not data.endswith(b"\n"):
            chunk = sock.recv(65536)
            if not chunk:
                break
            data += chunk
    reply = json.loads(data)
    if not reply.pop("ok"):
        raise ValueError(reply["error"])
    return reply
