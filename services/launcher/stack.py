"""Bring a stack up in the background and take it down again: what `dlo up`, `dlo down` and `dlo demo` share."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from services.launcher.supervisor import (ROOT, StackPlan, host_port, pid_alive, port_open, read_state,
                                          terminate_group, write_json)


class StackError(RuntimeError):
    """Why a stack could not be brought up (for the operator)."""


def default_run_dir(endpoint: str, rig: str) -> Path:
    """Where a stack on `endpoint` keeps its state and logs: one folder per endpoint, so stacks can coexist."""
    host, port = host_port(endpoint)
    base = Path(os.environ.get("XDG_STATE_HOME") or Path.home() / ".local" / "state") / "dlo"
    return base / f"{rig}-{host}-{port}"


def features_variables(features: str = "twin", cameras: int = 1) -> dict[str, str]:
    """What deploy/compose.yaml needs for the controller to follow vision (profile "vision", camera frames
    from robot_io, `cameras` of them fused by `dlo vision`) or the twin's ground truth: `profiles` and the
    DLO_ variables, for make_plan; StackError for a combination that cannot run."""
    if features not in ("twin", "vision"):
        raise StackError(f"features come from the twin or vision, not {features!r}")
    if cameras != 1 and features != "vision":
        raise StackError("--cameras is for --features vision")
    if features == "vision":
        return {"profiles": "vision", "features": "vision", "camera_flag": "--camera", "cameras": str(cameras)}
    return {"profiles": "", "features": "twin", "camera_flag": "--no-camera", "cameras": "1"}


def robot_variables(robot: str, task: str, clock: str) -> dict[str, str]:
    """What deploy/compose.yaml needs for the robot: the twin, or `dlo ur-sim` stand-ins (one per end the task
    drives, at DLO_UR_SIM_HOST_0/_1 or 127.0.0.2/.3) with the UR5 backend on them; StackError if it cannot run."""
    if robot == "twin":
        return {"profiles": "", "backend": "twin"}
    if robot != "ur-sim":
        raise StackError(f"the robot is the twin or ur-sim, not {robot!r}")
    if clock != "wall":
        raise StackError("--robot ur-sim runs on wall time, as a real arm does: drop --clock sim")
    from schemas.tasks import task_spec
    from services.robot_io.ur5.frames import moving_ends
    from services.robot_io.ur5.stand_in_rig import STAND_IN_HOSTS

    hosts = [os.environ.get(f"DLO_UR_SIM_HOST_{i}") or STAND_IN_HOSTS[i] for i in range(2)]
    arms = len(moving_ends(task_spec(task)))
    return {"profiles": ",".join(["ur-sim", "ur-sim-2"][:arms]), "backend": "ur5", "ur_sim": ",".join(hosts[:arms]),
            "ur_sim_host_0": hosts[0], "ur_sim_host_1": hosts[1]}


def security_variables(endpoint: str, run_dir: Path, secure: bool, insecure: bool,
                       mtls: bool = False) -> dict[str, str]:
    """What deploy/compose.yaml needs for a secure stack (DLO_CREDENTIALS, made on first use under
    RUN_DIR/credentials; `mtls`: with client certificates) or for a router allowed off loopback unsecured
    (DLO_INSECURE); StackError when the endpoint cannot be secured."""
    if mtls and not secure:
        raise StackError("--mtls is a kind of --secure stack: give both")
    if not secure:
        return {"insecure": "1"} if insecure else {}
    if insecure:
        raise StackError("--secure and --insecure exclude each other")
    if not endpoint.startswith("tls/"):
        raise StackError(f"--secure needs a TLS endpoint: --connect tls/HOST:PORT (not {endpoint})")
    from services.bus.credentials import ensure_credentials  # cryptography: only secure stacks import it

    host, _ = host_port(endpoint)
    credentials = Path(run_dir).resolve() / "credentials"
    try:
        ensure_credentials(credentials, endpoint, sorted({host, "localhost", "127.0.0.1"}), mtls)
    except ValueError as e:
        raise StackError(str(e)) from None
    return {"credentials": str(credentials)}


def make_plan(compose: Path, endpoint: str, rig: str, run_dir: Path, record_dir: Path, profiles: str = "",
              **variables: str) -> StackPlan:
    """The plan of a stack; `variables` (task, clock, dlo, …) become DLO_<NAME> for the compose file, and
    `profiles` (comma-separated) are enabled together with those of COMPOSE_PROFILES, as Docker Compose does."""
    env = {k: v for k, v in os.environ.items() if k.startswith("DLO_")}
    env.update({f"DLO_{k.upper()}": str(v) for k, v in variables.items() if v is not None})
    env.update(DLO_CONNECT=endpoint, DLO_LISTEN=endpoint, DLO_RIG=rig, DLO_RECORD_DIR=str(record_dir.resolve()),
               DLO_RUN_DIR=str(run_dir.resolve()))
    active = ",".join(p for p in (os.environ.get("COMPOSE_PROFILES", ""), profiles) if p)
    if active:
        env["COMPOSE_PROFILES"] = active
    return StackPlan(compose=compose.resolve(), endpoint=endpoint, rig=rig, variables=env, run_dir=run_dir.resolve(),
                     record_dir=record_dir.resolve())


def check_free(plan: StackPlan) -> None:
    state = read_state(plan.run_dir)
    if state and pid_alive(state.get("supervisor_pid")):
        raise StackError(f"a stack is already up on {plan.endpoint} (state in {plan.run_dir}): run `dlo down` first")
    host, port = host_port(plan.endpoint)
    if port_open(host, port):
        raise StackError(f"something already listens on {plan.endpoint}: stop it, or choose another endpoint "
                         f"with --connect tcp/{host}:PORT (or DLO_CONNECT)")


def start_detached(plan: StackPlan, timeout_s: float = 120.0) -> dict:
    """Start the supervisor in the background and wait until the stack runs; the state, or StackError."""
    check_free(plan)
    run_dir = Path(plan.run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "state.json").unlink(missing_ok=True)
    write_json(run_dir / "plan.json", plan.model_dump(mode="json"))
    with open(run_dir / "supervisor.log", "ab") as out:
        proc = subprocess.Popen([sys.executable, "-m", "services.launcher.supervisor", str(run_dir)],
                                stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT, cwd=ROOT,
                                env={**os.environ, "PYTHONUNBUFFERED": "1"}, start_new_session=True)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        state = read_state(run_dir)
        if state and state.get("supervisor_pid") == proc.pid and state["state"] in ("running", "failed", "stopped"):
            if state["state"] != "running":
                proc.wait(30)
                raise StackError(f"the stack did not come up: {state.get('reason') or state['state']}\n"
                                 + failing_log_tail(state))
            return state
        if proc.poll() is not None:
            raise StackError(f"the supervisor exited with code {proc.returncode} (see {run_dir / 'supervisor.log'})")
        time.sleep(0.1)
    stop_stack(run_dir)
    raise StackError(f"the stack was not up after {timeout_s:g} s (see {run_dir / 'logs'})")


def failing_log_tail(state: dict, lines: int = 15) -> str:
    for name, svc in state.get("services", {}).items():
        if svc.get("state") == "failed":
            try:
                tail = Path(svc["log"]).read_text(errors="replace").splitlines()[-lines:]
            except OSError:
                return ""
            return f"last lines of {svc['log']}:\n" + "\n".join("  " + t for t in tail)
    return ""


def _ours(pid: int) -> bool:
    """Guard against a recycled pid: only processes started from this package are signalled."""
    try:
        cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ")
    except OSError:
        return False
    return b"services." in cmdline or b"dlo" in cmdline


def stop_stack(run_dir: Path, timeout_s: float = 60.0) -> list[str]:
    """Stop the stack of `run_dir`: its supervisor stops the services (SIGTERM, then SIGKILL); if the
    supervisor is gone, the services left are stopped here. Lines saying what happened."""
    state = read_state(run_dir)
    if state is None:
        return [f"no stack state in {run_dir}: nothing to stop"]
    said = []
    sup = state.get("supervisor_pid")
    if pid_alive(sup) and _ours(sup):
        os.kill(sup, signal.SIGTERM)
        deadline = time.monotonic() + timeout_s
        while pid_alive(sup) and time.monotonic() < deadline:
            time.sleep(0.05)
        if pid_alive(sup):
            os.kill(sup, signal.SIGKILL)
            said.append(f"the supervisor (pid {sup}) did not stop in {timeout_s:g} s: killed")
    state = read_state(run_dir) or state
    for name, svc in reversed(list(state.get("services", {}).items())):
        pid = svc.get("pid")
        if pid_alive(pid) and _ours(pid):
            result = terminate_group(pid, 5.0, lambda p=pid: pid_alive(p))
            said.append(f"{name} (pid {pid}) was still running: {result}")
        else:
            code = svc.get("exit_code")
            said.append(f"{name}: {svc.get('stop') or svc.get('state')}" + (f" (exit code {code})" if code is not None else ""))
    return said
