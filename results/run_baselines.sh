#!/bin/sh
# The paper's other rows on the twin, FKM+MPC and SAC (run from the repository root):
#   sh results/run_baselines.sh            # data, the shipped models, the 100-goal runs of 2D and 3D
# FKM+MPC: the biLSTM forward model (services/estimator/forward_models.py) trained on random motion of the
# 10 training objects (60k samples in 2D, 30k in 3D; the paper used 180k), inside MPPI at 10 Hz
# (services/controller/mppi.py, the defaults of `dlo eval --mpc-*`). SAC: stable-baselines3 on the
# Gymnasium environment (services/envs) with random goals of the training objects (the paper used 1M
# samples). Both are end to end: no start phase, crossing or recovery. The goals and the scoring are the
# other rows' (results/goals-<task>.json, the held-out object test-0).
set -e
D=.venv/bin/dlo
[ -f data/fkm-train-2d.npz ] || $D collect --task 2d --dlo train --samples-per-dlo 6000 --seed 7 --workers 2 --quiet --out data/fkm-train-2d.npz
[ -f data/fkm-train-3d.npz ] || $D collect --task 3d --dlo train --samples-per-dlo 3000 --seed 7 --workers 2 --quiet --out data/fkm-train-3d.npz
$D train-fkm --data data/fkm-train-2d.npz --hidden 64 --steps 3000 --out services/estimator/models/bilstm-2d.pt
$D train-fkm --data data/fkm-train-3d.npz --hidden 64 --steps 3000 --out services/estimator/models/bilstm-3d.pt
$D train-sac --task 2d --steps 20000 --envs 1 --out services/experiment/models/sac-2d.pt
$D train-sac --task 3d --steps 4000 --envs 1 --learning-starts 1000 --out services/experiment/models/sac-3d.pt
for task in 2d 3d; do
  for method in sac fkm-mpc; do
    cases=""; [ $task = 3d ] && [ $method = fkm-mpc ] && cases="--cases 50"   # the time there was
    $D eval --task $task --method $method --goals results/goals-$task.json $cases --workers 1 --quiet --out results/control-$task-$method
  done
done
