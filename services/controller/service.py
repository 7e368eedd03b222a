"""The controller service: goals in, one Jacobian query and one velocity command per tick out.

Clocks:
- wall: robot_io publishes a state every 0.1 s on its own drift-free schedule; each new state (with the
  features of its step) triggers one tick at once, so the command is ready for robot_io's next step.
  When samples stop, the controller keeps ticking on its own drift-free 10 Hz schedule, commanding zero
  and saying why.
- sim (lockstep, as robot_io's service describes it): command seq k, then wait for the state with command_seq == k and the
  features of the same step; one 0.1 s step per tick, as fast as the loop runs.

Whenever features, state or the estimator are missing or stale, the robot is told to hold still (wall) or
is not stepped (sim), and the status says why. Every command is finite and within the bounds. An overrun
tick (wall: its command would go out more than a period after the sample it was computed from, e.g. under
CPU starvation) holds too rather than act on stale data. robot_io's liveliness token gone for a second ends the
goal ("robot_io lost").

A tick that acts on a sample times its stages with time.perf_counter_ns (prepare, the Jacobian query, the
law, the command's put) and its status carries them (ControllerStatus.stages, TickStages), so every recording
says where a tick's time went.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

import numpy as np
from pydantic import ValidationError

from schemas import keys
from schemas.keys import health_key
from schemas.messages import (ControllerStatus, EndEffectorState, FeaturePositions, GoalCancel, GoalOutcome,
                              GoalResponse, GoalShape, JacobianContext, JacobianPush, JacobianReply, JacobianRequest,
                              RobotRequest, ServiceHealth, TickInputs, TickStages, VelocityCommand)
from schemas.tasks import task_spec
from services.bus.lifecycle import Service
from services.bus.typed import Invalid, Latest, decode
from services.controller.config import ControllerConfig
from services.controller.goal_run import GoalRun, NoCommand, start_goal
from services.core.rig_limits import SafetyLimits
from services.core.bounds import is_safe_command
from services.core.sample import Sample, sample_of
from services.core.pairing import SentCommands, StateHistory
from services.rate_limit import RateLimit
from services.controller.validation import GoalRejected, goal_id_of, observed_length_m, parse_goal


ROBOT_IO_GRACE_S = 1.0
"""robot_io's liveliness token gone this long ends the goal, s."""
PUSHES_LIVE_S = 2.0
"""A tick waits for a pushed Ĵ only when a push arrived within this, s (an estimator that does not push costs
nothing)."""


def _ms_since(t0_ns: int) -> float:
    """Time since `t0_ns` (a time.perf_counter_ns()), ms: a tick's stages (TickStages) are timed so."""
    return (time.perf_counter_ns() - t0_ns) / 1e6


class Hold(Exception):
    """The loop cannot act this tick; str(e) says why (goes into the status)."""


class Abort(Exception):
    """The goal cannot go on at all (the robot latched a fault); str(e) is the outcome's reason."""


@dataclass
class Observation:
    state: EndEffectorState
    features: FeaturePositions
    received_mono_s: float  # arrival of the newer of the two


@dataclass
class Run:
    """A goal being executed: its pure core (shared with the eval harness and the replay's re-run) and the
    service's bookkeeping around it."""

    core: GoalRun
    accepted_mono_s: float
    start_time_s: float | None = None  # in the goal's clock (sim time in sim clock), set at the first tick
    last_time_s: float = 0.0
    holding_since_mono_s: float | None = None
    hold_reason: str = ""
    ended: bool = False
    logged_stage: str = ""  # the stage last written to the log
    inputs: dict | None = None  # TickInputs fields: what the current tick computed from, for its status (and `dlo replay rerun`)


