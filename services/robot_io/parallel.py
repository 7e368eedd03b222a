"""Running many independent twin episodes on several cores: spawned workers, one cached twin per worker."""

from __future__ import annotations

import multiprocessing as mp
from typing import Callable, Iterable, Iterator

from services.robot_io.twin.catalogue import DLOParams

_TWINS: dict = {}  # per process: the twin of the object it worked on last


def cached_twin(task: str, dlo: DLOParams, features: int):
    """A connected TwinRobot for (task, object, m), reused across the episodes one worker runs."""
    from services.robot_io.twin import TwinConfig, TwinRobot

    key = (task, dlo.model_dump_json(), features)
    if key not in _TWINS:
        for old in _TWINS.values():
            old.disconnect()
        _TWINS.clear()
        robot = TwinRobot(TwinConfig(task=task, dlo=dlo, features=features, render_table=False))
        robot.connect()
        _TWINS[key] = robot
    return _TWINS[key]


def imap_spawn(fn: Callable, jobs: list, workers: int, ray: str | None = None) -> Iterator:
    """fn(job) for every job, in completion order; `workers` spawned processes (1: in this process), or
    tasks on a Ray cluster when `ray` names one (services/robot_io/ray_pool.py).

    `fn` must be a module-level function and each job picklable; spawn (never fork) keeps workers free of
    whatever the parent holds open (Zenoh sessions, PyBullet clients). Every job's result depends on the job
    alone, so where it ran never changes it."""
    if ray is not None:
        from services.robot_io.ray_pool import imap_ray

        yield from imap_ray(fn, jobs, ray, workers)
        return
    if workers <= 1 or len(jobs) <= 1:
        yield from map(fn, jobs)
        return
    with mp.get_context("spawn").Pool(min(workers, len(jobs))) as pool:
        yield from pool.imap_unordered(fn, jobs)


def ordered(results: Iterable[tuple[int, object]], n: int, on_each: Callable[[object], None] = lambda r: None) -> list:
    """Collect (index, result) pairs arriving in any order into a list by index."""
    out: list = [None] * n
    for i, res in results:
        out[i] = res
        on_each(res)
    return out
