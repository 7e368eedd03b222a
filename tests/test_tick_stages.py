"""What a controller tick's stages took (ControllerStatus.stages) and the estimator's own time in its reply
(JacobianReply.compute_ms), over a real router on loopback: the plant of tests/test_controller_service.py
stands in for robot_io (and, in the first test, for the estimator too); the second test runs the estimator
service itself, on the shipped 2D model.
"""

from __future__ import annotations

import contextlib
import json
import threading

import numpy as np
import pytest

from schemas import keys
from schemas.messages import ControllerStatus, GoalShape, JacobianReply, JacobianRequest
from services.bus.inbox import Inbox
from services.estimator.service import EstimatorConfig, serve
from conftest import wait_until
from test_controller_service import controller_thread, inboxes, make_plant, send

TICKS = 15
"""acting ticks each test looks at"""
MARGIN_MS = 0.05
"""how far the stages' sum may exceed the tick's latency, ms: the stages and the latency are read from the same
clock (CLOCK_MONOTONIC), so only the rounding of the readings separates them"""


def stage_sum_ms(status: ControllerStatus) -> float:
    st = status.stages
    return st.prepare_ms + st.query_ms + st.law_ms + st.publish_ms


def acting_statuses(boxes, goal_id: str, count: int, timeout_s: float) -> list[ControllerStatus]:
    """The first `count` statuses of ticks of `goal_id` that sent a command they computed."""
    def acting():
        return [s for s in list(boxes["status"].items)
                if s.goal_id == goal_id and s.inputs is not None and s.inputs.command_seq is not None]
    assert wait_until(lambda: len(acting()) >= count, timeout_s), \
        f"{len(acting())} acting ticks of {goal_id!r} within {timeout_s} s; last status: {boxes['status'].items[-1:]}"
    return acting()[:count]


def assert_timed(status: ControllerStatus) -> None:
    """An acting tick: every stage timed, none empty, their sum within the tick's latency."""
    st = status.stages
    assert st is not None, f"tick {status.tick} acted but carries no stages"
    assert status.inputs.reached == "commanded" and status.tick_latency_s is not None, status
    for name in ("prepare_ms", "query_ms", "law_ms", "publish_ms"):
        value = getattr(st, name)
        assert value is not None and value > 0, f"tick {status.tick}: {name} = {value}"  # each stage runs code
    assert stage_sum_ms(status) <= status.tick_latency_s * 1000 + MARGIN_MS, \
        f"tick {status.tick}: stages {st} add up to more than its latency {status.tick_latency_s * 1000:.3f} ms"


@pytest.mark.parametrize("clock", ["sim", "wall"])
def test_acting_ticks_carry_every_stage_within_their_latency_and_holds_what_they_reached(bus_config, bus, clock):
    plant, _ = make_plant(bus, clock)
    far = plant.x.reshape(8, 2) + np.array([0.0, 0.3])  # far enough for the whole test at this gain
    boxes = inboxes(bus)
    with controller_thread(bus_config, clock=clock, law={"alpha": 0.05}):
        plant.start()
        assert send(bus, GoalShape(goal_id="far", positions=far.tolist()), boxes, "far").accepted
        acting = acting_statuses(boxes, "far", TICKS, 30.0)
        last = max(s.tick for s in acting)
        plant.estimator.undeclare()  # the estimator dies: the ticks hold, timed as far as they got
        held = boxes["status"].wait(lambda s: s.tick > last and s.phase == "holding" and "estimator" in s.reason, 10)
    plant.close()
    for s in acting:
        assert_timed(s)
        assert s.stages.estimator_ms is None  # the plant's replies do not say what their work took
    assert held is not None, boxes["status"].items[-1:]
    st = held.stages
    assert st is not None and st.prepare_ms > 0 and st.query_ms is not None and st.query_ms > 0, st
    assert st.law_ms is None and held.inputs.reached == "queried" and held.inputs.command_seq is None, held
    # on wall clock a held tick still puts a (zero) command, and times it; in lockstep it sends none
    assert (st.publish_ms is not None and st.publish_ms > 0) if clock == "wall" else st.publish_ms is None, st


@contextlib.contextmanager
def estimator_thread(bus_config, bus, state_file, **overrides):
    """The estimator service (services/estimator/service.py serve, the shipped 2D model; EstimatorConfig
    `overrides`) on its own session, in a thread of this process, until the block ends."""
    stop, errors = threading.Event(), []
    cfg = EstimatorConfig(**{"task": "2d", "state_file": state_file, "resume": False, **overrides})

    def main():
        try:
            serve(cfg, bus_config, stop)
        except Exception as e:  # noqa: BLE001 - reported by the test
            errors.append(e)

    thread = threading.Thread(target=main, daemon=True)
    thread.start()
    try:
        assert bus.wait_alive("estimator", 60) and not errors, errors or "the estimator did not come up"
        yield
    finally:
        stop.set()
        thread.join(30)
        assert not thread.is_alive() and not errors, errors


def test_the_estimator_says_what_its_work_took_and_each_tick_carries_it_within_its_query(bus_config, bus, tmp_path):
    plant, _ = make_plant(bus, "sim")
    plant.estimator.undeclare()  # the estimator service answers instead of the plant
    replies = Inbox()
    bus.subscribe(keys.JACOBIAN_REPLY_LOG, replies.add)
    boxes = inboxes(bus)
    with estimator_thread(bus_config, bus, tmp_path / "estimator.npz"), \
            controller_thread(bus_config, clock="sim", law={"alpha": 0.05}, push_wait_s=0.0):  # every tick queries
        plant.start()
        far = plant.x.reshape(8, 2) + np.array([0.0, 0.3])
        assert send(bus, GoalShape(goal_id="far", positions=far.tolist()), boxes, "far").accepted
        acting = acting_statuses(boxes, "far", TICKS, 60.0)
        ticks = {s.tick for s in acting}
        assert wait_until(lambda: ticks <= {r.tick for r in list(replies.items)}, 10), "replies missing from the log"
        # a refusal is timed too, and the asker sees it
        refused = bus.query(keys.JACOBIAN, JacobianRequest(task="3d", positions=[[0.0, 0.0, 0.0]] * 8,
                                                           ends_pos=[[0.0, 0, 0], [1.0, 0, 0]],
                                                           ends_quat=[[0, 0, 0, 1.0]] * 2, targets=[0]))
    plant.close()
    assert isinstance(refused, JacobianReply) and not refused.ok and refused.compute_ms is not None \
        and refused.compute_ms > 0, refused
    by_tick = {r.tick: r for r in replies.items}
    for s in acting:
        assert_timed(s)
        reply = by_tick[s.tick]
        assert reply.ok and reply.compute_ms is not None and reply.compute_ms > 0, reply
        assert s.stages.estimator_ms == reply.compute_ms  # what the reply said, echoed in the tick's status
        assert s.stages.estimator_ms <= s.stages.query_ms, s.stages  # the estimator's work is within the query


def test_statuses_and_replies_recorded_before_the_stages_still_parse():
    status = json.loads(ControllerStatus(phase="running", goal_id="g", tick_latency_s=0.003).to_json_bytes())
    reply = json.loads(JacobianReply(targets=[0], jacobian=[[0.0] * 6] * 2).to_json_bytes())
    del status["stages"], reply["compute_ms"]
    assert ControllerStatus.model_validate(status).stages is None
    assert JacobianReply.model_validate(reply).compute_ms is None
