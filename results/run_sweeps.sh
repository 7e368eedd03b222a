#!/bin/sh
# The README's headline: ours over 10 objects drawn from the training distribution and never trained on
# (random-1000 to random-1009: --dlo random --seed 1), 100 goals each, both tasks, the reported settings.
# Resumable: run again on the same --out and only what is missing is made. About 50 and 80 min here (each
# sequence sweep about as long again on a quiet machine: its objects run two at a time).
# Run from the repository root.
set -e
.venv/bin/dlo sweep --task 2d --objects 10 --goals-per-object 100 --methods ours --dlo random --seed 1 --workers 2 --quiet --out results/sweep-2d
.venv/bin/dlo sweep --task 3d --objects 10 --goals-per-object 100 --methods ours --dlo random --seed 1 --workers 2 --quiet --out results/sweep-3d
# Goals in sequence (issue 28): the same objects and goals (the same seed makes the same ones; copied, not made
# again), each object's 100 goals one after another; then the out-of-distribution objects.
for t in 2d 3d; do mkdir -p results/sweep-$t-sequence && cp -rn results/sweep-$t/objects results/sweep-$t-sequence/; done
.venv/bin/dlo sweep --task 2d --objects 10 --goals-per-object 100 --methods ours --dlo random --seed 1 --workers 2 --sequence --quiet --out results/sweep-2d-sequence
.venv/bin/dlo sweep --task 3d --objects 10 --goals-per-object 100 --methods ours --dlo random --seed 1 --workers 2 --sequence --quiet --out results/sweep-3d-sequence
.venv/bin/dlo sweep --task 2d --objects 3 --goals-per-object 100 --methods ours --dlo ood --seed 1 --workers 2 --sequence --quiet --out results/sweep-2d-ood-sequence
.venv/bin/dlo sweep --task 3d --objects 3 --goals-per-object 100 --methods ours --dlo ood --seed 1 --workers 2 --sequence --quiet --out results/sweep-3d-ood-sequence
