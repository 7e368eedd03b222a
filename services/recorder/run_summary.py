"""What a recorded run did, from its decoded records (no I/O, no plotting): a summary per goal and the time
series `dlo record plot` draws.

    run = summarize_run(read_messages(path, topics=run_topics("sim")), "sim")
    for goal in run.goals:
        print(goal_line(goal))

Times are in s from the first record given; errors in m (the printed lines say cm).
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from typing import Iterable

from pydantic import ValidationError

from schemas.base import Message
from schemas.keys import CONTROLLER_STATUS, DEFAULT_RIG, GOAL, GOAL_OUTCOME, GOAL_RESPONSE, ROBOT_COMMAND
from schemas.messages import ControllerStatus, GoalOutcome, GoalResponse, GoalShape, VelocityCommand
from schemas.tasks import ANGULAR_AXES, task_spec
from services.recorder.records import invalid_topic

RUN_KEYS = (CONTROLLER_STATUS, GOAL, GOAL_RESPONSE, GOAL_OUTCOME, ROBOT_COMMAND)
SHORT_REASON_CHARS = 60

Timed = tuple[int, Message]
"""(log time in ns since the Unix epoch, message)"""


def run_topics(rig: str = DEFAULT_RIG) -> set[str]:
    """The topics a run summary reads: its five keys on `rig` and the topics of their invalid payloads."""
    keys = {k.on(rig) for k in RUN_KEYS}
    return keys | {invalid_topic(k) for k in keys}


@dataclass
class GoalSummary:
    """One goal as the recording tells it; None where the recording holds no such message (yet)."""

    goal_id: str
    arrival_s: float | None = None
    """when the GoalShape was received, s from the start of the run"""
    tolerance_m: float | None = None
    accepted: bool | None = None
    response_reason: str = ""
    outcome_s: float | None = None
    """when the GoalOutcome was received, s from the start of the run"""
    success: bool | None = None
    final_error_m: float | None = None
    task_time_s: float | None = None
    outcome_reason: str = ""


@dataclass
class Series:
    """Samples of one quantity: times in s from the start of the run, values in the quantity's unit."""

    t_s: list[float] = field(default_factory=list)
    values: list[float] = field(default_factory=list)


@dataclass
class RunSummary:
    rig: str
    start_ns: int | None
    """log time of the first record, ns since the Unix epoch (None: no records)"""
    goals: list[GoalSummary]
    task_error_m: Series
    """‖Δx‖ of every ControllerStatus, m; NaN while no goal runs, so a line breaks there"""
    velocity: dict[str, Series]
    """r_dot of every VelocityCommand per DoF (end0.vx, ...): m/s for linear axes, rad/s for angular ones"""
    skipped: Counter[str]
    """per topic: records that are InvalidMessage, or that no longer validate against their schema"""

    @property
    def status_count(self) -> int:
        return len(self.task_error_m.t_s)

    @property
    def command_count(self) -> int:
        return max((len(s.t_s) for s in self.velocity.values()), default=0)

    @property
    def end_s(self) -> float:
        """Time of the last status, command, goal arrival or outcome, s from the start of the run."""
        times = [*self.task_error_m.t_s[-1:], *(t for s in self.velocity.values() for t in s.t_s[-1:]),
                 *(t for g in self.goals for t in (g.arrival_s, g.outcome_s) if t is not None)]
        return max(times, default=0.0)

    @property
    def empty(self) -> bool:
        """No status, goal or command: nothing of this rig's run was recorded."""
        return not (self.status_count or self.goals or self.velocity)

    def velocity_of(self, angular: bool) -> dict[str, Series]:
        """The linear (m/s) or the angular (rad/s) axes of `velocity`."""
        return {name: s for name, s in self.velocity.items() if (name.split(".")[-1] in ANGULAR_AXES) == angular}


def seconds_since(start_ns: int, log_time_ns: int) -> float:
    return (log_time_ns - start_ns) / 1e9


def goal_summaries(messages: list[Timed], start_ns: int) -> list[GoalSummary]:
    """One summary per GoalShape, in arrival order (`messages` sorted by log time). A response goes to the
    first goal of its id without one; an outcome to the first goal of its id not rejected and without one (a
    goal replaced by another of the same id ends before the new one is answered). A response or outcome whose
    goal was not recorded gets a summary of its own."""
    goals: list[GoalSummary] = []

    def goal_for(goal_id: str, wants) -> GoalSummary:
        goal = next((g for g in goals if g.goal_id == goal_id and wants(g)), None)
        if goal is None:
            goal = GoalSummary(goal_id)
            goals.append(goal)
        return goal

    for log_time_ns, msg in messages:
        t_s = seconds_since(start_ns, log_time_ns)
        if isinstance(msg, GoalShape):
            goals.append(GoalSummary(msg.goal_id, arrival_s=t_s, tolerance_m=msg.tolerance_m))
        elif isinstance(msg, GoalResponse):
            goal = goal_for(msg.goal_id, lambda g: g.accepted is None)
            goal.accepted, goal.response_reason = msg.accepted, msg.reason
        elif isinstance(msg, GoalOutcome):
            goal = goal_for(msg.goal_id, lambda g: g.success is None and g.accepted is not False)
            goal.outcome_s, goal.success, goal.outcome_reason = t_s, msg.success, msg.reason
            goal.final_error_m, goal.task_time_s = msg.final_error_m, msg.task_time_s
    return goals


