"""Real-time scheduling for the processes of the 10 Hz loop (`--realtime`): robot_io, estimator, controller.

Each asks, before it opens its bus session (Zenoh's threads inherit what the process has then), for
SCHED_FIFO at `priority` and, when the machine has a core for each loop process and one for the rest, a
core of its own. What the system refuses is said, not hidden: a container without CAP_SYS_NICE (or an
`rtprio` limit of 0) keeps normal scheduling, and a machine with fewer cores shares them (measured on 2
cores: the estimator and the controller pinned together on one core were no faster, and a process whose
threads all run SCHED_FIFO on one core can starve itself).

A runaway real-time thread cannot take the machine: RLIMIT_RTTIME ends a process whose real-time thread runs
`max_busy_s` without blocking (the kernel's own throttling, sched_rt_runtime_us, stays on as well).
"""

from __future__ import annotations

import os
import resource

from pydantic import BaseModel, Field

LOOP_ROLES = ("robot_io", "estimator", "controller")
"""The processes on the path from a robot state to its command, in core order."""


class Realtime(BaseModel):
    priority: int = Field(40, ge=1, le=98, description="SCHED_FIFO priority of the loop processes (1-98; the "
                                                       "kernel's own threads run at 50 and 99)")
    max_busy_s: float = Field(0.5, gt=0, description="a real-time thread that runs this long without blocking "
                                                     "ends its process (RLIMIT_RTTIME), s")


def loop_core(role: str, cpus: set[int]) -> int | None:
    """The core `role` gets to itself out of `cpus` (the last ones, in LOOP_ROLES order), or None when there
    are not enough for one per loop process and one for everything else."""
    if role not in LOOP_ROLES or len(cpus) < len(LOOP_ROLES) + 1:
        return None
    ordered = sorted(cpus)
    return ordered[len(ordered) - len(LOOP_ROLES) + LOOP_ROLES.index(role)]


def shared_cores(cpus: set[int]) -> set[int]:
    """The cores left to the processes outside the loop (router, recorder, vision, tools)."""
    if len(cpus) < len(LOOP_ROLES) + 1:
        return set(cpus)
    return set(sorted(cpus)[: len(cpus) - len(LOOP_ROLES)])


def keep_off_loop_cores(pid: int) -> None:
    """A process outside the loop (started by `dlo up --realtime`) runs on the cores the loop leaves free."""
    try:
        os.sched_setaffinity(pid, shared_cores(os.sched_getaffinity(pid)))
    except OSError:  # it exited already, or the system does not let us: it shares every core, as before
        pass


def leave_realtime() -> None:
    """Every thread of this process back to normal scheduling: for the way out, where the interpreter's and
    Zenoh's teardown may run long without blocking (under SCHED_FIFO that ends in RLIMIT_RTTIME's SIGXCPU)."""
    for tid in os.listdir("/proc/self/task"):
        try:
            os.sched_setscheduler(int(tid), os.SCHED_OTHER, os.sched_param(0))
        except OSError:  # the thread ended meanwhile
            pass


def enter_realtime(role: str, cfg: Realtime | None = None) -> list[str]:
    """Give this process real-time scheduling (and its core, see `loop_core`); returns what was done and what
    the system did not allow, a line each, for the service's log."""
    cfg = cfg or Realtime()
    said = []
    cpus = os.sched_getaffinity(0)
    core = loop_core(role, cpus)
    if core is None:
        said.append(f"{len(cpus)} core{'s' * (len(cpus) != 1)}: too few for one per loop process and one for the "
                    f"rest (needs {len(LOOP_ROLES) + 1}); sharing them")
    else:
        try:
            os.sched_setaffinity(0, {core})
            said.append(f"pinned to core {core}")
        except OSError as e:
            said.append(f"could not pin to core {core}: {e.strerror}")
    try:
        busy_us = int(cfg.max_busy_s * 1e6)
        resource.setrlimit(resource.RLIMIT_RTTIME, (busy_us, 2 * busy_us))
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(cfg.priority))
        said.append(f"SCHED_FIFO priority {cfg.priority}")
    except (OSError, ValueError) as e:
        said.append(f"real-time scheduling not allowed here ({getattr(e, 'strerror', None) or e}; it needs "
                    "CAP_SYS_NICE or an rtprio limit, e.g. `ulimit -r 99`): normal scheduling")
    return said
