"""What TLS and the access-control list cost the control loop: state -> command latency, secure against plain.

Two stacks side by side in one run, under the same load: each a router, `dlo estimator` and `dlo controller
--clock wall`, every node a client of its router. One router is plain TCP; the other speaks TLS, checks each
client's password and enforces the roles' ACL (`dlo up --secure`'s credentials). This process plays robot_io
on both (robot_io role on the secure one): a state and its features at 10 Hz, the features held still so the
goal never ends, and it times each state's put to the arrival of the command the controller answers it with
(the controller's Jacobian query to the estimator included: three trips through the router). The two stacks
tick half a period apart, so neither loop waits for the other's CPU.

The stacks are made afresh each round (where the scheduler puts their processes differs from one start to
the next on a shared machine) and the latencies of all rounds are pooled.

Target: secure median <= 1.10 x plain median. Exits 1 when missed.

    .venv/bin/python bench/bench_secure.py [--ticks 300] [--rounds 3]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import zenoh

from common import DLO_COMMAND, free_port, percentile, spawn_dlo, stop, verdict, wait_for_port
from schemas import keys
from schemas.messages import EndEffectorState, FeaturePositions, GoalShape
from schemas.paper import CONTROL_PERIOD_S
from services.bus import Bus, BusConfig
from services.bus.config import role_config_file
from services.bus.credentials import make_credentials

RIG = "sim"
TARGET_RATIO = 1.10
ENDS = [[-0.25, 0.0, 0.0], [0.25, 0.0, 0.0]]
QUATS = [[0.0, 0.0, 0.0, 1.0]] * 2
FEATURES = [[-0.25 + 0.5 * (k + 1) / 9, 0.0] for k in range(8)]
LENGTH_M = 0.5
PING_RIG = "ping"
PINGS = 1000


class Plant:
    """robot_io for one stack: publishes at 10 Hz and times state put -> command arrival (perf_counter, s)."""

    def __init__(self, bus: Bus):
        self.bus = bus
        self.lock = threading.Lock()
        self.put_s: list[float] = []
        self.latencies: list[float] = []
        self.state_pub = bus.publisher(keys.ROBOT_STATE)
        self.features_pub = bus.publisher(keys.FEATURES_TWIN)
        bus.subscribe_raw(keys.ROBOT_COMMAND, self.on_command)
        self.answered = -1

    def tick(self, step: int) -> None:
        with self.lock:
            self.put_s.append(time.perf_counter())
        self.state_pub.put(EndEffectorState(task="2d", seq=step, step=step, ends_pos=ENDS, ends_quat=QUATS,
                                            r_dot_applied=[0.0] * 6))
        self.features_pub.put(FeaturePositions(source="twin", seq=step, step=step, positions=FEATURES))

    def on_command(self, sample: zenoh.Sample) -> None:
        t = time.perf_counter()
        if b'"goal_id":"bench"' not in sample.payload.to_bytes():
            return
        with self.lock:
            newest = len(self.put_s) - 1
            if newest > self.answered:  # the first command after a state answers it
                self.answered = newest
                self.latencies.append(t - self.put_s[newest])


class Echo:
    """A bare round trip through one router, beside the loop: robot_io puts a state on rig PING_RIG, a session
    of the controller's role puts it back as a command."""

    def __init__(self, out: zenoh.Session, echo: zenoh.Session):
        self.arrived = threading.Event()
        back = echo.declare_publisher(f"dlo/{PING_RIG}/robot/command")
        self.declared = [back,
                         echo.declare_subscriber(f"dlo/{PING_RIG}/robot/state", lambda s: back.put(s.payload.to_bytes())),
                         out.declare_subscriber(f"dlo/{PING_RIG}/robot/command", lambda s: self.arrived.set())]
        self.out = out.declare_publisher(f"dlo/{PING_RIG}/robot/state")
        deadline = time.monotonic() + 10
        while not (self.out.matching_status.matching and back.matching_status.matching):
            if time.monotonic() > deadline:
                raise RuntimeError("the echo never matched")
            time.sleep(0.01)

    def once(self, payload: bytes) -> float | None:
        """Seconds for one round trip, None when it did not come back within 1 s."""
        self.arrived.clear()
        t = time.perf_counter()
        self.out.put(payload)
        return time.perf_counter() - t if self.arrived.wait(1.0) else None


