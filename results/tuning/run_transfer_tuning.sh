#!/bin/sh
# Why online updating does or does not help across the gap (issue 25), on tuning objects only: random-5005 and
# random-5024 (the tuning objects of the 3D sequence work), simulated by MuJoCo, 30 goals each made on MuJoCo,
# the shipped PyBullet-trained models, 3D (where the paper's gap is: 92 against 69). Ours against ours w/o
# online with the reported settings; with the loop's manoeuvres and limits off (3d-paper-loop.json: eq. 13
# alone with the velocity bounds, as the paper's loop); and ours with the update's rate opened up (no cap on
# the share of the approximation error one update removes).
set -e
T=results/tuning/transfer
for o in 5005 5024; do
  [ -f $T/goals-3d-mujoco-random-$o.json ] || .venv/bin/dlo goals make --task 3d --dlo random-$o --physics mujoco --count 30 --seed 0 --workers 1 --out $T/goals-3d-mujoco-random-$o.json
done
run() {  # task object name method flags...
  t=$1 o=$2 name=$3 method=$4; shift 4
  [ -f $T/$t-random-$o-$name/summary.json ] && return 0
  .venv/bin/dlo eval --task $t --method $method --goals $T/goals-$t-mujoco-random-$o.json --physics mujoco --workers 1 --quiet "$@" --out $T/$t-random-$o-$name
}
for o in 5005 5024; do
  run 3d $o ours ours
  run 3d $o offline ours-offline
  run 3d $o ours-paper-loop ours --config $T/3d-paper-loop.json
  run 3d $o offline-paper-loop ours-offline --config $T/3d-paper-loop.json
  run 3d $o ours-uncapped ours --max-step-gain 1
done
