"""A viewer that stops reading costs the control loop nothing: the same goal with and without one, side by side.

Each round runs `dlo up --secure` (2D twin, wall clock) twice, the second time with a viewer (the viewer role,
a raw Zenoh session) subscribed to dlo/** whose callback sleeps for an hour at its first sample, so its socket is
never read again. Camera-sized frames (400 kB at 10 Hz, on camera/frame as robot_io) run in both, so what the
router keeps for the sleeping viewer fills its queues within seconds, as a camera would. A watcher (viewer role
too, quick) times the arrival of every command computed from a state (the loop's ticks), and sees the robot's
states. The goal is the one `dlo demo` draws (`dlo goals make --seed 2`), sent and waited for with the
operator's credentials. The conditions alternate round by round, so both see the same load.

Targets, with the sleeping viewer: the goal is reached; the robot never holds for want of a command (no state
of the goal without a command applied); the p99 jitter of the command period (|arrival interval - 0.1 s|) is
within 1 ms of the run without it. Exits 1 when missed.

    .venv/bin/python bench/bench_viewer.py [--rounds 2]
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

from common import DLO_COMMAND, ROOT, free_port, percentile, verdict
from schemas.paper import CONTROL_PERIOD_S
from services.bus.config import role_config_file

TARGET_JITTER_S = 0.001
FRAME_BYTES = 400_000


def dlo(*args: str, timeout_s: float = 180) -> subprocess.CompletedProcess:
    return subprocess.run([*DLO_COMMAND, *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout_s)


class Watcher:
    """Arrival times of the goal's commands (perf_counter, s) and the robot's states while it runs."""

    def __init__(self, session: zenoh.Session, goal_id: str):
        self.goal = f'"goal_id":"{goal_id}"'.encode()
        self.lock = threading.Lock()
        self.arrivals: list[float] = []
        self.stamps_ns: list[int] = []
        self.states: list[dict] = []
        session.declare_subscriber("dlo/sim/robot/command", self._command)
        session.declare_subscriber("dlo/sim/robot/state", self._state)

    def _command(self, sample: zenoh.Sample) -> None:
        t = time.perf_counter()
        data = sample.payload.to_bytes()
        command = json.loads(data) if self.goal in data else {}
        if command.get("state_seq") is not None:  # a tick's, not a stop
            with self.lock:
                self.arrivals.append(t)
                self.stamps_ns.append(command["stamp_ns"])

    def _state(self, sample: zenoh.Sample) -> None:
        with self.lock:
            self.states.append(json.loads(sample.payload.to_bytes()))


def frames(session: zenoh.Session, stop: threading.Event) -> None:
    """Camera-sized frames at 10 Hz until `stop`, dropped under congestion as robot_io's camera frames are."""
    pub = session.declare_publisher("dlo/sim/camera/frame", congestion_control=zenoh.CongestionControl.DROP)
    junk = b"x" * FRAME_BYTES
    while not stop.wait(CONTROL_PERIOD_S):
        pub.put(junk)
    pub.undeclare()


