"""deploy/compose.yaml and `dlo up` / `dlo down`: real processes, free ports, a run dir per test."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from conftest import free_port, wait_until
from conftest import dlo as shared_dlo
from services.launcher.compose import DEFAULT_COMPOSE, interpolate, load_plan, parse_duration_s
from services.launcher.supervisor import pid_alive, read_state

PY = sys.executable
SLEEPER = [PY, "-c", "import time; time.sleep(600)"]
STUBBORN = [PY, "-c", "import signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); time.sleep(600)"]
CRASHER = [PY, "-c", "import sys, time; time.sleep(0.3); sys.exit(3)"]


def test_interpolation_as_docker_compose_does_it():
    env = {"A": "1", "EMPTY": ""}
    assert interpolate("${A}-${B:-x}-${EMPTY:-d}-${EMPTY-d}-$$A-$A", env) == "1-x-d--$A-1"
    assert interpolate("${MISSING}", env) == ""
    assert parse_duration_s("1m30s", 0) == 90 and parse_duration_s("500ms", 0) == 0.5
    assert parse_duration_s(None, 7) == 7
    with pytest.raises(ValueError):
        parse_duration_s("soon", 0)


def test_the_shipped_compose_file_describes_the_stack():
    env = {"DLO_TASK": "3d", "DLO_CLOCK": "sim", "DLO_CONNECT": "tcp/127.0.0.1:9", "DLO_LISTEN": "tcp/127.0.0.1:9"}
    plans = load_plan(DEFAULT_COMPOSE, env)
    names = [p.name for p in plans]
    assert names == ["router", "recorder", "robot_io", "estimator", "controller"]
    by = {p.name: p for p in plans}
    assert by["router"].command[-1] == "tcp/127.0.0.1:9" and by["router"].supervision.ready == "port"
    assert ["--task", "3d"] == by["controller"].command[2:4] and "sim" in by["robot_io"].command
    assert all(p.environment["DLO_CONNECT"] == "tcp/127.0.0.1:9" for p in plans)
    assert by["robot_io"].supervision.on_failure == "stop" and by["estimator"].supervision.on_failure == "restart"
    assert by["router"].supervision.on_failure == "restart"  # services reconnect by themselves
    # with no variables, the Docker defaults: services reach the router by its service name
    docker = {p.name: p for p in load_plan(DEFAULT_COMPOSE, {})}
    assert docker["controller"].environment["DLO_CONNECT"] == "tcp/router:7447"
    assert docker["router"].command[-1] == "tcp/0.0.0.0:7447"
    # `dlo up --realtime` reaches every service; the loop processes act on it (services/realtime.py)
    assert all(p.environment["DLO_REALTIME"] == "" for p in plans)
    assert all(p.environment["DLO_REALTIME"] == "1" for p in load_plan(DEFAULT_COMPOSE, {**env, "DLO_REALTIME": "1"}))


def test_the_ur_sim_profile_starts_a_stand_in_per_driven_end_before_robot_io():
    from services.launcher.stack import StackError, robot_variables

    variables = robot_variables("ur-sim", "real2d", "wall")
    assert variables["profiles"] == "ur-sim" and variables["ur_sim"] == "127.0.0.2" and variables["backend"] == "ur5"
    assert robot_variables("ur-sim", "3d", "wall")["ur_sim"] == "127.0.0.2,127.0.0.3"
    with pytest.raises(StackError, match="wall time"):
        robot_variables("ur-sim", "2d", "sim")
    env = {"DLO_TASK": "3d", "COMPOSE_PROFILES": "ur-sim,ur-sim-2", "DLO_BACKEND": "ur5", "DLO_UR_SIM": "127.9.9.2,127.9.9.3",
           "DLO_UR_SIM_HOST_0": "127.9.9.2", "DLO_UR_SIM_HOST_1": "127.9.9.3"}
    by = {p.name: p for p in load_plan(DEFAULT_COMPOSE, env)}
    names = list(by)
    assert names.index("ur_sim_0") < names.index("robot_io") and names.index("ur_sim_1") < names.index("robot_io")
    assert by["ur_sim_1"].supervision.ready == "tcp" and by["ur_sim_1"].supervision.address == "127.9.9.3:30004"
    assert by["robot_io"].command[2:4] == ["--backend", "ur5"] and by["robot_io"].environment["DLO_UR_SIM"] == env["DLO_UR_SIM"]
    # without the profiles the stand-ins are not started, and robot_io does not wait for them (required: false)
    twin = {p.name: p for p in load_plan(DEFAULT_COMPOSE, {"DLO_TASK": "2d"})}
    assert "ur_sim_0" not in twin and twin["robot_io"].depends_on == ["router", "recorder"]


def test_dependency_order_and_cycles(tmp_path):
    f = tmp_path / "c.yaml"
    f.write_text("services:\n  b: {command: [x], depends_on: [a]}\n  a: {command: [y]}\n")
    assert [p.name for p in load_plan(f)] == ["a", "b"]
    f.write_text("services:\n  b: {command: [x], depends_on: [a]}\n  a: {command: [y], depends_on: [b]}\n")
    with pytest.raises(ValueError, match="cycle"):
        load_plan(f)
    f.write_text("services:\n  b: {command: [x], depends_on: [nope]}\n")
    with pytest.raises(ValueError, match="unknown service nope"):
        load_plan(f)


def write_compose(path: Path, extra: str) -> Path:
    path.write_text(textwrap.dedent("""\
        services:
          router:
            command: ["dlo", "router", "--listen", "${DLO_LISTEN}"]
            stop_grace_period: 3s
            x-dlo: {ready: port, on_failure: stop}
        """) + textwrap.indent(textwrap.dedent(extra), "  "))
    return path


def dlo(*args, timeout=60) -> subprocess.CompletedProcess:
    """The shared `dlo` with a 60 s timeout by default, not 120 (test_launcher_faults imports it too)."""
    return shared_dlo(*args, timeout=timeout)


def wait_state(run_dir: Path, predicate, timeout_s=20.0) -> dict:
    seen: list = [None]

    def matched() -> bool:
        seen[0] = read_state(run_dir)
        return bool(seen[0]) and predicate(seen[0])

    assert wait_until(matched, timeout_s, poll_s=0.05), f"state never matched: {seen[0]}"
    return seen[0]


def up(compose: Path, run_dir: Path, port: int, *extra):
    return dlo("up", "--compose", str(compose), "--run-dir", str(run_dir), "--connect", f"tcp/127.0.0.1:{port}",
               "--record-dir", str(run_dir / "rec"), *extra)


@pytest.mark.stack
def test_up_and_down_two_stacks_side_by_side(tmp_path):
    compose = write_compose(tmp_path / "c.yaml", f"""\
        worker:
          command: {json.dumps(SLEEPER)}
          depends_on: [router]
          stop_grace_period: 2s
          x-dlo: {{ready: none}}
        stubborn:
          command: {json.dumps(STUBBORN)}
          depends_on: [router]
          stop_grace_period: 0.5s
          x-dlo: {{ready: none}}
        """)
    stacks = [(tmp_path / f"run{i}", free_port()) for i in range(2)]
    try:
        for run_dir, port in stacks:
            r = up(compose, run_dir, port)
            assert r.returncode == 0, r.stderr
            assert f"tcp/127.0.0.1:{port}" in r.stdout and "running" in r.stdout
        states = [read_state(run_dir) for run_dir, _ in stacks]
        pids = [svc["pid"] for s in states for svc in s["services"].values()]
        assert len(set(pids)) == 6 and all(pid_alive(p) for p in pids)
        # the same port again: refused with a reason, nothing started
        again = up(compose, stacks[0][0], stacks[0][1])
        assert again.returncode == 1 and "already up" in again.stderr
        assert (stacks[0][0] / "logs" / "router.log").read_text().strip()
    finally:
        for run_dir, port in stacks:
            down = dlo("down", "--run-dir", str(run_dir), "--connect", f"tcp/127.0.0.1:{port}")
            assert down.returncode == 0, down.stderr
    for (run_dir, _), state in zip(stacks, states):
        final = read_state(run_dir)
        assert final["state"] == "stopped"
        assert final["services"]["stubborn"]["stop"] == "killed"  # ignored SIGTERM: SIGKILL after its grace
        assert final["services"]["worker"]["stop"] == "terminated"
    assert not any(pid_alive(p) for p in pids)


@pytest.mark.slow
def test_a_crashing_service_is_restarted_then_the_stack_stops(tmp_path):
    compose = write_compose(tmp_path / "c.yaml", f"""\
        flaky:
          command: {json.dumps(CRASHER)}
          depends_on: [router]
          x-dlo: {{ready: none, on_failure: restart, max_restarts: 2, restart_window_s: 60}}
        """)
    run_dir, port = tmp_path / "run", free_port()
    r = up(compose, run_dir, port)
    try:
        assert r.returncode == 0, r.stderr
        state = wait_state(run_dir, lambda s: s["state"] == "failed", 30)
        assert "flaky exited with code 3" in state["reason"] and "restarted 2 times" in state["reason"]
        final = wait_state(run_dir, lambda s: s["services"]["router"]["state"] == "stopped", 10)
        assert final["services"]["flaky"]["restarts"] == 2
        assert (run_dir / "logs" / "flaky.log").read_text().count("starting:") == 3
        assert wait_until(lambda: not pid_alive(final["supervisor_pid"]), 10, poll_s=0.05)  # it ends with its stack
    finally:
        dlo("down", "--run-dir", str(run_dir), "--connect", f"tcp/127.0.0.1:{port}")


@pytest.mark.slow
def test_a_service_whose_policy_is_stop_stops_the_stack(tmp_path):
    compose = write_compose(tmp_path / "c.yaml", f"""\
        worker:
          command: {json.dumps(SLEEPER)}
          depends_on: [router]
          x-dlo: {{ready: none}}
        fragile:
          command: {json.dumps(CRASHER)}
          depends_on: [router]
          x-dlo: {{ready: none, on_failure: stop}}
        """)
    run_dir, port = tmp_path / "run", free_port()
    r = up(compose, run_dir, port)
    try:
        assert r.returncode == 0, r.stderr
        state = wait_state(run_dir, lambda s: s["state"] == "failed" and s["services"]["worker"]["state"] == "stopped", 30)
        assert "fragile exited with code 3" in state["reason"]
        assert not pid_alive(state["services"]["worker"]["pid"])
    finally:
        dlo("down", "--run-dir", str(run_dir), "--connect", f"tcp/127.0.0.1:{port}")


def test_a_stack_that_cannot_start_says_why(tmp_path):
    compose = write_compose(tmp_path / "c.yaml", """\
        broken:
          command: ["dlo", "no-such-command"]
          depends_on: [router]
          x-dlo: {ready: alive, on_failure: stop}
        """)
    run_dir, port = tmp_path / "run", free_port()
    r = up(compose, run_dir, port)
    assert r.returncode == 1
    assert "broken exited with code 2 while starting" in r.stderr and "No such command" in r.stderr
    state = read_state(run_dir)
    assert state["state"] == "failed" and not pid_alive(state["services"]["router"]["pid"])


def test_dlo_seed_names_the_object_goals_make_draws_and_a_wrong_name_fails_before_anything_starts():
    import click

    from services.launcher.cli import object_name
    from services.robot_io.twin.catalogue import ood_dlo, random_dlo, resolve_dlo

    assert resolve_dlo("random-7") == [random_dlo(7)] and resolve_dlo("ood-3") == [ood_dlo(3)]
    assert resolve_dlo("random-7") == resolve_dlo("test", seed=7)   # --dlo random-7 is --dlo-seed 7
    assert object_name("test", 7) == "random-7" and object_name("train-3", None) == "train-3"
    with pytest.raises(click.BadParameter, match="random-N"):
        object_name("randon-7", None)
