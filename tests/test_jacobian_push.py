"""Ĵ pushed (services/estimator/pusher.py): the estimator builds the controller's next request itself from the
controller's JacobianContext, the state and the features, answers it ahead, and applies its online update only
once the controller used it; the controller uses the push only when it asks exactly that.
"""

from __future__ import annotations

import numpy as np
import pytest

from schemas import keys
from schemas.messages import (EndEffectorState, FeaturePositions, GoalShape, JacobianContext, JacobianRequest,
                              Transition)
from services.bus.inbox import Inbox
from services.controller.config import ControllerConfig
from services.controller.goal_run import start_goal
from services.core.sample import sample_of
from services.estimator.adaptive import load_adaptive
from services.estimator.jacobian_server import JacobianServer
from services.estimator.pusher import Pusher, next_request
from services.estimator.synthetic import random_states
from conftest import wait_until
from test_controller_service import controller_thread, inboxes, make_plant, send
from test_tick_stages import acting_statuses, estimator_thread

TARGETS = [0, 3, 7]


def states(count: int, seed: int = 0):
    """`count` 2D states (8 features) along a small random motion, with the transitions between them."""
    rng = np.random.default_rng(seed)
    x, p, q = random_states("2d", 1, rng)
    out = []
    for _ in range(count):
        r_dot = rng.normal(0, 0.02, 6)
        x_dot = rng.normal(0, 0.01, (8, 2))
        out.append((x[0].copy(), p[0].copy(), q[0].copy(), x_dot, r_dot))
        x = x + 0.1 * x_dot
        p = p.copy()
        p[0, 0, :2] += 0.1 * r_dot[:2]
        p[0, 1, :2] += 0.1 * r_dot[3:5]
    return out


def request(i: int, x, p, q, x_dot, r_dot, goal_id: str = "g") -> JacobianRequest:
    return JacobianRequest(task="2d", goal_id=goal_id, positions=x.tolist(), ends_pos=p.tolist(), ends_quat=q.tolist(),
                           targets=TARGETS, task_error=[[0.01, -0.02]] * 3, tick=i,
                           transition=Transition(x_dot=x_dot.tolist(), r_dot=r_dot.tolist(), dt_s=0.1))


def test_a_planned_update_once_applied_is_the_update_to_the_last_bit():
    direct, planned = load_adaptive("2d"), load_adaptive("2d")
    learnt = 0
    for x, p, q, x_dot, r_dot in states(40):
        args = (x, p, q, TARGETS, x_dot, r_dot, np.full((3, 2), 0.01))
        learnt += direct.update(*args)
        J = direct.jacobian(x, p, q, TARGETS)
        before = planned.weights.copy()
        plan = planned.plan_update(*args)
        J_ahead = planned.jacobian_after(plan, x, p, q, TARGETS)
        assert np.array_equal(planned.weights, before) and planned.update_count == direct.update_count - plan.learns
        planned.apply(plan)
        assert np.array_equal(J_ahead, J) and np.array_equal(planned.jacobian(x, p, q, TARGETS), J)
        assert np.array_equal(planned.weights, direct.weights) and planned.elapsed_s == direct.elapsed_s
    assert learnt > 10, "the motion never got past the hold-off: nothing compared"
    with pytest.raises(ValueError, match="changed since"):
        x, p, q, x_dot, r_dot = states(1, seed=3)[0]
        stale = planned.plan_update(x, p, q, TARGETS, x_dot, r_dot, np.zeros((3, 2)))
        planned.reset()
        planned.apply(stale)


