"""The stack heals itself: a killed router is restarted (and the services reconnect); a goal the controller's
death interrupted ends with an outcome that says so."""

from __future__ import annotations

import json
import os
import signal
import sys
import textwrap

import pytest
import zenoh

from conftest import free_port
from schemas.keys import CONTROLLER_STATUS, GOAL_OUTCOME
from schemas.messages import ControllerStatus, GoalOutcome
from services.bus import Bus, BusConfig
from services.bus.inbox import Inbox
from services.launcher.faults import STATUS_FRESH_S, interrupted_outcome
from services.processes import wait_for_port
from test_launcher import dlo, up, wait_state, write_compose

# a stand-in controller: alive token, a "running" status every 50 ms, killed by the test
FAKE_CONTROLLER = [sys.executable, "-c", textwrap.dedent("""\
    import time, zenoh
    from schemas.keys import CONTROLLER_STATUS
    from schemas.messages import ControllerStatus
    from services.bus import Bus, BusConfig
    with zenoh.open(BusConfig().zenoh_config()) as s:
        bus = Bus(s, "sim")
        pub = bus.publisher(CONTROLLER_STATUS)
        bus.liveliness_token("controller")
        while True:
            pub.put(ControllerStatus(phase="running", goal_id="g-7", task_error_m=0.2, elapsed_s=3.0))
            time.sleep(0.05)
    """)]


def test_the_outcome_of_an_interrupted_goal_says_what_happened():
    running = ControllerStatus(phase="running", goal_id="g1", task_error_m=0.1, elapsed_s=2.0)
    now = running.stamp_ns + 10**8
    restarted = interrupted_outcome("controller", -9, True, running, now)
    assert restarted.goal_id == "g1" and not restarted.success and restarted.reason.startswith("controller restarted")
    assert "-9" in restarted.reason and restarted.final_error_m == 0.1
    assert interrupted_outcome("controller", 1, False, running, now).reason.startswith("controller lost")
    assert interrupted_outcome("estimator", -9, True, running, now) is None  # the controller holds and goes on
    stopped = interrupted_outcome("robot_io", -9, False, running, now)  # the stack stops with it
    assert not stopped.success and stopped.reason.startswith("robot_io lost: it exited with code -9")
    assert interrupted_outcome("controller", -9, True, running.model_copy(update={"phase": "idle"}), now) is None
    assert interrupted_outcome("controller", -9, True, running, running.stamp_ns + int(STATUS_FRESH_S * 1e9) + 1) is None
    assert interrupted_outcome("controller", -9, True, None, now) is None


@pytest.mark.stack
def test_a_killed_router_is_restarted_and_a_killed_controller_ends_its_goal(tmp_path):
    compose = write_compose(tmp_path / "c.yaml", f"""\
        controller:
          command: {json.dumps(FAKE_CONTROLLER)}
          depends_on: [router]
          x-dlo: {{ready: alive, on_failure: restart, max_restarts: 3, restart_window_s: 60}}
        """)
    compose.write_text(compose.read_text().replace("on_failure: stop}", "on_failure: restart}"))  # the shipped policy
    run_dir, port = tmp_path / "run", free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    r = up(compose, run_dir, port)
    try:
        assert r.returncode == 0, r.stderr
        state = wait_state(run_dir, lambda s: s["state"] == "running")
        os.kill(state["services"]["router"]["pid"], signal.SIGKILL)
        state = wait_state(run_dir, lambda s: s["services"]["router"]["restarts"] == 1
                           and s["services"]["router"]["state"] == "running", 20)
        wait_for_port(port)
        assert state["state"] == "running"
        with zenoh.open(BusConfig(mode="client", connect=[endpoint]).zenoh_config()) as session:
            bus = Bus(session, "sim")
            outcomes: Inbox = Inbox()
            bus.subscribe(GOAL_OUTCOME, outcomes.add)
            # through the restarted router: the controller's status reaches a new client
            assert bus.latest(CONTROLLER_STATUS).wait_for(lambda s: True, 10)
            os.kill(state["services"]["controller"]["pid"], signal.SIGKILL)
            outcome: GoalOutcome | None = outcomes.wait(lambda o: o.goal_id == "g-7", 10)
            bus.undeclare_all()
        assert outcome is not None and not outcome.success
        assert outcome.reason.startswith("controller restarted: it exited with code -9 while the goal was running")
        wait_state(run_dir, lambda s: s["services"]["controller"]["restarts"] == 1
                   and s["services"]["controller"]["state"] == "running", 20)
    finally:
        dlo("down", "--run-dir", str(run_dir), "--connect", endpoint)

