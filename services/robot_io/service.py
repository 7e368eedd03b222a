"""The robot_io service: velocity commands from the bus in, the robot's state (and the twin's features) out.

wall clock: a drift-free 10 Hz loop applies the newest command if it is fresher than 0.25 s, else holds
            still (deadman). When the commanding service's liveliness token vanishes (its process died),
            the newest command is dropped at once: the next step holds still. Each state leaves 60 ms into
            its period (`state_phase_s`), stamped with when it was read (`measured_ns`) and when its step
            began (`applied_ns`), so the states, and the commands each triggers, are as regular as the clock.
sim clock:  lockstep: each command is one step of its duration (0.1 s), answered by one state with
            command_seq = that command's seq and one features message with the same step. At start, and
            every 0.5 s of wall time without commands, the latest state and features are published
            again unchanged, so a controller that starts later sees where things are.
A command for another task, one that does not decode, or one the command gate refuses (stale, out of
order, during a fault, of a goal a fault interrupted: services/robot_io/command_gate.py) is not applied: it is
logged and the service's health turns "degraded" with the reason (back to "running" at the next good command).

Operator requests (`dlo robot home|reset`), each answered on ROBOT_RESPONSE: home drives the ends to the
backend's home pose at bounded speed (velocity commands are ignored meanwhile; in sim clock it steps on
its own); reset puts the twin's object back to its straight start at once, and a real rig refuses it.
"""

from __future__ import annotations

import contextlib
import logging
import queue
import threading
import time

import numpy as np
from pydantic import BaseModel, Field

from schemas.keys import FEATURES_TWIN, ROBOT_COMMAND, ROBOT_HOME, ROBOT_RESET, ROBOT_RESPONSE, ROBOT_STATE
from schemas.messages import EndEffectorState, FeaturePositions, RobotRequest, RobotResponse, VelocityCommand
from schemas.paper import CONTROL_PERIOD_S
from services.bus.config import BusConfig
from services.bus.lifecycle import Service, run_service
from services.bus.typed import Invalid
from services.rate_limit import RateLimit
from services.robot_io.command_gate import CommandGate
from services.realtime import Realtime, enter_realtime
from services.core.pose_servo import PoseServo, end_poses_reached, pose_velocity
from services.robot_io.robot import AppliedAction, Robot, RobotState
from services.core.choices import ClockName

log = logging.getLogger("dlo.robot_io")


class ServiceConfig(BaseModel):
    name: str = Field("robot_io", pattern=r"^[A-Za-z0-9_\-]+$")
    clock: ClockName = "wall"
    period_s: float = Field(CONTROL_PERIOD_S, gt=0, le=1.0, description="wall clock: loop period, s")
    deadman_s: float = Field(0.25, gt=0, le=5.0, description="wall clock: a command older than this is ignored, s")
    sim_max_age_s: float = Field(5.0, gt=0, le=60.0,
                                 description="sim clock: a command stamped further than this from now is ignored, s "
                                             "(lockstep waits for nobody's clock, but a replayed command is old)")
    queue_max: int = Field(64, ge=1, le=10_000, description="sim clock: commands waiting for their step, at most")
    requests_max: int = Field(8, ge=1, le=1000, description="home and reset requests waiting, at most")
    requests_per_s: float = Field(1.0, gt=0, description="home and reset requests accepted per second, on average ...")
    requests_burst: int = Field(3, ge=1, description="... and at most this many at once (a flood is refused, with why)")
    state_phase_s: float | None = Field(
        0.06, ge=0, description="wall clock: publish each state this long after its step began, s, so that states "
                                "(and the commands they trigger) follow the clock, not the backend's step time (the "
                                "twin's physics takes 20-50 ms and varies by several); a step that takes longer "
                                "publishes at once. The command computed from it is applied at the next step either "
                                "way. None: publish as soon as the state is read")
    commander: str = Field("controller", pattern=r"^[A-Za-z0-9_\-]+$",
                           description="the service whose liveliness token vanishing stops the robot at the next step")
    idle_republish_s: float = Field(0.5, gt=0, le=10.0, description="sim clock: republish the state when idle this long, s")
    camera: bool = Field(False, description="twin: also publish camera frames of each state on CAMERA_FRAME "
                                            "(services/robot_io/twin/camera_publisher.py)")
    camera_hz: float = Field(10.0, gt=0, le=60.0, description="camera frame rate in simulated time, Hz")
    cameras: int = Field(1, ge=1, le=2, description="twin, 3d: 2 also renders the side view of each state "
                                                    "(CameraSetup.side_for_task), for `dlo vision --cameras 2`")
    home_servo: PoseServo = Field(default_factory=PoseServo, description="`dlo robot home`: gain and speed bounds")
    home_timeout_s: float = Field(60.0, gt=0, description="`dlo robot home` fails after this long of motion, s")
    home_done_m: float = Field(0.002, gt=0, description="home is reached with every end within this, m ...")
    home_done_rad: float = Field(0.02, gt=0, description="... and this of its home orientation, rad")


