"""The controller service over a real router, against a plant whose physics is known exactly.

The plant stands in for robot_io and the estimator at once: features move as x ← x + dt·J·ṙ, and the
Jacobian queryable answers that same J. So the loop must reach any goal in the range of J, and every
transition the controller reports must satisfy ẋ = J ṙ. The real robot_io and estimator are exercised in
tests/test_end_to_end.py.
"""

from __future__ import annotations

import contextlib
import threading
import time

import numpy as np

from schemas import keys
from schemas.tasks import task_spec
from schemas.messages import (ControllerStatus, EndEffectorState, FeaturePositions, GoalCancel, GoalOutcome,
                              GoalResponse, GoalShape, JacobianReply, RobotRequest, VelocityCommand)
from services.bus import Bus
from services.bus.lifecycle import run_service
from services.bus.inbox import Inbox
from services.controller.config import ControllerConfig
from services.core.bounds import axis_limits, is_safe_command
from services.controller.service import ControllerService
from tests.conftest import wait_until

SPEC = task_spec("2d")
BOUNDS = axis_limits(SPEC, 0.1, 0.5)
ENDS = [[-0.25, 0.0, 0.0], [0.25, 0.0, 0.0]]
QUATS = [[0.0, 0.0, 0.0, 1.0]] * 2


class LinearPlant:
    """robot_io and estimator in one, with linear physics. clock "sim": one step per command;
    "wall": a 10 Hz thread applying the newest command (zero when older than 0.3 s)."""

    def __init__(self, bus: Bus, J: np.ndarray, x0: np.ndarray, clock: str):
        self.bus, self.J, self.x, self.clock = bus, J, x0.copy(), clock
        self.step, self.seq = 0, 0
        self.commands: list[VelocityCommand] = []
        self.requests = []
        self.features_on = True
        self.fault = ""
        self.lock = threading.Lock()
        self.state_pub = bus.publisher(keys.ROBOT_STATE)
        self.features_pub = bus.publisher(keys.FEATURES_TWIN)
        bus.subscribe(keys.ROBOT_COMMAND, self.on_command)
        self.estimator = bus.queryable(keys.JACOBIAN, self.on_query)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.run_wall, daemon=True) if clock == "wall" else None

    def publish(self, r_dot, command_seq):
        self.seq += 1
        self.state_pub.put(EndEffectorState(task="2d", seq=self.seq, step=self.step, sim_time_s=0.1 * self.step,
                                            ends_pos=ENDS, ends_quat=QUATS, r_dot_applied=list(r_dot),
                                            command_seq=command_seq, fault=self.fault))
        if self.features_on:
            self.features_pub.put(FeaturePositions(source="twin", seq=self.seq, step=self.step, sim_time_s=0.1 * self.step,
                                                   positions=self.x.reshape(8, 2).tolist()))

    def apply(self, r_dot, command_seq):
        with self.lock:
            self.x = self.x + 0.1 * self.J @ np.asarray(r_dot)
            self.step += 1
            self.publish(r_dot, command_seq)

    def on_command(self, cmd: VelocityCommand):
        self.commands.append(cmd)
        if self.clock == "sim":
            self.apply(cmd.r_dot, cmd.seq)

    def run_wall(self):
        t0 = time.monotonic()
        k = 0
        while not self.stop.is_set():
            k += 1
            self.stop.wait(max(0.0, t0 + 0.1 * k - time.monotonic()))
            fresh = self.commands[-1] if self.commands and time.time_ns() - self.commands[-1].stamp_ns < 3e8 else None
            self.apply(fresh.r_dot if fresh else [0.0] * 6, fresh.seq if fresh else None)

    def on_query(self, req):
        self.requests.append(req)
        rows = [2 * t + j for t in req.targets for j in range(2)]
        return JacobianReply(targets=req.targets, jacobian=self.J[rows].tolist(), model_version="linear-plant")

    def start(self):
        # sim clock publishes a state only in answer to a command: the first must reach the controller
        assert self.state_pub.wait_matched(10) and self.features_pub.wait_matched(10), "controller never subscribed"
        with self.lock:
            self.publish([0.0] * 6, None)
        if self.thread:
            self.thread.start()

    def close(self):
        self.stop.set()
        if self.thread:
            self.thread.join(2)


