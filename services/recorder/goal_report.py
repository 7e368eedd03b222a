"""One row per goal of a recording, streamed (`dlo record report`): how it ended, and how the loop ran meanwhile.

    for row in goal_rows(read_messages(path, topics=report_topics("sim")), "sim", recording=path.name):
        print(row["goal_id"], row["outcome"], row["latency_p99_ms"])

Records are read one at a time; only the running goal's tick latencies and periods are kept, so memory does
not grow with the recording. A goal runs from its GoalShape to its GoalOutcome (or the end of the recording):
robot states and faults in between count toward it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterable, Iterator

import numpy as np

from schemas import keys
from schemas.keys import DEFAULT_RIG
from services.controller.step import refused

REPORT_KEYS = (keys.GOAL, keys.GOAL_RESPONSE, keys.GOAL_OUTCOME, keys.CONTROLLER_STATUS, keys.ROBOT_STATE,
               keys.ROBOT_COMMAND, keys.ROBOT_FAULT)
COLUMNS = ("recording", "goal_id", "outcome", "success", "final_error_cm", "task_time_s", "ticks", "commands",
           "clipped_steps", "refused_steps", "faults", "latency_p50_ms", "latency_p99_ms", "tick_jitter_ms", "reason")
"""outcome: succeeded, failed, preempted, cancelled, rejected, or running (no outcome recorded);
latency: robot state to command (ControllerStatus.tick_latency_s), ms; tick jitter: standard deviation of the
controller's tick period, ms; refused steps: states whose applied velocity is zero for a non-zero command."""


def report_topics(rig: str = DEFAULT_RIG) -> set[str]:
    return {k.on(rig) for k in REPORT_KEYS}


@dataclass
class _Goal:
    recording: str
    goal_id: str
    row: dict = field(default_factory=dict)
    latencies_s: list[float] = field(default_factory=list)
    periods_s: list[float] = field(default_factory=list)
    ticks: int = 0
    commands: int = 0
    clipped: int = 0
    refused: int = 0
    faults: int = 0
    fault: str = ""  # the fault latched now (counted once per latch)
    answered: bool = False  # its GoalResponse was read

    def finish(self) -> dict:
        lat = np.asarray(self.latencies_s) * 1000
        per = np.asarray(self.periods_s) * 1000
        return {"recording": self.recording, "goal_id": self.goal_id, "outcome": "running", "success": None,
                "final_error_cm": None, "task_time_s": None, "ticks": self.ticks, "reason": "",
                **self.row, "commands": self.commands, "clipped_steps": self.clipped, "refused_steps": self.refused,
                "faults": self.faults,
                "latency_p50_ms": _round(np.percentile(lat, 50)) if lat.size else None,
                "latency_p99_ms": _round(np.percentile(lat, 99)) if lat.size else None,
                "tick_jitter_ms": _round(per.std()) if per.size > 1 else None}

    def fault_seen(self, fault: str) -> None:
        if fault and fault != self.fault:
            self.faults += 1
        self.fault = fault


def _round(v: float) -> float:
    return round(float(v), 4)


def goal_rows(records: Iterable[tuple[str, int, dict]], rig: str = DEFAULT_RIG, recording: str = "") -> Iterator[dict]:
    """The rows (dicts with COLUMNS) of the goals in `records` (topic, log time, decoded JSON), each when it
    ends (its outcome, its rejection, or the end of the records). The robot's states and faults count toward
    the newest goal; a preempted goal stays open until its outcome arrives."""
    topic = {k: k.on(rig) for k in REPORT_KEYS}
    goals: list[_Goal] = []  # open goals, oldest first (a replaced goal's outcome comes after its successor)
    sent: dict[int, np.ndarray] = {}  # command seq → ṙ, for the states that answer them

    def oldest(goal_id, wants=lambda g: True) -> _Goal | None:
        return next((g for g in goals if g.goal_id == goal_id and wants(g)), None)

    for t, _, msg in records:
        if t == topic[keys.GOAL]:
            goals.append(_Goal(recording, str(msg.get("goal_id", ""))))
            continue
        if not goals:
            continue
        newest = goals[-1]
        goal_id = str(msg.get("goal_id", ""))
        if t == topic[keys.GOAL_RESPONSE]:
            goal = oldest(goal_id, lambda g: not g.answered)
            if goal is not None:
                goal.answered = True
                if not msg.get("accepted", True):
                    goal.row.update(outcome="rejected", success=False, reason=msg.get("reason", ""))
                    goals.remove(goal)
                    yield goal.finish()
        elif t == topic[keys.GOAL_OUTCOME]:
            goal = oldest(goal_id, lambda g: g.answered) or oldest(goal_id)
            if goal is not None:
                err, task_time = msg.get("final_error_m"), msg.get("task_time_s")
                goal.row.update(outcome=msg.get("result") or ("succeeded" if msg.get("success") else "failed"),
                                success=bool(msg.get("success")), reason=msg.get("reason", ""),
                                final_error_cm=None if err is None else round(err * 100, 4),
                                task_time_s=None if task_time is None else round(task_time, 4))
                goals.remove(goal)
                yield goal.finish()
        elif t == topic[keys.CONTROLLER_STATUS]:
            goal = next((g for g in reversed(goals) if g.goal_id == goal_id), None)
            if goal is not None and msg.get("phase") in ("running", "holding"):
                goal.ticks += 1
                if msg.get("tick_latency_s") is not None:
                    goal.latencies_s.append(msg["tick_latency_s"])
                if msg.get("tick_period_s") is not None:
                    goal.periods_s.append(msg["tick_period_s"])
        elif t == topic[keys.ROBOT_COMMAND]:
            if len(sent) > 1000:  # states answer the newest commands: old ones are not needed
                sent.clear()
            sent[msg.get("seq")] = np.asarray(msg.get("r_dot", ()), dtype=float)
            if newest.goal_id == goal_id:
                newest.commands += 1
        elif t == topic[keys.ROBOT_STATE]:
            newest.clipped += bool(msg.get("clipped"))
            newest.refused += refused(sent.get(msg.get("command_seq")), np.asarray(msg.get("r_dot_applied", ()), dtype=float))
            newest.fault_seen(msg.get("fault", ""))
        elif t == topic[keys.ROBOT_FAULT]:
            newest.fault_seen(msg.get("fault", ""))
    for goal in goals:
        yield goal.finish()
