"""Against `dlo up --secure` (the twin on the wall clock), raw Zenoh clients holding another role's credentials try
to pass for the controller: the operator forging a goal's outcome, vision and the recorder holding the controller's
liveliness token while it dies. Neither has any effect."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import threading
import time

import pytest
import zenoh

from conftest import DLO_COMMAND, ROOT, free_port, wait_until
from secure_bus import open_raw
from services.bus.config import role_config_file
from test_launcher import wait_state
from test_secure_stack import dlo

GOAL = {"targets": [2, 5], "positions": [[-0.08, 0.06], [0.08, 0.06]], "time_budget_s": 60.0}


class Seen:
    """What the viewer sees: states (with when they arrived), goal responses and outcomes."""

    def __init__(self, session: zenoh.Session):
        self.lock = threading.Lock()
        self.states: list[tuple[float, dict]] = []
        self.outcomes: list[dict] = []
        self.responses: list[dict] = []
        self.statuses: list[dict] = []
        session.declare_subscriber("dlo/sim/robot/state", self._state)
        session.declare_subscriber("dlo/sim/controller/status", lambda s: self._add(self.statuses, s))
        session.declare_subscriber("dlo/sim/goal/outcome", lambda s: self._add(self.outcomes, s))
        session.declare_subscriber("dlo/sim/goal/response", lambda s: self._add(self.responses, s))

    def _state(self, sample) -> None:
        with self.lock:
            self.states.append((time.monotonic(), json.loads(sample.payload.to_bytes())))

    def _add(self, into: list, sample) -> None:
        with self.lock:
            into.append(json.loads(sample.payload.to_bytes()))

    def of(self, into: list, goal_id: str) -> list[dict]:
        with self.lock:
            return [m for m in into if m.get("goal_id") == goal_id]

    def moving(self) -> bool:
        with self.lock:
            return bool(self.states) and any(self.states[-1][1]["r_dot_applied"])


@pytest.fixture(scope="module")
def secure_stack(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("secure-roles")
    endpoint = f"tls/127.0.0.1:{free_port()}"
    common = ("--connect", endpoint, "--run-dir", str(tmp / "run"))
    up = dlo("up", "--secure", "--task", "2d", "--clock", "wall", "--record-dir", str(tmp / "rec"), *common)
    try:
        assert up.returncode == 0, up.stdout + up.stderr
        creds = tmp / "run" / "credentials"
        config = lambda role: json.loads(role_config_file(creds, role).read_text())  # noqa: E731
        with open_raw(config("viewer")) as viewer:
            yield tmp / "run", creds, config, Seen(viewer)
    finally:
        dlo("down", *common)


def start_goal(config, seen: Seen, goal_id: str) -> zenoh.Session:
    with seen.lock:
        before = len(seen.statuses)
    assert wait_until(lambda: len(seen.statuses) > before + 1, 20)  # a controller runs (maybe a restarted one)
    operator = open_raw(config("operator"))
    operator.put("dlo/sim/goal", json.dumps({**GOAL, "goal_id": goal_id}))
    assert wait_until(lambda: seen.of(seen.responses, goal_id), 10)
    assert seen.of(seen.responses, goal_id)[0]["accepted"], seen.responses
    running = lambda: [s for s in seen.of(seen.statuses, goal_id) if s["phase"] == "running"]  # noqa: E731
    assert wait_until(lambda: len(running()) >= 3 and seen.moving(), 10)  # the controller moves the robot for it
    return operator


def test_the_operator_forging_an_outcome_does_not_end_dlo_goal_wait(secure_stack):
    run_dir, creds, config, seen = secure_stack
    operator = start_goal(config, seen, "g-wait")
    try:
        wait = subprocess.Popen([*DLO_COMMAND, "goal", "wait", "--goal-id", "g-wait",
                                 "--quiet", "--timeout-s", "30", "--bus-config", str(role_config_file(creds, "operator"))],
                                cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        forged = json.dumps({"goal_id": "g-wait", "success": True, "result": "succeeded", "reason": "FORGERY",
                             "elapsed_s": 1.0})
        deadline = time.monotonic() + 4.0
        while time.monotonic() < deadline and wait.poll() is None:  # as long as it listens, and well after
            operator.put("dlo/sim/goal/outcome", forged)
            time.sleep(0.1)
        assert wait.poll() is None  # not fooled: still waiting
        operator.put("dlo/sim/goal/cancel", json.dumps({"goal_id": "g-wait"}))
        out, err = wait.communicate(timeout=30)
    finally:
        operator.close()
    assert wait.returncode == 1 and "cancelled" in out and "FORGERY" not in out, out + err
    assert not [o for o in seen.of(seen.outcomes, "g-wait") if o.get("reason") == "FORGERY"]


def test_vision_or_the_recorder_holding_alive_controller_does_not_delay_the_stop(secure_stack):
    run_dir, creds, config, seen = secure_stack
    operator = start_goal(config, seen, "g-killed")
    forgers = [open_raw(config(role)) for role in ("vision", "recorder")]
    try:
        tokens = [f.liveliness().declare_token("dlo/sim/alive/controller") for f in forgers]
        controller = wait_state(run_dir, lambda s: s["services"]["controller"]["pid"])["services"]["controller"]
        killed_at = time.monotonic()
        os.kill(controller["pid"], signal.SIGKILL)
        assert wait_until(lambda: any(t > killed_at and not any(s["r_dot_applied"]) for t, s in seen.states), 5)
        stopped_at = next(t for t, s in seen.states if t > killed_at and not any(s["r_dot_applied"]))
        assert stopped_at - killed_at < 0.3, stopped_at - killed_at
        assert wait_until(lambda: seen.of(seen.outcomes, "g-killed"), 20)
        (outcome,) = seen.of(seen.outcomes, "g-killed")
        assert not outcome["success"] and outcome["reason"].startswith("controller restarted"), outcome
        robot_io_log = (run_dir / "logs" / "robot_io.log").read_text()
        assert "controller is gone" in robot_io_log  # stopped because its token vanished, not by the deadman
        for t in tokens:
            t.undeclare()
    finally:
        for f in forgers:
            f.close()
        operator.close()


def ticks_between(seen: Seen, goal_id: str, start_ns: int, end_ns: int) -> list[float]:
    """The controller's tick periods (each status says how long since the tick before), s."""
    with seen.lock:
        return [s["tick_period_s"] for s in seen.statuses
                if s["goal_id"] == goal_id and s["tick_period_s"] and start_ns <= s["stamp_ns"] <= end_ns]


