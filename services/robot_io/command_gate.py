"""robot_io's own defence, behind the bus's access control: which velocity commands may move the robot (pure).

    gate = CommandGate(max_age_s=0.3)
    why = gate.check(cmd, now_ns=time.time_ns(), fault=robot.fault)   # "" admits it, else the reason

Refused: anything while a fault is latched; a command older than the deadman (by its stamp: the hosts'
clocks must agree to well within it, e.g. NTP; in lockstep a looser one); a sequence number at or below the
last one admitted for its goal (replayed, duplicated or overtaken; each goal counts on its own, and the first
command of a goal never seen before passes whatever its number: a restarted controller counts again from 0),
or more than MAX_SEQ_JUMP ahead of it (one forged number of 10^18 would lock the goal out); and every command
of a goal a fault interrupted: clearing the fault does not resume it, motion needs a new goal.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field

from schemas.messages import VelocityCommand

GOALS_REMEMBERED = 256
"""Goal ids kept (seen, interrupted); older ones are forgotten first."""
MAX_SEQ_JUMP = 1000
"""How far a goal's sequence number may jump ahead of its last admitted one: 100 s of commands lost at 10 Hz."""


def _remember(goals: OrderedDict, goal_id: str, value=None) -> None:
    goals[goal_id] = value
    goals.move_to_end(goal_id)
    while len(goals) > GOALS_REMEMBERED:
        goals.popitem(last=False)


@dataclass
class CommandGate:
    """`max_age_s`: the deadman on a command's stamp, s (None: off, as in lockstep)."""

    max_age_s: float | None = None
    last_goal: str | None = None
    seen: OrderedDict[str, int] = field(default_factory=OrderedDict)
    """goal id -> the last sequence number admitted for it"""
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
        last = self.seen.get(cmd.goal_id)
        if last is not None and cmd.seq <= last:
            return f"command {cmd.seq} of goal {cmd.goal_id!r} is out of order (last admitted {last})"
        if last is not None and cmd.seq - last > MAX_SEQ_JUMP:
            return (f"command {cmd.seq} of goal {cmd.goal_id!r} jumps {cmd.seq - last} ahead of the last admitted "
                    f"({last}; at most {MAX_SEQ_JUMP})")
        self.last_goal = cmd.goal_id
        _remember(self.seen, cmd.goal_id, cmd.seq)
        return ""
