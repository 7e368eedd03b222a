"""Independent episodes as tasks on a Ray cluster: `--ray local|auto|ray://host:port`.

`local` starts a cluster of `workers` CPUs on this machine for the call and stops it after; `auto` joins
the cluster this machine belongs to (`ray start --head` or a worker node); `ray://host:port` connects to
a remote one through Ray Client (its nodes need this package installed). Ray is an optional extra
(`pip install 'dlo[ray]'`, about 250 MB): without `--ray` the local process pool runs the jobs.
"""

from __future__ import annotations

from typing import Callable, Iterator


def ray_init_args(address: str, workers: int) -> dict:
    """ray.init keyword arguments for `address` (local: a fresh cluster of `workers` CPUs)."""
    quiet = {"include_dashboard": False, "log_to_driver": False, "configure_logging": False}
    if address == "local":
        return {"address": "local", "num_cpus": max(1, workers), **quiet}
    return {"address": address, "log_to_driver": False, "configure_logging": False}


class RayCluster:
    """A Ray session for many batches: joined (or, `local`, started) at construction, left by `close`."""

    def __init__(self, address: str, workers: int):
        try:
            import ray
        except ImportError:
            raise RuntimeError("--ray needs Ray: pip install 'dlo[ray]'") from None
        self._ray = ray
        self._started_here = not ray.is_initialized()
        if self._started_here:
            ray.init(**ray_init_args(address, workers))

    def imap(self, fn: Callable, jobs: list) -> Iterator:
        """fn(job) for every job as a one-CPU Ray task, in completion order."""
        ray = self._ray
        task = ray.remote(num_cpus=1)(fn)
        pending = [task.remote(job) for job in jobs]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])

    def close(self) -> None:
        if self._started_here:
            self._ray.shutdown()
            self._started_here = False
