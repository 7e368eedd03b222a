"""The trained RBFN as plain arrays, and its checkpoint file.

A checkpoint is a `torch.save` of a dict holding only tensors and plain values, so it loads with
`torch.load(path, weights_only=True)` (no pickled objects):

    {"format": "dlo.rbfn/v1", "centres": (q, d), "widths": (q,), "weights": (m, n·l, q),
     "meta": {"task", "representation", "m", "l", "n", "q", "config": {...}, "data": {...}, ...}}
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from schemas.tasks import task_spec
from services.estimator import core

FORMAT = "dlo.rbfn/v1"
MODELS_DIR = Path(__file__).resolve().parent / "models"


def shipped_model_path(task: str) -> Path:
    """The model that ships in the package for `task`: services/estimator/models/rbfn-<task>.pt."""
    return MODELS_DIR / f"rbfn-{task}.pt"


@dataclass
class RBFNModel:
    task: str
    representation: str                  # "relative" (φ of eq. 7) or "absolute" ([x; r])
    centres: np.ndarray                  # (q, d)
    widths: np.ndarray                   # (q,)
    weights: np.ndarray                  # (m, n·l, q)
    meta: dict = field(default_factory=dict)

    @property
    def m(self) -> int:
        return self.weights.shape[0]

    @property
    def l(self) -> int:
        return int(self.meta["l"])

    @property
    def n(self) -> int:
        return self.weights.shape[1] // self.l

    @property
    def q(self) -> int:
        return self.weights.shape[2]

    @property
    def angular_scale(self) -> str:
        """With "length" the angular Jacobian columns are predicted per metre of object (J = J' diag(s),
        see core.dof_scales); with "none" the model is the paper's plain J(φ)."""
        return self.meta.get("angular_scale", "none")

    def dof_scales(self, positions, ends_pos) -> np.ndarray | None:
        """s of J = J' diag(s) for these states (..., n), or None when the model predicts J itself."""
        if self.angular_scale == "none":
            return None
        return core.dof_scales(core.object_length_estimate(positions, ends_pos), task_spec(self.task).angular_mask)

    @property
    def version(self) -> str:
        """`rbfn-<task>@<first 12 hex of the SHA-256 of the parameters>`: names the offline weights."""
        h = hashlib.sha256()
        for a in (self.centres, self.widths, self.weights):
            h.update(np.ascontiguousarray(a, dtype=np.float32).tobytes())
        return f"rbfn-{self.task}@{h.hexdigest()[:12]}"

    def inputs(self, positions, ends_pos, ends_quat) -> np.ndarray:
        return core.REPRESENTATIONS[self.representation](positions, ends_pos, ends_quat)

    def jacobians(self, positions, ends_pos, ends_quat, chunk: int = 4096) -> np.ndarray:
        """J_k for (..., m, l) states → (..., m, l, n), computed in chunks to bound memory."""
        phi = self.inputs(positions, ends_pos, ends_quat)
        scales = self.dof_scales(positions, ends_pos)
        flat = phi.reshape(-1, phi.shape[-1])
        out = np.concatenate([
            core.feature_jacobians(core.rbf_features(flat[s:s + chunk], self.centres, self.widths), self.weights, self.l)
            for s in range(0, len(flat), chunk)
        ]) if len(flat) else np.zeros((0, self.m, self.l, self.n))
        J = out.reshape(*phi.shape[:-1], self.m, self.l, self.n)
        return J if scales is None else J * scales[..., None, None, :]

    def predict_x_dot(self, positions, ends_pos, ends_quat, r_dot) -> np.ndarray:
        return core.predict_feature_velocities(self.jacobians(positions, ends_pos, ends_quat), np.asarray(r_dot, float))


def save_checkpoint(model: RBFNModel, path: Path) -> Path:
    import torch

    payload = {
        "format": FORMAT,
        "centres": torch.from_numpy(np.asarray(model.centres, np.float32)),
        "widths": torch.from_numpy(np.asarray(model.widths, np.float32)),
        "weights": torch.from_numpy(np.asarray(model.weights, np.float32)),
        "meta": {**model.meta, "task": model.task, "representation": model.representation,
                 "m": model.m, "l": model.l, "n": model.n, "q": model.q},
    }
    return save_weights(payload, path)


def save_weights(payload: dict, path: Path) -> Path:
    """`torch.save` of tensors and plain values, written under a .part name and renamed when complete."""
    import torch

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".part")
    torch.save(payload, tmp)
    tmp.replace(path)
    return path


def load_weights(path: Path, fmt: str) -> dict:
    """A file of `save_weights` whose "format" is `fmt` (weights only: no pickled objects); ValueError if not."""
    import torch

    payload = torch.load(Path(path), map_location="cpu", weights_only=True)
    if not isinstance(payload, dict) or payload.get("format") != fmt:
        raise ValueError(f"{path} is not a {fmt} file")
    return payload


def load_checkpoint(path: Path) -> RBFNModel:
    """Read a checkpoint written by `save_checkpoint` (weights only; raises ValueError when it is not one)."""
    payload = load_weights(path, FORMAT)
    meta = dict(payload["meta"])
    return RBFNModel(task=meta["task"], representation=meta["representation"],
                     centres=payload["centres"].double().numpy(), widths=payload["widths"].double().numpy(),
                     weights=payload["weights"].double().numpy(), meta=meta)
