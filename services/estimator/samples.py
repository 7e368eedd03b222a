"""Transitions as the estimator uses them: the dataset arrays of services/robot_io/dataset.py, sliceable and translatable."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from schemas.paper import CONTROL_PERIOD_S


@dataclass
class Samples:
    """N transitions: state at t, the applied ṙ over [t, t+dt] and the resulting ẋ (SI units, world frame)."""

    task: str
    x: np.ndarray            # (N, m, l) feature positions, m
    x_dot: np.ndarray        # (N, m, l) m/s
    r_dot: np.ndarray        # (N, n) m/s, rad/s in the task's DoF order
    ends_pos: np.ndarray     # (N, 2, 3) m
    ends_quat: np.ndarray    # (N, 2, 4) xyzw
    dlo_id: np.ndarray       # (N,) int
    episode: np.ndarray | None = None   # (N,) run index; with `step`, says which samples chain in time
    step: np.ndarray | None = None      # (N,) control step within the run
    dt_s: float = CONTROL_PERIOD_S
    source: dict = field(default_factory=dict)   # where the data came from: file name, sha256, meta

    def __len__(self) -> int:
        return len(self.x)

    def subset(self, index) -> "Samples":
        return replace(self, x=self.x[index], x_dot=self.x_dot[index], r_dot=self.r_dot[index],
                       ends_pos=self.ends_pos[index], ends_quat=self.ends_quat[index], dlo_id=self.dlo_id[index],
                       episode=None if self.episode is None else self.episode[index],
                       step=None if self.step is None else self.step[index])

    def translated(self, offset_m: float) -> "Samples":
        """The same transitions with the whole scene moved by `offset_m` along each of the l axes."""
        l = self.x.shape[-1]
        shift = np.zeros(3)
        shift[:l] = offset_m
        return replace(self, x=self.x + shift[:l], ends_pos=self.ends_pos + shift)

    def objects(self) -> list[int]:
        return sorted(int(i) for i in np.unique(self.dlo_id))

    def chained(self) -> np.ndarray:
        """Indices i whose sample i + 1 continues the same run one step later (none without episode/step)."""
        if self.episode is None or self.step is None:
            return np.zeros(0, dtype=int)
        same = (self.episode[1:] == self.episode[:-1]) & (self.dlo_id[1:] == self.dlo_id[:-1])
        return np.flatnonzero(same & (self.step[1:] == self.step[:-1] + 1))


def concatenated(parts: list[Samples]) -> Samples:
    """One Samples of several of one task and one dt (episodes renumbered so they stay apart)."""
    if len(parts) == 1:
        return parts[0]
    first = parts[0]
    if any(p.task != first.task for p in parts) or any(abs(p.dt_s - first.dt_s) > 1e-9 for p in parts):
        raise ValueError("the data sets differ in task or step duration: " +
                         ", ".join(f"{p.source.get('file')} ({p.task}, {p.dt_s:g} s)" for p in parts))
    episodes, offset = [], 0
    for p in parts:
        e = p.episode if p.episode is not None else np.zeros(len(p), int)
        episodes.append(e + offset)
        offset += int(e.max()) + 1 if len(e) else 0
    cat = lambda name: np.concatenate([getattr(p, name) for p in parts])  # noqa: E731
    steps = [p.step if p.step is not None else np.arange(len(p)) for p in parts]
    return Samples(task=first.task, x=cat("x"), x_dot=cat("x_dot"), r_dot=cat("r_dot"), ends_pos=cat("ends_pos"),
                   ends_quat=cat("ends_quat"), dlo_id=cat("dlo_id"), episode=np.concatenate(episodes),
                   step=np.concatenate(steps), dt_s=first.dt_s,
                   source={"file": " + ".join(str(p.source.get("file")) for p in parts),
                           "samples": sum(len(p) for p in parts), "parts": [p.source for p in parts]})


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def load_samples(path: Path) -> Samples:
    """Read a `dlo collect` file (through robot_io's loader) into Samples, noting its name and hash."""
    from services.robot_io.dataset import load_dataset

    path = Path(path)
    ds = load_dataset(path)
    meta = ds.meta
    return Samples(task=meta["task"], x=np.asarray(ds.x, float), x_dot=np.asarray(ds.x_dot, float),
                   r_dot=np.asarray(ds.r_dot, float), ends_pos=np.asarray(ds.ends_pos, float),
                   ends_quat=np.asarray(ds.ends_quat, float), dlo_id=np.asarray(ds.dlo_id, int),
                   episode=np.asarray(ds.episode), step=np.asarray(ds.step), dt_s=float(ds.dt_s),
                   source={"file": path.name, "sha256": file_sha256(path), "samples": int(len(ds.x)),
                           "objects": meta.get("objects", []), "seed": meta.get("seed")})


def save_samples(path: Path, samples: Samples, meta: dict | None = None) -> Path:
    """Write Samples as a `dlo collect` file (robot_io's format), e.g. synthetic data for tests and benchmarks."""
    from services.robot_io.dataset import Dataset, save_dataset

    n = len(samples)
    return save_dataset(path, Dataset(
        x=samples.x, x_dot=samples.x_dot, r_dot=samples.r_dot, ends_pos=samples.ends_pos, ends_quat=samples.ends_quat,
        dlo_id=samples.dlo_id, episode=samples.episode if samples.episode is not None else np.zeros(n, int),
        step=samples.step if samples.step is not None else np.arange(n), grip_error_m=np.zeros((n, 2)),
        max_bend_rad=np.zeros(n), dt_s=samples.dt_s,
        meta={"task": samples.task, "m": int(samples.x.shape[1]), "seed": 0, **(meta or {})}))
