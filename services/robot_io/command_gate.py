"""robot_io's own defence, behind the bus's access control: which velocity commands may move the robot (pure).

    gate = CommandGate(max_age_s=0.3)
    why = gate.check(cmd, now_ns=time.time_ns(), fault=robot.fault)   # "" admits it, else the reason

Refused: anything while a fault is latched; a command older than the deadman (by its stamp: the hosts'
clocks must agree to well within it, e.g. NTP); a sequence number at or below the last admitted one (replayed,
duplicated or overtaken), unless it is the first command of a goal never seen before (a restarted controller
counts again from 0); and every command of a goal a fault interrupted: clearing the fault does not resume
it, motion needs a new goal.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field

from schemas.messages import VelocityCommand

GOALS_REMEMBERED = 256
"""Goal ids kept (seen, interrupted); older ones are forgotten first."""


def _remember(goals: OrderedDict[str, None], goal_id: str) -> None:
    goals[goal_id] = None
    goals.move_to_end(goal_id)
    while len(goals) > GOALS_REMEMBERED:
        goals.popitem(last=False)


@dataclass
class CommandGate:
    """`max_age_s`: the deadman on a command's stamp, s (None: off, as in lockstep)."""

    max_age_s: float | None = None
    last_seq: int | None = None
    last_goal: str | None = None
    seen: OrderedDict[str, None] = field(default_factory=OrderedDict)
    interrupted: OrderedDict[str, None] = field(default_factory=OrderedDict)

    def interrupt(self) -> None:
        """A fault latched: the goal of the last admitted command is over."""
        if self.last_goal is not None:
            _remember(self.interrupted, self.last_goal)

    def check(self, cmd: VelocityCommand, now_ns: int, fault: str) -> str:
        """'' when `cmd` may be applied (and it becomes the last admitted), else why it is ignored."""
        if fault:
            self.interrupt()
            return f"a fault is latched ({fault}): nothing moves until it is cleared and a new goal starts"
        if cmd.goal_id in self.interrupted:
            return f"goal {cmd.goal_id!r} was interrupted by a fault: motion needs a new goal"
        if self.max_age_s is not None:
            age_s = (now_ns - cmd.stamp_ns) * 1e-9
            if abs(age_s) > self.max_age_s:
                when = "old" if age_s > 0 else "in the future"
                return f"command {cmd.seq} is {abs(age_s):.3f} s {when} (deadman {self.max_age_s:g} s)"
        new_goal = cmd.goal_id not in self.seen
        if not new_goal and self.last_seq is not None and cmd.seq <= self.last_seq:
            return f"command {cmd.seq} is out of order (last admitted {self.last_seq})"
        self.last_seq, self.last_goal = cmd.seq, cmd.goal_id
        _remember(self.seen, cmd.goal_id)
        return ""
