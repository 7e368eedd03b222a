"""Run the services of a compose plan as local processes and keep them running.

Each service is started with subprocess (its own process group and session, so a terminal's Ctrl-C
reaches only the supervisor), logs to RUN_DIR/logs/<service>.log, and counts as started once it is
ready (the router's port accepts; a service's liveliness token exists). An unexpected exit is handled
by the service's policy: restarted (a bounded number of times), or the whole stack is stopped; a goal the
exit interrupted gets its outcome (services/launcher/faults.py). Stopping
goes in reverse start order: SIGTERM to the process group, SIGKILL after the grace period.
RUN_DIR/state.json tells `dlo down` (and people) what runs.

    python -m services.launcher.supervisor RUN_DIR      (what `dlo up` starts in the background)
"""

from __future__ import annotations

import json
import logging
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import zenoh
from pydantic import BaseModel, Field

from schemas.keys import CONTROLLER_STATUS, GOAL_OUTCOME, alive_key
from services.bus.config import BusConfig, ca_dir_of, role_config_file
from services.bus.typed import Bus, Latest
from services.launcher.compose import ServicePlan, load_plan
from services.realtime import LOOP_ROLES, keep_off_loop_cores
from services.launcher.faults import interrupted_outcome
from services.processes import DLO_COMMAND

log = logging.getLogger("dlo.launcher")
ROOT = Path(__file__).resolve().parents[2]


class StackPlan(BaseModel):
    """What `dlo up` asked for; written to RUN_DIR/plan.json for the supervisor."""

    compose: Path
    endpoint: str = Field(description="where the router listens and every service connects")
    rig: str = "sim"
    variables: dict[str, str] = Field(default_factory=dict, description="compose interpolation variables")
    run_dir: Path
    record_dir: Path


def host_port(endpoint: str) -> tuple[str, int]:
    """('127.0.0.1', 7447) from 'tcp/127.0.0.1:7447'."""
    address = endpoint.split("/", 1)[-1]
    host, _, port = address.rpartition(":")
    if not host or not port.isdigit():
        raise ValueError(f"not a tcp/HOST:PORT endpoint: {endpoint!r}")
    return host.strip("[]"), int(port)


def port_open(host: str, port: int) -> bool:
    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET) as s:
        s.settimeout(0.2)
        return s.connect_ex((host, port)) == 0


def local_command(command: list[str]) -> list[str]:
    """`dlo …` runs with this interpreter, so the venv is used whatever PATH says."""
    return [*DLO_COMMAND, *command[1:]] if command and command[0] == "dlo" else command


def write_json(path: Path, data: dict) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(data, indent=2, default=str))
    os.replace(tmp, path)


def read_state(run_dir: Path) -> dict | None:
    try:
        return json.loads((Path(run_dir) / "state.json").read_text())
    except (OSError, ValueError):
        return None


def pid_alive(pid: int | None) -> bool:
    if not pid:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:  # a zombie child of ours counts as gone
        return Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0] != "Z"
    except OSError:
        return True


def terminate_group(pid: int, grace_s: float, is_alive) -> str:
    """SIGTERM to the process group of `pid`, SIGKILL after `grace_s`: 'terminated', 'killed' or 'gone'."""
    try:
        os.killpg(pid, signal.SIGTERM)
    except ProcessLookupError:
        return "gone"
    deadline = time.monotonic() + grace_s
    while time.monotonic() < deadline:
        if not is_alive():
            return "terminated"
        time.sleep(0.05)
    try:
        os.killpg(pid, signal.SIGKILL)
    except ProcessLookupError:
        return "terminated"
    return "killed"


@dataclass
class Running:
    plan: ServicePlan
    log_path: Path
    process: subprocess.Popen | None = None
    state: str = "pending"
    restarts: list[float] = field(default_factory=list)
    exit_code: int | None = None
    stop_result: str = ""


