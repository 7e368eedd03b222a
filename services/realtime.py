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
import threading
import time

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
    if role not in LOOP_ROLES:  # a process beside the loop (a `dlo ur-sim` controller): the priority alone
        pass
    elif core is None:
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


class Rehearsal:
    """Runs `rehearse()` (a dry run of the work an event brings) `lead_s` before the next event of a periodic
    stream is due, so the real work finds its code and data in the caches.

    Why: on these machines, work that ran 0.17 ms back to back takes 0.7 ms after a 10 ms pause and 0.9 ms after
    100 ms, whether the core idled or spun meanwhile; only running the same code again restores it. The
    period is learnt from the arrivals (`arrived()`); a stream that is not periodic (lockstep, as fast as it
    goes) gets no rehearsals."""

    def __init__(self, rehearse, lead_s: float = 0.002, min_period_s: float = 0.05, max_period_s: float = 0.2):
        self.rehearse, self.lead_s = rehearse, lead_s
        self.min_period_s, self.max_period_s = min_period_s, max_period_s
        self._cond = threading.Condition()
        self._last: float | None = None
        self._period: float | None = None
        self.rehearsals = 0

    def arrived(self, t_mono_s: float) -> None:
        with self._cond:
            if self._last is not None:
                gap = t_mono_s - self._last
                self._period = gap if self.min_period_s <= gap <= self.max_period_s else None
            self._last = t_mono_s
            self._cond.notify_all()

    def due_mono_s(self) -> float | None:
        """When the next rehearsal is due (None: not periodic, or not known yet)."""
        with self._cond:
            if self._last is None or self._period is None:
                return None
            return self._last + self._period - self.lead_s

    def run(self, stop: threading.Event) -> None:
        """Rehearse before each expected event until `stop` (a thread of its own)."""
        rehearsed_for = None
        while not stop.is_set():
            with self._cond:  # a Condition's lock is re-entrant: due_mono_s() takes it again
                last, due = self._last, self.due_mono_s()
                if due is None or last == rehearsed_for:
                    due, wait = None, 0.5  # until the next arrival
                else:
                    wait = max(0.0, due - time.monotonic())
                # a new arrival meanwhile moves the schedule: start over
                if self._cond.wait_for(lambda: self._last != last or stop.is_set(), wait):
                    continue
            if due is not None:
                rehearsed_for = last
                try:
                    self.rehearse()
                    self.rehearsals += 1
                except Exception:  # noqa: BLE001 - a rehearsal must never take the service down
                    pass
