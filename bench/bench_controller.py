"""The control loop on wall clock, through the bus, with the twin: reaction latency and tick jitter, against a
raw Zenoh chain of the same shape measured in the same run.

Processes: a router, `dlo robot-io --clock wall` (the twin, 10 Hz drift-free), `dlo estimator`,
`dlo controller --clock wall` (one goal of `dlo goals make` for the whole run, --stop-when budget, so every
tick acts), the raw chain, and this observer. With --realtime (the default) the loop processes and the raw
chain's get the same real-time scheduling (services/realtime.py), as `dlo up --realtime` gives the stack.

  latency:   robot_io puts a state -> the controller puts the command computed from it (its state_seq), by
             the messages' stamp_ns (one host, one clock): the hop to the controller, Ĵ (pushed by the
             estimator as the state arrives, services/estimator/pusher.py; else queried), and its work. (The same measured on arrival at this observer is printed
             too; on 2 shared cores the observer often sees the state late, so it is not the figure of record.)
  jitter:    |interval between consecutive commands' stamps - 100 ms|.
  raw chain: the same hops with no work, in processes of their own: a raw robot publishes a payload of a
             state's size 50 ms after each real state (so the two chains interleave), a raw controller gets
             it, queries a raw estimator answering a reply of a Jacobian reply's size, and publishes a
             payload of a command's size.
  raw push chain: the shape with no query (the estimator takes each state and publishes Ĵ, the controller
             takes Ĵ and publishes its command), 25 ms after the raw chain's state: what a pushed Ĵ could reach.

  stages:    what each measured tick's stages took, as its ControllerStatus.stages says (the controller times
             them): prepare (checks, sample, score, request), Ĵ (the wait for the push of the tick's request,
             the estimator's own work, as its compute_ms says, done before; or the query, and within it that work
             and the rest: transport, scheduling, JSON), the law, the
             command's put; their sum against the tick's latency (state put -> command put, stamps): what is
             left is the state's hop to the controller, its wake-up and the pairing before the tick acts.

Targets (issue 27): latency p99 <= 2 ms, jitter p99 <= 1 ms; the ratio to the raw push chain (the floor of the
loop's design, Ĵ pushed) and to the raw query chain printed beside them. Exit 1 when
one is missed (each miss is printed as a MISSES line).

    .venv/bin/python bench/bench_controller.py [--ticks 600] [--no-realtime]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import zenoh

from common import DLO_COMMAND, percentile, router, spawn, spawn_dlo, stop, verdict
from schemas import keys
from schemas.messages import ControllerStatus, VelocityCommand
from services.bus import Bus, BusConfig
from services.realtime import Realtime, enter_realtime, keep_off_loop_cores

RIG = "sim"
TARGET_LATENCY_P99_S = 0.002
TARGET_JITTER_P99_S = 0.001
RAW = "dlo/bench/raw"
RAW_STATE, RAW_JACOBIAN, RAW_COMMAND = f"{RAW}/state", f"{RAW}/jacobian", f"{RAW}/command"
# the chain of a pushed Ĵ: the estimator takes the state and publishes Ĵ, the controller takes Ĵ and commands
PUSH_STATE, PUSH_JACOBIAN, PUSH_COMMAND = f"{RAW}/push/state", f"{RAW}/push/jacobian", f"{RAW}/push/command"
STATE_BYTES, REPLY_BYTES, COMMAND_BYTES = 700, 1300, 260  # a 2D EndEffectorState, JacobianReply, VelocityCommand


def raw_session(endpoint: str, realtime: bool, role: str):
    if realtime:
        enter_realtime(role, Realtime())
    return zenoh.open(BusConfig(connect=[endpoint]).zenoh_config())


def serve_raw(role: str, endpoint: str, realtime: bool) -> None:
    """One process of the raw chains, until SIGTERM. robot: a state-sized payload 50 ms after each real state,
    another 25 ms after it for the push chain; estimator: a queryable; controller: state -> query -> command,
    the handoff to the main thread as ours; push-estimator: state -> a reply-sized put; push-controller: that
    put -> command."""
    import queue
    import signal

    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    with raw_session(endpoint, realtime, {"robot": "robot_io"}.get(role, role)) as session:
        declared, workers = [], []
        if role == "estimator":
            payload = b"x" * REPLY_BYTES

            def on_query(query: zenoh.Query) -> None:
                with query:
                    query.reply(RAW_JACOBIAN, payload)

            declared.append(session.declare_queryable(RAW_JACOBIAN, on_query))
        elif role in ("push-estimator", "push-controller"):
            source, target = (PUSH_STATE, PUSH_JACOBIAN) if role == "push-estimator" else (PUSH_JACOBIAN, PUSH_COMMAND)
            pub = session.declare_publisher(target)
            size = REPLY_BYTES if role == "push-estimator" else COMMAND_BYTES
            payload = b"x" * size

            def forward(sample: zenoh.Sample, pub=pub, payload=payload) -> None:
                head = sample.payload.to_bytes()[:16]  # which state, and when it was put
                pub.put(head + time.time_ns().to_bytes(8, "little") + payload[24:])

            declared += [pub, session.declare_subscriber(source, forward)]
        elif role == "robot":
            pub, push_pub, payload = session.declare_publisher(RAW_STATE), session.declare_publisher(PUSH_STATE), b"x" * STATE_BYTES
            arrivals: queue.SimpleQueue = queue.SimpleQueue()
            declared += [pub, session.declare_subscriber(keys.ROBOT_STATE.on(RIG),
                                                          lambda _s: arrivals.put(time.monotonic()))]

            def publish_after_states():
                count = 0
                while not done.is_set():
                    try:
                        t = arrivals.get(timeout=0.5)
                    except queue.Empty:
                        continue
                    count += 1
                    for at_s, publisher in ((0.05, pub), (0.075, push_pub)):
                        time.sleep(max(0.0, t + at_s - time.monotonic()))
                        publisher.put(count.to_bytes(8, "little") + time.time_ns().to_bytes(8, "little") + payload[16:])

            workers.append(threading.Thread(target=publish_after_states))
        elif role == "controller":
            pub, payload = session.declare_publisher(RAW_COMMAND), b"x" * COMMAND_BYTES
            states: queue.SimpleQueue = queue.SimpleQueue()
            declared += [pub, session.declare_subscriber(RAW_STATE, lambda s: states.put(s.payload.to_bytes()))]

            def tick():
                while not done.is_set():
                    try:
                        state = states.get(timeout=0.5)
                    except queue.Empty:
                        continue
                    for reply in session.get(RAW_JACOBIAN, timeout=0.05, consolidation=zenoh.ConsolidationMode.NONE):
                        if reply.ok is not None:
                            # which state it answers and when that was put, as ours say, and when this is put
                            pub.put(state[:16] + time.time_ns().to_bytes(8, "little") + payload[24:])
                        break

            workers.append(threading.Thread(target=tick))
        for w in workers:
            w.start()
        token = session.liveliness().declare_token(f"dlo/bench/alive/raw-{role}")
        done.wait()
        for w in workers:  # each sees `done` within 0.5 s; none may use the session once it closes
            w.join()
        token.undeclare()
        for d in declared:
            d.undeclare()


class Observer:
    """Arrival times (perf_counter, s) with the payloads of states and commands, ours and the raw chain's,
    and the statuses."""

    def __init__(self):
        self.lock = threading.Lock()
        self.states: list[tuple[float, bytes]] = []
        self.commands: list[tuple[float, bytes]] = []
        self.raw_states: list[tuple[float, bytes]] = []
        self.raw_commands: list[tuple[float, bytes]] = []
        self.push_commands: list[tuple[float, bytes]] = []
        self.statuses: list[bytes] = []

    def on(self, name: str):
        target = getattr(self, name)

        def handler(sample: zenoh.Sample) -> None:
            t = time.perf_counter()
            with self.lock:
                target.append((t, sample.payload.to_bytes()))
        return handler

    def on_status(self, sample: zenoh.Sample) -> None:
        with self.lock:
            self.statuses.append(sample.payload.to_bytes())


def dlo(*args: str, endpoint: str, log: Path) -> subprocess.Popen:
    return spawn_dlo(*args, "--connect", endpoint, stdout=open(log, "wb"), stderr=subprocess.STDOUT)


def run(ticks: int, work: Path, model: str | None, realtime: bool) -> dict:
    goals = work / "goals.json"
    made = subprocess.run([*DLO_COMMAND, "goals", "make", "--task", "2d", "--dlo", "test", "--count", "1", "--seed",
                           "3", "--out", str(goals)], capture_output=True, text=True)
    if made.returncode != 0:
        raise RuntimeError(f"dlo goals make failed:\n{made.stdout}{made.stderr}")
    budget_s = ticks / 10 + 10
    rt = ["--realtime"] if realtime else []
    with router() as endpoint:
        procs = [
            dlo("robot-io", "--backend", "twin", "--task", "2d", "--clock", "wall", "--dlo", "test", *rt,
                endpoint=endpoint, log=work / "robot_io.log"),
            dlo("estimator", "--task", "2d", "--state-file", str(work / "estimator.npz"), "--no-resume", *rt,
                *(["--model", model] if model else []), endpoint=endpoint, log=work / "estimator.log"),
            dlo("controller", "--task", "2d", "--clock", "wall", "--dlo", "test", "--stop-when", "budget", *rt,
                endpoint=endpoint, log=work / "controller.log"),
            *[spawn(__file__, "--serve", role, endpoint, *rt, stdout=subprocess.DEVNULL)
              for role in ("estimator", "controller", "push-estimator", "push-controller", "robot")],
        ]
        try:
            with zenoh.open(BusConfig(connect=[endpoint], rig=RIG).zenoh_config()) as session:
                bus = Bus(session, RIG)
                for name in ("robot_io", "estimator", "controller"):
                    if not bus.wait_alive(name, 60.0):
                        raise RuntimeError(f"{name} did not come up (see {work}/{name}.log)")
                obs = Observer()
                subs = [session.declare_subscriber(bus.key(keys.ROBOT_STATE), obs.on("states")),
                        session.declare_subscriber(bus.key(keys.ROBOT_COMMAND), obs.on("commands")),
                        session.declare_subscriber(bus.key(keys.CONTROLLER_STATUS), obs.on_status),
                        session.declare_subscriber(RAW_STATE, obs.on("raw_states")),
                        session.declare_subscriber(RAW_COMMAND, obs.on("raw_commands")),
                        session.declare_subscriber(PUSH_COMMAND, obs.on("push_commands"))]
                sent = subprocess.run([*DLO_COMMAND, "goal", "send", str(goals), "--goal-id", "bench",
                                       "--time-budget-s", str(budget_s), "--connect", endpoint],
                                      capture_output=True, text=True)
                if sent.returncode != 0:
                    raise RuntimeError(f"goal not accepted: {sent.stdout}{sent.stderr}")
                deadline = time.monotonic() + budget_s + 30
                while time.monotonic() < deadline:
                    with obs.lock:
                        acting = sum(1 for _, p in obs.commands if b'"goal_id":"bench"' in p)
                    if acting >= ticks + 1:
                        break
                    time.sleep(0.2)
                for s in subs:
                    s.undeclare()
                bus.undeclare_all()
        finally:
            for p in reversed(procs):
                stop(p)
    return summarise(obs, ticks)


def reaction_latencies(states: dict[int, float], commands: list[tuple[float, int]]) -> list[float]:
    """For each command (arrival, seq of the state it was computed from), the time since that state arrived, s
    (an observer on 2 shared cores sees a state late as often as not: the figures of record are the stamps)."""
    return [t - states[seq] for t, seq in commands if seq in states]


def jitter(times: list[float], period_s: float = 0.1) -> list[float]:
    return [abs(b - a - period_s) for a, b in zip(times, times[1:])]


STAGES = (("prepare_ms", "prepare: checks, sample, score, request"),
          ("query_ms", "Ĵ: the wait for its push, or the query"),
          ("pushed_wait_ms", "  pushed: the wait for the push"),
          ("queried_ms", "  queried: request put -> reply decoded"),
          ("estimator_ms", "  the estimator's own work (its compute_ms)"),
          ("transport_ms", "  queried: the rest (transport, scheduling, JSON)"),
          ("law_ms", "law: GoalRun.decide"),
          ("publish_ms", "publish: VelocityCommand built and put"),
          ("sum_ms", "sum of the stages"),
          ("tick_latency_ms", "sample arrival -> command (tick_latency_s)"),
          ("latency_ms", "state put -> command put (stamps)"),
          ("outside_ms", "state put -> command put, less the stages"))


def stage_table(statuses: list[ControllerStatus], acting: list[VelocityCommand], stamps: dict[int, int]) -> dict:
    """Per stage (STAGES), its times over the ticks of the commands `acting` (ms), from the statuses of those
    ticks (their inputs.command_seq) that carry stages; `stamps`: each state's stamp_ns by seq."""
    by_command = {s.inputs.command_seq: s for s in statuses
                  if s.inputs is not None and s.inputs.command_seq is not None and s.stages is not None}
    table: dict[str, list[float]] = {name: [] for name, _ in STAGES}
    for c in acting:
        status = by_command.get(c.seq)
        if status is None:
            continue
        st = status.stages
        timed = [st.prepare_ms, st.query_ms, st.law_ms, st.publish_ms]
        if any(v is None for v in timed):
            continue
        total = sum(timed)
        row = {"prepare_ms": st.prepare_ms, "query_ms": st.query_ms, "law_ms": st.law_ms,
               "publish_ms": st.publish_ms, "sum_ms": total}
        pushed = status.inputs.jacobian == "pushed"
        row["pushed_wait_ms" if pushed else "queried_ms"] = st.query_ms
        if st.estimator_ms is not None:  # pushed: the estimator worked before the tick waited
            row["estimator_ms"] = st.estimator_ms
            if not pushed:
                row["transport_ms"] = st.query_ms - st.estimator_ms
        if status.tick_latency_s is not None:
            row["tick_latency_ms"] = status.tick_latency_s * 1000
        if c.state_seq in stamps:
            row["latency_ms"] = (c.stamp_ns - stamps[c.state_seq]) / 1e6
            row["outside_ms"] = row["latency_ms"] - total
        for name, value in row.items():
            table[name].append(value)
    return table


