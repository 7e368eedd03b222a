"""A rig's own motion as offline data: the transitions the estimator was taught during recorded runs.

    samples = recorded_samples(["runs/rec"], task="2d")       # Samples, as `dlo collect` would give them

Each JacobianRequest the estimator logged (dlo/<rig>/estimator/log/request) carries the transition that led to
its state (ẋ over the last step, ṙ as applied); the state before that step is the previous request of the
same goal. A pair becomes one sample when the previous request's features, moved by ẋ·dt, give the new
ones (the two are consecutive ticks; anything else was a gap the controller did not bridge either).
"""

from __future__ import annotations

from pathlib import Path
from typing import Iterable

import numpy as np

from schemas import keys
from schemas.keys import DEFAULT_RIG
from schemas.messages import JacobianRequest
from schemas.tasks import task_spec
from services.estimator.samples import Samples
from services.recorder.typed import typed_records

CONSECUTIVE_TOLERANCE_M = 1e-6
"""previous features + ẋ·dt must give the new features within this, m"""


def recorded_samples(paths: Iterable[str | Path], task: str, rig: str = DEFAULT_RIG) -> Samples:
    """The recorded transitions of `task` in `paths` (files or directories); one episode per goal."""
    paths = list(paths)
    spec = task_spec(task)
    rows: dict[str, list] = {k: [] for k in ("x", "x_dot", "r_dot", "ends_pos", "ends_quat", "episode", "step")}
    dts: list[float] = []
    prev: JacobianRequest | None = None
    episodes: dict[str, int] = {}
    steps: dict[str, int] = {}
    for rec in typed_records(paths, rig, (keys.JACOBIAN_REQUEST_LOG,)):
        req: JacobianRequest = rec.message
        if req.task != task:
            continue
        t = req.transition
        if prev is not None and t is not None and prev.goal_id == req.goal_id:
            x0, x1 = np.asarray(prev.positions, dtype=float), np.asarray(req.positions, dtype=float)
            x_dot = np.asarray(t.x_dot, dtype=float)
            if x0.shape == x1.shape == x_dot.shape and np.abs(x0 + x_dot * t.dt_s - x1).max() < CONSECUTIVE_TOLERANCE_M:
                episode = episodes.setdefault(req.goal_id, len(episodes))
                rows["x"].append(x0)
                rows["x_dot"].append(x_dot)
                rows["r_dot"].append(np.asarray(t.r_dot, dtype=float))
                rows["ends_pos"].append(np.asarray(prev.ends_pos, dtype=float))
                rows["ends_quat"].append(np.asarray(prev.ends_quat, dtype=float))
                rows["episode"].append(episode)
                rows["step"].append(prev.tick if prev.tick is not None else steps.get(req.goal_id, 0))
                steps[req.goal_id] = steps.get(req.goal_id, 0) + 1
                dts.append(t.dt_s)
        prev = req
    n = len(rows["x"])
    if n == 0:
        raise ValueError(f"no recorded transition of task {task} in {', '.join(map(str, paths))} (rig {rig}): "
                         "the estimator's request log (estimator/log/request) holds none")
    m = rows["x"][0].shape[0]
    keep = [i for i in range(n) if rows["x"][i].shape == (m, spec.l)]
    pick = lambda name, dtype=float: np.asarray([rows[name][i] for i in keep], dtype=dtype)  # noqa: E731
    return Samples(task=task, x=pick("x"), x_dot=pick("x_dot"), r_dot=pick("r_dot"), ends_pos=pick("ends_pos"),
                   ends_quat=pick("ends_quat"), dlo_id=np.zeros(len(keep), dtype=int), episode=pick("episode", int),
                   step=pick("step", int), dt_s=float(np.median(dts)),
                   source={"file": ", ".join(map(str, paths)), "recordings": [str(p) for p in paths],
                           "samples": len(keep)})