def task_error_series(messages: list[Timed], start_ns: int) -> Series:
    """‖Δx‖ (m) of every ControllerStatus in `messages`, NaN for ticks without a goal."""
    series = Series()
    for log_time_ns, msg in messages:
        if isinstance(msg, ControllerStatus):
            series.t_s.append(seconds_since(start_ns, log_time_ns))
            series.values.append(math.nan if msg.task_error_m is None else msg.task_error_m)
    return series


def velocity_series(messages: list[Timed], start_ns: int) -> dict[str, Series]:
    """r_dot of every VelocityCommand in `messages`, per DoF name of its task (m/s or rad/s)."""
    series: dict[str, Series] = {}
    for log_time_ns, msg in messages:
        if isinstance(msg, VelocityCommand):
            t_s = seconds_since(start_ns, log_time_ns)
            for name, value in zip(task_spec(msg.task).dof_names, msg.r_dot):
                s = series.setdefault(name, Series())
                s.t_s.append(t_s)
                s.values.append(value)
    return series


def summarize_run(records: Iterable[tuple[str, int, dict]], rig: str = DEFAULT_RIG) -> RunSummary:
    """The run on `rig` in `records` (topic, log time in ns, decoded JSON), in any order: records of other
    topics are ignored, InvalidMessage records and records that do not validate are counted and skipped."""
    models = {k.on(rig): k.message for k in RUN_KEYS}
    invalid = {invalid_topic(topic) for topic in models}
    skipped: Counter[str] = Counter()
    messages: list[Timed] = []
    start_ns: int | None = None
    for topic, log_time_ns, data in records:
        if topic not in models and topic not in invalid:
            continue
        start_ns = log_time_ns if start_ns is None else min(start_ns, log_time_ns)
        if topic in invalid:
            skipped[topic] += 1
            continue
        try:
            messages.append((log_time_ns, models[topic].model_validate(data)))
        except ValidationError:
            skipped[topic] += 1
    messages.sort(key=lambda m: m[0])
    start = start_ns or 0
    return RunSummary(rig, start_ns, goal_summaries(messages, start), task_error_series(messages, start),
                      velocity_series(messages, start), skipped)


def short(reason: str) -> str:
    return reason if len(reason) <= SHORT_REASON_CHARS else reason[: SHORT_REASON_CHARS - 1] + "…"


def response_text(goal: GoalSummary) -> str:
    """accepted, rejected (why), or no response."""
    if goal.accepted is None:
        return "no response"
    if goal.accepted:
        return "accepted"
    return f"rejected ({short(goal.response_reason)})" if goal.response_reason else "rejected"


def outcome_text(goal: GoalSummary) -> str:
    """success, failure (why), none yet (accepted or unanswered, not ended), or no outcome (rejected)."""
    if goal.success is None:
        return "no outcome" if goal.accepted is False else "none yet"
    if goal.success:
        return "success"
    return f"failure ({short(goal.outcome_reason)})" if goal.outcome_reason else "failure"


def goal_line(goal: GoalSummary) -> str:
    """One line for a terminal: id; response; outcome; final error, cm; task time, s ("-": not known)."""
    error = "-" if goal.final_error_m is None else f"{goal.final_error_m * 100:.2f} cm"
    task_time = "-" if goal.task_time_s is None else f"{goal.task_time_s:.2f} s"
    return (f"goal {goal.goal_id}: {response_text(goal)}; {outcome_text(goal)}; final error {error}; "
            f"task time {task_time}")


def plural(n: int, noun: str) -> str:
    return f"{n} {noun}" + ("" if n == 1 else "s")


def counts_line(run: RunSummary) -> str:
    """How many statuses, commands and goals the run has, and which records were skipped."""
    line = (f"{run.status_count} ControllerStatus, {run.command_count} VelocityCommand, "
            f"{plural(len(run.goals), 'goal')}")
    if run.skipped:
        line += (f"; skipped {plural(sum(run.skipped.values()), 'invalid record')} ("
                 + ", ".join(f"{topic} {n}" for topic, n in sorted(run.skipped.items())) + ")")
    return line
