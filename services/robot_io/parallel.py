"""Running many independent twin episodes on several cores: spawned workers, one cached twin per worker."""

from __future__ import annotations

import multiprocessing as mp
from typing import Callable, Iterable, Iterator

from services.core.choices import DEFAULT_PHYSICS
from services.robot_io.physics import make_twin
from services.robot_io.twin.catalogue import DLOParams

_TWINS: dict = {}  # per process: the twin of the object it worked on last


def cached_twin(task: str, dlo: DLOParams, features: int, physics: str = DEFAULT_PHYSICS):
    """A connected twin of `physics` for (task, object, m), reused across the episodes one worker runs."""
    key = (task, dlo.model_dump_json(), features, physics)
    if key not in _TWINS:
        for old in _TWINS.values():
            old.disconnect()
        _TWINS.clear()
        robot = make_twin(physics, task, dlo=dlo, features=features, render_table=False)
        robot.connect()
        _TWINS[key] = robot
    return _TWINS[key]


class WorkerPool:
    """Where independent jobs run: `workers` spawned processes (1: this process), or tasks on a Ray cluster
    when `ray` names one (services/robot_io/ray_pool.py). Open it once for many batches (`dlo sweep`): the
    processes, and the caches they fill (twin, model, goals), are started once; they start at the first batch.

        with WorkerPool(2) as pool:
            results = list(pool.imap(fn, jobs))

    `fn` must be a module-level function and each job picklable; spawn (never fork) keeps workers free of
    whatever the parent holds open (Zenoh sessions, PyBullet clients). Every job's result depends on the job
    alone, so where it ran never changes it."""

    def __init__(self, workers: int = 1, ray: str | None = None):
        self.workers, self.ray = workers, ray
        self._pool = None
        self._cluster = None

    def imap(self, fn: Callable, jobs: list) -> Iterator:
        """fn(job) for every job, in completion order."""
        if self.ray is not None:
            from services.robot_io.ray_pool import RayCluster

            if self._cluster is None:
                self._cluster = RayCluster(self.ray, self.workers)
            yield from self._cluster.imap(fn, jobs)
            return
        if self.workers <= 1 or (len(jobs) <= 1 and self._pool is None):
            yield from map(fn, jobs)
            return
        if self._pool is None:
            self._pool = mp.get_context("spawn").Pool(self.workers)
        yield from self._pool.imap_unordered(fn, jobs)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.terminate()
            self._pool = None
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None

    def __enter__(self) -> WorkerPool:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def ordered(results: Iterable[tuple[int, object]], n: int, on_each: Callable[[object], None] = lambda r: None) -> list:
    """Collect (index, result) pairs arriving in any order into a list by index."""
    out: list = [None] * n
    for i, res in results:
        out[i] = res
        on_each(res)
    return out