@contextlib.contextmanager
def controller_thread(bus_config, **overrides):
    """A controller service on its own session, in a thread of this process."""
    stop, ready, errors = threading.Event(), threading.Event(), []
    cfg = ControllerConfig(**{"dlo_length_m": 5.0, **overrides})

    def main():
        try:
            with run_service("controller", bus_config, stop, announce=False) as svc:
                service = ControllerService(svc, cfg)
                svc.announce()
                ready.set()
                service.serve()
        except Exception as e:  # noqa: BLE001 - reported by the test
            errors.append(e)
            ready.set()

    thread = threading.Thread(target=main, daemon=True)
    thread.start()
    assert ready.wait(10) and not errors, errors
    try:
        yield
    finally:
        stop.set()
        thread.join(10)
        assert not thread.is_alive() and not errors, errors


def make_plant(bus, clock, seed=0):
    rng = np.random.default_rng(seed)
    J = rng.normal(scale=0.5, size=(16, 6))
    x0 = np.array([[k * 0.05 - 0.2, 0.0] for k in range(8)]).reshape(-1)
    return LinearPlant(bus, J, x0, clock), rng


def inboxes(bus):
    boxes = {name: Inbox() for name in ("response", "outcome", "status")}
    bus.subscribe(keys.GOAL_RESPONSE, boxes["response"].add)
    bus.subscribe(keys.GOAL_OUTCOME, boxes["outcome"].add)
    bus.subscribe(keys.CONTROLLER_STATUS, boxes["status"].add)
    return boxes


def send(bus, goal: GoalShape | bytes, boxes, goal_id: str) -> GoalResponse:
    pub = bus.publisher(keys.GOAL)
    assert pub.wait_matched(5)
    if isinstance(goal, bytes):
        bus.session.put(bus.key(keys.GOAL), goal)
    else:
        pub.put(goal)
    answer = boxes["response"].wait(lambda r: r.goal_id == goal_id, 5)
    assert answer is not None, f"no answer to {goal_id}"
    return answer


def test_sim_lockstep_drives_the_plant_to_its_goal_and_reports_transitions(bus_config, bus):
    plant, rng = make_plant(bus, "sim")
    goal_x = plant.x + plant.J @ rng.normal(scale=0.15, size=6)  # reachable
    boxes = inboxes(bus)
    with controller_thread(bus_config, clock="sim", law={"alpha": 1.0}):
        plant.start()
        answer = send(bus, GoalShape(goal_id="reach", positions=goal_x.reshape(8, 2).tolist(), tolerance_m=0.01),
                      boxes, "reach")
        assert answer.accepted, answer.reason
        outcome: GoalOutcome = boxes["outcome"].wait(lambda o: o.goal_id == "reach", 30)
    assert outcome is not None and outcome.success, outcome
    assert outcome.final_error_m < 0.01 and outcome.task_time_s is not None
    assert outcome.task_time_s <= outcome.elapsed_s + 1e-9
    # lockstep: each command produced exactly one step, every command within its bounds
    assert plant.step == len(plant.commands) > 10
    assert all(is_safe_command(np.array(c.r_dot), BOUNDS) for c in plant.commands)
    assert [c.seq for c in plant.commands] == sorted({c.seq for c in plant.commands})
    # one query per tick; from the second tick on, each carries the last transition: ẋ = J ṙ exactly here
    with_transition = [r for r in plant.requests if r.transition is not None]
    assert len(plant.requests) >= len(plant.commands) and len(with_transition) >= len(plant.commands) - 1
    for r in with_transition:
        x_dot = np.asarray(r.transition.x_dot).reshape(-1)
        np.testing.assert_allclose(x_dot, plant.J @ np.asarray(r.transition.r_dot), atol=1e-9)
    last = boxes["status"].items[-1]
    assert last.phase == "succeeded" and last.last_outcome.goal_id == "reach"
    plant.close()


BAD_GOALS = [
    ("sizes", GoalShape(goal_id="sizes", positions=[[0.0, 0.0]] * 5), "5 desired positions for 8 features"),
    ("coords", GoalShape(goal_id="coords", positions=[[0.0, 0.0, 0.0]] * 8), "needs 2"),
    ("index", GoalShape(goal_id="index", positions=[[0.0, 0.0]], targets=[12]), "do not exist"),
    ("outside", GoalShape(goal_id="outside", positions=[[3.0, 0.0]], targets=[0]), "outside the workspace"),
    ("stretch", GoalShape(goal_id="stretch", positions=[[-0.9, 0.0], [0.9, 0.0]], targets=[0, 7]), "over-stretches"),
    ("nan", b'{"goal_id": "nan", "positions": [[NaN, 0.0]], "targets": [0]}', "finite number"),
    ("", b'{"goal_id": "json", "positions": [[0.1, ', "Invalid JSON"),  # no goal_id can be read back from it
]


