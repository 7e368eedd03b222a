"""The fkm-mpc baseline as a per-goal controller for the eval harness: each tick, MPPI (services/baselines/
mppi.py, its MPPIConfig) on the learned biLSTM forward model maps the state and the goal straight to ṙ, with no
start phase, crossing or recovery (those belong to ours, eq. 13), within the rig's bounds (the environment's
action space)."""

from __future__ import annotations

import numpy as np

from schemas.tasks import TaskSpec
from services.baselines.mppi import MPPI, MPPIConfig
from services.core.sample import Sample
from services.controller.validation import ValidGoal
from services.envs.shape_control import velocity_bounds
from services.core.rig_limits import twin_rig


class MPCController:
    def __init__(self, task: TaskSpec, fkm, cfg: MPPIConfig, goal: ValidGoal, length_m: float, seed):
        self.goal = goal
        self.separation_m = twin_rig(task.name).separation_m(length_m)
        self.mppi = MPPI(task, cfg, fkm.predict_x_dot, velocity_bounds(task.name), seed=seed)

    def command(self, sample: Sample) -> np.ndarray:
        return self.mppi.command(sample.positions, sample.ends_pos, sample.ends_quat, self.goal.desired,
                                 self.goal.targets, self.separation_m)
