#!/bin/sh
# The paper's other rows on the twin, FKM+MPC and SAC (run from the repository root):
#   sh results/run_baselines.sh            # data, the shipped models, the runs in results/control-*-{fkm-mpc,sac}
# FKM+MPC: the biLSTM forward model (services/estimator/forward_models.py) trained on random motion of the
# 10 training objects (60k samples in 2D, 30k in 3D; the paper used 180k), inside MPPI at 10 Hz
# (services/baselines/mppi.py, the defaults of `dlo eval --mpc-*`). SAC: stable-baselines3 on the
# Gymnasium environment (services/envs) with random goals of the training objects (20k samples in 2D and
# 10k in 3D, what the shared machine allowed in the time; the paper used 1M). Both are end to end: no start
# phase, crossing or recovery. The goals and the scoring are the other rows' (results/goals-<task>.json, the
# held-out object test-0).
# The 2D runs predate the "end-to-end" stage their cases.jsonl would now record (they record "").
set -e
D=.venv/bin/dlo
[ -f data/fkm-train-2d.npz ] || $D collect --task 2d --dlo train --samples-per-dlo 6000 --seed 7 --workers 2 --quiet --out data/fkm-train-2d.npz
[ -f data/fkm-train-3d.npz ] || $D collect --task 3d --dlo train --samples-per-dlo 3000 --seed 7 --workers 2 --quiet --out data/fkm-train-3d.npz
$D train-fkm --data data/fkm-train-2d.npz --hidden 64 --steps 3000 --out services/estimator/models/bilstm-2d.pt
$D train-fkm --data data/fkm-train-3d.npz --hidden 64 --steps 3000 --out services/estimator/models/bilstm-3d.pt
$D train-sac --task 2d --steps 20000 --envs 1 --out services/baselines/models/sac-2d.pt
$D train-sac --task 3d --steps 10000 --envs 1 --out services/baselines/models/sac-3d.pt
$D eval --task 2d --method fkm-mpc --goals results/goals-2d.json --workers 1 --quiet --out results/control-2d-fkm-mpc
$D eval --task 2d --method sac --goals results/goals-2d.json --workers 1 --quiet --out results/control-2d-sac
$D eval --task 3d --method fkm-mpc --goals results/goals-3d.json --workers 1 --quiet --out results/control-3d-fkm-mpc
$D eval --task 3d --method sac --goals results/goals-3d.json --workers 1 --quiet --out results/control-3d-sac
