"""Multi-host for real: the router, robot_io + estimator + controller, and an operator each in a network
namespace of their own (veth pairs on a bridge in the router's namespace; addresses exist only inside these
namespaces), over TLS with the credentials of a secure stack. The operator's goal is reached; a client in a
fourth namespace without credentials is refused."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import subprocess
import sys

import pytest

from conftest import DLO_COMMAND, ROOT, stop_process
from services.bus.config import role_config_file
from services.bus.credentials import make_credentials

SUBNET = "10.212.0"
ROUTER_IP = f"{SUBNET}.1"
PORT = 7447
NAMES = ("router", "robot", "operator", "stranger")


def netns_unavailable() -> str:
    """Why namespaces cannot be made here ('' when they can)."""
    if os.geteuid() != 0:
        return "network namespaces need root"
    if shutil.which("ip") is None:
        return "no `ip` command (iproute2)"
    probe = f"dlo-probe-{os.getpid()}"
    made = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True)
    if made.returncode != 0:
        return f"`ip netns add` fails here: {made.stderr.strip()}"
    subprocess.run(["ip", "netns", "del", probe], capture_output=True)
    return ""


UNAVAILABLE = netns_unavailable()
pytestmark = pytest.mark.skipif(bool(UNAVAILABLE), reason=UNAVAILABLE or "netns available")


def ip(*args: str, ns: str | None = None) -> None:
    cmd = ["ip", *(("-n", ns) if ns else ()), *args]
    done = subprocess.run(cmd, capture_output=True, text=True)
    assert done.returncode == 0, f"{' '.join(cmd)}: {done.stderr}"


@contextlib.contextmanager
def hosts():
    """One namespace per name; the router's holds a bridge at ROUTER_IP, each other one a veth into it.
    Yields name → (namespace, address)."""
    tag = f"{os.getpid() % 100000}"
    made: dict[str, tuple[str, str]] = {}
    try:
        for i, name in enumerate(NAMES):
            ns = f"dlo12-{tag}-{name}"
            ip("netns", "add", ns)
            made[name] = (ns, f"{SUBNET}.{1 if i == 0 else 10 + i}")
            ip("link", "set", "lo", "up", ns=ns)
        router_ns = made["router"][0]
        ip("link", "add", "br0", "type", "bridge", ns=router_ns)
        ip("addr", "add", f"{ROUTER_IP}/24", "dev", "br0", ns=router_ns)
        ip("link", "set", "br0", "up", ns=router_ns)
        for i, name in enumerate(NAMES[1:], start=1):
            ns, address = made[name]
            outer, inner = f"d{tag}h{i}", f"d{tag}c{i}"
            ip("link", "add", outer, "netns", router_ns, "type", "veth", "peer", "name", inner, "netns", ns)
            ip("link", "set", outer, "master", "br0", "up", ns=router_ns)
            ip("addr", "add", f"{address}/24", "dev", inner, ns=ns)
            ip("link", "set", inner, "up", ns=ns)
        yield made
    finally:
        for ns, _ in made.values():
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)


def in_ns(ns: str, *command: str, **kwargs) -> subprocess.Popen:
    """`COMMAND` (`python ...` or `dlo ...`) inside namespace `ns` (`ip netns exec` execs it: the pid is its own)."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    for k in ("DLO_CONNECT", "DLO_CREDENTIALS", "DLO_ROLE", "DLO_INSECURE"):
        env.pop(k, None)
    return subprocess.Popen(["ip", "netns", "exec", ns, *command], cwd=ROOT, env=env, **kwargs)


