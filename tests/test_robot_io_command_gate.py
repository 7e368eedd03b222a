"""robot_io's command gate: stale, out-of-order and faulted commands are ignored; a fault ends its goal for good."""

from __future__ import annotations

from schemas.messages import VelocityCommand
from services.robot_io.command_gate import CommandGate

NOW_NS = 1_000_000_000_000


def cmd(seq: int, goal: str = "g1", age_s: float = 0.0) -> VelocityCommand:
    return VelocityCommand(task="2d", seq=seq, goal_id=goal, r_dot=[0.01] + [0.0] * 5,
                           stamp_ns=NOW_NS - int(age_s * 1e9))


def test_fresh_commands_in_order_pass_and_stale_ones_do_not():
    gate = CommandGate(max_age_s=0.3)
    assert gate.check(cmd(1), NOW_NS, "") == ""
    assert gate.check(cmd(2, age_s=0.29), NOW_NS, "") == ""
    assert "old" in gate.check(cmd(3, age_s=0.31), NOW_NS, "")
    assert "future" in gate.check(cmd(4, age_s=-0.5), NOW_NS, "")
    assert gate.check(cmd(5), NOW_NS, "") == ""


def test_replayed_duplicated_or_overtaken_sequence_numbers_are_ignored():
    gate = CommandGate()
    assert gate.check(cmd(10), NOW_NS, "") == ""
    assert "out of order" in gate.check(cmd(10), NOW_NS, "")
    assert "out of order" in gate.check(cmd(9), NOW_NS, "")
    assert gate.check(cmd(11, goal="g2"), NOW_NS, "") == ""
    assert "out of order" in gate.check(cmd(8, goal="g1"), NOW_NS, "")  # a late command of the earlier goal


def test_a_restarted_controller_counts_from_zero_with_a_new_goal():
    gate = CommandGate()
    assert gate.check(cmd(500, goal=""), NOW_NS, "") == ""
    assert "out of order" in gate.check(cmd(1, goal=""), NOW_NS, "")
    assert gate.check(cmd(2, goal="fresh"), NOW_NS, "") == ""


def test_nothing_passes_while_a_fault_is_latched_and_clearing_does_not_resume_the_goal():
    gate = CommandGate()
    assert gate.check(cmd(1), NOW_NS, "") == ""
    assert "fault is latched" in gate.check(cmd(2), NOW_NS, "protective stop")
    assert "fault is latched" in gate.check(cmd(3, goal="other"), NOW_NS, "protective stop")
    assert "interrupted by a fault" in gate.check(cmd(4), NOW_NS, "")  # cleared: the goal stays ended
    assert gate.check(cmd(5, goal="g2"), NOW_NS, "") == ""  # motion needs a new goal


def test_a_fault_between_two_commands_still_ends_the_goal():
    gate = CommandGate()
    assert gate.check(cmd(1), NOW_NS, "") == ""
    gate.interrupt()  # latched and cleared before the next command arrived
    assert "interrupted by a fault" in gate.check(cmd(2), NOW_NS, "")
    assert gate.check(cmd(3, goal="g2"), NOW_NS, "") == ""


def test_each_goal_counts_on_its_own_so_a_huge_number_locks_nobody_out():
    gate = CommandGate()
    assert gate.check(cmd(41, goal="g1"), NOW_NS, "") == ""
    assert gate.check(cmd(10**18, goal="lock"), NOW_NS, "") == ""  # a new goal passes whatever its number
    assert gate.check(cmd(42, goal="g1"), NOW_NS, "") == ""  # ... and does not touch the running one's
    why = gate.check(cmd(10**18, goal="g1"), NOW_NS, "")
    assert "jumps" in why and "at most 1000" in why
    assert gate.check(cmd(43, goal="g1"), NOW_NS, "") == ""
    assert gate.check(cmd(43 + 1000, goal="g1"), NOW_NS, "") == ""  # 100 s of lost commands is not a forgery


def test_a_stamp_or_a_number_no_int64_holds_is_refused_when_decoded():
    from services.bus.typed import Invalid, decode

    for field, value in (("stamp_ns", 10**400), ("seq", 2**63), ("stamp_ns", 2**63)):
        data = cmd(1).model_dump() | {field: value}
        bad = decode(VelocityCommand, VelocityCommand.model_construct(**data).model_dump_json().encode())
        assert isinstance(bad, Invalid) and field in bad.error, bad