class Supervisor:
    def __init__(self, plan: StackPlan, stop: threading.Event | None = None):
        self.plan = plan
        self.stop = stop or threading.Event()
        self.run_dir = Path(plan.run_dir)
        (self.run_dir / "logs").mkdir(parents=True, exist_ok=True)
        services = load_plan(plan.compose, plan.variables)
        self.services = [Running(s, self.run_dir / "logs" / f"{s.name}.log") for s in services]
        self.state, self.reason = "starting", ""
        self._session: zenoh.Session | None = None
        self._bus: Bus | None = None
        self._status: Latest | None = None  # the controller's, for the goal an exit interrupts

    # -- state file ------------------------------------------------------------------------------------------

    def save(self) -> None:
        write_json(self.run_dir / "state.json", {
            "state": self.state, "reason": self.reason, "supervisor_pid": os.getpid(),
            "endpoint": self.plan.endpoint, "rig": self.plan.rig, "record_dir": str(self.plan.record_dir),
            "run_dir": str(self.run_dir), "compose": str(self.plan.compose), "updated": time.strftime("%Y-%m-%dT%H:%M:%S"),
            "services": {r.plan.name: {"pid": r.process.pid if r.process else None, "state": r.state,
                                       "restarts": len(r.restarts), "exit_code": r.exit_code, "log": str(r.log_path),
                                       "command": r.plan.command, "stop": r.stop_result}
                         for r in self.services},
        })

    # -- one service -----------------------------------------------------------------------------------------

    def _command_and_env(self, r: Running) -> tuple[list[str], dict[str, str]]:
        """What runs and with which environment. In a secure stack DLO_CREDENTIALS names the service's own role
        folder, and the service runs where the other roles' folders and the CA are not there (isolation.py)."""
        env = {**os.environ, **r.plan.environment, "DLO_CONNECT": self.plan.endpoint, "DLO_RIG": self.plan.rig,
               "PYTHONUNBUFFERED": "1"}
        command = local_command(r.plan.command)
        credentials = self.plan.variables.get("DLO_CREDENTIALS")
        if not credentials:
            env.pop("DLO_CREDENTIALS", None)
            return command, env
        role = r.plan.environment.get("DLO_ROLE")
        own = Path(credentials) / role if role else None
        env["DLO_CREDENTIALS"] = str(own) if own else ""
        hide = [f"--hide={p}" for p in (credentials, ca_dir_of(Path(credentials)))]
        keep = [f"--keep={own}"] if own else []
        return [sys.executable, "-m", "services.launcher.isolation", *hide, *keep, "--", *command], env

    def _start(self, r: Running) -> None:
        command, env = self._command_and_env(r)
        with open(r.log_path, "ab") as out:
            out.write(f"\n--- {time.strftime('%H:%M:%S')} starting: {' '.join(r.plan.command)}\n".encode())
            out.flush()
            r.process = subprocess.Popen(command, stdin=subprocess.DEVNULL, stdout=out,
                                         stderr=subprocess.STDOUT, env=env, cwd=ROOT, start_new_session=True)
        if env.get("DLO_REALTIME") and r.plan.name not in LOOP_ROLES:
            keep_off_loop_cores(r.process.pid)
        r.state, r.exit_code = "starting", None
        self.save()
        log.info("%s: started (pid %d)", r.plan.name, r.process.pid)

    def _ready(self, r: Running) -> bool:
        kind = r.plan.supervision.ready
        if kind == "none":
            return True
        if kind == "port":
            return port_open(*host_port(self.plan.endpoint))
        if kind == "tcp":
            host, _, port = (r.plan.supervision.address or "").rpartition(":")
            return port_open(host.strip("[]"), int(port))
        replies = self._open_bus().session.liveliness().get(alive_key(r.plan.token, self.plan.rig), timeout=0.5)
        return any(reply.ok is not None for reply in replies)

    def _open_bus(self) -> Bus:
        """The supervisor's own session (it reconnects by itself after a router restart). In a secure stack it
        joins as the supervisor: it reads the controller's status and puts the outcome of a goal a fault ended."""
        if self._bus is None:
            credentials = self.plan.variables.get("DLO_CREDENTIALS")
            if credentials:
                cfg = BusConfig.from_file(role_config_file(Path(credentials), "supervisor"), connect=[self.plan.endpoint],
                                          rig=self.plan.rig)
            else:
                cfg = BusConfig(connect=[self.plan.endpoint], rig=self.plan.rig)
            self._session = zenoh.open(cfg.zenoh_config())
            self._bus = Bus(self._session, self.plan.rig)
            self._status = self._bus.latest(CONTROLLER_STATUS)
        return self._bus

    def _report_interrupted_goal(self, r: Running, code: int, restarting: bool) -> None:
        if self._status is None:
            return
        outcome = interrupted_outcome(r.plan.name, code, restarting, self._status.value)
        if outcome is not None:
            log.warning("goal %r: %s", outcome.goal_id, outcome.reason)
            self._bus.put(GOAL_OUTCOME, outcome)

    def _wait_ready(self, r: Running) -> str:
        """'' once ready, else why not (it exited, it took too long, or we are stopping)."""
        deadline = time.monotonic() + r.plan.supervision.ready_timeout_s
        while time.monotonic() < deadline:
            if self.stop.is_set():
                return "stopping"
            code = r.process.poll()
            if code is not None:
                r.exit_code = code
                return f"{r.plan.name} exited with code {code} while starting (see {r.log_path})"
            if self._ready(r):
                r.state = "running"
                self.save()
                log.info("%s: ready", r.plan.name)
                return ""
            time.sleep(0.1)
        return f"{r.plan.name} was not ready after {r.plan.supervision.ready_timeout_s:g} s (see {r.log_path})"

    def _stop_one(self, r: Running) -> None:
        p = r.process
        if p is None or p.poll() is not None:
            r.state = "stopped" if r.state != "failed" else r.state
            return
        r.state = "stopping"
        self.save()
        r.stop_result = terminate_group(p.pid, r.plan.stop_grace_s, lambda: p.poll() is None)
        p.wait()
        r.exit_code, r.state = p.returncode, "stopped"
        log.info("%s: %s (exit code %s)", r.plan.name, r.stop_result, p.returncode)
        self.save()

    # -- the stack -------------------------------------------------------------------------------------------

    def run(self) -> int:
        """Start everything, supervise until asked to stop or a failure stops the stack; 0 on a clean stop."""
        self.save()
        try:
            for r in self.services:
                self._start(r)
                why = self._wait_ready(r)
                if why:
                    self._fail(r, why)
                    break
            else:
                self.state = "running"
                self.save()
                log.info("stack running on %s", self.plan.endpoint)
                self._open_bus()
                self._supervise()
        finally:
            if self.state not in ("failed",):
                self.state = "stopping"
            self.save()
            if self._session is not None:
                self._bus.undeclare_all()
                self._session.close()
                self._session, self._bus, self._status = None, None, None
            for r in reversed(self.services):
                self._stop_one(r)
            if self.state != "failed":
                self.state = "stopped"
            self.save()
        return 1 if self.state == "failed" else 0

    def _fail(self, r: Running, why: str) -> None:
        r.state = "failed"
        self.state, self.reason = "failed", why
        log.error("stopping the stack: %s", why)
        self.save()

    def _supervise(self) -> None:
        while not self.stop.wait(0.1):
            for r in self.services:
                code = r.process.poll()
                if code is None:
                    continue
                r.exit_code = code
                policy = r.plan.supervision
                now = time.monotonic()
                r.restarts = [t for t in r.restarts if now - t < policy.restart_window_s]
                why = f"{r.plan.name} exited with code {code} (see {r.log_path})"
                restarting = policy.on_failure == "restart" and len(r.restarts) < policy.max_restarts
                self._report_interrupted_goal(r, code, restarting)
                if policy.on_failure != "restart":
                    self._fail(r, why)
                    return
                if not restarting:
                    self._fail(r, f"{why}; restarted {len(r.restarts)} times within {policy.restart_window_s:g} s")
                    return
                log.warning("%s; restarting", why)
                r.restarts.append(now)
                r.state = "restarting"
                self.save()
                time.sleep(0.5)
                self._start(r)
                why = self._wait_ready(r)
                if why and why != "stopping":
                    self._fail(r, why)
                    return


def main() -> int:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    run_dir = Path(sys.argv[1])
    plan = StackPlan.model_validate_json((run_dir / "plan.json").read_text())
    stop = threading.Event()
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: stop.set())
    return Supervisor(plan, stop).run()


if __name__ == "__main__":
    sys.exit(main())