class Homing:
    """A `dlo robot home` under way: the pose servo toward the home pose, one step at a time."""

    def __init__(self, request: RobotRequest, target: tuple[np.ndarray, np.ndarray], cfg: ServiceConfig):
        self.request, self.cfg = request, cfg
        self.pos, self.quat = target
        self.moved_s = 0.0

    def velocity(self, robot: Robot, state: RobotState) -> np.ndarray | None:
        """ṙ of the next step, or None once home is reached."""
        if end_poses_reached(robot.task, state.ends_pos, state.ends_quat, self.pos, self.quat, self.cfg.home_done_m,
                             self.cfg.home_done_rad):
            return None
        return pose_velocity(robot.task, state.ends_pos, state.ends_quat, self.pos, self.quat, self.cfg.home_servo)


class RobotIO:
    """The shell around one connected robot; `run()` until the service is asked to stop."""

    def __init__(self, robot: Robot, cfg: ServiceConfig, svc: Service):
        self.robot, self.cfg, self.svc, self.bus = robot, cfg, svc, svc.bus
        self.task = robot.task
        self.step = 0
        self.seq = 0
        self._lock = threading.Lock()
        self._newest: tuple[VelocityCommand, float] | None = None  # wall clock: command, monotonic arrival
        # sim clock (None: a request to handle); bounded, as every queue on the way in
        self._queue: queue.Queue[VelocityCommand | None] = queue.Queue(cfg.queue_max)
        self._degraded = ""
        self.gate = CommandGate(cfg.deadman_s if cfg.clock == "wall" else cfg.sim_max_age_s)
        self._request_rate = RateLimit(cfg.requests_per_s, cfg.requests_burst)
        robot.on_fault(self._on_fault)
        self._last: tuple[EndEffectorState, FeaturePositions | None] | None = None
        self.state_pub = self.bus.publisher(ROBOT_STATE)
        self.features_pub = self.bus.publisher(FEATURES_TWIN)
        self.bus.subscribe(ROBOT_COMMAND, self._on_command, on_invalid=self._on_invalid)
        self.response_pub = self.bus.publisher(ROBOT_RESPONSE)
        self._requests: queue.Queue[tuple[str, RobotRequest]] = queue.Queue(cfg.requests_max)
        self._homing: Homing | None = None
        for key, operation in ((ROBOT_HOME, "home"), (ROBOT_RESET, "reset")):
            self.bus.subscribe(key, lambda r, op=operation: self._on_request(op, r),
                               on_invalid=lambda bad, op=operation: self._respond(RobotResponse(
                                   request_id="", operation=op, accepted=False,
                                   reason=f"not a RobotRequest: {bad.error}"[:1000])))
        self.bus.watch_alive(cfg.commander, self._on_commander_alive)
        self.camera = None
        if cfg.camera:
            if robot.name != "twin" or getattr(robot, "physics_name", "") != "pybullet":
                raise ValueError(f"--camera renders the PyBullet twin; backend {robot.name} "
                                 f"({getattr(robot, 'physics_name', 'a real robot')}) has no scene it draws")
            from services.robot_io.twin.camera_publisher import CameraPublisher

            self.camera = CameraPublisher(robot, self.bus, cfg.camera_hz, cameras=cfg.cameras)

    # ---- commands in ------------------------------------------------------------------------------------
    def _on_command(self, cmd: VelocityCommand) -> None:
        if cmd.task != self.task.name:
            self._degrade(f"command {cmd.seq} is for task {cmd.task}, this robot runs {self.task.name}: not applied")
            return
        with self._lock:
            why = self.gate.check(cmd, time.time_ns(), self.robot.fault)
        if why:
            if why != self._degraded:  # a latched fault refuses every command: say so once
                self._degrade(why)
            return
        if self.cfg.clock == "sim":
            try:
                self._queue.put_nowait(cmd)
            except queue.Full:
                self._degrade(f"command {cmd.seq} not applied: {self.cfg.queue_max} commands wait for their step already")
        else:
            with self._lock:
                self._newest = (cmd, time.monotonic())

    def _on_request(self, operation: str, request: RobotRequest) -> None:
        refusal = dict(request_id=request.request_id, operation=operation, accepted=False)
        if not self._request_rate.allow(time.monotonic()):
            self._respond(RobotResponse(**refusal, reason=f"too many home and reset requests: at most "
                                                           f"{self.cfg.requests_burst} at once and "
                                                           f"{self.cfg.requests_per_s:g} a second"))
            return
        try:
            self._requests.put_nowait((operation, request))
        except queue.Full:
            self._respond(RobotResponse(**refusal, reason=f"{self.cfg.requests_max} requests wait already"))
            return
        if self.cfg.clock == "sim":
            with contextlib.suppress(queue.Full):  # a full queue wakes the lockstep loop anyway
                self._queue.put_nowait(None)  # wakes the lockstep loop, which handles requests between steps

    def _respond(self, response: RobotResponse) -> None:
        (log.info if response.accepted else log.warning)("%s %r: %s", response.operation, response.request_id,
                                                        response.reason or ("done" if response.done else "accepted"))
        self.response_pub.put(response)

    def _handle_requests(self) -> None:
        """Operator requests received since the last step (the loop's thread: the robot is not stepping)."""
        while True:
            try:
                operation, request = self._requests.get_nowait()
            except queue.Empty:
                return
            answer = dict(request_id=request.request_id, operation=operation)
            if operation == "reset":
                try:
                    state = self.robot.reset_object()
                except NotImplementedError as e:
                    self._respond(RobotResponse(**answer, accepted=False, reason=str(e)[:1000]))
                    continue
                self._homing = None
                self.publish(state, None, None)
                self._respond(RobotResponse(**answer, accepted=True, done=True, reason="the object is back at its start"))
                continue
            try:
                target = self.robot.home_pose()
            except ValueError as e:
                self._respond(RobotResponse(**answer, accepted=False, reason=str(e)[:1000]))
                continue
            self._homing = Homing(request, target, self.cfg)
            self._respond(RobotResponse(**answer, accepted=True, reason="driving the ends home; commands are ignored "
                                                                          "until they are there"))

    def _home_step(self, duration_s: float, publish_at_mono_s: float | None = None) -> None:
        """One step toward home (the homing under way), or its end."""
        homing = self._homing
        answer = dict(request_id=homing.request.request_id, operation="home", accepted=True)
        fault = self.robot.fault
        if fault:  # a fault ends homing: after the clear nothing moves until a new request
            self._homing = None
            self._respond(RobotResponse(**answer, done=False, reason=f"homing ended by a fault ({fault}) after "
                                                                     f"{homing.moved_s:.1f} s; clear it, then ask again"))
            self.apply(np.zeros(self.task.n), duration_s, None, publish_at_mono_s)
            return
        r_dot = homing.velocity(self.robot, self.robot.get_state())
        if r_dot is None or homing.moved_s >= self.cfg.home_timeout_s:
            self._homing = None
            with self._lock:
                self._newest = None  # a command from before the end of homing is not applied
        if r_dot is None:
            self._respond(RobotResponse(**answer, done=True, reason=f"home reached after {homing.moved_s:.1f} s"))
        elif homing.moved_s >= self.cfg.home_timeout_s:
            self._respond(RobotResponse(**answer, done=False, reason=f"home not reached within "
                                                                      f"{self.cfg.home_timeout_s:g} s of motion"))
        else:
            homing.moved_s += duration_s
            self.apply(r_dot, duration_s, None, publish_at_mono_s)

    def _on_fault(self, fault: str) -> None:
        if fault:  # latched, maybe between two commands: the running goal must not resume once it is cleared
            with self._lock:
                self.gate.interrupt()
                self._newest = None

    def _on_commander_alive(self, alive: bool) -> None:
        if not alive:
            with self._lock:
                dropped, self._newest = self._newest, None
            if dropped is not None:
                log.warning("%s is gone: command %d dropped, holding still", self.cfg.commander, dropped[0].seq)

    def _on_invalid(self, bad: Invalid) -> None:
        self._degrade(f"invalid command on {bad.key}: {bad.error}: not applied")

    def _degrade(self, reason: str) -> None:
        log.warning(reason)
        self._degraded = reason
        self.bus.health(self.cfg.name, "degraded", reason[:1000])

    # ---- state out --------------------------------------------------------------------------------------
    def publish(self, state: RobotState, applied: AppliedAction | None, command_seq: int | None,
                measured_ns: int | None = None, applied_ns: int | None = None) -> None:
        """`measured_ns`: when `state` was read (default: now); `applied_ns`: when the step that led to it began."""
        r_dot = np.zeros(self.task.n) if applied is None else applied.r_dot
        reasons = [] if applied is None else [r[:200] for r in applied.reasons[:16]]
        msg = EndEffectorState(
            task=self.task.name, seq=self.seq, step=self.step, sim_time_s=state.sim_time_s,
            ends_pos=state.ends_pos.tolist(), ends_quat=state.ends_quat.tolist(), r_dot_applied=r_dot.tolist(),
            command_seq=command_seq, clipped=bool(applied and applied.clipped), clip_reasons=reasons,
            fault=state.fault[:500], measured_ns=measured_ns or time.time_ns(), applied_ns=applied_ns)
        features = None
        if state.features is not None:
            features = FeaturePositions(source="twin", seq=self.seq, step=self.step, sim_time_s=state.sim_time_s,
                                        positions=state.features.tolist())
        self._send(msg, features)
        if self.camera is not None:
            self.camera.after_state(self.step, state.sim_time_s)
        self.seq += 1

    def _send(self, msg: EndEffectorState, features: FeaturePositions | None) -> None:
        if features is not None:  # first: whoever acts on the state finds its features already there
            self.features_pub.put(features)
        self.state_pub.put(msg)
        self._last = (msg, features)

    def apply(self, r_dot: np.ndarray, duration_s: float, command_seq: int | None,
              publish_at_mono_s: float | None = None) -> None:
        """One step of the robot, then its state on the bus (not before `publish_at_mono_s`, if given)."""
        applied_ns = time.time_ns()
        try:
            applied = self.robot.send_action(r_dot, duration_s)
        except ValueError as e:
            self._degrade(f"command {command_seq} refused: {e}")
            return
        self.step += 1
        if command_seq is not None and self._degraded:
            self._degraded = ""
            self.bus.health(self.cfg.name, "running", "commands accepted again")
        state = self.robot.get_state()
        measured_ns = time.time_ns()
        if publish_at_mono_s is not None:
            self.svc.stop.wait(max(0.0, publish_at_mono_s - time.monotonic()))
        self.publish(state, applied, command_seq, measured_ns, applied_ns)

    # ---- loops ------------------------------------------------------------------------------------------
    def run(self) -> None:
        self.publish(self.robot.get_state(), None, None)
        (self._run_sim if self.cfg.clock == "sim" else self._run_wall)()

    def _run_wall(self) -> None:
        period, stop, phase = self.cfg.period_s, self.svc.stop, self.cfg.state_phase_s
        next_tick = time.monotonic()
        while not stop.is_set():
            self._handle_requests()
            with self._lock:
                newest = self._newest
            publish_at = None if phase is None else next_tick + phase
            if self._homing is not None:
                self._home_step(period, publish_at)
            elif newest is not None and time.monotonic() - newest[1] <= self.cfg.deadman_s:
                self.apply(np.asarray(newest[0].r_dot, dtype=float), period, newest[0].seq, publish_at)
            else:
                self.apply(np.zeros(self.task.n), period, None, publish_at)
            next_tick += period
            late = time.monotonic() - next_tick
            if late > period:  # fell behind (a slow step): start again from now rather than rush
                log.warning("loop %.0f ms late; skipping ahead", late * 1000)
                next_tick = time.monotonic()
            stop.wait(max(0.0, next_tick - time.monotonic()))

    def _run_sim(self) -> None:
        stop = self.svc.stop
        while not stop.is_set():
            self._handle_requests()
            if self._homing is not None:  # on its own, as fast as it goes; commands meanwhile are dropped
                self._home_step(0.1)
                self._drop_commands("robot_io is driving the ends home")
                continue
            try:
                cmd = self._queue.get(timeout=self.cfg.idle_republish_s)
            except queue.Empty:
                if self._last is not None and not stop.is_set():
                    self._send(*self._last)
                    if self.camera is not None:
                        self.camera.republish()
                continue
            if cmd is not None:
                self.apply(np.asarray(cmd.r_dot, dtype=float), cmd.duration_s, cmd.seq)

    def _drop_commands(self, why: str) -> None:
        while True:
            try:
                cmd = self._queue.get_nowait()
            except queue.Empty:
                return
            if cmd is not None:
                log.warning("command %d not applied: %s", cmd.seq, why)


