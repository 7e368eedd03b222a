"""Per-tick compute of the paper's other rows on this machine: fkm-mpc (MPPI on the biLSTM forward model,
target ≤ 50 ms) and sac (the policy's action, target ≤ 2 ms), with the shipped models and the eval's
settings, timed on the states of real twin episodes (goals 0-1 of results/goals-<task>.json, 10 s each;
only the command is timed, not the twin). The verdict is on the 95th percentile of the ticks' wall time;
their CPU time (this process's) is printed beside it: on a machine others load, it is the compute itself.
A task whose model is not shipped is reported as such and not timed.

    .venv/bin/python bench/bench_baselines.py
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.common import percentile, verdict  # noqa: E402

TARGETS_MS = {"fkm-mpc": 50.0, "sac": 2.0}
TICKS_PER_CASE = 100


def tick_times_ms(task: str, method: str) -> tuple[list[float], list[float]]:
    """(wall ms, CPU ms) of every tick's command."""
    import torch

    from schemas.tasks import task_spec
    from services.core.sample import Sample
    from services.controller.validation import ObjectLimits, validate_goal
    from services.experiment.config import EvalConfig
    from services.experiment.runner import cached_goals, case_controller
    from services.robot_io.parallel import cached_twin

    torch.set_num_threads(1)   # as every eval worker
    cfg = EvalConfig.build(task, method)
    gf = cached_goals(Path(__file__).resolve().parents[1] / "results" / f"goals-{task}.json")
    spec = task_spec(task)
    lo, hi = cfg.controller.workspace()
    limits = ObjectLimits(m=gf.m, l=spec.l, length_m=gf.object.length_m, workspace_min_m=lo, workspace_max_m=hi)
    robot = cached_twin(task, gf.object, gf.m)
    times, cpu = [], []
    for index in (0, 1):
        robot.reset()
        goal = validate_goal(gf.goal_message(index), limits)
        ctl = case_controller(cfg, goal, gf.m, gf.object.length_m, index)
        applied = np.zeros(spec.n)
        for step in range(TICKS_PER_CASE):
            st = robot.get_state()
            sample = Sample(positions=st.features, ends_pos=st.ends_pos, ends_quat=st.ends_quat, r_dot_applied=applied,
                            time_s=st.sim_time_s, step=step, state_step=step)
            t0, c0 = time.perf_counter(), time.process_time()
            r_dot = ctl.command(sample)
            times.append(1000 * (time.perf_counter() - t0))
            cpu.append(1000 * (time.process_time() - c0))
            applied = robot.send_action(r_dot, cfg.controller.period_s).r_dot
    return times, cpu


def main() -> int:
    ok = True
    print(f"{'method':8} {'task':4} {'ticks':>5} {'mean ms':>8} {'p50 ms':>7} {'p95 ms':>7} {'max ms':>7} "
          f"{'cpu mean':>8} {'cpu p95':>7} {'target':>7} {'p95/target':>10}")
    from services.estimator.forward_models import shipped_fkm_path
    from services.baselines.sac import shipped_policy_path

    shipped = {"fkm-mpc": shipped_fkm_path, "sac": shipped_policy_path}
    for method, target in TARGETS_MS.items():
        for task in ("2d", "3d"):
            if not shipped[method](task).exists():
                print(f"{method:8} {task:4} no shipped model ({shipped[method](task).name}): not timed")
                continue
            t, cpu = tick_times_ms(task, method)
            p95 = percentile(t, 95)
            met = p95 <= target
            ok &= met
            print(f"{method:8} {task:4} {len(t):5d} {np.mean(t):8.2f} {percentile(t, 50):7.2f} {p95:7.2f} "
                  f"{max(t):7.2f} {np.mean(cpu):8.2f} {percentile(cpu, 95):7.2f} {target:7.1f} {p95 / target:10.2f}  "
                  f"{verdict(met)}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
