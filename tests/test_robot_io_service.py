"""`dlo robot-io --backend twin` over a real router: lockstep in sim clock, the deadman in wall clock,
clipping reported, wrong commands refused with the health turning degraded."""

from __future__ import annotations

import contextlib
import subprocess
import threading
import time

import pytest

from conftest import dlo_process, stop_process, wait_until
from schemas import keys
from schemas.messages import EndEffectorState, FeaturePositions, ServiceHealth, VelocityCommand


class Recorder:
    """Everything robot_io publishes, in arrival order."""

    def __init__(self, bus):
        self.lock = threading.Lock()
        self.states: list[EndEffectorState] = []
        self.features: list[FeaturePositions] = []
        self.health: list[ServiceHealth] = []
        bus.subscribe(keys.ROBOT_STATE, self._add(self.states))
        bus.subscribe(keys.FEATURES_TWIN, self._add(self.features))
        bus.subscribe(keys.HEALTH, self._add(self.health))

    def _add(self, into):
        def add(msg):
            with self.lock:
                into.append(msg)
        return add

    def with_command(self, seq: int) -> list[EndEffectorState]:
        with self.lock:
            return [s for s in self.states if s.command_seq == seq]


@contextlib.contextmanager
def robot_io(router, *args):
    proc = dlo_process("robot-io", "--connect", router, "--task", "2d", *args,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        yield proc
    finally:
        assert stop_process(proc) == 0  # a clean stop on SIGTERM


def test_sim_clock_one_command_one_state_stepped_by_a_tenth_of_a_second(router, bus):
    rec = Recorder(bus)
    with robot_io(router, "--clock", "sim"):
        # the idle republish lets a late subscriber see the initial state
        assert wait_until(lambda: rec.states and rec.features, timeout_s=20)
        first = rec.states[-1]
        assert first.step == 0 and first.sim_time_s == 0.0 and first.command_seq is None
        pub = bus.publisher(keys.ROBOT_COMMAND)
        assert pub.wait_matched(10), "robot_io never subscribed to commands"  # each command is put once
        for k in range(1, 6):
            pub.put(VelocityCommand(task="2d", seq=100 + k, r_dot=[0.02, 0.0, 0.1, -0.02, 0.0, 0.0]))
            assert wait_until(lambda: rec.with_command(100 + k), timeout_s=5)
        pub.put(VelocityCommand(task="2d", seq=200, r_dot=[0.5, 0.0, 0.0, 0.0, 0.0, 0.0]))  # too fast
        assert wait_until(lambda: rec.with_command(200), timeout_s=5)
        assert wait_until(lambda: len(rec.states) >= 2 and rec.states[-1].step == 6 and
                          sum(s.step == 6 for s in rec.states) >= 2, timeout_s=3)  # idle republish, unchanged
        with rec.lock:
            states, features = list(rec.states), list(rec.features)
    stepped = [s for s in states if s.command_seq is not None]
    by_step = {}
    for s in stepped:
        by_step.setdefault(s.step, set()).add(s.command_seq)
    assert by_step == {k: {100 + k} for k in range(1, 6)} | {6: {200}}  # exactly one state per command
    for k in range(1, 7):
        s = next(s for s in stepped if s.step == k)
        assert s.sim_time_s == pytest.approx(0.1 * k)
        f = [f for f in features if f.step == k]
        assert f and f[0].sim_time_s == s.sim_time_s and f[0].source == "twin" and len(f[0].positions) == 8
    fast = next(s for s in stepped if s.command_seq == 200)
    assert fast.clipped and fast.r_dot_applied[0] == pytest.approx(0.1) and "speed limit" in fast.clip_reasons[0]
    moved = next(s for s in stepped if s.step == 5).ends_pos[0][0] - first.ends_pos[0][0]
    assert moved == pytest.approx(5 * 0.1 * 0.02)
    repeats = [s for s in states if s.step == 6]
    assert all(r == repeats[0] for r in repeats)  # republished unchanged


def test_commands_for_another_task_or_garbage_are_refused(router, bus):
    rec = Recorder(bus)
    with robot_io(router, "--clock", "sim"):
        assert wait_until(lambda: rec.states, timeout_s=20)
        # its states reach us, but its command subscriber may not be known here yet: each command is put once
        assert bus.publisher(keys.ROBOT_COMMAND).wait_matched(10), "robot_io never subscribed to commands"
        bus.put(keys.ROBOT_COMMAND, VelocityCommand(task="3d", seq=7, r_dot=[0.01] * 12))
        assert wait_until(lambda: any(h.state == "degraded" and "task 3d" in h.detail for h in rec.health), timeout_s=5)
        bus.session.put(keys.ROBOT_COMMAND.on(bus.rig), b'{"kind": "dlo.VelocityCommand/v1", "r_dot": [NaN]}')
        assert wait_until(lambda: any(h.state == "degraded" and "invalid" in h.detail for h in rec.health), timeout_s=5)
        old = VelocityCommand(task="2d", seq=6, r_dot=[0.0] * 6, stamp_ns=time.time_ns() - 60 * 10**9)  # replayed
        bus.put(keys.ROBOT_COMMAND, old)
        assert wait_until(lambda: any(h.state == "degraded" and "60.0" in h.detail and "old" in h.detail
                                      for h in rec.health), timeout_s=5)  # lockstep has its gate too
        bus.put(keys.ROBOT_COMMAND, VelocityCommand(task="2d", seq=8, r_dot=[0.0] * 6))
        assert wait_until(lambda: rec.with_command(8), timeout_s=5)
        assert wait_until(lambda: rec.health[-1].state == "running", timeout_s=5)
        assert not rec.with_command(7) and not rec.with_command(6) and rec.with_command(8)[0].step == 1


def test_wall_clock_runs_at_10_hz_and_holds_still_without_fresh_commands(router, bus):
    rec = Recorder(bus)
    with robot_io(router, "--clock", "wall"):
        assert wait_until(lambda: len(rec.states) >= 5, timeout_s=20)
        assert bus.publisher(keys.ROBOT_COMMAND).wait_matched(10), "robot_io never subscribed to commands"
        bus.put(keys.ROBOT_COMMAND, VelocityCommand(task="2d", seq=1, r_dot=[0.05, 0.0, 0.0, 0.0, 0.0, 0.0]))
        assert wait_until(lambda: rec.with_command(1), timeout_s=3)
        n0 = len(rec.states)
        assert wait_until(lambda: len(rec.states) >= n0 + 10, timeout_s=5)
        with rec.lock:
            states = list(rec.states)
    applied = rec.with_command(1)
    assert 1 <= len(applied) <= 4  # fresh for 0.25 s only: two or three 0.1 s ticks
    after = [s for s in states if s.step > applied[-1].step]
    assert after and all(s.command_seq is None and not any(s.r_dot_applied) for s in after)
    assert after[-1].ends_pos == after[0].ends_pos  # the deadman holds the ends still
    moved = applied[-1].ends_pos[0][0] - applied[0].ends_pos[0][0]
    assert moved == pytest.approx(0.005 * (len(applied) - 1), abs=1e-9)
    span = (states[-1].stamp_ns - states[-11].stamp_ns) / 1e9
    assert 0.8 < span < 1.5  # 10 states per second of wall time (a loaded machine may stretch it)


def test_wall_clock_stops_at_the_next_step_when_the_controller_dies(router, bus, bus_config):
    """The controller's liveliness token vanishing (its process died) stops the robot well before the deadman."""
    import time

    import zenoh

    from services.bus import Bus

    rec = Recorder(bus)
    with robot_io(router, "--clock", "wall"):
        assert wait_until(lambda: len(rec.states) >= 3, timeout_s=20)
        with zenoh.open(bus_config.zenoh_config()) as session:
            controller = Bus(session, bus_config.rig)
            controller.liveliness_token("controller")
            pub = controller.publisher(keys.ROBOT_COMMAND)
            assert pub.wait_matched(10)
            for seq in range(1, 11):  # a command per 0.05 s: the robot moves at every step
                pub.put(VelocityCommand(task="2d", seq=seq, r_dot=[0.05, 0.0, 0.0, 0.0, 0.0, 0.0]))
                time.sleep(0.05)
            assert wait_until(lambda: rec.with_command(9) or rec.with_command(10), timeout_s=1)
            controller.undeclare_all()
            died_ns = time.time_ns()
        n0 = len(rec.states)
        assert wait_until(lambda: len(rec.states) >= n0 + 4, timeout_s=5)
        with rec.lock:
            states = list(rec.states)
    # the deadman alone (0.25 s) would still move the robot at the first two steps after the death
    later = [s for s in states if s.stamp_ns > died_ns + 100_000_000]
    assert later and all(s.command_seq is None and not any(s.r_dot_applied) for s in later)
