#!/bin/sh
# The commands that made results/goals-*.json and results/control-*/ (run from the repository root):
#   sh results/run_all.sh 2d 3d real2d
# Each `dlo eval` writes cases.jsonl, summary.json, table.md and errors.png into its directory;
# `python -m services.experiment.report results/control-*` prints the combined Table II.
set -e
for task in "$@"; do
  [ -f results/goals-$task.json ] || .venv/bin/dlo goals make --task $task --dlo test --count 100 --seed 1 --out results/goals-$task.json
  for method in ours ours-offline wls replay; do
    .venv/bin/dlo eval --task $task --method $method --goals results/goals-$task.json --workers 2 --quiet \
      --out results/control-$task-$method
  done
done