def one_goal(work: Path, goals: Path, goal_id: str, sleeping_viewer: bool) -> dict:
    endpoint = f"tls/127.0.0.1:{free_port()}"
    run_dir = work / goal_id
    common = ("--connect", endpoint, "--run-dir", str(run_dir))
    up = dlo("up", "--secure", "--task", "2d", "--clock", "wall", "--record-dir", str(run_dir / "rec"), *common)
    if up.returncode != 0:
        raise RuntimeError(f"dlo up failed: {up.stdout}{up.stderr}")
    creds = run_dir / "credentials"
    config = lambda role: zenoh.Config.from_file(str(role_config_file(creds, role)))  # noqa: E731
    operator = ("--bus-config", str(role_config_file(creds, "operator")))
    awake = threading.Event()
    slept = []
    try:
        with zenoh.open(config("viewer")) as watching, zenoh.open(config("viewer")) as viewer, \
                zenoh.open(config("robot_io")) as camera:
            watcher = Watcher(watching, goal_id)
            framing = threading.Thread(target=frames, args=(camera, awake))
            framing.start()
            if sleeping_viewer:
                def sleep_an_hour(_sample) -> None:  # never returns while the goal runs: its socket is not read
                    slept.append(time.monotonic())
                    awake.wait(3600)
                viewer.declare_subscriber("dlo/**", sleep_an_hour)
            sent = dlo("goal", "send", str(goals), "--index", "0", "--goal-id", goal_id, *operator)
            if sent.returncode != 0:
                raise RuntimeError(f"goal not accepted: {sent.stdout}{sent.stderr}")
            waited = dlo("goal", "wait", "--goal-id", goal_id, "--quiet", "--timeout-s", "90", *operator)
            awake.set()
            framing.join()
            with watcher.lock:
                arrivals, stamps, states = list(watcher.arrivals), list(watcher.stamps_ns), list(watcher.states)
    finally:
        awake.set()
        dlo("down", *common)
    first = next(i for i, s in enumerate(states) if s["command_seq"] is not None)
    during = states[first:]
    last = max(i for i, s in enumerate(during) if s["command_seq"] is not None)
    periods = [b - a for a, b in zip(arrivals, arrivals[1:])]
    sent = [(b - a) * 1e-9 for a, b in zip(stamps, stamps[1:])]
    return {"reached": waited.returncode == 0, "outcome": waited.stdout.strip() or waited.stderr.strip(),
            "jitter": [abs(p - CONTROL_PERIOD_S) for p in periods],
            "sent_jitter": [abs(p - CONTROL_PERIOD_S) for p in sent],
            "commands": len(arrivals),
            "holds": sum(s["command_seq"] is None for s in during[:last]), "viewer_slept": bool(slept)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=2, help="rounds, each a goal without and one with the viewer")
    args = parser.parse_args()
    results: dict[str, list[dict]] = {"without": [], "with": []}
    with tempfile.TemporaryDirectory(prefix="bench-viewer-") as tmp:
        work = Path(tmp)
        goals = work / "goals.json"
        made = dlo("goals", "make", "--task", "2d", "--dlo", "test", "--count", "1", "--seed", "2", "--out", str(goals))
        if made.returncode != 0:
            raise RuntimeError(made.stdout + made.stderr)
        for k in range(args.rounds):
            order = ("without", "with") if k % 2 == 0 else ("with", "without")
            for name in order:
                r = one_goal(work, goals, f"{name}-{k}", sleeping_viewer=name == "with")
                results[name].append(r)
                print(f"round {k} {name:7s} the viewer: {r['outcome'][:90]}; {r['commands']} commands, "
                      f"{r['holds']} holds, jitter p99 {percentile(r['jitter'], 99) * 1000:.2f} ms", flush=True)
    jitter = {name: percentile([j for r in rs for j in r["jitter"]], 99) for name, rs in results.items()}
    sent = {name: percentile([j for r in rs for j in r["sent_jitter"]], 99) for name, rs in results.items()}
    reached = all(r["reached"] for r in results["with"])
    holds = sum(r["holds"] for r in results["with"])
    slept = all(r["viewer_slept"] for r in results["with"])
    print(f"command period jitter p99: without the viewer {jitter['without'] * 1000:.2f} ms, with it "
          f"{jitter['with'] * 1000:.2f} ms (difference {(jitter['with'] - jitter['without']) * 1000:+.2f} ms, "
          f"target <= {TARGET_JITTER_S * 1000:g} ms); ratio {jitter['with'] / max(jitter['without'], 1e-9):.2f}")
    print(f"  as sent (the commands' stamps): without {sent['without'] * 1000:.2f} ms, with {sent['with'] * 1000:.2f} ms")
    print(f"with the sleeping viewer: goals reached {sum(r['reached'] for r in results['with'])}/{args.rounds}, "
          f"holds for want of a command {holds}, the viewer's callback asleep in every run: {slept}")
    met = reached and holds == 0 and slept and jitter["with"] - jitter["without"] <= TARGET_JITTER_S
    print(f"a sleeping viewer costs the loop nothing: {verdict(met)}")
    return 0 if met else 1


if __name__ == "__main__":
    sys.exit(main())