def test_a_speculated_answer_is_the_query_reply_and_changes_the_weights_once():
    alone, ahead = JacobianServer(load_adaptive("2d")), JacobianServer(load_adaptive("2d"))
    alone.handle(request(0, *states(1)[0]))  # the first request of goal g resets both; only queries may do that
    ahead.handle(request(0, *states(1)[0]))
    for i, s in enumerate(states(40)[1:], start=1):
        req = request(i, *s)
        reply = alone.handle(req)
        pushed = ahead.speculate(req, seq=i)
        assert pushed is not None and pushed.jacobian == reply.jacobian and pushed.updated == reply.updated
        assert pushed.update_count == reply.update_count
        asked = JacobianRequest.model_validate_json(req.to_json_bytes())  # the controller's own copy of it
        if i % 2:  # used, and said so in the next context
            assert ahead.commit(i)[1] is pushed and ahead.commit(i) is None  # once only
        else:  # the controller queried instead: the same reply, applied now
            assert ahead.handle(asked) is pushed
        assert np.array_equal(ahead.est.weights, alone.est.weights), f"request {i}"
    assert alone.est.update_count > 10 and ahead.served == alone.served

    # an answer not used is dropped by the next one: the weights are those of the requests answered only
    x, p, q, x_dot, r_dot = states(2, seed=5)[1]
    ahead.speculate(request(90, x, p, q, x_dot, r_dot), seq=90)
    other = request(91, x, p, q, x_dot, 2 * r_dot)
    assert ahead.handle(other).jacobian == alone.handle(other).jacobian and ahead.commit(90) is None
    assert np.array_equal(ahead.est.weights, alone.est.weights)


def test_only_a_query_answers_a_new_goal_or_what_it_refuses():
    server = JacobianServer(load_adaptive("2d"))
    x, p, q, x_dot, r_dot = states(1)[0]
    assert server.speculate(request(1, x, p, q, x_dot, r_dot, goal_id="new"), seq=1) is None  # its reset
    server.handle(request(1, x, p, q, x_dot, r_dot, goal_id="new"))
    before = server.est.weights.copy()
    assert server.speculate(request(2, x, p, q, x_dot, r_dot).model_copy(update={"goal_id": "new", "task": "3d"}), 2) is None
    coincident = request(3, np.tile(p[0, :2], (8, 1)), p, q, x_dot, r_dot, goal_id="new")
    assert server.speculate(coincident, seq=3) is None and not server.handle(coincident).ok
    assert np.array_equal(server.est.weights, before)


def messages(clock: str, step: int, x, p, q, r_dot, seq: int, t0_ns: int = 1_800_000_000 * 10**9):
    """The state and features robot_io would put at `step`."""
    t_ns = t0_ns + step * 100_000_000
    state = EndEffectorState(task="2d", seq=seq, step=step, sim_time_s=0.1 * step if clock == "sim" else None,
                             ends_pos=p.tolist(), ends_quat=q.tolist(), r_dot_applied=r_dot.tolist(),
                             command_seq=seq, measured_ns=t_ns)
    features = FeaturePositions(source="twin", seq=seq, step=step, sim_time_s=0.1 * step if clock == "sim" else None,
                                positions=x.tolist(), capture_ns=t_ns)
    return [type(m).model_validate_json(m.to_json_bytes()) for m in (state, features)]  # as they arrive


@pytest.mark.parametrize("clock", ["sim", "wall"])
def test_the_pushed_request_is_the_one_the_controllers_tick_makes(clock):
    (x0, p0, q0, _, r0), (x1, p1, q1, _, r1) = states(2, seed=2)
    cfg = ControllerConfig(task="2d", clock=clock, online_below_m=0.5)
    run = start_goal(cfg, GoalShape(goal_id="g", positions=(x0[TARGETS] + 0.01).tolist(), targets=TARGETS), 8, 5.0)
    state0, features0 = messages(clock, 10, x0, p0, q0, r0, seq=10)
    first = sample_of(state0, features0, x0, clock, cfg.period_s)
    run.observe(0.0, first.positions)
    run.accept(first)  # tick 1 acted on step 10
    context = JacobianContext.model_validate_json(
        run.context(seq=1, next_tick=2, after_state_seq=state0.seq).to_json_bytes())

    state1, features1 = messages(clock, 11, x1, p1, q1, r1, seq=11)
    asked = run.request(sample_of(state1, features1, np.asarray(features1.positions), clock, cfg.period_s))
    asked.tick = 2
    built = next_request(context, state1, features1)
    assert built.transition is not None and built.asks_same(asked)
    assert not built.asks_same(asked.model_copy(update={"tick": 3}))

    pusher = Pusher(JacobianServer(load_adaptive("2d")))
    pusher.server.goal_id = "g"
    pusher.on_context(context)
    for m in (state0, features0):  # what the last tick acted on makes no push
        (pusher.on_state if isinstance(m, EndEffectorState) else pusher.on_features)(m)
        assert pusher.push() is None
    pusher.on_state(state1)
    assert pusher.push() is None  # its features not there yet: the state of step 11 pairs with nothing newer
    pusher.on_features(features1)
    push = pusher.push()
    assert push is not None and push.request.asks_same(asked) and (push.state_seq, push.features_seq) == (11, 11)
    assert pusher.push() is None  # answered once