@contextlib.contextmanager
def stack(name: str, router_args: list[str], port: int, node: dict[str, list[str]], work: Path):
    """Router, estimator and controller; yields once all are alive."""
    procs = []
    log = lambda service: open(work / f"{name}-{service}.log", "wb")  # noqa: E731
    try:
        procs.append(spawn_dlo("router", *router_args, stdout=log("router"), stderr=subprocess.STDOUT))
        wait_for_port(port, timeout_s=15)
        procs.append(spawn_dlo("estimator", "--task", "2d", "--no-resume",
                               "--state-file", str(work / f"{name}-estimator.npz"), *node["estimator"],
                               stdout=log("estimator"), stderr=subprocess.STDOUT))
        procs.append(spawn_dlo("controller", "--task", "2d", "--clock", "wall",
                               "--dlo-length-m", str(LENGTH_M), "--stop-when", "budget", *node["controller"],
                               stdout=log("controller"), stderr=subprocess.STDOUT))
        yield
    finally:
        for p in reversed(procs):
            stop(p)


def run(ticks: int, work: Path) -> dict[str, list[float]]:
    """Latencies of each stack's loop ("plain", "secure") and of bare round trips beside it ("plain-rtt", ...), s."""
    plain_port, secure_port = free_port(), free_port()
    plain = f"tcp/127.0.0.1:{plain_port}"
    secure = f"tls/127.0.0.1:{secure_port}"
    creds = work / "credentials"
    make_credentials(creds, secure, ["127.0.0.1"])
    role = lambda r: ["--bus-config", str(role_config_file(creds, r))]  # noqa: E731
    client = ["--mode", "client", "--connect", plain]
    configs = {"plain": BusConfig(mode="client", connect=[plain], rig=RIG),
               "secure": BusConfig.from_file(role_config_file(creds, "robot_io"), rig=RIG)}
    echoes = {"plain": configs["plain"], "secure": BusConfig.from_file(role_config_file(creds, "controller"))}
    operators = {"plain": client, "secure": role("operator")}
    budget_s = ticks * CONTROL_PERIOD_S + 30
    goal = GoalShape(goal_id="bench", positions=[[x, y + 0.1] for x, y in FEATURES], time_budget_s=budget_s)
    (work / "goal.json").write_text(goal.model_dump_json())
    with contextlib.ExitStack() as es:
        es.enter_context(stack("plain", ["--listen", plain], plain_port,
                               {"estimator": client, "controller": client}, work))
        es.enter_context(stack("secure", ["--listen", secure, *role("router")], secure_port,
                               {"estimator": role("estimator"), "controller": role("controller")}, work))
        plants = {}
        for name, cfg in configs.items():
            session = es.enter_context(zenoh.open(cfg.zenoh_config()))
            bus = Bus(session, RIG)
            es.callback(bus.undeclare_all)
            for service in ("estimator", "controller"):
                if not bus.wait_alive(service, 60.0):
                    raise RuntimeError(f"{name}: {service} did not come up (see {work}/{name}-{service}.log)")
            plants[name] = Plant(bus)
        stop_ticks = threading.Event()

        def publish() -> None:
            """Each stack at 10 Hz, half a period apart: neither loop competes with the other for the CPU."""
            t0, k = time.monotonic(), 0
            order = list(plants.values())
            while not stop_ticks.wait(max(0.0, t0 + k * CONTROL_PERIOD_S / 2 - time.monotonic())):
                order[k % 2].tick(k // 2)
                k += 1

        ticker = threading.Thread(target=publish)
        ticker.start()
        es.callback(ticker.join)
        es.callback(stop_ticks.set)
        for name, args in operators.items():
            sent = subprocess.run([*DLO_COMMAND, "goal", "send", "--raw",
                                   (work / "goal.json").read_text(), "--timeout-s", "20", *args],
                                  capture_output=True, text=True)
            if sent.returncode != 0:
                raise RuntimeError(f"{name}: goal not accepted: {sent.stdout}{sent.stderr}")
        deadline = time.monotonic() + budget_s
        while time.monotonic() < deadline and min(len(p.latencies) for p in plants.values()) < ticks:
            time.sleep(0.2)
        pings = {name: Echo(plants[name].bus.session, es.enter_context(zenoh.open(cfg.zenoh_config())))
                 for name, cfg in echoes.items()}
        payload = b"x" * 600  # about a state message
        rtt: dict[str, list[float]] = {name: [] for name in pings}
        for _ in range(PINGS):  # interleaved: both see the same load
            for name, echo in pings.items():
                t = echo.once(payload)
                if t is not None:
                    rtt[name].append(t)
    return {**{name: p.latencies[:ticks] for name, p in plants.items()}, **{f"{k}-rtt": v for k, v in rtt.items()}}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--ticks", type=int, default=300, help="control ticks per stack and round (10 per second)")
    parser.add_argument("--rounds", type=int, default=3, help="rounds, each with freshly started stacks")
    args = parser.parse_args()
    r: dict[str, list[float]] = {"plain": [], "secure": [], "plain-rtt": [], "secure-rtt": []}
    for k in range(args.rounds):
        with tempfile.TemporaryDirectory(prefix="bench-secure-") as tmp:
            one = run(args.ticks, Path(tmp))
        print(f"round {k + 1}: median plain {percentile(one['plain'], 50) * 1000:.3f} ms, secure "
              f"{percentile(one['secure'], 50) * 1000:.3f} ms, ratio "
              f"{percentile(one['secure'], 50) / percentile(one['plain'], 50):.3f}", flush=True)
        for name, values in one.items():
            r[name] += values
    ms = lambda v: f"{v * 1000:8.3f}"  # noqa: E731
    print(f"state -> command latency over {args.rounds} rounds, two stacks side by side (routers on loopback, "
          "every node a client; 2 shared cores: noisy)")
    print(f"{'stack':<34} {'samples':>7} {'p50 ms':>8} {'p90 ms':>8} {'p99 ms':>8}")
    for name, label in (("plain", "plain TCP, no authentication"), ("secure", "TLS + passwords + ACL"),
                        ("plain-rtt", "bare round trip, plain"), ("secure-rtt", "bare round trip, secure")):
        v = r[name]
        print(f"{label:<34} {len(v):>7} {ms(percentile(v, 50))} {ms(percentile(v, 90))} {ms(percentile(v, 99))}")
    if min(len(r[k]) for k in ("plain", "secure")) < args.rounds * args.ticks // 2:
        print(f"too few ticks measured ({ {k: len(v) for k, v in r.items()} }): MISSES the target")
        return 1
    ratio = percentile(r["secure"], 50) / percentile(r["plain"], 50)
    met = ratio <= TARGET_RATIO
    print(f"median ratio secure / plain {ratio:.3f}, target <= {TARGET_RATIO:.2f}: {verdict(met)} "
          f"(ratio to target {ratio / TARGET_RATIO:.2f})")
    added_us = (percentile(r["secure-rtt"], 50) - percentile(r["plain-rtt"], 50)) * 1e6
    print(f"secured, a bare round trip (through the router and back) changes by {added_us:+.0f} us at the median")
    print(json.dumps({"plain_p50_ms": round(percentile(r["plain"], 50) * 1000, 3),
                      "secure_p50_ms": round(percentile(r["secure"], 50) * 1000, 3), "ratio_p50": round(ratio, 3),
                      "rtt_added_us": round(added_us, 1)}))
    return 0 if met else 1


if __name__ == "__main__":
    sys.exit(main())
