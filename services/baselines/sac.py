"""The paper's SAC baseline: Soft Actor-Critic (Haarnoja et al. 2018, stable-baselines3) trained on the
twin's Gymnasium environment (services/envs), and the small file its policy ships in.

    report = train_sac(SACTrainConfig(task="2d", steps=100_000), out="sac-2d.pt")
    policy = load_policy("sac-2d.pt")                  # stable-baselines3's SAC policy, actor loaded
    r_dot, _ = policy.predict(observation(...), deterministic=True)

Training runs the environment on the training objects (never the held-out one), random goals drawn as
`dlo goals make` draws them, in `envs` spawned processes. The policy file holds the actor's weights only
(`torch.load(path, weights_only=True)`), the network layout and the training record: a few hundred kB
where the whole model with critics, optimisers and replay buffer would be tens of MB.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from pydantic import BaseModel, Field

from schemas.tasks import TaskName
from services.core.sample import Sample
from services.controller.validation import ValidGoal

FORMAT = "dlo.sac-actor/v1"
MODELS_DIR = Path(__file__).resolve().parent / "models"


def shipped_policy_path(task: str) -> Path:
    """The SAC policy that ships in the package for `task`: services/baselines/models/sac-<task>.pt."""
    return MODELS_DIR / f"sac-{task}.pt"


class SACTrainConfig(BaseModel):
    task: TaskName = "2d"
    steps: int = Field(100_000, ge=1, description="environment steps (samples) to train on")
    envs: int = Field(2, ge=1, le=64, description="environments, each in its own spawned process")
    dlo: str = Field("train", description="objects the episodes draw from (a --dlo name)")
    seed: int = 0
    net_arch: list[int] = Field([256, 256], description="hidden layers of the actor and of each critic")
    learning_rate: float = Field(3e-4, gt=0)
    batch_size: int = Field(256, ge=1)
    gamma: float = Field(0.98, gt=0, le=1, description="discount per 0.1 s step")
    learning_starts: int = Field(2000, ge=0, description="random-action steps before the first update")
    gradient_steps: int = Field(1, ge=1, description="updates per vectorised step (of `envs` samples)")
    threads: int = Field(1, ge=1, description="torch CPU threads of the learner")


def _progress_callback(total: int, enabled: bool):
    from stable_baselines3.common.callbacks import BaseCallback
    from tqdm import tqdm

    class Progress(BaseCallback):
        def _on_training_start(self):
            self.bar = tqdm(total=total, unit="step", desc="sac", disable=not enabled)

        def _on_step(self) -> bool:
            self.bar.n = self.num_timesteps
            returns = [ep["r"] for ep in self.model.ep_info_buffer]
            if returns:
                self.bar.set_postfix(episode_return=f"{np.mean(returns):.0f}", refresh=False)
            self.bar.refresh()
            return True

        def _on_training_end(self):
            self.bar.close()

    return Progress()


def train_sac(cfg: SACTrainConfig, out: str | Path, progress: bool = True, command: str = "") -> dict:
    """Train, write the policy file `out`, and return the training record (also stored in the file)."""
    import torch
    from stable_baselines3 import SAC
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    from services.envs.shape_control import ShapeControlEnv

    torch.set_num_threads(cfg.threads)
    vec_cls = SubprocVecEnv if cfg.envs > 1 else DummyVecEnv
    vec_kwargs = {"start_method": "spawn"} if cfg.envs > 1 else None
    env = make_vec_env(ShapeControlEnv, n_envs=cfg.envs, seed=cfg.seed, env_kwargs={"task": cfg.task, "dlo": cfg.dlo},
                       vec_env_cls=vec_cls, vec_env_kwargs=vec_kwargs)
    started = time.perf_counter()
    try:
        model = SAC("MultiInputPolicy", env, learning_rate=cfg.learning_rate, buffer_size=max(cfg.steps, 1),
                    learning_starts=cfg.learning_starts, batch_size=cfg.batch_size, gamma=cfg.gamma, train_freq=1,
                    gradient_steps=cfg.gradient_steps, policy_kwargs={"net_arch": list(cfg.net_arch)}, seed=cfg.seed,
                    device="cpu", verbose=0)
        model.learn(total_timesteps=cfg.steps, callback=_progress_callback(cfg.steps, progress))
        returns = [float(ep["r"]) for ep in model.ep_info_buffer]
        record = {"config": cfg.model_dump(), "steps": int(model.num_timesteps), "wall_s": round(time.perf_counter() - started, 1),
                  "episodes": int(model._episode_num), "last_episodes_mean_return": float(np.mean(returns)) if returns else None,
                  "stable_baselines3": __import__("stable_baselines3").__version__, "command": command}
        save_policy(model.policy, out, record)
    finally:
        env.close()
    return record


def save_policy(policy, path: str | Path, record: dict) -> Path:
    """The actor's weights and the record, weights only."""
    from services.estimator.model import save_weights

    return save_weights({"format": FORMAT, "record": record,
                         "actor": {k: v.detach().clone() for k, v in policy.actor.state_dict().items()}}, path)


def read_record(path: str | Path) -> dict:
    """The training record of a policy file (config, steps, wall time, episodes, command)."""
    from services.estimator.model import load_weights

    return load_weights(path, FORMAT)["record"]


def load_policy(path: str | Path, m: int = 8):
    """stable-baselines3's SAC policy for the file's task with the file's actor (the critics stay untrained:
    acting needs only the actor)."""
    from gymnasium import spaces
    from stable_baselines3.sac.policies import MultiInputPolicy

    from services.envs.shape_control import observation_space, velocity_bounds
    from services.estimator.model import load_weights

    payload = load_weights(path, FORMAT)
    cfg = SACTrainConfig(**payload["record"]["config"])
    bounds = velocity_bounds(cfg.task).astype(np.float32)
    policy = MultiInputPolicy(observation_space(cfg.task, m), spaces.Box(-bounds, bounds, dtype=np.float32),
                              lr_schedule=lambda _: 0.0, net_arch=list(cfg.net_arch))
    policy.actor.load_state_dict(payload["actor"])
    policy.set_training_mode(False)
    policy.record = payload["record"]
    return policy


class SACController:
    """The sac baseline as a per-goal controller for the eval harness: the policy's deterministic action on the
    environment's observation, within the rig's bounds (its action space)."""

    def __init__(self, policy, goal: ValidGoal, m: int):
        if list(goal.targets) != list(range(m)):
            raise ValueError("sac: the policy was trained on whole shapes; give every feature as a target")
        import torch

        from services.envs.shape_control import observation  # gymnasium: only for a run that uses the policy

        self.torch, self.policy, self.goal, self.observation = torch, policy, goal, observation

    def command(self, sample: Sample) -> np.ndarray:
        """The actor's mean action, squashed and scaled to the bounds (SB3's predict without its overhead)."""
        obs = self.observation(sample.positions, sample.ends_pos, sample.ends_quat, self.goal.desired)
        with self.torch.no_grad():
            squashed = self.policy.actor({k: self.torch.as_tensor(v)[None] for k, v in obs.items()}, deterministic=True)
        return self.policy.unscale_action(squashed.numpy()[0]).astype(float)
