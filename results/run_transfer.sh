#!/bin/sh
# Issue 25's transfer experiment, as it ran (from the repository root; each step resumable: a sweep given the
# same --out runs only what is missing, `dlo eval --resume` keeps an interrupted run's cases).
set -e
# The shipped models, trained on PyBullet data only, control the MuJoCo twin's objects: the headline sweeps'
# 10 objects (--dlo random --seed 1: random-1000 to random-1009), 100 goals each made on MuJoCo, ours, ours
# w/o online and WLS, every goal from the straight start (2D was interrupted at 1700 cases and resumed by the same
# command).
.venv/bin/dlo sweep --task 2d --objects 10 --goals-per-object 100 --methods ours,ours-offline,wls --physics mujoco --dlo random --seed 1 --workers 2 --out results/transfer-2d
# 3D as run: ours and ours w/o online (first --objects 6, then this command resumed them to 10). WLS (16 s a goal
# in 3D) did not fit the session: add it with --methods ours,ours-offline,wls and the sweep runs only WLS.
.venv/bin/dlo sweep --task 3d --objects 10 --goals-per-object 100 --methods ours,ours-offline --physics mujoco --dlo random --seed 1 --workers 2 --out results/transfer-3d
# How wrong the shipped model is on each of those objects in each engine, offline and learning online along the
# same random motion, beside each object's successes.
.venv/bin/python results/transfer_model_error.py --task 2d --samples 2000 --sweep results/transfer-2d --out results/transfer-2d/model-error
.venv/bin/python results/transfer_model_error.py --task 3d --samples 2000 --sweep results/transfer-3d --out results/transfer-3d/model-error
# The reverse: an RBFN trained on the MuJoCo twin's objects controls PyBullet's held-out object, Table II's goals
# (ours was interrupted at 41 cases and resumed with --resume: its summary counts them as resumed_cases).
.venv/bin/dlo models build --task 2d --physics mujoco --workers 1 --out-dir results/reverse-2d
.venv/bin/dlo eval --task 2d --method ours --goals results/goals-2d.json --model results/reverse-2d/rbfn-2d-mujoco.pt --workers 1 --quiet --out results/reverse-2d/ours
.venv/bin/dlo eval --task 2d --method ours-offline --goals results/goals-2d.json --model results/reverse-2d/rbfn-2d-mujoco.pt --workers 1 --quiet --out results/reverse-2d/ours-offline
# Each model's error on the held-out object in each engine (3000 samples of random motion each).
for physics in pybullet mujoco; do
  .venv/bin/dlo collect --task 2d --dlo test --samples-per-dlo 3000 --seed 1 --physics $physics --workers 1 --out data/test-2d-$physics-3k.npz
done
for physics in pybullet mujoco; do
  for model in services/estimator/models/rbfn-2d.pt results/reverse-2d/rbfn-2d-mujoco.pt; do
    printf '%s on %s: ' $model $physics; .venv/bin/dlo model eval --task 2d --model $model --data data/test-2d-$physics-3k.npz
  done
done > results/reverse-2d/model-error.txt
# The 3D reverse, the same way (each eval from the straight start on Table II's 3D goals, today's settings), and the
# shipped model on the same goals with the same settings beside it.
.venv/bin/dlo models build --task 3d --physics mujoco --workers 1 --out-dir results/reverse-3d
for method in ours ours-offline; do
  .venv/bin/dlo eval --task 3d --method $method --goals results/goals-3d.json --model results/reverse-3d/rbfn-3d-mujoco.pt --workers 1 --quiet --out results/reverse-3d/$method
done
for physics in pybullet mujoco; do
  .venv/bin/dlo collect --task 3d --dlo test --samples-per-dlo 3000 --seed 1 --physics $physics --workers 1 --out data/test-3d-$physics-3k.npz
done
for physics in pybullet mujoco; do
  for model in services/estimator/models/rbfn-3d.pt results/reverse-3d/rbfn-3d-mujoco.pt; do
    printf '%s on %s: ' $model $physics; .venv/bin/dlo model eval --task 3d --model $model --data data/test-3d-$physics-3k.npz
  done
done > results/reverse-3d/model-error.txt
.venv/bin/dlo eval --task 3d --method ours --goals results/goals-3d.json --workers 1 --quiet --out results/reverse-3d/shipped-ours
