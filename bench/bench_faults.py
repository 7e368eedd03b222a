"""The fault matrix: `dlo up --task 3d` on wall clock, a goal running, then one fault at a random point of it.

Faults, in this order (one stack, so each starts from where the last left it): kill -9 of the recorder,
the estimator, the router; SIGSTOP of the controller for 2 s; kill -9 of the controller; the recorder's
disk full (its file-size limit set to the size of its file with prlimit, so its next flush fails with
EFBIG); CPU starvation (two busy processes per core for 3 s); kill -9 of robot_io (last: its policy stops
the stack). After the router's restart a new goal is sent: it must be reached.

Measured from the recording (all files of the run, those of killed recorders included):
- stop time: from the fault to robot_io's first state that applied zero velocity, s (when the robot must stop);
- states lost: robot states missing between the first and the last recorded in the fault's window;
- overruns: controller ticks that held the robot because they overran (their status says `overrun`);
- outcome: the reason the interrupted goal (or, for the router, the next goal) ended with.

Targets: stop time <= 0.3 s after a kill (the controller's, the estimator's) and <= 0.4 s after a freeze (the
0.25 s deadman and one 0.1 s step); 0 states lost everywhere; an outcome for every goal, naming the fault
when the fault ended it (controller restarted, robot_io lost); the goal after the router's restart reached.

    .venv/bin/python bench/bench_faults.py [--seed 0] [--out DIR]
"""

from __future__ import annotations

import argparse
import os
import random
import resource
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import zenoh

from common import ROOT, free_port, verdict
from schemas import keys
from schemas.messages import ControllerStatus, EndEffectorState, GoalOutcome, GoalResponse
from services.bus import Bus, BusConfig
from services.bus.inbox import Inbox
from services.launcher.compose import DEFAULT_COMPOSE
from services.launcher.stack import features_variables, make_plan, start_detached, stop_stack
from services.launcher.supervisor import read_state
from services.recorder.reader import read_messages
from services.recorder.records import GAP_PREFIX
from services.robot_io.goals import load_goals

GOALS = ROOT / "results" / "goals-3d.json"
STOP_AFTER_KILL_S = 0.3
STOP_AFTER_FREEZE_S = 0.4
FREEZE_S = 2.0
STARVE_S = 3.0
SERVICES = ("recorder", "robot_io", "estimator", "controller")


@dataclass(frozen=True)
class Fault:
    service: str
    kind: str  # kill | freeze | disk-full | starve
    must_stop: float | None  # the stop-time target, s; None: the robot may go on
    ends_goal: str = ""  # the outcome's reason must start with this ("": any outcome)

    @property
    def name(self) -> str:
        if self.kind == "starve":
            return f"CPU starved {STARVE_S:g} s"
        return {"kill": "kill -9", "freeze": f"SIGSTOP {FREEZE_S:g} s", "disk-full": "disk full"}[self.kind] + \
            f" {self.service}"


FAULTS = (
    Fault("recorder", "kill", None),
    Fault("estimator", "kill", STOP_AFTER_KILL_S),
    Fault("router", "kill", None),
    Fault("controller", "freeze", STOP_AFTER_FREEZE_S),
    Fault("controller", "kill", STOP_AFTER_KILL_S, ends_goal="controller restarted"),
    Fault("recorder", "disk-full", None),
    Fault("cpu", "starve", None),
    Fault("robot_io", "kill", None, ends_goal="robot_io lost"),
)


@dataclass
class Trial:
    fault: Fault
    goal_id: str
    start_ns: int
    fault_ns: int = 0
    end_ns: int = 0
    outcome: GoalOutcome | None = None
    next_outcome: GoalOutcome | None = None  # router: the goal sent after its restart


