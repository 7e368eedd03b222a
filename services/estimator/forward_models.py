"""Two nonlinear forward models for the offline comparison of the paper's Fig. 5: they predict ẋ from
(x, end poses, ṙ) directly, where the RBFN predicts J(φ) and then ẋ = Jṙ.

- MLP: the whole state and action in one vector, three hidden layers.
- biLSTM (after Yan et al. 2020): the object as a chain of nodes p0, x_1, …, x_m, p1; each node sees its
  own position with the action and end orientations, and a bidirectional LSTM passes information along
  the chain; each feature node reads out its velocity.

Both normalise inputs and outputs with training-set statistics and train with Adam on the MSE of the
normalised ẋ for a fixed number of gradient steps. The biLSTM is also the learned forward kinematics
model (FKM) of `dlo eval --method fkm-mpc`: `save_forward` / `load_forward` keep it in a weights-only
checkpoint, `shipped_fkm_path(task)` is the one in the package (`dlo train-fkm` makes one).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import BaseModel, Field

from services.estimator import core
from services.estimator.model import MODELS_DIR, load_weights, save_weights
from services.estimator.samples import Samples

FORMAT = "dlo.forward/v1"


def shipped_fkm_path(task: str) -> Path:
    """The forward model that ships in the package for `task`: services/estimator/models/bilstm-<task>.pt."""
    return MODELS_DIR / f"bilstm-{task}.pt"


class ForwardConfig(BaseModel):
    kind: Literal["mlp", "bilstm"]
    hidden: int | None = Field(None, ge=2, description="MLP layer width (default 256) / both LSTM directions "
                                                       "together (default 128)")
    steps: int = Field(3000, ge=1, description="gradient steps, whatever the training-set size")
    batch_size: int = Field(256, ge=1)
    lr: float = Field(1e-3, gt=0)
    seed: int = 0
    threads: int = Field(1, ge=1, description="torch CPU threads (small models: more threads mostly add overhead)")


def _node_inputs(x, ends_pos, ends_quat, r_dot) -> np.ndarray:
    """(N, m + 2, l + n + 2·l·l): per chain node its position, the action and both end orientations."""
    l = x.shape[-1]
    nodes = np.concatenate([ends_pos[:, :1, :l], x, ends_pos[:, 1:, :l]], axis=1)
    shared = np.concatenate([r_dot, core.orientation_encoding(ends_quat, l)], axis=1)
    return np.concatenate([nodes, np.repeat(shared[:, None, :], nodes.shape[1], axis=1)], axis=2)


def _flat_inputs(x, ends_pos, ends_quat, r_dot) -> np.ndarray:
    return np.concatenate([core.absolute_representation(x, ends_pos, ends_quat), r_dot], axis=1)


class ForwardModel:
    """ẋ̂ = f(x, ends, ṙ); `predict_x_dot` has the signature of RBFNModel's, so rollouts treat both alike."""

    def __init__(self, cfg: ForwardConfig):
        self.cfg = cfg
        self.net = None
        self.meta: dict = {}

    def _inputs(self, x, ends_pos, ends_quat, r_dot) -> np.ndarray:
        make = _node_inputs if self.cfg.kind == "bilstm" else _flat_inputs
        return make(np.asarray(x, float), np.asarray(ends_pos, float), np.asarray(ends_quat, float), np.asarray(r_dot, float))

    def _build(self, in_dim: int, m: int, l: int):
        from torch import nn

        h = self.cfg.hidden or (256 if self.cfg.kind == "mlp" else 128)
        if self.cfg.kind == "mlp":
            return nn.Sequential(nn.Linear(in_dim, h), nn.ReLU(), nn.Linear(h, h), nn.ReLU(),
                                 nn.Linear(h, h), nn.ReLU(), nn.Linear(h, m * l))

        class BiLSTM(nn.Module):
            def __init__(self):
                super().__init__()
                self.embed = nn.Sequential(nn.Linear(in_dim, h // 2), nn.ReLU())
                self.lstm = nn.LSTM(h // 2, h // 2, num_layers=2, batch_first=True, bidirectional=True)
                self.head = nn.Linear(h, l)

            def forward(self, nodes):
                out, _ = self.lstm(self.embed(nodes))
                return self.head(out[:, 1:-1]).reshape(len(nodes), -1)   # the m feature nodes

        return BiLSTM()

    def fit(self, samples: Samples) -> "ForwardModel":
        import torch

        torch.set_num_threads(self.cfg.threads)
        gen = torch.Generator().manual_seed(self.cfg.seed)
        torch.manual_seed(self.cfg.seed)
        inputs = self._inputs(samples.x, samples.ends_pos, samples.ends_quat, samples.r_dot)
        target = samples.x_dot.reshape(len(samples), -1)
        axes = tuple(range(inputs.ndim - 1))
        self.in_mean, self.in_std = inputs.mean(axes), inputs.std(axes) + 1e-6
        self.out_mean, self.out_std = target.mean(0), target.std(0) + 1e-6
        X = torch.as_tensor((inputs - self.in_mean) / self.in_std, dtype=torch.float32)
        Y = torch.as_tensor((target - self.out_mean) / self.out_std, dtype=torch.float32)
        self.shape = samples.x.shape[1:]
        self.net = self._build(X.shape[-1], *self.shape)
        opt = torch.optim.Adam(self.net.parameters(), lr=self.cfg.lr)
        batch = min(self.cfg.batch_size, len(X))
        per_epoch = math.ceil(len(X) / batch)
        step = 0
        while step < self.cfg.steps:
            order = torch.randperm(len(X), generator=gen)
            for s in range(per_epoch):
                b = order[s * batch:(s + 1) * batch]
                loss = torch.nn.functional.mse_loss(self.net(X[b]), Y[b])
                opt.zero_grad()
                loss.backward()
                opt.step()
                step += 1
                if step >= self.cfg.steps:
                    break
        self.net.eval()
        self.meta = {"train_samples": len(samples), "data": {k: samples.source.get(k) for k in ("file", "sha256", "samples")},
                     "task": samples.task}
        return self

    def predict_x_dot(self, x, ends_pos, ends_quat, r_dot) -> np.ndarray:
        import torch

        inputs = (self._inputs(x, ends_pos, ends_quat, r_dot) - self.in_mean) / self.in_std
        with torch.no_grad():
            out = self.net(torch.as_tensor(inputs, dtype=torch.float32)).double().numpy()
        return (out * self.out_std + self.out_mean).reshape(len(inputs), *self.shape)


def save_forward(model: ForwardModel, path: Path) -> Path:
    """A weights-only checkpoint (`torch.load(path, weights_only=True)`): the configuration, the normalisers,
    the network's state and plain metadata (task, training data, sample count)."""
    import torch

    f32 = lambda a: torch.from_numpy(np.asarray(a, np.float32))  # noqa: E731
    return save_weights({"format": FORMAT, "config": model.cfg.model_dump(), "shape": list(model.shape),
                         "meta": model.meta, "in_mean": f32(model.in_mean), "in_std": f32(model.in_std),
                         "out_mean": f32(model.out_mean), "out_std": f32(model.out_std),
                         "state": {k: v.detach().clone() for k, v in model.net.state_dict().items()}}, path)


def load_forward(path: Path) -> ForwardModel:
    """Read a checkpoint written by `save_forward` (ValueError when it is not one)."""
    payload = load_weights(path, FORMAT)
    model = ForwardModel(ForwardConfig(**payload["config"]))
    model.shape = tuple(payload["shape"])
    model.meta = dict(payload["meta"])
    for k in ("in_mean", "in_std", "out_mean", "out_std"):
        setattr(model, k, payload[k].double().numpy())
    state = payload["state"]
    in_dim = state["embed.0.weight" if model.cfg.kind == "bilstm" else "0.weight"].shape[1]
    model.net = model._build(in_dim, *model.shape)
    model.net.load_state_dict(state)
    model.net.eval()
    return model
