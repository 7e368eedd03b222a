#!/bin/sh
# Ablations (run from the repository root after results/run_all.sh 2d 3d): sh results/run_ablations.sh
# paper-settings: the paper's update law as shipped (η2 = 50, step cap 1, updates at any error);
# online-always:  the step cap of ours (0.1) but updates at any error;
# no-start-*:     no start phase (eq. 13 from the straight start, as the paper);
# 3d-ours-online-near-goal: updates only within 10 cm of the goal, as in the planar tasks;
# 3d-ours-no-damping:       the plain pseudo-inverse (no --damping);
# 3d-ours-eta2-50:          the paper's simulation gain η2 = 50 instead of 200.
# 3d-ours-damping0.05:      λ = 0.05 instead of 0.02 (issue 18's re-choice of the damping, see results/README.md).
# The runs were made when the defaults were the paper's plain values; the flags that were implied then
# (--max-step-gain 1, --online-below-m inf, --damping 0, --eta2 50) are spelled out since the defaults
# became the reported settings (services/tuned.py).
set -e
g="--task 2d --goals results/goals-2d.json --workers 2 --quiet"
.venv/bin/dlo eval $g --method ours --max-step-gain 1 --online-below-m inf --out results/ablations/2d-ours-paper-settings
.venv/bin/dlo eval $g --method ours --max-step-gain 0.1 --online-below-m inf --out results/ablations/2d-ours-online-always
.venv/bin/dlo eval $g --method ours --max-step-gain 0.1 --online-below-m 0.1 --no-start-phase --out results/ablations/2d-ours-no-start
.venv/bin/dlo eval $g --method ours-offline --no-start-phase --out results/ablations/2d-ours-offline-no-start
.venv/bin/dlo eval $g --method wls --no-start-phase --out results/ablations/2d-wls-no-start
# the paper's plain update law (no step cap), everything else as reported (the defaults of services/tuned.py)
.venv/bin/dlo eval --task 2d --goals results/goals-2d.json --workers 2 --quiet --method ours --max-step-gain inf --out results/ablations/2d-ours-plain-update
g3="--task 3d --goals results/goals-3d.json --workers 2 --quiet --method ours --max-step-gain 0.1"
.venv/bin/dlo eval $g3 --eta2 200 --damping 0.02 --online-below-m 0.1 --out results/ablations/3d-ours-online-near-goal
.venv/bin/dlo eval $g3 --eta2 200 --damping 0 --out results/ablations/3d-ours-no-damping
.venv/bin/dlo eval $g3 --damping 0.02 --eta2 50 --out results/ablations/3d-ours-eta2-50
.venv/bin/dlo eval $g3 --eta2 200 --damping 0.05 --no-crossing --no-recovery --out results/ablations/3d-ours-damping0.05
.venv/bin/dlo eval --task 3d --goals results/goals-3d.json --workers 2 --quiet --method ours --max-step-gain inf --no-crossing --no-recovery --out results/ablations/3d-ours-plain-update
