"""Faults on the real-arm path (`dlo up --robot ur-sim --realtime`, real2d: one stand-in arm, the installed
ur-rtde, the UR5 backend): each ends with the arm's speed zero, as the stand-in measures it, within 300 ms
and the goal failed with its reason; then a clear, and a new goal is reached."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import threading
import time
from pathlib import Path

import pytest

from conftest import DLO_COMMAND, ROOT, dlo, free_port, make_goal_file, wait_until
from services.launcher.supervisor import read_state
from services.ur_sim.server import send_fault
from ur_sim_stand_in import random_loopback

# one real-time stack at a time (the Makefile says why)
pytestmark = pytest.mark.xdist_group("realtime-stack")

STOP_WITHIN_S = 0.3


class Stack:
    """A real2d stack on one stand-in, and the goal `dlo goals make` drew for it."""

    def __init__(self, tmp: Path, goals: Path):
        self.host = random_loopback()
        self.env = {"DLO_CONNECT": f"tcp/127.0.0.1:{free_port()}", "DLO_UR_SIM_HOST_0": self.host}
        self.run_dir, self.goals, self.tmp = tmp / "run", goals, tmp
        self.count = 0
        self.up_stdout = ""  # what the first `dlo up` said

    def up(self) -> str:
        up = dlo("up", "--task", "real2d", "--robot", "ur-sim", "--realtime", "--run-dir", str(self.run_dir),
                 "--record-dir", str(self.tmp / "rec"), env=self.env)
        assert up.returncode == 0, up.stdout + up.stderr
        return up.stdout

    def down(self) -> None:
        dlo("down", "--run-dir", str(self.run_dir), env=self.env)

    def status(self) -> dict:
        return send_fault(self.host, "status")

    def send_goal(self) -> str:
        self.count += 1
        goal_id = f"fault-{self.count}"
        sent = dlo("goal", "send", str(self.goals), "--index", "0", "--goal-id", goal_id, env=self.env)
        assert sent.returncode == 0, sent.stdout + sent.stderr
        return goal_id

    def wait(self, goal_id: str) -> subprocess.CompletedProcess:
        return dlo("goal", "wait", "--goal-id", goal_id, "--quiet", "--timeout-s", "90", env=self.env, timeout=120)

    def moving_goal(self) -> tuple[str, float]:
        """A goal under way: (its id, the time the fault goes in, once the arm moves)."""
        home = dlo("robot", "home", env=self.env)
        assert home.returncode == 0, home.stdout + home.stderr
        goal_id = self.send_goal()
        assert wait_until(lambda: self.status()["tcp_speed_m_s"] > 0.005, 20.0), "the arm never moved"
        return goal_id, time.monotonic()

    def assert_stopped_within(self, t0: float, status: dict | None = None) -> float:
        if status is None:
            assert wait_until(lambda: not self.status()["moving"], 2.0)
            status = self.status()
        stop_s = status["stopped_moving_mono_s"] - t0
        assert 0.0 <= stop_s <= STOP_WITHIN_S, f"the arm stopped {stop_s:.3f} s after the fault"
        return stop_s

    def assert_failed(self, goal_id: str, *reasons: str) -> None:
        waited = self.wait(goal_id)
        assert waited.returncode != 0 and f"goal '{goal_id}' failed" in waited.stdout + waited.stderr, waited.stdout
        assert any(r in waited.stdout + waited.stderr for r in reasons), waited.stdout + waited.stderr

    def fault_mid_goal(self, fault: tuple[str, ...], *reasons: str) -> None:
        """A goal under way, the fault: the arm still within 300 ms, the goal failed with one of `reasons`."""
        goal_id, t0 = self.moving_goal()
        send_fault(self.host, *fault)
        self.assert_stopped_within(t0)
        self.assert_failed(goal_id, *reasons)

    def outcome_watcher(self, goal_id: str) -> tuple[subprocess.Popen, str]:
        """`dlo goal wait` already listening (its first status line read) before a fault that ends the stack or
        restarts the controller: the outcome is put once, when it happens."""
        proc = subprocess.Popen([*DLO_COMMAND, "goal", "wait", "--goal-id", goal_id,
                                 "--timeout-s", "60"], cwd=ROOT, text=True, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, env={**os.environ, **self.env})
        return proc, proc.stdout.readline()

    def clear(self) -> subprocess.CompletedProcess:
        return dlo("robot", "clear", env=self.env)

    def unlock(self) -> subprocess.CompletedProcess:
        return dlo("robot", "unlock", "--operator", "tester", env=self.env)

    def assert_new_goal_reached(self) -> None:
        home = dlo("robot", "home", env=self.env)
        assert home.returncode == 0, home.stdout + home.stderr
        waited = self.wait(self.send_goal())
        assert waited.returncode == 0, waited.stdout + waited.stderr


@pytest.fixture(scope="module")
def goals(tmp_path_factory) -> Path:
    return make_goal_file(tmp_path_factory.mktemp("goals") / "goals.json", "real2d")


@pytest.fixture(scope="module")
def stack(tmp_path_factory, goals):
    s = Stack(tmp_path_factory.mktemp("stack"), goals)
    s.up_stdout = s.up()
    yield s
    s.down()


def test_a_goal_through_the_real_library_and_the_stand_in_is_reached(stack):
    """The real2d case of test_ur_sim_stack's, on this module's stack (first, before any fault)."""
    assert "ur_sim_0" in stack.up_stdout and "ur_sim_1" not in stack.up_stdout
    before = stack.status()["tcp_pose"]
    sent = dlo("goal", "send", str(stack.goals), "--index", "0", "--goal-id", "ur-sim-real2d", env=stack.env)
    assert sent.returncode == 0, sent.stdout + sent.stderr
    waited = stack.wait("ur-sim-real2d")
    assert waited.returncode == 0, waited.stdout + waited.stderr + (stack.run_dir / "logs" / "robot_io.log").read_text()
    assert float(re.search(r"final task error ([\d.]+) cm", waited.stdout).group(1)) < 5.0
    status = stack.status()  # the stand-in's arm did the moving, through ur-rtde
    assert status["program_running"] and status["safety_mode"] == "NORMAL"
    assert max(abs(a - b) for a, b in zip(status["tcp_pose"][:3], before[:3])) > 0.01


def test_a_protective_stop_mid_goal(stack):
    goal_id, t0 = stack.moving_goal()
    send_fault(stack.host, "protective-stop", "collision")
    stack.assert_stopped_within(t0)
    # first, well within UR's 5 s of the stop (the checks below take seconds on a loaded machine): robot_io
    # refuses the unlock before the dashboard is asked
    early = stack.unlock()
    assert early.returncode == 1 and "5 s after the stop" in early.stderr, early.stdout + early.stderr
    assert stack.status()["safety_mode"] == "PROTECTIVE_STOP"
    stack.assert_failed(goal_id, "protective stop")
    assert stack.clear().returncode == 1 and stack.status()["safety_mode"] == "PROTECTIVE_STOP"  # a clear never unlocks
    assert wait_until(lambda: stack.unlock().returncode == 0, 20.0, poll_s=1.0)
    assert stack.status()["safety_mode"] == "NORMAL" and stack.status()["program_running"]
    stack.assert_new_goal_reached()


def test_remote_control_lost_mid_goal(stack):
    stack.fault_mid_goal(("remote-control", "off"), "control script stopped")
    refused = stack.clear()
    assert refused.returncode == 1 and "Remote Control" in refused.stderr, refused.stdout + refused.stderr
    send_fault(stack.host, "remote-control", "on")
    cleared = stack.clear()
    assert cleared.returncode == 0 and stack.status()["program_running"], cleared.stdout + cleared.stderr
    stack.assert_new_goal_reached()


def test_the_rtde_connection_cut_mid_goal(stack):
    # the arm keeps its speedL until the watchdog, 200 ms; what robot_io sees first depends on ur-rtde's own reconnect
    stack.fault_mid_goal(("drop-connections", "rtde"), "connection lost", "control script stopped", "Failed to execute")
    assert wait_until(lambda: stack.clear().returncode == 0, 20.0, poll_s=1.0)  # once robot_io is reconnected
    stack.assert_new_goal_reached()


def test_kill_9_of_the_controller_mid_goal(stack):
    goal_id, _ = stack.moving_goal()
    watcher, first = stack.outcome_watcher(goal_id)
    t0 = time.monotonic()
    os.kill(read_state(stack.run_dir)["services"]["controller"]["pid"], signal.SIGKILL)
    stack.assert_stopped_within(t0)  # robot_io sees the controller's token vanish and stops at its next step
    said = first + watcher.communicate(timeout=60)[0]
    assert watcher.returncode != 0 and f"goal '{goal_id}' failed" in said and "controller restarted" in said, said
    assert wait_until(lambda: read_state(stack.run_dir)["services"]["controller"]["state"] == "running", 30.0)
    stack.assert_new_goal_reached()


def test_a_fault_ends_homing_and_nothing_moves_after_the_clear(stack):
    stack.moving_goal()
    time.sleep(2.0)  # the ends away from home
    home = subprocess.Popen([*DLO_COMMAND, "robot", "home"], cwd=ROOT, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env={**os.environ, **stack.env})
    first = home.stdout.readline()  # accepted: "driving the ends home ..."
    assert "driving the ends home" in first, first
    send_fault(stack.host, "protective-stop", "during homing")
    out, _ = home.communicate(timeout=30)
    assert home.returncode != 0 and "homing ended by a fault" in out, first + out
    assert wait_until(lambda: stack.unlock().returncode == 0, 20.0, poll_s=1.0)
    time.sleep(1.0)
    assert not stack.status()["moving"]  # no motion without a new request
    stack.assert_new_goal_reached()


def test_kill_9_of_robot_io_mid_goal_stops_the_arm_by_the_watchdog(stack):
    # the module's last test: robot_io's death ends the stack, which comes up again for a new goal
    goal_id, _ = stack.moving_goal()
    last: list[dict] = []
    watching = threading.Event()

    def watch():  # the stack stops when robot_io dies: read the stand-in while it is there
        while not watching.is_set():
            try:
                last.append(stack.status())
            except OSError:
                return
            time.sleep(0.005)

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    outcome, first = stack.outcome_watcher(goal_id)
    t0 = time.monotonic()
    os.kill(read_state(stack.run_dir)["services"]["robot_io"]["pid"], signal.SIGKILL)
    assert wait_until(lambda: last and not last[-1]["moving"], 2.0)
    watching.set()
    stopped = last[-1]
    assert "watchdog" in stopped["program_stop_reason"]
    stack.assert_stopped_within(t0, stopped)
    said = first + outcome.communicate(timeout=60)[0]  # the supervisor says robot_io's end ended the goal
    assert outcome.returncode != 0 and f"goal '{goal_id}' failed" in said and "robot_io" in said, said
    stack.down()
    stack.up()  # robot_io stops the stack when it dies; a new one reaches a new goal (the fixture stops it)
    stack.assert_new_goal_reached()