def summarise(obs: Observer, ticks: int) -> dict:
    commands = [(t, VelocityCommand.model_validate_json(p)) for t, p in obs.commands]
    acting = [(t, c) for t, c in commands if c.goal_id == "bench" and c.state_seq is not None][:ticks + 1]
    if len(acting) < ticks:
        raise RuntimeError(f"only {len(acting)} commands of the goal (wanted {ticks})")
    times = [t for t, _ in acting]
    decoded = [json.loads(p) for _, p in obs.states]
    states = {d["seq"]: t for d, (t, _) in zip(decoded, obs.states)}
    stamps = {d["seq"]: d["stamp_ns"] for d in decoded}
    def put_times(arrivals):  # (state put, command put) ns of each raw command while our goal ran
        return [(int.from_bytes(p[8:16], "little"), int.from_bytes(p[16:24], "little"))
                for t, p in arrivals if times[0] <= t <= times[-1]]

    raw_put, push_put = put_times(obs.raw_commands), put_times(obs.push_commands)
    statuses = [ControllerStatus.model_validate_json(p) for p in obs.statuses]
    mine = [s for s in statuses if s.goal_id == "bench"]
    return {"ticks": len(times) - 1,
            "latency": [(c.stamp_ns - stamps[c.state_seq]) * 1e-9 for _, c in acting if c.state_seq in stamps],
            "jitter": jitter([c.stamp_ns * 1e-9 for _, c in acting]),
            "here": reaction_latencies(states, [(t, c.state_seq) for t, c in acting]), "here_jitter": jitter(times),
            "raw_latency": [(c - s) * 1e-9 for s, c in raw_put], "raw_jitter": jitter([c * 1e-9 for _, c in raw_put]),
            "push_latency": [(c - s) * 1e-9 for s, c in push_put],
            "own_latency": [s.tick_latency_s for s in mine if s.tick_latency_s is not None],
            "holding": [s.reason for s in mine if s.phase == "holding"],
            "pushed": sum(1 for s in mine if s.inputs is not None and s.inputs.jacobian == "pushed"),
            "queried": sum(1 for s in mine if s.inputs is not None and s.inputs.jacobian == "queried"),
            "stages": stage_table(mine, [c for _, c in acting], stamps),
            "nonzero": sum(1 for _, c in acting[:ticks + 1] if any(v != 0 for v in c.r_dot))}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--ticks", type=int, default=600, help="control ticks to measure (10 per second)")
    parser.add_argument("--model", default=None, help="estimator checkpoint (default: the shipped model)")
    parser.add_argument("--realtime", action=argparse.BooleanOptionalAction, default=True,
                        help="run the loop processes and the raw chain with --realtime (default: yes)")
    parser.add_argument("--serve", nargs=2, metavar=("ROLE", "ENDPOINT"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.serve:
        serve_raw(args.serve[0], args.serve[1], args.realtime)
        return 0
    if args.realtime:  # this observer is outside the loop, as the recorder is under `dlo up --realtime`
        keep_off_loop_cores(os.getpid())
    with tempfile.TemporaryDirectory(prefix="bench-controller-") as tmp:
        r = run(args.ticks, Path(tmp), args.model, args.realtime)
    ms = lambda v: f"{v * 1000:8.2f}"  # noqa: E731
    print(f"controller on wall clock with the twin, through the bus (router on loopback, peers; "
          f"{'--realtime' if args.realtime else 'normal scheduling'}; {os.cpu_count()} cores)")
    print(f"{r['ticks']} ticks of one goal, {r['nonzero']} non-zero commands, {len(r['holding'])} holding ticks"
          + (f" (first: {r['holding'][0]})" if r["holding"] else "")
          + f"; Ĵ pushed on {r['pushed']} ticks, queried on {r['queried']}")
    print(f"{'quantity':<46} {'p50 ms':>8} {'p99 ms':>8} {'max ms':>8}")
    rows = [("latency state put -> command put", r["latency"]),
            ("tick jitter |command period - 100 ms|", r["jitter"]),
            ("raw chain latency state put -> command put", r["raw_latency"]),
            ("raw chain jitter", r["raw_jitter"]),
            ("raw push chain (Ĵ pushed, no query) latency", r["push_latency"]),
            ("latency state -> command as they arrive here", r["here"]),
            ("jitter of the commands as they arrive here", r["here_jitter"]),
            ("latency sample -> command (controller's own)", r["own_latency"])]
    for name, values in rows:
        if values:
            print(f"{name:<46} {ms(percentile(values, 50))} {ms(percentile(values, 99))} {ms(max(values))}")
    stages = r["stages"]
    timed = len(stages["sum_ms"])
    untimed = r["ticks"] + 1 - timed
    print(f"\nstages of the ticks of {timed} of those {r['ticks'] + 1} commands, as their ControllerStatus.stages say"
          + (f" (the other {untimed}: no stages in their status, or it was not seen)" if untimed else ""))
    if timed:
        print(f"{'stage':<46} {'p50 ms':>8} {'p99 ms':>8} {'max ms':>8}")
        for name, text in STAGES:
            values = stages[name]
            if values:
                print(f"{text:<46} {percentile(values, 50):8.2f} {percentile(values, 99):8.2f} {max(values):8.2f}")
        print("(percentiles of each row over the ticks: the rows' p50s need not add up)\n")
    lat99, jit99, raw99, push99 = (percentile(r[k], 99) for k in ("latency", "jitter", "raw_latency", "push_latency"))
    checks = [(f"latency p99 {lat99 * 1000:.2f} ms, target <= {TARGET_LATENCY_P99_S * 1000:g} ms",
               lat99 <= TARGET_LATENCY_P99_S, lat99 / TARGET_LATENCY_P99_S),
              (f"tick jitter p99 {jit99 * 1000:.2f} ms, target <= {TARGET_JITTER_P99_S * 1000:g} ms",
               jit99 <= TARGET_JITTER_P99_S, jit99 / TARGET_JITTER_P99_S),
              ]
    for text, met, ratio in checks:
        print(f"{text}: {verdict(met)} (ratio to target {ratio:.2f})")
    print(f"latency p99 against the floor, the raw push chain's ({push99 * 1000:.2f} ms): x{lat99 / push99:.2f}; "
          f"against the raw query chain's ({raw99 * 1000:.2f} ms): x{lat99 / raw99:.2f}")
    print(json.dumps({"latency_p50_ms": round(percentile(r["latency"], 50) * 1000, 3), "latency_p99_ms": round(lat99 * 1000, 3),
                      "jitter_p50_ms": round(percentile(r["jitter"], 50) * 1000, 3), "jitter_p99_ms": round(jit99 * 1000, 3),
                      "raw_latency_p50_ms": round(percentile(r["raw_latency"], 50) * 1000, 3),
                      "raw_latency_p99_ms": round(raw99 * 1000, 3),
                      "push_latency_p50_ms": round(percentile(r["push_latency"], 50) * 1000, 3),
                      "push_latency_p99_ms": round(push99 * 1000, 3), "holding_ticks": len(r["holding"]),
                      "pushed_ticks": r["pushed"], "queried_ticks": r["queried"],
                      "stages_p50_ms": {k: round(percentile(v, 50), 3) for k, v in stages.items() if v},
                      "stages_p99_ms": {k: round(percentile(v, 99), 3) for k, v in stages.items() if v},
                      "realtime": args.realtime}))
    return 0 if all(met for _, met, _ in checks) else 1


if __name__ == "__main__":
    sys.exit(main())
