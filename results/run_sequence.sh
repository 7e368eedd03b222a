#!/bin/sh
# Goals in sequence (an operator's session: no reset between goals, each goal from the shape the last one
# left; the first from the straight start), with the reported settings (services/tuned.py: the branch
# crossing and the stuck recovery on). Run from the repository root:
#   sh results/run_sequence.sh 2d 3d real2d
# The settings were chosen before these goals were run, on the tuning goals (results/run_tuning.sh, the
# "sequence" part: goals of seed 1000, kept in results/tuning/goals-*.json).
set -e
for task in "$@"; do
  .venv/bin/dlo eval --task $task --method ours --goals results/goals-$task.json --sequence --quiet \
    --out results/sequence-$task-ours
done
