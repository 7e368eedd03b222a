"""`--realtime` (services/realtime.py): which core each loop process gets, and what is said when refused."""

from __future__ import annotations

import os

import pytest

from services.realtime import LOOP_ROLES, Realtime, enter_realtime, loop_core, shared_cores


def test_each_loop_process_gets_a_core_of_its_own_only_when_one_is_left_for_the_rest():
    eight = set(range(8))
    assert [loop_core(role, eight) for role in LOOP_ROLES] == [5, 6, 7] and shared_cores(eight) == {0, 1, 2, 3, 4}
    assert [loop_core(r, {0, 2, 4, 6}) for r in LOOP_ROLES] == [2, 4, 6] and shared_cores({0, 2, 4, 6}) == {0}
    assert loop_core("controller", {0, 1, 2}) is None and shared_cores({0, 1, 2}) == {0, 1, 2}  # too few: shared
    assert loop_core("recorder", eight) is None                                                # not a loop process


def test_what_the_system_refuses_is_said(monkeypatch):
    calls = []

    def refuse(pid, policy, param):
        calls.append((policy, param.sched_priority))
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0})
    monkeypatch.setattr("resource.setrlimit", lambda *a: None)
    said = enter_realtime("controller", Realtime(priority=30))
    assert calls == [(os.SCHED_FIFO, 30)]
    assert any("1 core: too few" in line for line in said)
    assert any("real-time scheduling not allowed here (Operation not permitted" in line for line in said)


def test_granted_real_time_is_said_and_pins_the_process(monkeypatch):
    pinned, policy = [], []
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(range(4)))
    monkeypatch.setattr(os, "sched_setaffinity", lambda pid, cpus: pinned.append(cpus))
    monkeypatch.setattr(os, "sched_setscheduler", lambda pid, p, param: policy.append(p))
    monkeypatch.setattr("resource.setrlimit", lambda *a: None)
    said = enter_realtime("estimator")
    assert pinned == [{2}] and policy == [os.SCHED_FIFO]
    assert said == ["pinned to core 2", f"SCHED_FIFO priority {Realtime().priority}"]


@pytest.mark.slow
def test_a_loop_service_started_with_realtime_says_what_it_got(router, bus, tmp_path):
    import subprocess

    from tests.conftest import dlo_process, stop_process

    proc = dlo_process("estimator", "--task", "2d", "--state-file", str(tmp_path / "e.npz"), "--connect", router,
                       stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env={"DLO_REALTIME": "1"})
    try:
        assert bus.wait_alive("estimator", 60.0)
    finally:
        # 30 s, not 5: in a clean-clone CI (2 cores, the suite in parallel) it logged "stopped" and had not
        # exited 5 s after SIGTERM, so it was killed; it must still end by itself.
        code = stop_process(proc, timeout_s=30.0)
        out = proc.stdout.read().decode(errors="replace")
    assert code == 0, out
    lines = [line for line in out.splitlines() if "--realtime:" in line]
    assert any("SCHED_FIFO priority" in line or "real-time scheduling not allowed here" in line for line in lines), out
    assert any("cores" in line or "pinned to core" in line for line in lines), out


def test_a_rehearsal_comes_just_before_the_next_event_of_a_periodic_stream_only():
    import threading
    import time

    from services.realtime import Rehearsal

    done = threading.Event()
    rehearsed_at = []
    r = Rehearsal(lambda: (rehearsed_at.append(time.monotonic()), done.set()), lead_s=0.02)
    assert r.due_mono_s() is None                       # nothing known yet
    now = time.monotonic()
    r.arrived(now - 0.01)
    r.arrived(now + 0.001)                              # 11 ms apart: lockstep speed, not a 10 Hz stream
    assert r.due_mono_s() is None
    r.arrived(now + 0.1)                                # 99 ms: periodic
    assert abs(r.due_mono_s() - (now + 0.1 + 0.099 - 0.02)) < 1e-9
    stop = threading.Event()
    thread = threading.Thread(target=r.run, args=(stop,))
    thread.start()
    try:
        assert done.wait(2.0)
        assert rehearsed_at[0] >= now + 0.179 - 1e-3   # not before it is due
    finally:
        stop.set()
        thread.join(2.0)
    assert r.rehearsals == 1                            # once per expected event, not again and again
