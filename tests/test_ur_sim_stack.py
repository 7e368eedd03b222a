"""`dlo up --robot ur-sim`: the real-arm path end to end without an arm. Stand-ins of UR controllers
(`dlo ur-sim`, one per driven end, each on a random 127.x.y.z), robot_io's UR5 backend on them through the
installed ur-rtde, the twin playing the object; one goal from `dlo goals make`, reached, in wall clock.

The stack runs with --realtime, as a real cell should: ur-rtde's 5 Hz watchdog leaves 200 ms between kicks,
which a loaded machine can take from a process at normal priority."""

from __future__ import annotations

import re
import subprocess

import pytest

from conftest import DLO_COMMAND, ROOT, dlo, free_port
from ur_sim_stand_in import random_loopback
from services.ur_sim.server import send_fault

# one real-time stack at a time (the Makefile says why)
pytestmark = pytest.mark.xdist_group("realtime-stack")


@pytest.mark.parametrize("task, arms", [("3d", 2)])  # real2d's case runs on test_ur_sim_faults' stack
def test_a_goal_through_the_real_library_and_the_stand_ins_is_reached(tmp_path, task, arms):
    hosts = [random_loopback() for _ in range(2)]
    env = {"DLO_CONNECT": f"tcp/127.0.0.1:{free_port()}", "DLO_UR_SIM_HOST_0": hosts[0], "DLO_UR_SIM_HOST_1": hosts[1]}
    goals, run_dir = tmp_path / "goals.json", tmp_path / "run"
    maker = subprocess.Popen([*DLO_COMMAND, "goals", "make", "--task", task, "--dlo", "test",
                              "--count", "1", "--seed", "2", "--out", str(goals)], cwd=ROOT, stdout=subprocess.PIPE,
                             stderr=subprocess.STDOUT, text=True)
    up = dlo("up", "--task", task, "--robot", "ur-sim", "--realtime", "--run-dir", str(run_dir),
             "--record-dir", str(tmp_path / "rec"), env=env)
    try:
        assert up.returncode == 0, up.stdout + up.stderr
        assert sum(f"ur_sim_{i}" in up.stdout for i in range(2)) == arms
        made, _ = maker.communicate(timeout=120)
        assert maker.returncode == 0, made
        start = [send_fault(h, "status")["tcp_pose"] for h in hosts[:arms]]
        sent = dlo("goal", "send", str(goals), "--index", "0", "--goal-id", f"ur-sim-{task}", env=env)
        assert sent.returncode == 0, sent.stdout + sent.stderr
        waited = dlo("goal", "wait", "--goal-id", f"ur-sim-{task}", "--quiet", "--timeout-s", "90", env=env,
                     timeout=120)
        assert waited.returncode == 0, waited.stdout + waited.stderr + (run_dir / "logs" / "robot_io.log").read_text()
        assert float(re.search(r"final task error ([\d.]+) cm", waited.stdout).group(1)) < 5.0
        for host, before in zip(hosts, start):  # the stand-ins' arms did the moving, through ur-rtde
            status = send_fault(host, "status")
            assert status["program_running"] and status["safety_mode"] == "NORMAL"
            assert max(abs(a - b) for a, b in zip(status["tcp_pose"][:3], before[:3])) > 0.01
    finally:
        if maker.poll() is None:
            maker.kill()
        down = dlo("down", "--run-dir", str(run_dir), env=env)
    assert down.returncode == 0, down.stderr