def test_bad_goals_are_rejected_with_a_reason_and_never_move_the_robot(bus_config, bus):
    plant, _ = make_plant(bus, "sim")
    boxes = inboxes(bus)
    with controller_thread(bus_config, clock="sim", dlo_length_m=0.5):
        plant.start()
        for goal_id, goal, words in BAD_GOALS:
            answer = send(bus, goal, boxes, goal_id)
            assert not answer.accepted and words in answer.reason, (goal_id, answer.reason)
        status = boxes["status"].wait(lambda s: s.stamp_ns > answer.stamp_ns, 5)
    assert status.phase == "idle" and status.goal_id == ""
    assert plant.commands == [] and plant.step == 0
    plant.close()


def wait_status(boxes, predicate, timeout_s=5.0) -> ControllerStatus:
    s = boxes["status"].wait(predicate, timeout_s)
    assert s is not None, f"no such status; last: {boxes['status'].items[-1:] }"
    return s


def commands_after(plant, stamp_ns, count, timeout_s=3.0):
    after = lambda: [c for c in plant.commands if c.stamp_ns > stamp_ns]  # noqa: E731
    assert wait_until(lambda: len(after()) >= count, timeout_s), f"fewer than {count} commands after the status"
    return after()


def test_wall_clock_stale_features_and_dead_estimator_stop_the_motion(bus_config, bus):
    plant, _ = make_plant(bus, "wall")
    far = plant.x.reshape(8, 2) + np.array([0.0, 0.3])
    boxes = inboxes(bus)
    with controller_thread(bus_config, clock="wall", dlo_length_m=5.0):
        plant.start()
        assert send(bus, GoalShape(goal_id="far", positions=far.tolist()), boxes, "far").accepted
        wait_status(boxes, lambda s: s.phase == "running" and s.tick_latency_s is not None)
        moving = commands_after(plant, 0, 3)
        assert any(np.any(np.asarray(c.r_dot) != 0) for c in moving)

        plant.features_on = False  # the state keeps coming, the features stop
        held = wait_status(boxes, lambda s: s.phase == "holding" and "feature positions are stale" in s.reason, 3)
        assert all(np.all(np.asarray(c.r_dot) == 0) for c in commands_after(plant, held.stamp_ns, 3))

        plant.features_on = True
        back = wait_status(boxes, lambda s: s.phase == "running" and s.stamp_ns > held.stamp_ns, 3)
        assert any(np.any(np.asarray(c.r_dot) != 0) for c in commands_after(plant, back.stamp_ns, 2))

        plant.estimator.undeclare()  # the estimator dies
        dead = wait_status(boxes, lambda s: s.phase == "holding" and "estimator" in s.reason, 3)
        assert all(np.all(np.asarray(c.r_dot) == 0) for c in commands_after(plant, dead.stamp_ns, 3))

        periods = [s.tick_period_s for s in boxes["status"].items if s.tick_period_s is not None]
        assert 0.08 < float(np.median(periods)) < 0.12  # ticks follow the 10 Hz samples

        pub = bus.publisher(keys.GOAL_CANCEL)
        assert pub.wait_matched(5)
        pub.put(GoalCancel(goal_id=""))
        cancelled = boxes["outcome"].wait(lambda o: o.goal_id == "far", 3)
    assert cancelled is not None and not cancelled.success and "cancelled" in cancelled.reason
    assert all(is_safe_command(np.array(c.r_dot), BOUNDS) for c in plant.commands)
    plant.close()