def run_in_ns(ns: str, *command: str, timeout_s: float) -> subprocess.CompletedProcess:
    proc = in_ns(ns, *command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        out, err = proc.communicate(timeout=timeout_s)
    finally:
        stop_process(proc)
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


WAIT_ALIVE = """
import sys, zenoh
from services.bus import Bus, BusConfig
with zenoh.open(BusConfig.from_file(sys.argv[1]).zenoh_config()) as s:
    bus = Bus(s, "sim")
    ok = all(bus.wait_alive(name, 60) for name in sys.argv[2:])
    bus.undeclare_all()
sys.exit(0 if ok else 1)
"""

TRY_OPEN = """
import json, sys, zenoh
for name, cfg in json.loads(sys.argv[1]).items():
    try:
        zenoh.open(zenoh.Config.from_json5(json.dumps(cfg))).close()
        print(name, "OPENED")
    except zenoh.ZError:
        print(name, "refused")
"""


@pytest.mark.stack
def test_an_operator_on_another_host_reaches_a_goal_and_a_stranger_is_refused(tmp_path, goal_2d_file):
    goals = goal_2d_file
    creds = tmp_path / "credentials"
    endpoint = f"tls/{ROUTER_IP}:{PORT}"
    make_credentials(creds, endpoint, [ROUTER_IP])
    file = lambda role: str(role_config_file(creds, role))  # noqa: E731
    logs = tmp_path / "logs"
    logs.mkdir()
    with hosts() as net, contextlib.ExitStack() as procs:
        def start(host: str, name: str, *args: str) -> None:
            with open(logs / f"{name}.log", "w") as out:
                proc = in_ns(net[host][0], *DLO_COMMAND, *args, stdout=out, stderr=subprocess.STDOUT)
            procs.callback(stop_process, proc)

        start("router", "router", "router", "--bus-config", file("router"))
        listening = run_in_ns(net["robot"][0], sys.executable, "-c",
                              "import sys; from services.processes import wait_for_port; "
                              f"wait_for_port({PORT}, 20, {ROUTER_IP!r})", timeout_s=30)
        assert listening.returncode == 0, listening.stderr + (logs / "router.log").read_text()
        start("robot", "estimator", "estimator", "--task", "2d", "--state-file", str(tmp_path / "estimator.npz"),
              "--bus-config", file("estimator"))
        start("robot", "robot_io", "robot-io", "--task", "2d", "--clock", "sim", "--bus-config", file("robot_io"))
        start("robot", "controller", "controller", "--task", "2d", "--clock", "sim", "--dlo", "test",
              "--bus-config", file("controller"))
        operator_ns = net["operator"][0]
        alive = run_in_ns(operator_ns, sys.executable, "-c", WAIT_ALIVE, file("viewer"), "robot_io", "estimator",
                          "controller", timeout_s=90)
        assert alive.returncode == 0, alive.stderr + "".join(p.read_text() for p in logs.iterdir())
        sent = run_in_ns(operator_ns, *DLO_COMMAND, "goal", "send", str(goals), "--goal-id", "remote-1",
                         "--timeout-s", "20", "--bus-config", file("operator"), timeout_s=60)
        assert sent.returncode == 0 and "accepted" in sent.stdout, sent.stdout + sent.stderr
        waited = run_in_ns(operator_ns, *DLO_COMMAND, "goal", "wait", "--goal-id", "remote-1", "--quiet",
                           "--timeout-s", "120", "--bus-config", file("operator"), timeout_s=150)
        assert waited.returncode == 0 and "succeeded" in waited.stdout, waited.stdout + waited.stderr

        viewer = json.loads(role_config_file(creds, "viewer").read_text())
        no_credentials = json.loads(json.dumps(viewer))
        del no_credentials["transport"]["auth"]
        plain = json.loads(json.dumps(no_credentials))
        del plain["transport"]["link"]["tls"]
        plain["connect"]["endpoints"] = [f"tcp/{ROUTER_IP}:{PORT}"]
        tried = run_in_ns(net["stranger"][0], sys.executable, "-c", TRY_OPEN,
                          json.dumps({"tls-no-credentials": no_credentials, "plain-tcp": plain, "viewer": viewer}),
                          timeout_s=60)
        assert tried.returncode == 0, tried.stderr
        assert tried.stdout.split() == ["tls-no-credentials", "refused", "plain-tcp", "refused", "viewer", "OPENED"]