class Stack:
    """The bench's view of the stack: its state file, and a session of its own on its bus."""

    def __init__(self, run_dir: Path, endpoint: str, session: zenoh.Session):
        self.run_dir, self.endpoint = run_dir, endpoint
        self.bus = Bus(session, "sim")
        self.outcomes, self.responses = Inbox(), Inbox()
        self.bus.subscribe(keys.GOAL_OUTCOME, self.outcomes.add)
        # the status repeats the last outcome, for one put while this session was cut off (as `dlo goal wait`)
        self.bus.subscribe(keys.CONTROLLER_STATUS,
                           lambda s: s.last_outcome is not None and self.outcomes.add(s.last_outcome))
        self.bus.subscribe(keys.GOAL_RESPONSE, self.responses.add)
        self.state = self.bus.latest(keys.ROBOT_STATE)
        self.goal_pub = self.bus.publisher(keys.GOAL)
        self.goals = load_goals(GOALS)
        self.sent = 0

    def pid(self, service: str) -> int:
        return read_state(self.run_dir)["services"][service]["pid"]

    def wait_healthy(self, timeout_s: float = 60.0) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            state = read_state(self.run_dir)
            services = state["services"].values() if state else ()
            if state and state["state"] == "running" and all(s["state"] == "running" for s in services):
                if all(self.bus.wait_alive(s, max(0.1, deadline - time.monotonic())) for s in SERVICES):
                    return
            time.sleep(0.1)
        raise RuntimeError(f"the stack did not come back within {timeout_s:g} s: {read_state(self.run_dir)}")

    def send_goal(self) -> str:
        goal_id = f"fault-{self.sent}-{random.getrandbits(16):04x}"
        goal = self.goals.goal_message(self.sent % len(self.goals.goals), goal_id=goal_id)
        self.sent += 1
        if not self.goal_pub.wait_matched(10.0):
            raise RuntimeError("no controller listens for goals")
        self.goal_pub.put(goal)
        answer: GoalResponse | None = self.responses.wait(lambda r: r.goal_id == goal_id, 10.0)
        if answer is None or not answer.accepted:
            raise RuntimeError(f"goal {goal_id} not accepted: {answer}")
        return goal_id

    def outcome(self, goal_id: str, timeout_s: float = 60.0) -> GoalOutcome | None:
        return self.outcomes.wait(lambda o: o.goal_id == goal_id, timeout_s)


def recorder_part(record_dir: Path) -> Path:
    return max(record_dir.glob("*.mcap.part"), key=lambda p: p.stat().st_mtime)


def starve(seconds: float) -> None:
    """Two busy processes per core for `seconds`."""
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2 * (os.cpu_count() or 1))]
    try:
        time.sleep(seconds)  # the fault's length
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait()


def inject(stack: Stack, fault: Fault, record_dir: Path) -> None:
    if fault.kind == "starve":
        starve(STARVE_S)
        return
    pid = stack.pid(fault.service)
    if fault.kind == "kill":
        os.kill(pid, signal.SIGKILL)
    elif fault.kind == "freeze":
        os.kill(pid, signal.SIGSTOP)
        time.sleep(FREEZE_S)  # the fault's length
        os.kill(pid, signal.SIGCONT)
    else:  # the file may not grow any more: its next flush fails (Python ignores SIGXFSZ, so write() -> EFBIG)
        size = recorder_part(record_dir).stat().st_size
        resource.prlimit(pid, resource.RLIMIT_FSIZE, (size, size))


def run_trial(stack: Stack, fault: Fault, record_dir: Path, rng: random.Random) -> Trial:
    stack.wait_healthy()
    trial = Trial(fault, stack.send_goal(), time.time_ns())
    time.sleep(rng.uniform(1.0, 3.0))  # a random point of the running goal
    trial.fault_ns = time.time_ns()
    inject(stack, fault, record_dir)
    trial.outcome = stack.outcome(trial.goal_id)
    if fault.service == "router":
        stack.wait_healthy()
        trial.next_outcome = stack.outcome(stack.send_goal())
    trial.end_ns = time.time_ns()
    return trial


# -- from the recording ----------------------------------------------------------------------------------------

def robot_states(record_dir: Path) -> dict[int, EndEffectorState]:
    """Every recorded robot state by seq (a restarted recorder writes some twice)."""
    states = {}
    for path in sorted(record_dir.glob("*.mcap*")):
        for r in read_messages(path, topics={keys.ROBOT_STATE.on()}):
            s = EndEffectorState.model_validate(r.message)
            states[s.seq] = s
    return states


def overrun_stamps(record_dir: Path) -> list[int]:
    """stamp_ns of every controller status that held for an overrun."""
    stamps = []
    for path in sorted(record_dir.glob("*.mcap*")):
        for r in read_messages(path, topics={keys.CONTROLLER_STATUS.on()}):
            s = ControllerStatus.model_validate(r.message)
            if s.reason.startswith("overrun"):
                stamps.append(s.stamp_ns)
    return stamps