def test_a_huge_goal_and_a_huge_payload_do_not_stall_the_controller(secure_stack):
    run_dir, creds, config, seen = secure_stack
    operator = start_goal(config, seen, "g-big")
    try:
        points = b",".join([b"[0.1,0.2]"] * 10**6)
        huge_goal = b'{"goal_id":"huge","targets":[0],"positions":[' + points + b"]}"  # 10 MB: reaches the controller
        junk = b"x" * 100_000_000  # 100 MB: more than any session takes, dropped on the way
        quiet_from = time.time_ns()
        time.sleep(1.5)  # the same time without them, to compare
        began = time.time_ns()
        block = zenoh.CongestionControl.BLOCK  # all of it leaves
        operator.put("dlo/sim/goal", huge_goal, congestion_control=block)
        operator.put("dlo/sim/goal", junk, congestion_control=block)
        assert wait_until(lambda: [r for r in seen.of(seen.responses, "") if "not parsed" in r["reason"]], 10)
        time.sleep(1.0)  # the ticks of the second after it, too
        ended = time.time_ns()
        operator.put("dlo/sim/goal/cancel", json.dumps({"goal_id": "g-big"}))
    finally:
        operator.close()
    quiet, ticks = ticks_between(seen, "g-big", quiet_from, began), ticks_between(seen, "g-big", began, ended)
    # no stall: it was 2-5 s; a loaded 2-core machine alone stretches a 0.1 s tick to 0.15 s now and then
    assert len(ticks) >= 10 and max(ticks) < 0.25, (ticks, quiet)
    services = json.loads((run_dir / "state.json").read_text())["services"]
    assert {name: s["restarts"] for name, s in services.items() if name != "controller"} == {
        "router": 0, "recorder": 0, "robot_io": 0, "estimator": 0}
    assert services["controller"]["restarts"] <= 1  # the test before killed it once


def test_floods_of_goals_and_resets_are_refused_past_a_rate_with_why(secure_stack):
    run_dir, creds, config, seen = secure_stack
    responses: list[dict] = []
    with open_raw(config("operator")) as operator, open_raw(config("viewer")) as viewer:
        viewer.declare_subscriber("dlo/sim/robot/response", lambda s: responses.append(json.loads(s.payload.to_bytes())))
        time.sleep(0.2)  # the subscription reaches the router before the flood starts (no reply waits for it)
        for i in range(30):
            operator.put("dlo/sim/goal", json.dumps({"goal_id": f"flood-{i}", "targets": [0], "positions": [[9.0, 9.0]]}))
        for i in range(10):
            operator.put("dlo/sim/robot/reset", json.dumps({"request_id": f"reset-{i}"}))
        ids = [f"flood-{i}" for i in range(30)]
        assert wait_until(lambda: all(seen.of(seen.responses, g) for g in ids) and len(responses) == 10, 10)
    flooded = [g for g in ids if "too many goals" in seen.of(seen.responses, g)[0]["reason"]]
    assert 15 <= len(flooded) <= 20, flooded  # 10 at once, then 5 a second
    refused = [r for r in responses if "too many home and reset requests" in r["reason"]]
    assert len(refused) == 7 and all(not r["accepted"] for r in refused), responses
