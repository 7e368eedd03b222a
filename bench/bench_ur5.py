"""The UR5 backend's own timing, on the fake arms of tests/ur5_fake.py (no robot here; the fake answers at once,
so these are the backend's overheads, not RTDE's round trips):

  cycle:      send_action + get_state, one arm (real2d) and two arms (2d); target p99 <= 5 ms of the 100 ms period
  fault:      protective stop on the arm -> speedStop sent; target p99 <= 50 ms (monitor every 20 ms)
  deadman:    last command + deadman_s -> speedStop sent; target overshoot p99 <= 50 ms

    .venv/bin/python bench/bench_ur5.py [--cycles 500] [--trials 20]
"""

from __future__ import annotations

import argparse
import logging
import sys
import time

import numpy as np

from common import ROOT, percentile, verdict

sys.path.insert(0, str(ROOT / "tests"))
import ur5_fake  # noqa: E402

from schemas.tasks import task_spec  # noqa: E402
from services.robot_io.ur5.backend import UR5Robot  # noqa: E402
from services.robot_io.ur5.config import ArmFrame, FixedEnd, TableFile, UR5Config  # noqa: E402

TURNED = [0.5, -0.2, 0.1, 0.0, 0.0, np.pi / 2]
_count = iter(range(10**6))


def rig(task: str) -> tuple[UR5Robot, list[ur5_fake.FakeArm]]:
    spec = task_spec(task)
    arms = [ur5_fake.FakeArm(f"bench-{next(_count)}") for axes in spec.end_axes if axes]
    fixed = [FixedEnd(end=1, pos_m=[0.3, 0.0, 0.02])] if len(arms) == 1 else []
    cfg = UR5Config(hosts=[a.host for a in arms], table=TableFile(arms=[ArmFrame(base_from_table=TURNED)] * len(arms),
                                                                  fixed_ends=fixed))
    robot = UR5Robot(cfg, spec, driver=ur5_fake.fake_driver())
    robot.connect()
    return robot, arms


def wait_for_call(arm: ur5_fake.FakeArm, name: str, after: int, timeout_s: float = 2.0) -> float:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        times = arm.times(name)
        if len(times) > after:
            return times[after]
        time.sleep(0.001)
    raise TimeoutError(f"no {name} within {timeout_s} s")


def bench_cycle(task: str, cycles: int) -> list[float]:
    robot, arms = rig(task)
    n = robot.task.n
    out = []
    try:
        for k in range(cycles):
            r = 0.01 * np.sin(0.1 * k + np.arange(n))
            t0 = time.perf_counter()
            robot.send_action(r)
            robot.get_state()
            out.append(time.perf_counter() - t0)
            for arm in arms:
                arm.advance(0.1)
    finally:
        robot.disconnect()
    return out


def moving_trials(trials: int, measure) -> list[float]:
    """`measure(robot, arm)` on a fresh one-arm rig whose arm was just commanded to move, `trials` times."""
    out = []
    for _ in range(trials):
        robot, (arm,) = rig("real2d")
        try:
            robot.send_action(np.array([0.01, 0.0, 0.0]))
            out.append(measure(robot, arm))
        finally:
            robot.disconnect()
    return out


def fault_reaction(robot: UR5Robot, arm: ur5_fake.FakeArm) -> float:
    before = arm.count("speedStop")
    t0 = time.monotonic()
    arm.protective_stop()
    return wait_for_call(arm, "speedStop", before) - t0


def deadman_overshoot(robot: UR5Robot, arm: ur5_fake.FakeArm) -> float:
    sent = arm.times("speedL")[-1]
    return wait_for_call(arm, "speedStop", arm.count("speedStop")) - sent - robot.config.deadman_s


def report(name: str, values: list[float], target_s: float) -> bool:
    p50, p99 = percentile(values, 50), percentile(values, 99)
    ok = p99 <= target_s
    print(f"{name:<22} p50 {p50 * 1000:7.2f} ms  p99 {p99 * 1000:7.2f} ms  target p99 <= {target_s * 1000:.0f} ms  "
          f"ratio {p99 / target_s:.3f}  {verdict(ok)}")
    return ok


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--cycles", type=int, default=500)
    parser.add_argument("--trials", type=int, default=20)
    args = parser.parse_args()
    logging.getLogger("dlo").setLevel(logging.CRITICAL)  # the deadman and faults here are on purpose
    ok = report("cycle, 1 arm (real2d)", bench_cycle("real2d", args.cycles), 0.005)
    ok &= report("cycle, 2 arms (2d)", bench_cycle("2d", args.cycles), 0.005)
    ok &= report("protective stop", moving_trials(args.trials, fault_reaction), 0.050)
    ok &= report("deadman overshoot", moving_trials(args.trials, deadman_overshoot), 0.050)
    print("timings on a shared 2-core machine are noisy; the fake adds no network time")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
