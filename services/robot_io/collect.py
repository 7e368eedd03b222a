"""`dlo collect`: random end motion on the twin, recorded at 10 Hz into a dataset (services/robot_io/dataset.py).

The work is cut into episodes, each started from the straight start with its own random stream
(seed, object, episode), so the data depends only on the seed and never on how many workers ran it.
Workers are spawned processes (each with its own PyBullet client); the output appears only when done.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from pydantic import BaseModel, Field
from tqdm import tqdm

from schemas.paper import CONTROL_PERIOD_S
from schemas.tasks import DEFAULT_FEATURES, TaskName, task_spec
from services.robot_io.dataset import Dataset, save_dataset
from services.robot_io.motion import MotionConfig, RandomMotion
from services.robot_io.parallel import WorkerPool, cached_twin, ordered
from services.core.choices import DEFAULT_PHYSICS, PhysicsName
from services.robot_io.twin.catalogue import DLOParams

MAX_REFUSED_IN_A_ROW = 10
"""After this many undone steps in a row the episode goes back to the straight start (also after an
undone step whose hold left the object unhealthy)."""


class CollectConfig(BaseModel):
    task: TaskName = "2d"
    samples_per_dlo: int = Field(3000, ge=1, le=1_000_000)
    seed: int = Field(0, ge=0)
    workers: int = Field(2, ge=1, le=64)
    episode_steps: int = Field(300, ge=1, description="control steps from each straight start (30 s)")
    dt_s: float = Field(CONTROL_PERIOD_S, gt=0, le=1.0, description="control step, s")
    features: int = Field(DEFAULT_FEATURES, ge=1, le=64)
    physics: PhysicsName = Field(DEFAULT_PHYSICS, description="the twin's engine (services/robot_io/physics.py)")
    motion: MotionConfig = Field(default_factory=MotionConfig)


def work_units(n_objects: int, samples_per_dlo: int, episode_steps: int) -> list[tuple[int, int, int]]:
    """(object index, episode index, samples) for every episode, in output order."""
    units = []
    for obj in range(n_objects):
        for ep, start in enumerate(range(0, samples_per_dlo, episode_steps)):
            units.append((obj, ep, min(episode_steps, samples_per_dlo - start)))
    return units


def run_episode(cfg: CollectConfig, dlo: DLOParams, obj: int, episode: int, count: int) -> dict[str, np.ndarray]:
    """`count` samples of random motion from the straight start (deterministic in seed, obj, episode)."""
    robot = cached_twin(cfg.task, dlo, cfg.features, cfg.physics)
    spec, l, dt = task_spec(cfg.task), task_spec(cfg.task).l, cfg.dt_s
    robot.reset()
    motion = RandomMotion(spec, dlo.length_m, np.random.default_rng([cfg.seed, obj, episode]), cfg.motion)
    rows: dict[str, list] = {k: [] for k in ("x", "x_dot", "r_dot", "ends_pos", "ends_quat", "step",
                                             "grip_error_m", "max_bend_rad")}
    obs, step, refused = robot.observe(), 0, 0
    while len(rows["x"]) < count:
        pos, quat = robot.ends_pos, robot.ends_quat
        applied = robot.send_action(motion.next(pos, quat, dt), dt)
        step += 1
        if robot.last_problem:
            motion.reject()
            refused += 1
            # holding still from where the step was undone may settle past a limit: start over then
            if refused >= MAX_REFUSED_IN_A_ROW or robot.health_problem():
                robot.reset()
                refused, step = 0, step + 1  # the skipped step index keeps the runs apart
            obs = robot.observe()
            continue
        refused = 0
        new = robot.observe()
        x, x_next = obs.features[:, :l], new.features[:, :l]
        for k, v in (("x", x), ("x_dot", (x_next - x) / dt), ("r_dot", applied.r_dot), ("ends_pos", pos),
                     ("ends_quat", quat), ("step", step - 1), ("grip_error_m", obs.grip_error_m),
                     ("max_bend_rad", obs.max_bend_rad)):
            rows[k].append(v)
        obs = new
    out = {k: np.array(v) for k, v in rows.items()}
    out["dlo_id"] = np.full(count, obj)
    out["episode"] = np.full(count, episode)
    return out


def _run_unit(job: tuple) -> tuple[int, dict[str, np.ndarray]]:
    index, cfg_json, dlo_json, obj, episode, count = job
    cfg, dlo = CollectConfig.model_validate_json(cfg_json), DLOParams.model_validate_json(dlo_json)
    return index, run_episode(cfg, dlo, obj, episode, count)


def collect(cfg: CollectConfig, objects: list[DLOParams], out: str | Path | None = None, progress: bool = True,
            command: str = "", ray: str | None = None) -> Dataset:
    """Collect `samples_per_dlo` samples of each object; write `out` (atomically) when given. `ray`: run the
    episodes on that Ray cluster (services/robot_io/ray_pool.py) instead of `cfg.workers` local processes."""
    units = work_units(len(objects), cfg.samples_per_dlo, cfg.episode_steps)
    cfg_json = cfg.model_dump_json()
    jobs = [(i, cfg_json, objects[o].model_dump_json(), o, ep, n) for i, (o, ep, n) in enumerate(units)]
    started = time.perf_counter()
    with tqdm(total=len(objects) * cfg.samples_per_dlo, unit="sample", disable=not progress,
              desc=f"collect {cfg.task}") as bar, WorkerPool(min(cfg.workers, len(jobs)), ray) as pool:
        parts = ordered(pool.imap(_run_unit, jobs), len(jobs), lambda r: bar.update(len(r["x"])))
    arrays = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    meta = {
        "task": cfg.task, "physics": cfg.physics, "m": cfg.features, "seed": cfg.seed, "samples_per_dlo": cfg.samples_per_dlo,
        "dt_s": cfg.dt_s, "episode_steps": cfg.episode_steps, "objects": [o.model_dump() for o in objects],
        "motion": cfg.motion.model_dump(), "dof_names": task_spec(cfg.task).dof_names,
        "collect_seconds": round(time.perf_counter() - started, 1), "workers": cfg.workers, "command": command,
    }
    ds = Dataset(**arrays, dt_s=cfg.dt_s, meta=meta)
    if out is not None:
        save_dataset(out, ds)
    return ds