@pytest.mark.stack
def test_the_loop_uses_the_pushed_jacobian_and_the_estimator_learns_once_per_tick(bus_config, bus, tmp_path):
    plant, _ = make_plant(bus, "sim")
    plant.estimator.undeclare()  # the estimator service answers (and pushes) instead of the plant
    replies, pushes = Inbox(), Inbox()
    bus.subscribe(keys.JACOBIAN_REPLY_LOG, replies.add)
    bus.subscribe(keys.JACOBIAN_PUSH, pushes.add)
    boxes = inboxes(bus)
    with estimator_thread(bus_config, bus, tmp_path / "estimator.npz"), \
            controller_thread(bus_config, clock="sim", law={"alpha": 0.05}):
        plant.start()
        far = plant.x.reshape(8, 2) + np.array([0.0, 0.3])
        assert send(bus, GoalShape(goal_id="far", positions=far.tolist()), boxes, "far").accepted
        acting = acting_statuses(boxes, "far", 45, 60.0)
        ticks = {s.tick for s in acting}
        assert wait_until(lambda: ticks <= {r.tick for r in list(replies.items)}, 10), "replies missing from the log"
    plant.close()
    how = [s.inputs.jacobian for s in acting]
    assert how[0] == "queried"  # a new goal: its reset is the query's
    assert how.count("pushed") >= 0.8 * len(how), how
    by_tick = {r.tick: r for r in replies.items}
    pushed = {(p.reply.tick, p.state_seq, p.features_seq): p.reply for p in pushes.items}
    for s in acting:
        if s.inputs.jacobian == "pushed":  # the reply logged for the tick is the push it used
            used = pushed[s.tick, s.inputs.state_seq, s.inputs.features_seq]
            assert by_tick[s.tick].jacobian == used.jacobian, s
    logged = sorted((r for r in replies.items if min(ticks) <= r.tick <= max(ticks)), key=lambda r: r.tick)
    assert len({r.tick for r in logged}) == len(logged)  # one answer a tick
    assert sum(r.updated for r in logged) == logged[-1].update_count > 10  # each tick's update applied once


@pytest.mark.stack
def test_an_estimator_that_does_not_push_is_queried_every_tick(bus_config, bus, tmp_path):
    plant, _ = make_plant(bus, "sim")
    plant.estimator.undeclare()
    pushes = Inbox()
    bus.subscribe(keys.JACOBIAN_PUSH, pushes.add)
    boxes = inboxes(bus)
    with estimator_thread(bus_config, bus, tmp_path / "estimator.npz", push=False), \
            controller_thread(bus_config, clock="sim", law={"alpha": 0.05}):
        plant.start()
        far = plant.x.reshape(8, 2) + np.array([0.0, 0.3])
        assert send(bus, GoalShape(goal_id="far", positions=far.tolist()), boxes, "far").accepted
        acting = acting_statuses(boxes, "far", 15, 60.0)
    plant.close()
    assert [s.inputs.jacobian for s in acting] == ["queried"] * len(acting) and not pushes.items
