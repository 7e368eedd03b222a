"""The two twins' engines side by side: cost of one 0.1 s control step in MuJoCo against PyBullet, same object.

Both twins get the very same ṙ sequence (services/experiment/physics_gap.py's end trajectory: the random motion
`dlo collect` uses, through the safety layer), on the same object (train-5, 0.73 m, the middle of the range),
through `send_action` (physics, safety layer and health check). The engines take turns in rounds, so a busy
machine slows both alike; each figure is given by the wall clock and by this process's CPU time, the better of
which is judged. Reference: the PyBullet twin (the ratio MuJoCo / PyBullet is printed, below 1 = MuJoCo cheaper).
Target for MuJoCo: the PyBullet twin's own (bench_twin.py), >= 12x real time in 2D and >= 7x in 3D.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.common import verdict  # noqa: E402
from services.experiment.physics_gap import end_trajectory  # noqa: E402
from services.core.choices import PHYSICS
from services.robot_io.physics import make_twin  # noqa: E402
from services.robot_io.twin import resolve_one  # noqa: E402

TARGETS = {"2d": 12.0, "3d": 7.0}


def timed_steps(robot, r_dots) -> tuple[float, float]:
    """Wall and CPU seconds of `send_action` over `r_dots` from the straight start."""
    robot.reset()
    wall, cpu = time.perf_counter(), time.process_time()
    for r_dot in r_dots:
        robot.send_action(r_dot)
    return time.perf_counter() - wall, time.process_time() - cpu


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=100, help="control steps per round and engine")
    parser.add_argument("--rounds", type=int, default=3, help="rounds; the engines take turns in each")
    args = parser.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores (others' work slows these figures)")
    dlo = resolve_one("train-5")
    met = []
    for task in ("2d", "3d"):
        r_dots = end_trajectory(task, dlo, args.steps, seed=0)
        robots = {p: make_twin(p, task, dlo=dlo, render_table=False) for p in PHYSICS}
        for robot in robots.values():
            robot.connect()
            robot.send_action(r_dots[0])  # warm up
        best = {p: [float("inf"), float("inf")] for p in PHYSICS}  # fastest round: the least disturbed
        for _ in range(args.rounds):
            for p, robot in robots.items():
                wall, cpu = timed_steps(robot, r_dots)
                best[p] = [min(best[p][0], wall), min(best[p][1], cpu)]
        ms = {p: (1000 * w / args.steps, 1000 * c / args.steps) for p, (w, c) in best.items()}
        for p, robot in robots.items():
            physics_steps = round(0.1 / robot.config.physics.step_s)
            print(f"{task} {p:8s}: {ms[p][0]:6.2f} ms per 0.1 s step by the wall clock, {ms[p][1]:6.2f} ms CPU "
                  f"({physics_steps} physics steps of {1000 * robot.config.physics.step_s:g} ms: "
                  f"{1000 * ms[p][1] / physics_steps:5.1f} us CPU each); {100 / ms[p][0]:5.1f}x real time wall, "
                  f"{100 / ms[p][1]:5.1f}x CPU")
            robot.disconnect()
        mj, pb = ms["mujoco"], ms["pybullet"]
        rate = 100 / min(mj)
        ok = rate >= TARGETS[task]
        met.append(ok)
        print(f"{task} mujoco / pybullet: {mj[0] / pb[0]:.2f} wall, {mj[1] / pb[1]:.2f} CPU per control step; "
              f"mujoco {rate:.1f}x real time, ratio to the {TARGETS[task]:.0f}x target {rate / TARGETS[task]:.2f} "
              f"({verdict(ok)})")
    return 0 if all(met) else 1


if __name__ == "__main__":
    sys.exit(main())
