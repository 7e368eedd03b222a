#!/bin/sh
# The README's headline: ours over 10 objects drawn from the training distribution and never trained on
# (random-1000 to random-1009: --dlo random --seed 1), 100 goals each, both tasks, the reported settings.
# Resumable: run again on the same --out and only what is missing is made. About 50 and 80 min here.
# Run from the repository root.
set -e
.venv/bin/dlo sweep --task 2d --objects 10 --goals-per-object 100 --methods ours --dlo random --seed 1 --workers 2 --quiet --out results/sweep-2d
.venv/bin/dlo sweep --task 3d --objects 10 --goals-per-object 100 --methods ours --dlo random --seed 1 --workers 2 --quiet --out results/sweep-3d
