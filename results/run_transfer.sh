#!/bin/sh
# Issue 25's transfer experiment (not yet run in full: the lead schedules it). The shipped models, trained on
# PyBullet data only, control the MuJoCo twin's objects: the headline sweeps' 10 objects (--dlo random --seed 1),
# 100 goals each made on MuJoCo, ours, ours w/o online and WLS. Then the same three methods on PyBullet for the
# same objects: resuming results/sweep-2d|3d runs only the methods they lack. Resumable, from the repository root.
# CPU estimates from this session's small runs (loaded machine): MuJoCo 2.3 s a case in 2D, 5.5 s in 3D;
# PyBullet (the headline sweeps) 5.9 and 9.3 s. So about 1.9 + 4.6 h of CPU for the MuJoCo sweeps and
# 3.3 + 5.2 h for the PyBullet methods added; with 2 workers, half that in wall time.
set -e
.venv/bin/dlo sweep --task 2d --objects 10 --goals-per-object 100 --methods ours,ours-offline,wls --physics mujoco --dlo random --seed 1 --workers 2 --quiet --out results/transfer-2d
.venv/bin/dlo sweep --task 3d --objects 10 --goals-per-object 100 --methods ours,ours-offline,wls --physics mujoco --dlo random --seed 1 --workers 2 --quiet --out results/transfer-3d
.venv/bin/dlo sweep --task 2d --objects 10 --goals-per-object 100 --methods ours,ours-offline,wls --dlo random --seed 1 --workers 2 --quiet --out results/sweep-2d
.venv/bin/dlo sweep --task 3d --objects 10 --goals-per-object 100 --methods ours,ours-offline,wls --dlo random --seed 1 --workers 2 --quiet --out results/sweep-3d
