"""The controller under faults: an overrun tick holds the robot and says so; robot_io's death ends the goal
with an outcome that says what happened."""

from __future__ import annotations

import contextlib
import time

import numpy as np

from schemas.messages import GoalShape
from test_controller_service import (LinearPlant, commands_after, controller_thread, inboxes, make_plant, send,
                                     wait_status)


@contextlib.contextmanager
def running_far_goal(bus, bus_config, plant, **overrides):
    """A wall-clock controller running goal "far" (out of reach) on `plant`; yields its inboxes."""
    far = plant.x.reshape(8, 2) + np.array([0.0, 0.3])
    boxes = inboxes(bus)
    with controller_thread(bus_config, clock="wall", dlo_length_m=5.0, **overrides):
        plant.start()
        assert send(bus, GoalShape(goal_id="far", positions=far.tolist()), boxes, "far").accepted
        wait_status(boxes, lambda s: s.phase == "running" and s.tick_latency_s is not None)
        yield boxes
    plant.close()


class SlowEstimatorPlant(LinearPlant):
    """Its Jacobian comes `delay_s` late: a tick then overruns its period, as under CPU starvation."""

    delay_s = 0.0

    def on_query(self, req):
        time.sleep(self.delay_s)  # the estimator's work, stretched
        return super().on_query(req)


def test_an_overrun_tick_holds_the_robot_and_says_so(bus_config, bus):
    x0 = np.array([[k * 0.05 - 0.2, 0.0] for k in range(8)]).reshape(-1)
    plant = SlowEstimatorPlant(bus, np.random.default_rng(0).normal(scale=0.5, size=(16, 6)), x0, "wall")
    with running_far_goal(bus, bus_config, plant, estimator_timeout_s=1.0) as boxes:
        assert any(np.any(np.asarray(c.r_dot) != 0) for c in commands_after(plant, 0, 2))
        plant.delay_s = 0.15  # longer than the 0.1 s period
        held = wait_status(boxes, lambda s: s.phase == "holding" and s.reason.startswith("overrun"), 5)
        assert "stale data" in held.reason
        assert all(np.all(np.asarray(c.r_dot) == 0) for c in commands_after(plant, held.stamp_ns, 2, timeout_s=5))
        plant.delay_s = 0.0
        back = wait_status(boxes, lambda s: s.phase == "running" and s.stamp_ns > held.stamp_ns, 5)
        assert any(np.any(np.asarray(c.r_dot) != 0) for c in commands_after(plant, back.stamp_ns, 2))


def test_robot_io_lost_for_a_second_ends_the_goal_with_that_reason(bus_config, bus):
    plant, _ = make_plant(bus, "wall")
    token = bus.liveliness_token("robot_io")
    with running_far_goal(bus, bus_config, plant) as boxes:
        token.undeclare()  # a flap, as the controller sees it after it froze and its session reconnects
        token = bus.liveliness_token("robot_io")
        flapped_ns = time.time_ns()
        wait_status(boxes, lambda s: s.stamp_ns > flapped_ns + 1.5e9 and s.phase == "running", 5)
        token.undeclare()  # as when its process dies
        outcome = boxes["outcome"].wait(lambda o: o.goal_id == "far", 5)
    assert outcome is not None and not outcome.success and outcome.reason.startswith("robot_io lost")
