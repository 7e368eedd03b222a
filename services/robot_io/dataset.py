"""The random-motion dataset `dlo collect` writes and `dlo train` reads: one .npz of the arrays in ARRAYS.

    ds = load_dataset("data/train-2d.npz")
    ds.x.shape, ds.x_dot.shape, ds.r_dot.shape      # (N, m, l), (N, m, l), (N, n)
    ds.meta["objects"][ds.dlo_id[0]]["length_m"]
    problems = check_dataset(ds)                    # [] for a sound file

Beyond the transitions (x, x_dot, r_dot, the end poses and the object of each) the file holds, per sample: `episode` (run from the straight start),
`step` (control step within it; consecutive steps chain: x[i] + x_dot[i]·dt = x[i+1]),
`grip_error_m` (N, 2) (each rod end's distance from its gripper at t, m) and `max_bend_rad` (N,)
(largest joint bend from rest at t, rad).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from schemas.paper import CONTROL_PERIOD_S

ARRAYS = ("x", "x_dot", "r_dot", "ends_pos", "ends_quat", "dlo_id", "episode", "step", "grip_error_m", "max_bend_rad")


@dataclass
class Dataset:
    x: np.ndarray  # (N, m, l) feature positions at t, m
    x_dot: np.ndarray  # (N, m, l) (x(t + dt) - x(t)) / dt, m/s
    r_dot: np.ndarray  # (N, n) applied velocity during [t, t + dt], task DoF order
    ends_pos: np.ndarray  # (N, 2, 3) m
    ends_quat: np.ndarray  # (N, 2, 4) x y z w
    dlo_id: np.ndarray  # (N,) index into meta["objects"]
    episode: np.ndarray  # (N,)
    step: np.ndarray  # (N,)
    grip_error_m: np.ndarray  # (N, 2)
    max_bend_rad: np.ndarray  # (N,)
    dt_s: float = CONTROL_PERIOD_S
    meta: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.x)

    @property
    def task(self) -> str:
        return self.meta["task"]

    def select(self, mask: np.ndarray) -> "Dataset":
        """The samples where `mask` holds (same meta)."""
        return Dataset(**{k: getattr(self, k)[mask] for k in ARRAYS}, dt_s=self.dt_s, meta=self.meta)

    def chained(self) -> np.ndarray:
        """Indices i whose next sample i + 1 continues the same run one step later."""
        same = (self.episode[1:] == self.episode[:-1]) & (self.dlo_id[1:] == self.dlo_id[:-1])
        return np.flatnonzero(same & (self.step[1:] == self.step[:-1] + 1))


def save_dataset(path: str | Path, ds: Dataset) -> Path:
    """Write atomically: the file appears under its name only when complete."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".part")
    with open(tmp, "wb") as f:
        np.savez(f, **{k: getattr(ds, k) for k in ARRAYS}, dt_s=np.float64(ds.dt_s), meta=json.dumps(ds.meta))
    os.replace(tmp, path)
    return path


def load_dataset(path: str | Path) -> Dataset:
    with np.load(path, allow_pickle=False) as z:
        missing = [k for k in ("x", "x_dot", "r_dot", "ends_pos", "ends_quat", "dlo_id", "dt_s", "meta") if k not in z]
        if missing:
            raise ValueError(f"{path}: not a dlo dataset (missing {', '.join(missing)})")
        n = len(z["x"])
        arrays = {k: z[k] if k in z else _default(k, n) for k in ARRAYS}
        ds = Dataset(**arrays, dt_s=float(z["dt_s"]), meta=json.loads(str(z["meta"])))
    for k in ARRAYS:
        if len(getattr(ds, k)) != n:
            raise ValueError(f"{path}: array {k} has {len(getattr(ds, k))} rows, x has {n}")
    return ds


def _default(name: str, n: int) -> np.ndarray:
    return {"episode": np.zeros(n, int), "step": np.arange(n), "grip_error_m": np.zeros((n, 2)),
            "max_bend_rad": np.zeros(n)}[name]


def check_dataset(ds: Dataset, max_grip_error_m: float = 0.004, max_bend_rad: float = 0.8) -> list[str]:
    """What is wrong with a dataset ([] when nothing): shapes, finiteness, x_dot against the motion of x,
    ends attached to their grippers, joints within their bend limit."""
    problems = []
    n, m, l = ds.x.shape
    if ds.x_dot.shape != ds.x.shape or ds.ends_pos.shape != (n, 2, 3) or ds.ends_quat.shape != (n, 2, 4):
        problems.append("array shapes disagree")
        return problems
    for k in ("x", "x_dot", "r_dot", "ends_pos", "ends_quat"):
        if not np.all(np.isfinite(getattr(ds, k))):
            problems.append(f"{k} has non-finite values")
    i = ds.chained()
    if len(i):
        err = np.abs(ds.x[i] + ds.x_dot[i] * ds.dt_s - ds.x[i + 1]).max()
        if err > 1e-9:
            problems.append(f"x_dot disagrees with the motion of x by up to {err:.2e} m over a step")
    if ds.grip_error_m.max(initial=0) > max_grip_error_m:
        problems.append(f"{int((ds.grip_error_m.max(axis=1) > max_grip_error_m).sum())} samples with an end "
                        f"more than {max_grip_error_m * 1000:.1f} mm off its gripper")
    if ds.max_bend_rad.max(initial=0) > max_bend_rad:
        problems.append(f"{int((ds.max_bend_rad > max_bend_rad).sum())} samples with a joint bent past {max_bend_rad} rad")
    lengths = np.array([o["length_m"] for o in ds.meta.get("objects", [])])
    if len(lengths):
        gap = lengths[ds.dlo_id] / (m + 1)  # arc length from an end to its nearest feature
        for end, feat in ((0, 0), (1, m - 1)):
            d = np.linalg.norm(ds.x[:, feat] - ds.ends_pos[:, end, :l], axis=1)
            bad = int((d > gap * 1.001 + max_grip_error_m).sum())
            if bad:
                problems.append(f"{bad} samples whose feature {feat} is farther than L/{m + 1} from end {end}")
    return problems
