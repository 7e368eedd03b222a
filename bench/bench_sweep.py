"""`dlo sweep` at scale: a 10-object × 100-goal 2D sweep of ours (target ≤ 20 min), and the same sweep on
a local Ray cluster against the local process pool (target: Ray ≤ 1.2 × the pool's wall time).

Each sweep starts from an empty directory (goals made, every run done); both use --workers 2. Smaller
sizes (--objects, --goals-per-object) measure the overhead quickly and judge the target by extrapolation
(their seconds per goal x 1000, a slight overestimate: the workers' start is counted in). The machine is
shared: figures are noisy.

    .venv/bin/python bench/bench_sweep.py [--objects 10] [--goals-per-object 100] [--no-ray]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time

from common import DLO_COMMAND, ROOT, verdict

TARGET_S = 1200.0
RAY_RATIO = 1.2


def sweep_wall_s(objects: int, goals: int, ray: bool) -> float:
    with tempfile.TemporaryDirectory(prefix="bench-sweep-") as out:
        t0 = time.perf_counter()
        subprocess.run([*DLO_COMMAND, "sweep", "--task", "2d", "--objects", str(objects),
                        "--goals-per-object", str(goals), "--methods", "ours", "--seed", "7", "--workers", "2",
                        "--out", out, "--quiet", *(["--ray", "local"] if ray else [])], cwd=ROOT, check=True,
                       stdout=subprocess.DEVNULL)
        return time.perf_counter() - t0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--objects", type=int, default=10)
    parser.add_argument("--goals-per-object", type=int, default=100)
    parser.add_argument("--no-ray", action="store_true", help="skip the Ray sweep")
    args = parser.parse_args()
    full = (args.objects, args.goals_per_object) == (10, 100)
    pool = sweep_wall_s(args.objects, args.goals_per_object, ray=False)
    if full:
        met = pool <= TARGET_S
        print(f"10 objects x 100 goals, local pool of 2: {pool:.0f} s wall ({pool / TARGET_S:.2f} x the "
              f"{TARGET_S:.0f} s target): {verdict(met)}")
    else:
        per_goal = pool / (args.objects * args.goals_per_object)
        met = per_goal * 1000 <= TARGET_S
        print(f"{args.objects} objects x {args.goals_per_object} goals, local pool of 2: {pool:.0f} s wall, "
              f"{per_goal:.2f} s a goal; 10 x 100 at that rate: about {per_goal * 1000:.0f} s "
              f"({per_goal * 1000 / TARGET_S:.2f} x the {TARGET_S:.0f} s target): {verdict(met)}")
    if not args.no_ray:
        ray = sweep_wall_s(args.objects, args.goals_per_object, ray=True)
        ratio = ray / pool
        met = met and ratio <= RAY_RATIO
        print(f"the same on --ray local (2 CPUs): {ray:.0f} s wall, {ratio:.2f} x the pool "
              f"(target <= {RAY_RATIO}): {verdict(ratio <= RAY_RATIO)}")
    return 0 if met else 1


if __name__ == "__main__":
    sys.exit(main())