class ControllerService:
    def __init__(self, svc: Service, cfg: ControllerConfig):
        self.svc, self.cfg, self.bus = svc, cfg, svc.bus
        self.spec = task_spec(cfg.task)
        self.bounds = cfg.law.limits(self.spec)
        self.log = svc.log
        b = self.bus
        self.command_pub = b.publisher(keys.ROBOT_COMMAND)
        self.status_pub = b.publisher(keys.CONTROLLER_STATUS)
        self.response_pub = b.publisher(keys.GOAL_RESPONSE)
        self.outcome_pub = b.publisher(keys.GOAL_OUTCOME)
        self.features: Latest[FeaturePositions] = b.latest(keys.features_key(cfg.features_source))
        self.history = StateHistory()  # wall clock: the state of each feature sample's instant (pairing.py)
        self.state: Latest[EndEffectorState] = b.latest(keys.ROBOT_STATE,
                                                        also=self.history.add if cfg.clock == "wall" else None)
        self.sent = SentCommands()  # what each state's command_seq commanded (pairing.py)
        self.context_pub = b.publisher(keys.JACOBIAN_CONTEXT)
        self.pushes: Latest[JacobianPush] = b.latest(keys.JACOBIAN_PUSH)
        self.context_seq = 0
        self._context_goal_id = ""  # of the last context put ("": none runs)
        self._used_push: int | None = None  # the push the tick used, for the next context
        self._context_sent = False  # this tick has put its context
        self._goal_rate = RateLimit(cfg.goals_per_s, cfg.goals_burst)
        b.subscribe(keys.GOAL, self._on_goal, on_invalid=self._on_bad_goal)
        b.subscribe(keys.GOAL_CANCEL, self._on_cancel)
        b.subscribe(keys.ROBOT_HOME, lambda r: self._on_robot_request("sent the robot home", r))
        b.subscribe(keys.ROBOT_RESET, lambda r: self._on_robot_request("reset the object", r))
        self._robot_io_lost_mono_s: float | None = None
        b.watch_alive("robot_io", self._on_robot_io_alive)
        self.robot_limits: SafetyLimits | None = None  # what robot_io announced its safety layer bounds
        b.subscribe_history(health_key("robot_io", b.rig), self._on_robot_io_health, lambda miss: None)
        self._lock = threading.RLock()
        self._wake = threading.Event()
        self.run: Run | None = None
        self.phase = "idle"
        self.reason = "waiting for a goal"
        self.last_outcome: GoalOutcome | None = None
        self.last_response: GoalResponse | None = None
        self.last_error_m: float | None = None
        self.seq = 0
        self.tick_count = 0
        self._last_tick_mono_s: float | None = None
        self._pending_seq: int | None = None  # sim: the command sent whose state has not been seen yet
        self._stop_now = False  # wall: send one zero command at the next tick (goal ended or cancelled)
        self._last_state_seq: int | None = None
        self._next_deadline_mono_s: float | None = None

    # -- goals -----------------------------------------------------------------------------------------------

    def _on_robot_io_health(self, sample) -> None:
        health = decode(ServiceHealth, sample.payload.to_bytes(), str(sample.key_expr))
        if isinstance(health, ServiceHealth) and health.state == "running" and "limits" in (health.settings or {}):
            try:
                self.robot_limits = SafetyLimits.model_validate(health.settings["limits"])
            except ValidationError as e:
                self.log.warning("robot_io announced limits that do not parse (%s); goals keep the configured ones", e)
                return
            self.log.info("robot_io's limits: %s", self.robot_limits)

    def object_seen(self) -> tuple[int, float | None]:
        """What a goal is validated against: the number of features seen and the object's length, m (the
        configured one, else the one observed; None: not known)."""
        f, s = self.features.value, self.state.value
        m = len(f.positions) if f is not None and f.valid else self.cfg.features_m
        length = self.cfg.dlo_length_m
        if length is None and f is not None and f.valid and s is not None:
            length = observed_length_m(np.asarray(s.ends_pos), np.asarray(f.positions))
        return m, length

    def _on_bad_goal(self, bad: Invalid) -> None:
        if self._flooded(""):
            return
        if bad.too_large:
            self._reject("", bad.error)
            return
        try:
            parse_goal(bad.payload)
        except GoalRejected as e:
            self._reject(goal_id_of(bad.payload), str(e))

    def _reject(self, goal_id: str, reason: str) -> None:
        self.log.warning("goal %r rejected: %s", goal_id, reason)
        self._respond(GoalResponse(goal_id=goal_id, accepted=False, reason=reason[:1000]))

    def _respond(self, response: GoalResponse) -> None:
        self.last_response = response  # the status repeats it for clients that missed the message
        self.response_pub.put(response)

    def _flooded(self, goal_id: str) -> bool:
        """Past the goals' rate: rejected (and True)."""
        if self._goal_rate.allow(time.monotonic()):
            return False
        self._reject(goal_id, f"too many goals: at most {self.cfg.goals_burst} at once and {self.cfg.goals_per_s:g} "
                              f"a second")
        return True

    def _on_goal(self, goal: GoalShape) -> None:
        if self._flooded(goal.goal_id):
            return
        robot = self.robot_limits
        try:
            core = start_goal(self.cfg, goal, *self.object_seen(), robot)
        except GoalRejected as e:
            self._reject(goal.goal_id, str(e))
            return
        valid, limits = core.goal, core.limits
        with self._lock:
            if self.run is not None:
                self._finish(False, f"preempted by goal {goal.goal_id!r}", phase="cancelled", result="preempted")
            self.run = Run(core, time.monotonic())
            self.phase, self.reason, self.last_error_m = "running", "", None
            self._respond(GoalResponse(goal_id=goal.goal_id, accepted=True,
                                       reason=f"{len(valid.targets)} targets, tolerance {valid.tolerance_m:g} m, "
                                              f"budget {valid.time_budget_s:g} s",
                                       features_m=limits.m, length_m=limits.length_m,
                                       robot_limits=robot.model_dump(mode="json") if robot else None))
        self.log.info("goal %r accepted (%d targets)", goal.goal_id, len(valid.targets))
        self._wake.set()

    def _on_cancel(self, cancel: GoalCancel) -> None:
        with self._lock:
            run = self.run
            if run is None:
                self.log.info("cancel ignored: no goal runs")
            elif cancel.goal_id not in ("", run.core.goal.goal_id):
                self.log.info("cancel for %r ignored: goal %r runs", cancel.goal_id, run.core.goal.goal_id)
            else:
                self._finish(False, "cancelled by the operator", phase="cancelled", result="cancelled")
        self._wake.set()

    def _on_robot_request(self, what: str, request: RobotRequest) -> None:
        """An operator takes the robot over (home, reset): the running goal ends, as cancelled."""
        with self._lock:
            if self.run is not None:
                self._finish(False, f"cancelled: the operator {what} ({request.request_id})", phase="cancelled",
                             result="cancelled")
        self._wake.set()

    def _on_robot_io_alive(self, alive: bool) -> None:
        self._robot_io_lost_mono_s = None if alive else time.monotonic()

    def _check_robot_io(self) -> None:
        """End the goal once robot_io's token has been gone for ROBOT_IO_GRACE_S (not at once: after this
        process froze, every token vanishes from its view until its session reconnects)."""
        lost = self._robot_io_lost_mono_s
        if lost is not None and time.monotonic() - lost > ROBOT_IO_GRACE_S:
            with self._lock:
                self._finish(False, f"robot_io lost: its liveliness token vanished {time.monotonic() - lost:.1f} s ago "
                                    "(the process died, froze or is cut off)")

    def _finish(self, success: bool, reason: str, phase: str | None = None, result: str | None = None) -> None:
        """End the current run (caller holds the lock) and publish its outcome."""
        run = self.run
        if run is None:
            return
        run.ended = True
        self.run = None
        score = run.core.score
        elapsed = (run.last_time_s - run.start_time_s) if run.start_time_s is not None else 0.0
        if self.cfg.clock == "wall":
            elapsed = time.monotonic() - run.accepted_mono_s
        outcome = GoalOutcome(goal_id=run.core.goal.goal_id, success=success, final_error_m=score.last_error_m,
                              task_time_s=score.first_under_s, elapsed_s=max(0.0, elapsed), reason=reason[:1000],
                              result=result or ("succeeded" if success else "failed"), stage=run.core.stepper.stage,
                              recoveries=run.core.stepper.recoveries)
        self.last_outcome = outcome
        self.phase = phase or ("succeeded" if success else "failed")
        self.reason = reason
        self._stop_now = True
        self.outcome_pub.put(outcome)
        self.log.info("goal %r %s: %s", run.core.goal.goal_id, self.phase, reason)

    # -- the loop --------------------------------------------------------------------------------------------

    def serve(self) -> None:
        """Tick until the service is asked to stop."""
        while not self.svc.stop.is_set():
            self._check_robot_io()
            with self._lock:
                run = self.run
            if self.cfg.clock == "sim":
                self._tick_sim(run)
            else:
                self._tick_wall(run)
        with self._lock:
            if self.run is not None:
                lost = "robot_io lost, then " if self._robot_io_lost_mono_s is not None else ""
                self._finish(False, f"{lost}the controller was stopped")
        if self.cfg.clock == "wall":
            self._publish_command(np.zeros(self.spec.n), "")

    def _tick_wall(self, run: Run | None) -> None:
        obs, why = self._await_wall()
        start = time.monotonic()
        if run is None:
            if self._stop_now:
                self._publish_command(np.zeros(self.spec.n), "")
                self._stop_now = False
            self._publish_status(start, None)
            return
        if obs is None:
            self._hold(run, why, start)
            return
        self._act(run, obs, start)

    def _await_wall(self) -> tuple[Observation | None, str]:
        """Wait for the next state (and its features); at the deadline, return what is there, or why not."""
        now = time.monotonic()
        if self._next_deadline_mono_s is None or self._next_deadline_mono_s < now - self.cfg.period_s:
            self._next_deadline_mono_s = now + 1.5 * self.cfg.period_s
        last = self._last_state_seq
        state = self.state.wait_for(lambda s: s.seq != last, max(0.0, self._next_deadline_mono_s - now))
        if self.svc.stop.is_set():
            return None, "stopping"
        if state is not None:
            self._last_state_seq = state.seq
            # the next deadline is half a period after robot_io's next sample would be due
            self._next_deadline_mono_s = time.monotonic() + 1.5 * self.cfg.period_s
            if self.cfg.features_source == "twin" and state.step is not None:
                self.features.wait_for(lambda f: f.step is not None and f.step >= state.step, self.cfg.features_wait_s)
        else:
            self._next_deadline_mono_s += self.cfg.period_s  # drift-free while samples are missing
        return self._fresh_observation()

    def _fresh_observation(self) -> tuple[Observation | None, str]:
        s, f = self.state.value, self.features.value
        if s is None:
            return None, f"no robot state yet on {self.bus.key(keys.ROBOT_STATE)} (is `dlo robot-io` running?)"
        if f is None:
            return None, f"no feature positions yet on {self.features_key} (is their source running?)"
        now = time.monotonic()
        if self.cfg.clock == "wall":
            for name, box in (("robot state", self.state), ("feature positions", self.features)):
                age = now - box.received_mono_s
                if age > self.cfg.stale_after_s:
                    return None, f"{name} are stale: the newest is {age:.2f} s old (bound {self.cfg.stale_after_s:g} s)"
            s, why = self.history.pair(f, self.cfg.period_s)
            if s is None:
                return None, why
        return Observation(s, f, max(self.state.received_mono_s, self.features.received_mono_s)), ""

    @property
    def features_key(self) -> str:
        return self.bus.key(keys.features_key(self.cfg.features_source))

    def _tick_sim(self, run: Run | None) -> None:
        if run is None:
            self._wake.wait(self.cfg.period_s)
            self._wake.clear()
            self._publish_status(time.monotonic(), None)
            return
        obs, why = self._await_sim(run)
        start = time.monotonic()
        if obs is None:
            self._hold(run, why, start)
            self._wake.wait(self.cfg.period_s)  # not stepped: no motion until the cause is gone
            self._wake.clear()
            return
        self._act(run, obs, start)

    def _await_sim(self, run: Run) -> tuple[Observation | None, str]:
        k, timeout = self._pending_seq, self.cfg.lockstep_timeout_s
        if k is not None:
            self._pending_seq = None
            state = self.state.wait_for(lambda s: s.command_seq == k, timeout)
            if state is None:
                return None, f"robot_io did not answer command {k} within {timeout:g} s (is `dlo robot-io --clock sim` running?)"
        else:
            state = self.state.wait_for(lambda s: True, timeout)
            if state is None:
                return None, f"no robot state on {self.bus.key(keys.ROBOT_STATE)} within {timeout:g} s (is `dlo robot-io` running?)"
        # vision too: it answers every frame (one per step in lockstep) with the frame's step, valid or not
        if state.step is not None and self.features.wait_for(lambda f: f.step == state.step, timeout) is None:
            return None, f"no feature positions for step {state.step} on {self.features_key} within {timeout:g} s"
        return self._fresh_observation()

    def _hold(self, run: Run, reason: str, start: float, inputs: dict | None = None,
              stages: dict | None = None) -> None:
        """No usable input this tick: zero velocity (wall) or no step (sim), and the reason in the status;
        `stages`: what the tick's stages took so far (TickStages fields), when it acted on a sample."""
        with self._lock:
            if self.run is not run:
                return
            if run.holding_since_mono_s is None:
                run.holding_since_mono_s = start
                self.log.warning("holding goal %r: %s", run.core.goal.goal_id, reason)
            run.hold_reason = reason
            run.core.forget()  # the next transition would span a gap
            self.phase, self.reason = "holding", reason
            if start - run.holding_since_mono_s > self.cfg.give_up_after_s:
                self._finish(False, f"could not act for {self.cfg.give_up_after_s:g} s: {reason}")
        if self.cfg.clock == "wall":
            self._publish_command(np.zeros(self.spec.n), run.core.goal.goal_id, stages=stages)
        self._publish_status(start, None, inputs, stages)

    def _act(self, run: Run, obs: Observation, start: float) -> None:
        """One tick of eq. 13 for a running goal; its stages are timed from here (TickStages)."""
        t0 = time.perf_counter_ns()
        run.inputs = None
        stages: dict[str, float] = {}  # TickStages fields, filled as the tick goes
        try:
            r_dot, sample = self._compute(run, obs, t0, stages)
            age_s = time.monotonic() - obs.received_mono_s
            if self.cfg.clock == "wall" and r_dot is not None and age_s > self.cfg.period_s:
                raise Hold(f"overrun: the command would act on a sample {age_s * 1000:.0f} ms old "
                           f"(period {self.cfg.period_s * 1000:.0f} ms); holding rather than acting on stale data")
        except Hold as h:
            stages.setdefault("prepare_ms", _ms_since(t0))
            self._hold(run, str(h), start, run.inputs, stages)
            return
        except Abort as a:
            stages.setdefault("prepare_ms", _ms_since(t0))
            with self._lock:
                if self.run is run:
                    self._finish(False, str(a))
            if self.cfg.clock == "wall":
                self._publish_command(np.zeros(self.spec.n), run.core.goal.goal_id, stages=stages)
                self._stop_now = False
            self._publish_status(start, None, run.inputs, stages)
            return
        with self._lock:
            if self.run is not run:  # replaced or cancelled meanwhile: its command must not go out
                return
            if run.core.ended:
                self._finish(run.core.score.success, run.core.score.verdict())
                r_dot = None
            else:
                if run.holding_since_mono_s is not None:
                    self.log.info("goal %r resumes", run.core.goal.goal_id)
                run.holding_since_mono_s, run.hold_reason = None, ""
                self.phase, self.reason = "running", ""
                run.core.accept(sample)
        if r_dot is not None:
            if self.cfg.clock == "sim":  # the command steps the twin at once: the estimator needs this first
                self._publish_context(next_tick=self.tick_count + 2)  # this tick's status takes tick_count + 1
            self._publish_command(r_dot, run.core.goal.goal_id, run.inputs, stages)
            run.inputs["command_seq"] = self.seq
            if self.cfg.clock == "sim":
                self._pending_seq = self.seq
        elif self.cfg.clock == "wall":
            self._publish_command(np.zeros(self.spec.n), run.core.goal.goal_id, stages=stages)
            self._stop_now = False
        self._publish_status(start, time.monotonic() - obs.received_mono_s, run.inputs, stages)

    def _compute(self, run: Run, obs: Observation, t0_ns: int,
                 stages: dict[str, float]) -> tuple[np.ndarray | None, Sample]:
        """ṙ of this tick (None: the goal ended) and its sample; `stages` gets the TickStages fields of the
        stages it went through (prepare from `t0_ns`, a time.perf_counter_ns(); the query; the law)."""
        state, feats = obs.state, obs.features
        if state.fault:
            # clearing the fault must not resume this goal's motion: it ends here, and motion needs a new goal
            raise Abort(f"robot fault: {state.fault}")
        if not feats.valid:
            raise Hold(f"features not usable: {feats.reason or 'no reason given'}")
        x = np.asarray(feats.positions, dtype=float)
        goal = run.core.goal
        if x.ndim != 2 or x.shape[1] != self.spec.l or max(goal.targets) >= len(x):
            raise Hold(f"features have shape {x.shape}; the goal needs {max(goal.targets) + 1}+ rows of {self.spec.l}")
        now_s = self._goal_clock(obs)
        if run.start_time_s is None:
            run.start_time_s = now_s
        run.last_time_s = now_s
        sample = sample_of(obs.state, obs.features, x, self.cfg.clock, self.cfg.period_s, self.sent.applied_by(obs.state))
        goal_time_s = now_s - run.start_time_s
        run.inputs = {"state_seq": state.seq, "features_seq": feats.seq, "goal_time_s": goal_time_s,
                      "reached": "scored"}
        ended = run.core.observe(goal_time_s, sample.positions)
        self.last_error_m = run.core.error_m
        if ended:
            stages["prepare_ms"] = _ms_since(t0_ns)
            return None, sample
        request = run.core.request(sample)
        request.tick = self.tick_count + 1  # this tick's status will carry that number
        run.inputs["reached"] = "queried"
        stages["prepare_ms"] = _ms_since(t0_ns)
        t_ns = time.perf_counter_ns()
        try:
            reply = self._jacobian(run, request)
        finally:
            stages["query_ms"] = _ms_since(t_ns)
        stages["estimator_ms"] = reply.compute_ms
        t_ns = time.perf_counter_ns()
        try:
            r_dot = run.core.decide(sample, reply, goal_time_s)
        except NoCommand as e:
            raise Hold(str(e)) from None
        finally:
            stages["law_ms"] = _ms_since(t_ns)
        run.inputs["reached"] = "commanded"
        if run.core.stepper.stage != run.logged_stage:
            run.logged_stage = run.core.stepper.stage
            self.log.info("goal %r: %s%s", goal.goal_id, run.logged_stage,
                          f" ({run.core.stepper.stage_reason})" if run.core.stepper.stage_reason else "")
        return r_dot, sample

    def _jacobian(self, run: Run, request: JacobianRequest) -> JacobianReply:
        """The estimator's answer to `request`: its push of this very request when one comes within push_wait_s
        (while pushes arrive at all), else the query; run.inputs says which."""
        wait_s, pushes = self.cfg.push_wait_s, self.pushes
        if wait_s > 0 and pushes.received_mono_s is not None and time.monotonic() - pushes.received_mono_s < PUSHES_LIVE_S:
            context = self.context_seq
            push = pushes.wait_for(lambda p: p.context_seq == context and p.request.asks_same(request), wait_s)
            if push is not None:
                self._used_push = push.seq
                run.inputs["jacobian"] = "pushed"
                return push.reply
        run.inputs["jacobian"] = "queried"
        reply = self.bus.query(keys.JACOBIAN, request, timeout_s=self.cfg.query_timeout_s)
        if reply is None:
            raise Hold(f"estimator: no reply within {self.cfg.query_timeout_s * 1000:.0f} ms "
                       "(is `dlo estimator` running?)")
        if isinstance(reply, Invalid):
            raise Hold(f"estimator: bad reply: {reply.error}")
        return reply

    def _publish_context(self, next_tick: int) -> None:
        """What the next tick (number `next_tick`) will ask besides its state and features (JacobianContext), once
        a tick of a goal: after its status on wall clock (the next state is a period away), before its command in
        lockstep (the twin steps at once); and once when the goal ends. The estimator builds that request itself
        and pushes Ĵ of it."""
        self._context_sent = True
        with self._lock:
            run = self.run
        if run is None and not self._context_goal_id:
            return
        self.context_seq += 1
        used, self._used_push = self._used_push, None
        fields = {"seq": self.context_seq, "next_tick": next_tick, "used_push": used}
        if run is None:
            context = JacobianContext(task=self.cfg.task, **fields)
        else:
            context = run.core.context(after_state_seq=(run.inputs or {}).get("state_seq", self._last_state_seq), **fields)
        self._context_goal_id = context.goal_id
        self.context_pub.put(context)

    def _goal_clock(self, obs: Observation) -> float:
        """Now, in the goal's clock: the twin's sim time in sim clock, wall time otherwise, s."""
        if self.cfg.clock == "sim":
            if obs.state.sim_time_s is not None:
                return float(obs.state.sim_time_s)
            if obs.state.step is not None:
                return obs.state.step * self.cfg.period_s
        return time.monotonic()

    # -- output ----------------------------------------------------------------------------------------------

    def _publish_command(self, r_dot: np.ndarray, goal_id: str, inputs: dict | None = None,
                         stages: dict | None = None) -> None:
        """`inputs`: the tick's TickInputs fields, when the command was computed from a state and features;
        `stages`: the tick's TickStages fields, which get the time this took (publish_ms)."""
        t_ns = time.perf_counter_ns()
        if not is_safe_command(r_dot, self.bounds):  # the last gate: nothing unsafe leaves
            self.log.error("refusing to send an unsafe command %s; sending zero", r_dot)
            r_dot = np.zeros(self.spec.n)
        self.seq += 1
        self.sent.add(self.seq, r_dot)
        self.command_pub.put(VelocityCommand(task=self.cfg.task, seq=self.seq, goal_id=goal_id,
                                             r_dot=[float(v) for v in r_dot], duration_s=self.cfg.period_s,
                                             computed_ns=time.time_ns(), state_seq=(inputs or {}).get("state_seq"),
                                             features_seq=(inputs or {}).get("features_seq")))
        if stages is not None:
            stages["publish_ms"] = _ms_since(t_ns)

    def _publish_status(self, start: float, latency_s: float | None, inputs: dict | None = None,
                        stages: dict | None = None) -> None:
        """Status of this tick; `latency_s`: from the arrival of the sample acted on to its command, s;
        `inputs`: what the tick computed from (TickInputs fields); `stages`: what its stages took (TickStages
        fields)."""
        period = (start - self._last_tick_mono_s) if self._last_tick_mono_s is not None else None
        self._last_tick_mono_s = start
        self.tick_count += 1
        with self._lock:
            run = self.run
            elapsed = 0.0
            if run is not None:
                elapsed = (run.last_time_s - run.start_time_s) if (run.start_time_s is not None and self.cfg.clock == "sim") \
                    else time.monotonic() - run.accepted_mono_s
            status = ControllerStatus(
                stage=run.core.stepper.stage if run else "", stage_reason=run.core.stepper.stage_reason[:1000] if run else "",
                phase=self.phase, goal_id=run.core.goal.goal_id if run else (self.last_outcome.goal_id if self.last_outcome else ""),
                task_error_m=self.last_error_m, elapsed_s=max(0.0, elapsed), tick=self.tick_count,
                tick_period_s=period, tick_latency_s=latency_s, reason=self.reason[:1000],
                last_outcome=self.last_outcome, last_response=self.last_response,
                inputs=TickInputs(**inputs) if inputs else None,
                stages=TickStages(**stages) if stages else None)
        self.status_pub.put(status)
        if not self._context_sent:
            self._publish_context(next_tick=self.tick_count + 1)
        self._context_sent = False