def serve(robot: Robot, cfg: ServiceConfig, bus_config: BusConfig, stop: threading.Event | None = None,
          realtime: Realtime | None = None) -> None:
    """Connect the robot, run the service until SIGINT/SIGTERM (or `stop`), then stop and disconnect it;
    `realtime`: see services/realtime.py."""
    if realtime is not None:  # before connect(): the threads a backend starts there (ur-rtde's receivers) inherit it
        enter_realtime(cfg.name, realtime)
    robot.connect()
    stopped = False

    def stop_robot() -> None:
        nonlocal stopped
        if not stopped:
            stopped = True
            robot.stop()
            robot.disconnect()

    try:
        with run_service(cfg.name, bus_config, stop, announce=False, realtime=realtime) as svc:
            svc.log.info("%s backend, task %s, %s clock", robot.name, robot.task.name, cfg.clock)
            if hasattr(robot, "attach_bus"):  # a backend with bus duties of its own (ur5: robot/fault, robot/clear)
                robot.attach_bus(svc.bus)
            # the controller keeps its goals and speeds within what the safety layer bounds
            svc.announce(settings={"limits": robot.limits.model_dump(mode="json")})
            try:
                RobotIO(robot, cfg, svc).run()
            finally:
                # before the session closes: a backend's own threads (the ur5 monitor) publish on it, and a
                # session closed under a publishing thread can hang the exit
                stop_robot()
    finally:
        stop_robot()  # also when the bus never opened
