#!/bin/sh
# Vision in the loop (issue 16): the commands that made results/vision-*-ours/ (run from the repository root):
#   sh results/run_vision.sh 2d 3d
# The experiment of results/control-*-ours with the twin's camera rendering every tick, the frame through the
# bus encoding and dlo vision's pipeline (tracking through occlusion, the prediction x̂ = x + Ĵ ṙ Δt), the
# controller seeing those features; scored on the true shape. Same goals (held-out object test-0), same
# settings (the defaults of services/tuned.py), one camera.
# Committed so far (issue 16's deadline on 2 shared cores): the first 20 goals in 2D and the first 30 in 3D;
# CASES=0-99 runs all 100 (about 30 min per task with 2 free cores).
set -e
for task in "$@"; do
  cases=${CASES:-$([ $task = 2d ] && echo 0-19 || echo 0-29)}
  .venv/bin/dlo eval --task $task --method ours --goals results/goals-$task.json --workers 2 --quiet \
    --features vision --cases $cases --out results/vision-$task-ours
done
