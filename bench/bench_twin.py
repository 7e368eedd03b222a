"""The PyBullet twin: control steps per second of wall time, and `dlo collect` throughput.

  steps:   TwinRobot.send_action (0.1 s of physics, safety layer and health check included) under the
           random motion `dlo collect` uses, on one core. Target: >= 12x real time in 2D, >= 7x in 3D.
  collect: `dlo collect` with 2 workers (spawned processes). Target: 30 000 samples of 2D in <= 5 min
           (3D: <= 10 min). By default a smaller run is timed and extrapolated linearly (the work is
           independent episodes, so it scales with the sample count); --full runs 30 000.

The machine is shared: wall-clock figures are noisy and lower when others are busy (the load average is
printed). So each figure is also given from CPU time (this process, or the collect workers together),
which is what a core of its own would do; the verdict uses the better of the two.
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.common import verdict  # noqa: E402
from schemas.tasks import task_spec  # noqa: E402
from services.robot_io.collect import CollectConfig, collect  # noqa: E402
from services.robot_io.motion import RandomMotion  # noqa: E402
from services.robot_io.twin import TwinConfig, TwinRobot, resolve_dlo, resolve_one  # noqa: E402

STEP_TARGETS = {"2d": 12.0, "3d": 7.0, "real2d": 12.0}
COLLECT_TARGET_S = {"2d": 300.0, "3d": 600.0}
TOTAL = 30_000


def bench_steps(task: str, steps: int) -> tuple[float, float]:
    """Simulated seconds per wall second and per CPU second over `steps` control steps of random motion."""
    dlo = resolve_one("train-5")  # 0.73 m, the middle of the range
    robot = TwinRobot(TwinConfig(task=task, dlo=dlo, render_table=False))
    robot.connect()
    motion = RandomMotion(task_spec(task), dlo.length_m, np.random.default_rng(0))
    robot.send_action(motion.next(robot.ends_pos, robot.ends_quat))  # warm up
    wall, cpu = time.perf_counter(), time.process_time()
    for _ in range(steps):
        robot.send_action(motion.next(robot.ends_pos, robot.ends_quat))
        if robot.last_problem:
            motion.reject()
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    robot.disconnect()
    return steps * 0.1 / wall, steps * 0.1 / cpu


def children_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def bench_collect(task: str, samples: int, workers: int) -> tuple[float, float, int]:
    """Wall seconds, CPU seconds of the workers, and samples, for a run over the 10 training objects."""
    objects = resolve_dlo("train")
    per = max(1, samples // len(objects))
    cfg = CollectConfig(task=task, samples_per_dlo=per, episode_steps=min(300, per), workers=workers, seed=0)
    wall, cpu = time.perf_counter(), children_cpu_s() + time.process_time()
    collect(cfg, objects, progress=False)
    return time.perf_counter() - wall, children_cpu_s() + time.process_time() - cpu, per * len(objects)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=300, help="control steps per task for the rate")
    parser.add_argument("--collect-samples", type=int, default=3000, help="samples per collect run (extrapolated)")
    parser.add_argument("--full", action="store_true", help="collect the full 30 000 samples per task")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores (others' work slows these figures)")
    met = []
    for task in ("2d", "3d", "real2d"):
        rate, cpu_rate = bench_steps(task, args.steps)
        target = STEP_TARGETS[task]
        ok = max(rate, cpu_rate) >= target
        met.append(ok)
        print(f"steps {task:6s}: {rate:5.1f}x real time by the wall clock ({100 / rate:5.1f} ms per 0.1 s step), "
              f"{cpu_rate:5.1f}x per CPU second; ratio to the {target:.0f}x target {rate / target:.2f} wall, "
              f"{cpu_rate / target:.2f} CPU ({verdict(ok)})")
    for task in ("2d", "3d"):
        samples = TOTAL if args.full else args.collect_samples
        wall, cpu, done = bench_collect(task, samples, args.workers)
        projected, projected_cpu = wall * TOTAL / done, cpu / args.workers * TOTAL / done
        target = COLLECT_TARGET_S[task]
        ok = min(projected, projected_cpu) <= target
        met.append(ok)
        how = "measured" if done == TOTAL else f"extrapolated from {done} samples in {wall:.1f} s"
        print(f"collect {task}: {TOTAL} samples with {args.workers} workers in {projected:6.1f} s ({how}), "
              f"{projected_cpu:6.1f} s on {args.workers} free cores (worker CPU time / {args.workers}); "
              f"ratio to the {target:.0f} s target {projected / target:.2f} wall, {projected_cpu / target:.2f} CPU "
              f"({verdict(ok)})")
    return 0 if all(met) else 1


if __name__ == "__main__":
    sys.exit(main())
