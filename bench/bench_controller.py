"""The control loop on wall clock, through the bus, with the twin: tick timing and reaction latency.

Processes: a router, `dlo robot-io --clock wall` (the twin, 10 Hz drift-free), `dlo estimator`,
`dlo controller --clock wall`, an echo server for the raw reference, and this observer. The controller
runs one goal (from `dlo goals make`) for the whole run (--stop-when budget), so every tick acts.

  tick period:   interval between consecutive velocity commands as they arrive here (p50, p99 and the
                 jitter |period - 100 ms|), and the controller's own tick_period_s
  latency:       newest robot state arriving here -> the command it produced arriving here; includes the
                 controller's Jacobian query to the estimator (one round trip) and two bus hops.
                 Target p99 <= 5 ms.
  raw reference: raw Zenoh get() to a raw queryable in another process with a reply of the Jacobian
                 reply's size, sampled at 20 Hz during the same run.

    .venv/bin/python bench/bench_controller.py [--ticks 600] [--strict]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import zenoh

from common import percentile, router, spawn, stop, verdict
from schemas import keys
from schemas.messages import ControllerStatus, VelocityCommand
from services.bus import Bus, BusConfig

RIG = "sim"
TARGET_P99_S = 0.005
RAW_KEY = "dlo/bench/raw/jacobian"


def serve_echo(endpoint: str, reply_bytes: int) -> None:
    """The raw reference server: a raw queryable answering `reply_bytes` bytes, until SIGTERM."""
    import signal

    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    payload = b"x" * reply_bytes
    with zenoh.open(BusConfig(connect=[endpoint]).zenoh_config()) as session:
        def on_query(query: zenoh.Query) -> None:
            with query:
                query.reply(RAW_KEY, payload)

        q = session.declare_queryable(RAW_KEY, on_query)
        token = session.liveliness().declare_token("dlo/bench/alive/echo")
        done.wait()
        token.undeclare()
        q.undeclare()


class Observer:
    """Arrival times (perf_counter, s) of states and commands, and the statuses, as seen by this process."""

    def __init__(self):
        self.lock = threading.Lock()
        self.states: list[float] = []
        self.commands: list[tuple[float, bytes]] = []
        self.statuses: list[bytes] = []

    def on_state(self, sample: zenoh.Sample) -> None:
        t = time.perf_counter()
        with self.lock:
            self.states.append(t)

    def on_command(self, sample: zenoh.Sample) -> None:
        t = time.perf_counter()
        with self.lock:
            self.commands.append((t, sample.payload.to_bytes()))

    def on_status(self, sample: zenoh.Sample) -> None:
        with self.lock:
            self.statuses.append(sample.payload.to_bytes())


def dlo(*args: str, endpoint: str, log: Path) -> subprocess.Popen:
    return spawn("-m", "services.cli", *args, "--connect", endpoint, stdout=open(log, "wb"), stderr=subprocess.STDOUT)


def run(ticks: int, work: Path, model: str | None) -> dict:
    goals = work / "goals.json"
    made = subprocess.run([sys.executable, "-m", "services.cli", "goals", "make", "--task", "2d", "--dlo", "test",
                           "--count", "1", "--seed", "3", "--out", str(goals)], capture_output=True, text=True)
    if made.returncode != 0:
        raise RuntimeError(f"dlo goals make failed:\n{made.stdout}{made.stderr}")
    budget_s = ticks / 10 + 10
    with router() as endpoint:
        procs = [
            dlo("robot-io", "--backend", "twin", "--task", "2d", "--clock", "wall", "--dlo", "test", endpoint=endpoint,
                log=work / "robot_io.log"),
            dlo("estimator", "--task", "2d", "--state-file", str(work / "estimator.npz"), "--no-resume",
                *(["--model", model] if model else []), endpoint=endpoint, log=work / "estimator.log"),
            dlo("controller", "--task", "2d", "--clock", "wall", "--dlo", "test", "--stop-when", "budget",
                endpoint=endpoint, log=work / "controller.log"),
            spawn(__file__, "--serve", endpoint, stdout=subprocess.DEVNULL),
        ]
        try:
            with zenoh.open(BusConfig(connect=[endpoint], rig=RIG).zenoh_config()) as session:
                bus = Bus(session, RIG)
                for name in ("robot_io", "estimator", "controller"):
                    if not bus.wait_alive(name, 60.0):
                        raise RuntimeError(f"{name} did not come up (see {work}/{name}.log)")
                obs = Observer()
                subs = [session.declare_subscriber(bus.key(keys.ROBOT_STATE), obs.on_state),
                        session.declare_subscriber(bus.key(keys.ROBOT_COMMAND), obs.on_command),
                        session.declare_subscriber(bus.key(keys.CONTROLLER_STATUS), obs.on_status)]
                sent = subprocess.run([sys.executable, "-m", "services.cli", "goal", "send", str(goals), "--goal-id",
                                       "bench", "--time-budget-s", str(budget_s), "--connect", endpoint],
                                      capture_output=True, text=True)
                if sent.returncode != 0:
                    raise RuntimeError(f"goal not accepted: {sent.stdout}{sent.stderr}")
                raw_rtt: list[float] = []
                stop_raw = threading.Event()
                reply_size = 1300  # a 2D JacobianReply of 8 targets is about this long

                def sample_raw():
                    while not stop_raw.wait(0.05):
                        t0 = time.perf_counter()
                        for r in session.get(RAW_KEY, timeout=1.0):
                            if r.ok is not None and len(r.ok.payload.to_bytes()) == reply_size:
                                raw_rtt.append(time.perf_counter() - t0)
                            break

                raw_thread = threading.Thread(target=sample_raw, daemon=True)
                deadline = time.monotonic() + budget_s + 30
                raw_thread.start()
                while time.monotonic() < deadline:
                    with obs.lock:
                        acting = sum(1 for _, p in obs.commands if b'"goal_id":"bench"' in p)
                    if acting >= ticks + 1:
                        break
                    time.sleep(0.2)
                stop_raw.set()
                raw_thread.join(2)
                for s in subs:
                    s.undeclare()
                bus.undeclare_all()
        finally:
            for p in reversed(procs):
                stop(p)
    return summarise(obs, raw_rtt, ticks)


def summarise(obs: Observer, raw_rtt: list[float], ticks: int) -> dict:
    commands = [(t, VelocityCommand.model_validate_json(p)) for t, p in obs.commands]
    acting = [(t, c) for t, c in commands if c.goal_id == "bench"]
    if len(acting) < ticks:
        raise RuntimeError(f"only {len(acting)} commands of the goal (wanted {ticks})")
    acting = acting[:ticks + 1]
    times = [t for t, _ in acting]
    periods = [b - a for a, b in zip(times, times[1:])]
    states = sorted(obs.states)
    latencies = []
    i = 0
    for t in times:
        while i + 1 < len(states) and states[i + 1] <= t:
            i += 1
        if states and states[i] <= t:
            latencies.append(t - states[i])
    statuses = [ControllerStatus.model_validate_json(p) for p in obs.statuses]
    own_period = [s.tick_period_s for s in statuses if s.goal_id == "bench" and s.tick_period_s is not None]
    own_latency = [s.tick_latency_s for s in statuses if s.goal_id == "bench" and s.tick_latency_s is not None]
    holding = sum(1 for s in statuses if s.phase == "holding")
    return {"ticks": len(periods), "periods": periods, "latencies": latencies, "raw": raw_rtt,
            "own_period": own_period, "own_latency": own_latency, "holding": holding,
            "nonzero": sum(1 for _, c in acting if any(v != 0 for v in c.r_dot))}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--ticks", type=int, default=600, help="control ticks to measure (10 per second)")
    parser.add_argument("--model", default=None, help="estimator checkpoint (default: the shipped model)")
    parser.add_argument("--strict", action="store_true", help="exit 1 when the target is missed")
    parser.add_argument("--serve", metavar="ENDPOINT", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.serve:
        serve_echo(args.serve, 1300)
        return 0
    with tempfile.TemporaryDirectory(prefix="bench-controller-") as tmp:
        r = run(args.ticks, Path(tmp), args.model)
    ms = lambda v: f"{v * 1000:8.2f}"  # noqa: E731
    jitter = [abs(p - 0.1) for p in r["periods"]]
    print("controller on wall clock with the twin, through the bus (router on loopback, peers; 2 shared cores: noisy)")
    print(f"{r['ticks']} ticks of one goal, {r['nonzero']} non-zero commands, {r['holding']} holding statuses")
    print(f"{'quantity':<44} {'p50 ms':>8} {'p99 ms':>8} {'max ms':>8}")
    rows = [("tick period (command arrivals here)", r["periods"]),
            ("tick jitter |period - 100 ms|", jitter),
            ("tick period (controller's own)", r["own_period"]),
            ("latency newest state -> command (here)", r["latencies"]),
            ("latency sample -> command (controller's own)", r["own_latency"]),
            ("raw Zenoh get() round trip, 1.3 kB reply", r["raw"])]
    for name, values in rows:
        if values:
            print(f"{name:<44} {ms(percentile(values, 50))} {ms(percentile(values, 99))} {ms(max(values))}")
    p99 = percentile(r["latencies"], 99)
    raw50, raw99 = percentile(r["raw"], 50), percentile(r["raw"], 99)
    met = p99 <= TARGET_P99_S
    print(f"latency p99 {p99 * 1000:.2f} ms, target <= {TARGET_P99_S * 1000:.0f} ms: {verdict(met)} "
          f"(ratio to target {p99 / TARGET_P99_S:.2f}); against the raw round trip: "
          f"p50 x{percentile(r['latencies'], 50) / raw50:.1f}, p99 x{p99 / raw99:.1f}")
    print(json.dumps({"latency_p50_ms": round(percentile(r["latencies"], 50) * 1000, 3), "latency_p99_ms": round(p99 * 1000, 3),
                      "period_p50_ms": round(percentile(r["periods"], 50) * 1000, 3),
                      "jitter_p50_ms": round(percentile(jitter, 50) * 1000, 3), "jitter_p99_ms": round(percentile(jitter, 99) * 1000, 3),
                      "raw_p50_ms": round(raw50 * 1000, 3), "raw_p99_ms": round(raw99 * 1000, 3)}))
    return 1 if args.strict and not met else 0


if __name__ == "__main__":
    sys.exit(main())
