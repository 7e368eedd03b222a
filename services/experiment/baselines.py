"""The paper's end-to-end baselines as per-goal controllers for the eval harness: each tick maps the state
and the goal straight to ṙ, with no start phase, crossing or recovery (those belong to ours, eq. 13).

- `MPCController` (fkm-mpc): MPPI (services/controller/mppi.py) on the learned biLSTM forward model.
- `SACController` (sac): the SAC policy's deterministic action on the environment's observation.

Both command within the rig's bounds (the environment's action space).
"""

from __future__ import annotations

import numpy as np

from schemas.tasks import TaskSpec
from services.controller.mppi import MPPI, MPPIConfig
from services.controller.step import Sample
from services.controller.validation import ValidGoal
from services.envs.shape_control import observation, velocity_bounds
from services.core.rig_limits import twin_rig


class MPCController:
    def __init__(self, task: TaskSpec, fkm, cfg: MPPIConfig, goal: ValidGoal, length_m: float, seed):
        self.goal = goal
        self.separation_m = twin_rig(task.name).separation_m(length_m)
        self.mppi = MPPI(task, cfg, fkm.predict_x_dot, velocity_bounds(task.name), seed=seed)

    def command(self, sample: Sample) -> np.ndarray:
        return self.mppi.command(sample.positions, sample.ends_pos, sample.ends_quat, self.goal.desired,
                                 self.goal.targets, self.separation_m)


class SACController:
    def __init__(self, policy, goal: ValidGoal, m: int):
        if list(goal.targets) != list(range(m)):
            raise ValueError("sac: the policy was trained on whole shapes; give every feature as a target")
        import torch

        self.torch, self.policy, self.goal = torch, policy, goal

    def command(self, sample: Sample) -> np.ndarray:
        """The actor's mean action, squashed and scaled to the bounds (SB3's predict without its overhead)."""
        obs = observation(sample.positions, sample.ends_pos, sample.ends_quat, self.goal.desired)
        with self.torch.no_grad():
            squashed = self.policy.actor({k: self.torch.as_tensor(v)[None] for k, v in obs.items()}, deterministic=True)
        return self.policy.unscale_action(squashed.numpy()[0]).astype(float)