def test_a_new_goal_preempts_the_running_one_and_a_robot_home_cancels_it(bus_config, bus):
    plant, _ = make_plant(bus, "sim")
    far = plant.x.reshape(8, 2) + np.array([0.0, 0.3])
    boxes = inboxes(bus)
    with controller_thread(bus_config, clock="sim", law={"alpha": 0.05}):
        plant.start()
        assert send(bus, GoalShape(goal_id="first", positions=far.tolist()), boxes, "first").accepted
        wait_status(boxes, lambda s: s.phase == "running" and s.goal_id == "first" and s.task_error_m is not None)
        assert send(bus, GoalShape(goal_id="second", positions=far.tolist()), boxes, "second").accepted
        replaced = boxes["outcome"].wait(lambda o: o.goal_id == "first", 3)
        running = wait_status(boxes, lambda s: s.phase == "running" and s.goal_id == "second" and s.stage == "tracking")
        home = bus.publisher(keys.ROBOT_HOME)
        assert home.wait_matched(5)
        home.put(RobotRequest(request_id="home-1", operator="test"))
        cancelled = boxes["outcome"].wait(lambda o: o.goal_id == "second", 3)
        idle = wait_status(boxes, lambda s: s.stamp_ns > cancelled.stamp_ns and s.phase == "cancelled")
        steps = plant.step
        wait_status(boxes, lambda s: s.tick > idle.tick + 3)
    assert replaced is not None and not replaced.success and replaced.result == "preempted"
    assert "preempted by goal 'second'" in replaced.reason
    assert running.stage_reason == ""  # the plain config has no start phase or crossing: eq. 13 from the first tick
    assert cancelled is not None and cancelled.result == "cancelled" and "sent the robot home (home-1)" in cancelled.reason
    assert idle.stage == "" and plant.step == steps  # nothing is commanded once the goal is cancelled
    plant.close()


def test_a_robot_fault_ends_the_goal_and_clearing_it_does_not_resume_motion(bus_config, bus):
    plant, _ = make_plant(bus, "wall")
    far = plant.x.reshape(8, 2) + np.array([0.0, 0.3])
    boxes = inboxes(bus)
    with controller_thread(bus_config, clock="wall"):
        plant.start()
        assert send(bus, GoalShape(goal_id="far", positions=far.tolist()), boxes, "far").accepted
        wait_status(boxes, lambda s: s.phase == "running" and s.tick_latency_s is not None)
        plant.fault = "protective stop"
        ended = boxes["outcome"].wait(lambda o: o.goal_id == "far", 3)
        plant.fault = ""  # cleared: the goal stays ended, nothing moves until a new goal
        idle = wait_status(boxes, lambda s: s.stamp_ns > ended.stamp_ns and s.phase == "failed")
        wait_status(boxes, lambda s: s.tick > idle.tick + 5)
    assert ended is not None and not ended.success and ended.reason == "robot fault: protective stop"
    after = [c for c in plant.commands if c.stamp_ns > idle.stamp_ns]
    assert all(not np.any(c.r_dot) for c in after)
    plant.close()


def test_goals_and_speeds_are_held_within_the_limits_robot_io_announced(bus_config, bus):
    from services.core.rig_limits import SafetyLimits

    slow = SafetyLimits(max_linear_m_s=0.02, max_angular_rad_s=0.2, workspace_min_m=(-0.3, -0.3, -0.1),
                        workspace_max_m=(0.3, 0.3, 0.1), max_separation_m=5.0, min_separation_m=0.0)
    bus.health("robot_io", "running", settings={"limits": slow.model_dump(mode="json")})  # before the controller
    plant, rng = make_plant(bus, "sim")
    boxes = inboxes(bus)
    with controller_thread(bus_config, clock="sim", law={"alpha": 1.0}):
        plant.start()
        outside = send(bus, GoalShape(goal_id="outside", positions=[[0.35, 0.0]], targets=[0]), boxes, "outside")
        assert not outside.accepted and "outside the workspace" in outside.reason  # in the twin's box, not this one
        goal_x = plant.x + plant.J @ rng.normal(scale=0.15, size=6)
        answer = send(bus, GoalShape(goal_id="slow", positions=goal_x.reshape(8, 2).tolist(), tolerance_m=0.01),
                      boxes, "slow")
        assert answer.accepted and SafetyLimits.model_validate(answer.robot_limits) == slow
        assert wait_until(lambda: len(plant.commands) >= 20, 20)
    plant.close()
    slow_bounds = axis_limits(SPEC, 0.02, 0.2)
    moving = [np.array(c.r_dot) for c in plant.commands if any(c.r_dot)]
    assert moving and all(is_safe_command(r, slow_bounds) for r in moving)
    assert any(np.isclose(np.abs(r / slow_bounds).max(), 1.0) for r in moving)  # the bound held, by scaling
