#!/bin/sh
# The commands that made results/goals-*.json and results/control-*/ (run from the repository root):
#   sh results/run_all.sh 2d 3d real2d
# Each `dlo eval` writes cases.jsonl, summary.json, table.md and errors.png into its directory;
# `.venv/bin/dlo report results/control-*` prints the combined Table II.
# The goals were never used for tuning: the settings beyond the defaults were chosen on separate goals
# (`dlo goals make ... --seed 1000`). For ours --max-step-gain 0.1 (an update removes at most 10 % of the
# approximation error). In the planar tasks --online-below-m 0.1 (update only within 10 cm of the goal: far
# from it the path is bistable and an update can flip the side the object buckles to). In 3D, which has no
# such branches, updates throughout with --eta2 200 (the paper's real-rig value; on the tuning goals
# 93/100, 0.228 cm against 93/100, 0.256 cm with η2 = 50 and 92/100, 0.257 cm offline; in 2D η2 = 200
# lost a case), and for every method that uses the control law --damping 0.02 (damped least squares: a
# near-singular Ĵ no longer asks for large gripper rotations). These are now also the defaults of `dlo eval`,
# `dlo controller` and `dlo estimator` (services/tuned.py); the flags keep the commands explicit.
set -e
for task in "$@"; do
  [ -f results/goals-$task.json ] || .venv/bin/dlo goals make --task $task --dlo test --count 100 --seed 1 --out results/goals-$task.json
  for method in ours ours-offline wls replay; do
    extra=""
    # the runs before the branch crossing and the stuck recovery (services/controller/crossing.py, stuck.py)
    [ $method != replay ] && extra="--no-crossing --no-recovery"
    [ $method = ours ] && extra="$extra --max-step-gain 0.1"
    [ $method = ours ] && [ $task != 3d ] && extra="$extra --online-below-m 0.1"
    [ $method = ours ] && [ $task = 3d ] && extra="$extra --eta2 200"
    [ $task = 3d ] && [ $method != replay ] && extra="$extra --damping 0.02"
    # 2D ours was run again with them on (the defaults now): 100/100 as before, one goal rescued by a recovery
    [ $task = 2d ] && [ $method = ours ] && extra=""
    .venv/bin/dlo eval --task $task --method $method --goals results/goals-$task.json --workers 2 --quiet $extra \
      --out results/control-$task-$method
  done
done
