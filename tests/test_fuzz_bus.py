"""Bad input at volume: while a goal runs on `dlo up --task 2d`, Hypothesis puts random bytes, random JSON and
valid messages with one field replaced on every key from a raw client. No service dies (or restarts), the
robot never exceeds its speed limits, and every payload that does not validate is recorded as invalid."""

from __future__ import annotations

import json
import threading
from collections import Counter

import numpy as np
import pytest
import zenoh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import ROOT, dlo, free_port, wait_until
from schemas import keys
from schemas.examples import concrete_suffix, example
from schemas.messages import EndEffectorState
from schemas.tasks import task_spec
from services.bus import Bus, BusConfig
from services.bus.typed import decode
from services.launcher.supervisor import pid_alive, read_state
from services.recorder.reader import message_counts
from services.recorder.records import classify, invalid_topic
from services.robot_io.goals import load_goals
from services.core.rig_limits import twin_rig

KEYS = {f"dlo/sim/{concrete_suffix(k)}": k for k in keys.ALL_KEYS}
SERVICES = ("router", "recorder", "robot_io", "estimator", "controller")
SPEC = task_spec("2d")
LIMITS = twin_rig("2d")  # the stack's robot_io: the twin, task 2d
BOUND = np.array([LIMITS.max_angular_rad_s if a else LIMITS.max_linear_m_s for a in SPEC.angular_mask])

json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-10**12, 10**12) | st.floats() | st.text(max_size=12),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
    max_leaves=12)


def mutated(key: keys.Key) -> st.SearchStrategy[bytes]:
    """A valid message of the key with one field replaced by any JSON value."""
    base = example(key.message).model_dump(mode="json")
    return st.tuples(st.sampled_from(sorted(base)), json_values).map(
        lambda fv: json.dumps({**base, fv[0]: fv[1]}).encode())


payloads = st.sampled_from(sorted(KEYS)).flatmap(lambda k: st.tuples(st.just(k), st.one_of(
    st.binary(max_size=300), json_values.map(lambda v: json.dumps(v).encode()), mutated(KEYS[k]))))


@pytest.mark.stack
def test_fuzzed_payloads_on_every_key_kill_nothing_and_are_recorded_as_invalid(tmp_path):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    run_dir, rec = tmp_path / "run", tmp_path / "rec"
    up = dlo("up", "--task", "2d", "--clock", "wall", "--run-dir", str(run_dir), "--record-dir", str(rec),
             "--connect", endpoint, timeout=180)
    assert up.returncode == 0, up.stdout + up.stderr
    sent: list[tuple[str, bytes]] = []
    sent_set: set[tuple[str, bytes]] = set()
    too_fast: list[EndEffectorState] = []
    lock = threading.Lock()
    try:
        with zenoh.open(BusConfig(mode="client", connect=[endpoint]).zenoh_config()) as session:
            bus = Bus(session, "sim")

            def on_state(sample: zenoh.Sample) -> None:
                payload = sample.payload.to_bytes()
                with lock:
                    if (str(sample.key_expr), payload) in sent_set:
                        return  # one of ours, not robot_io's
                state = decode(EndEffectorState, payload)
                if isinstance(state, EndEffectorState) and np.any(np.abs(state.r_dot_applied) > BOUND + 1e-9):
                    too_fast.append(state)

            bus.subscribe_raw(keys.ROBOT_STATE, on_state)
            goal = load_goals(ROOT / "results" / "goals-2d.json").goal_message(0, goal_id="fuzzed", time_budget_s=120)
            responses = bus.latest(keys.GOAL_RESPONSE)
            pub = bus.publisher(keys.GOAL)
            assert pub.wait_matched(10)
            pub.put(goal)
            assert responses.wait_for(lambda r: r.goal_id == "fuzzed" and r.accepted, 10), responses.value
            state = read_state(run_dir)
            procs = {name: state["services"][name]["pid"] for name in SERVICES}

            @settings(max_examples=300, deadline=None, database=None, derandomize=True,
                      suppress_health_check=list(HealthCheck))
            @given(payloads)
            def fuzz(case: tuple[str, bytes]) -> None:
                key, payload = case
                with lock:
                    sent.append(case)
                    sent_set.add(case)
                session.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK)
                if KEYS[key].reply is not None:  # queryables get the payload as a query too
                    for _ in session.get(key, payload=payload, timeout=0.5):
                        pass
                dead = [name for name, pid in procs.items() if not pid_alive(pid)]
                assert not dead, f"{dead} died after {key}: {payload[:200]!r}"

            fuzz()
            expected = Counter(invalid_topic(k) for k, p in sent if classify(k, p, 0).invalid)
            assert sum(expected.values()) > 100

            def recorded_all() -> bool:
                counts = Counter()
                for part in rec.glob("*.mcap*"):
                    counts.update(message_counts(part))
                return all(counts[t] >= n for t, n in expected.items())

            assert wait_until(recorded_all, timeout_s=15, poll_s=0.2), "not every bad payload was recorded"
            bus.undeclare_all()
        state = read_state(run_dir)
        assert state["state"] == "running"
        assert {n: (s["state"], s["restarts"]) for n, s in state["services"].items()} == \
            {n: ("running", 0) for n in SERVICES}
    finally:
        down = dlo("down", "--run-dir", str(run_dir), "--connect", endpoint, timeout=180)
    assert down.returncode == 0, down.stdout + down.stderr
    assert too_fast == [], f"robot_io applied {too_fast[0].r_dot_applied}"
    counts: Counter[str] = Counter()
    for path in rec.glob("*.mcap"):
        counts.update(message_counts(path))
    assert {t: counts[t] for t in expected} == dict(expected)  # each bad payload once, as invalid
