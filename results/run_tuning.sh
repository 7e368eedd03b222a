#!/bin/sh
# The tuning runs behind the settings in run_all.sh, on goals never used for the reported results
# (seed 1000 instead of 1). Each run's summary.json (its "command" field is the exact command) is kept as
# results/tuning/<run>/summary.json; the full runs went to /tmp/tune. `.venv/bin/dlo report --runs
# results/tuning/*/` tabulates them. Run from the repository root.
# Flags implied by the defaults of the time (--eta2 50, --max-step-gain 1) are spelled out: the defaults are
# now the reported settings (services/tuned.py).
set -e
t=/tmp/tune
.venv/bin/dlo goals make --task 2d --dlo test --count 100 --seed 1000 --out $t/goals-2d.json
.venv/bin/dlo goals make --task 3d --dlo test --count 100 --seed 1000 --out $t/goals-3d.json
g="--task 3d --goals $t/goals-3d.json --workers 2 --quiet --damping 0.02"
.venv/bin/dlo eval $g --method ours-offline --out $t/3d-offline
.venv/bin/dlo eval $g --method ours --eta2 50 --max-step-gain 0.1 --online-below-m 0.1 --out $t/3d-ours-below
.venv/bin/dlo eval $g --method ours --eta2 50 --max-step-gain 0.1 --out $t/3d-ours-always
.venv/bin/dlo eval $g --method ours --eta2 50 --max-step-gain 1 --out $t/3d-ours-paper
.venv/bin/dlo eval $g --method ours --eta2 500 --max-step-gain 0.3 --out $t/3d-ours-eta500
.venv/bin/dlo eval $g --method ours --eta2 200 --max-step-gain 0.1 --out $t/3d-ours-eta200
# 3D damping, chosen again on these goals (their committed copy) with today's defaults (stuck recovery on):
# λ = 0 / 0.02 / 0.05 reach 98 / 99 / 100 of 100 at 0.289 / 0.229 / 0.635 cm; 0.02 stays (results/README.md)
g3="--task 3d --goals results/tuning/goals-3d.json --workers 2 --quiet --method ours --eta2 200 --max-step-gain 0.1"
for damping in 0 0.02 0.05; do
  .venv/bin/dlo eval $g3 --damping $damping --out results/tuning/3d-ours-damping$damping
done
g="--task 2d --goals $t/goals-2d.json --workers 2 --quiet --method ours --max-step-gain 0.1 --online-below-m 0.1"
.venv/bin/dlo eval $g --out $t/2d-ours-eta50
.venv/bin/dlo eval $g --eta2 200 --out $t/2d-ours-eta200
.venv/bin/dlo eval --task 2d --goals $t/goals-2d.json --workers 2 --quiet --method ours-offline --out $t/2d-offline

# Goals in sequence (the branch crossing, the approach and the stuck recovery, services/controller/
# crossing.py, approach.py and stuck.py): the crossing's settings (stretch to 0.85 L, turn the ends 1 rad, a
# stall is < 10 % in 4 s) were set from a snap-through study of the twin from its straight start, then
# checked on these tuning goals before any reported goal ran; the approach was then tried on the first 12
# tuning goals and these sequences re-run with it (2d and real2d, to /tmp/tune2) before the reported ones.
# The goals files are kept in results/tuning/.
for task in 2d 3d real2d; do
  [ -f results/tuning/goals-$task.json ] || .venv/bin/dlo goals make --task $task --dlo test --count 100 --seed 1000 \
    --out results/tuning/goals-$task.json
  .venv/bin/dlo eval --task $task --method ours --goals results/tuning/goals-$task.json --sequence --quiet \
    --out ${t}2/sequence-$task-ours
done
# 3D refusals in the law (issue 28, services/tuned.py SPATIAL_LIMITS): chosen on two short, stiff, curved objects
# outside the training ranges, drawn for it (ood-5149, ood-5038; the reported ones are ood-1000 to 1002),
# 40 goals each in sequence; the "blocked-only" runs are the setting before (refused directions only blocked).
for o in ood-5149 ood-5038; do
  [ -f results/tuning/goals-3d-$o.json ] || .venv/bin/dlo goals make --task 3d --dlo $o --count 40 --seed 21 \
    --out results/tuning/goals-3d-$o.json
  .venv/bin/dlo eval --task 3d --method ours --goals results/tuning/goals-3d-$o.json --sequence --quiet \
    --out results/tuning/3d-sequence-$o
  .venv/bin/dlo eval --task 3d --method ours --goals results/tuning/goals-3d-$o.json --sequence --quiet \
    --config results/tuning/3d-refusals-blocked-only.json --out results/tuning/3d-sequence-$o-blocked-only
done

# Re-made with their cases (issue 26: every run commits cases.jsonl): the runs above whose full output went to
# /tmp/tune, each from its recorded parameters (--config its summary.json, which the re-made summary keeps) on the
# committed goals. Successes, task times and failed goals as committed; the errors from the 13th digit on (made on
# another processor before the kernels were pinned, services/kernels.py).
for run in 2d-offline 2d-ours-eta50 2d-ours-eta200; do
  method=$(python3 -c "import json; print(json.load(open('results/tuning/$run/summary.json'))['method'])")
  .venv/bin/dlo eval --task 2d --method $method --goals results/tuning/goals-2d.json --config results/tuning/$run/summary.json \
    --workers 1 --quiet --out results/tuning/$run
done
# The 3D ones the same way on results/tuning/goals-3d.json (3d-offline and the 3D damping runs not
# yet: about 10-30 min each at one worker).
for run in 3d-ours-paper 3d-ours-always 3d-ours-below 3d-ours-eta200 3d-ours-eta500; do
  method=$(python3 -c "import json; print(json.load(open('results/tuning/$run/summary.json'))['method'])")
  .venv/bin/dlo eval --task 3d --method $method --goals results/tuning/goals-3d.json --config results/tuning/$run/summary.json \
    --workers 1 --quiet --out results/tuning/$run
done