def gap_records(record_dir: Path) -> int:
    return sum(1 for path in sorted(record_dir.glob("*.mcap*")) for r in read_messages(path)
               if r.topic.startswith(GAP_PREFIX))


def stop_time_s(states: list[EndEffectorState], fault_ns: int) -> tuple[bool, float | None]:
    """(was the robot moving at the fault, seconds until its first still state after it)."""
    before = [s for s in states if s.stamp_ns <= fault_ns]
    moving = bool(before) and any(before[-1].r_dot_applied)
    still = next((s for s in states if s.stamp_ns > fault_ns and not any(s.r_dot_applied)), None)
    return moving, None if still is None else (still.stamp_ns - fault_ns) / 1e9


def lost_in(states: dict[int, EndEffectorState], start_ns: int, end_ns: int) -> int:
    seqs = [seq for seq, s in states.items() if start_ns <= s.stamp_ns <= end_ns]
    return (max(seqs) - min(seqs) + 1 - len(seqs)) if seqs else 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seed", type=int, default=0, help="seed of the random fault points")
    parser.add_argument("--out", type=Path, default=None, help="run directory (default: a temporary one)")
    args = parser.parse_args()
    rng = random.Random(args.seed)
    out = args.out or Path(tempfile.mkdtemp(prefix="dlo-faults-"))
    run_dir, record_dir = out / "stack", out / "recordings"
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    plan = make_plan(DEFAULT_COMPOSE, endpoint, "sim", run_dir, record_dir, task="3d", clock="wall", dlo="test",
                     **features_variables())
    print(f"stack on {endpoint}, run in {out}", flush=True)
    trials: list[Trial] = []
    start_detached(plan)
    try:
        with zenoh.open(BusConfig(connect=[endpoint]).zenoh_config()) as session:
            stack = Stack(run_dir, endpoint, session)
            for fault in FAULTS:
                print(f"  {fault.name} ...", flush=True)
                trials.append(run_trial(stack, fault, record_dir, rng))
            stack.bus.undeclare_all()
    finally:
        stop_stack(run_dir)
    states = robot_states(record_dir)
    ordered = [states[k] for k in sorted(states)]
    overruns = overrun_stamps(record_dir)
    ok = True
    print(f"\n{'fault':22s} {'moving':6s} {'stop s':>7s} {'target':>7s} {'ratio':>6s} {'lost':>5s} {'overruns':>8s}"
          "  outcome")
    for t in trials:
        moving, stop_s = stop_time_s(ordered, t.fault_ns)
        lost = lost_in(states, t.start_ns, t.end_ns)
        outcome = t.next_outcome if t.fault.service == "router" else t.outcome
        good = lost == 0 and outcome is not None
        if t.fault.must_stop is not None and moving:
            good &= stop_s is not None and stop_s <= t.fault.must_stop
        if t.fault.ends_goal:
            good &= outcome is not None and outcome.reason.startswith(t.fault.ends_goal)
        if t.fault.service == "router":
            good &= outcome is not None and outcome.success
        ok &= good
        said = "NONE (silent)" if outcome is None else \
            f"{'succeeded' if outcome.success else 'failed'}: {outcome.reason[:90]}"
        if t.fault.service == "router":
            said = "next goal " + said
        timed = stop_s is not None and t.fault.must_stop is not None
        target = f"{t.fault.must_stop:.2f}" if t.fault.must_stop is not None else "-"
        shown = f"{stop_s:.3f}" if timed else "-"
        ratio = f"{stop_s / t.fault.must_stop:.2f}" if timed else "-"
        held = sum(1 for stamp in overruns if t.start_ns <= stamp <= t.end_ns)
        print(f"{t.fault.name:22s} {'yes' if moving else 'no':6s} {shown:>7s} {target:>7s} {ratio:>6s} {lost:>5d} "
              f"{held:>8d}  {said}"
              f"{'' if good else '   <- MISSED'}")
    total_lost = (max(states) - min(states) + 1 - len(states)) if states else -1
    print(f"\nrobot states recorded: {len(states)}, lost over the whole run: {total_lost}; "
          f"gap records: {gap_records(record_dir)}")
    ok &= total_lost == 0
    print(f"fault matrix: {sum(1 for _ in trials)} faults; {verdict(ok)}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
