#!/bin/sh
# Vision in the loop (issue 16): the commands that made results/vision-*-ours/ (run from the repository root):
#   sh results/run_vision.sh 2d 3d
# The experiment of results/control-*-ours with the twin's camera rendering every tick, the frame through the
# bus encoding and dlo vision's pipeline (tracking through occlusion, the prediction x̂ = x + Ĵ ṙ Δt), the
# controller seeing those features; scored on the true shape. Same 100 goals (held-out object test-0), same
# settings (the defaults of services/tuned.py), one camera. About 30 min per task with 2 free cores;
# CASES=0-19 runs fewer goals.
set -e
for task in "$@"; do
  .venv/bin/dlo eval --task $task --method ours --goals results/goals-$task.json --workers 2 --quiet \
    --features vision --cases ${CASES:-0-99} --out results/vision-$task-ours
done
