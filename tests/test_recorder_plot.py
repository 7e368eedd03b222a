"""`dlo record plot`: the run summary of hand-made records, and the command on MCAP files written without a bus."""

from __future__ import annotations

import math
import random
from pathlib import Path

import pytest
from click.testing import CliRunner

from schemas import messages as m
from schemas.keys import CONTROLLER_STATUS, GOAL, GOAL_OUTCOME, GOAL_RESPONSE, ROBOT_COMMAND, Key
from services.recorder.cli import record
from services.recorder.mcap_file import McapFile
from services.recorder.records import classify, invalid_topic
from services.recorder.run_summary import counts_line, goal_line, summarize_run

T0_NS = 1_700_000_000 * 10**9
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
REJECTION = "target 3 is outside the workspace"
G1_LINE = "goal g1: accepted; success; final error 1.23 cm; task time 0.30 s"
G2_LINE = f"goal g2: rejected ({REJECTION}); no outcome; final error -; task time -"


def at(t_s: float) -> int:
    return T0_NS + round(t_s * 1e9)


def status(error_m: float | None, goal_id: str = "g1") -> m.ControllerStatus:
    return m.ControllerStatus(phase="idle" if error_m is None else "running", goal_id=goal_id, task_error_m=error_m)


def command(i: int) -> m.VelocityCommand:
    return m.VelocityCommand(task="2d", seq=i, goal_id="g1", r_dot=[0.01 * i, 0.0, 0.1 * i, 0.0, -0.01 * i, -0.2 * i])


def goal(goal_id: str, tolerance_m: float = 0.02) -> m.GoalShape:
    return m.GoalShape(goal_id=goal_id, positions=[[0.0, 0.1], [0.1, 0.1]], tolerance_m=tolerance_m)


def scenario(rig: str = "sim") -> list[tuple[str, int, m.Message]]:
    """(key, log time ns, message): goal g1 accepted and succeeded at 1.23 cm, then goal g2 rejected."""
    items: list[tuple[Key, float, m.Message]] = [
        (CONTROLLER_STATUS, 0.0, status(None, "")),
        (GOAL, 0.5, goal("g1")),
        (GOAL_RESPONSE, 0.51, m.GoalResponse(goal_id="g1", accepted=True, reason="2 targets")),
        *[(CONTROLLER_STATUS, 0.6 + 0.1 * i, status(e)) for i, e in enumerate([0.20, 0.10, 0.05, 0.015])],
        *[(ROBOT_COMMAND, 0.6 + 0.1 * i, command(i)) for i in range(4)],
        (GOAL_OUTCOME, 1.0, m.GoalOutcome(goal_id="g1", success=True, final_error_m=0.0123, task_time_s=0.3,
                                          elapsed_s=0.5, reason="settled")),
        (GOAL, 1.2, goal("g2")),
        (GOAL_RESPONSE, 1.21, m.GoalResponse(goal_id="g2", accepted=False, reason=REJECTION)),
        (CONTROLLER_STATUS, 1.3, status(None, "")),
    ]
    return [(key.on(rig), at(t_s), msg) for key, t_s, msg in items]


def decoded(items) -> list[tuple[str, int, dict]]:
    return [(key, t_ns, msg.model_dump(mode="json")) for key, t_ns, msg in items]


# -- the summary, no files --


def test_two_goals_one_succeeded_one_rejected_in_any_order():
    records = decoded(scenario())
    random.Random(1).shuffle(records)
    run = summarize_run(records)
    assert [goal_line(g) for g in run.goals] == [G1_LINE, G2_LINE]
    g1, g2 = run.goals
    assert math.isclose(g1.arrival_s, 0.5) and math.isclose(g1.outcome_s, 1.0) and g1.tolerance_m == 0.02
    assert (g2.accepted, g2.success, g2.outcome_s) == (False, None, None) and math.isclose(g2.arrival_s, 1.2)
    assert run.start_ns == T0_NS


def test_time_series_break_between_goals_and_split_linear_from_angular():
    run = summarize_run(decoded(scenario()))
    e = run.task_error_m
    assert run.status_count == 6 and [round(t, 3) for t in e.t_s] == [0.0, 0.6, 0.7, 0.8, 0.9, 1.3]
    assert math.isnan(e.values[0]) and math.isnan(e.values[-1]) and e.values[1:5] == [0.20, 0.10, 0.05, 0.015]
    linear, angular = run.velocity_of(angular=False), run.velocity_of(angular=True)
    assert list(linear) == ["end0.vx", "end0.vy", "end1.vx", "end1.vy"] and list(angular) == ["end0.wz", "end1.wz"]
    assert angular["end0.wz"].values == pytest.approx([0.0, 0.1, 0.2, 0.3])  # r_dot[2]: end 0's yaw
    assert linear["end1.vy"].values == pytest.approx([0.0, -0.01, -0.02, -0.03]) and linear["end1.vx"].values == [0.0] * 4
    assert [round(t, 3) for t in angular["end1.wz"].t_s] == [0.6, 0.7, 0.8, 0.9]
    assert run.command_count == 4


def test_invalid_records_and_other_rigs_are_skipped_and_counted():
    bad_outcome = (GOAL_OUTCOME.on(), at(0.7), {"kind": "dlo.GoalOutcome/v1", "goal_id": "g1"})  # no `success`
    invalid = (invalid_topic(GOAL.on()), at(0.8), m.InvalidMessage(key=GOAL.on(), error="x", payload_b64="").model_dump())
    run = summarize_run(decoded(scenario()) + decoded(scenario("lab")) + [bad_outcome, invalid])
    assert [goal_line(g) for g in run.goals] == [G1_LINE, G2_LINE]
    assert run.skipped == {GOAL_OUTCOME.on(): 1, invalid_topic(GOAL.on()): 1}
    assert counts_line(run) == ("6 ControllerStatus, 4 VelocityCommand, 2 goals; skipped 2 invalid records "
                                "(dlo/sim/goal/outcome 1, invalid/dlo/sim/goal 1)")


def test_a_goal_replaced_by_one_of_the_same_id_gets_its_own_outcome():
    items = [(GOAL.on(), at(0), goal("x")),
             (GOAL_RESPONSE.on(), at(0.1), m.GoalResponse(goal_id="x", accepted=True)),
             (GOAL.on(), at(1), goal("x", tolerance_m=0.01)),
             (GOAL_OUTCOME.on(), at(1.1), m.GoalOutcome(goal_id="x", success=False, final_error_m=0.2,
                                                         reason="replaced by goal 'x'")),
             (GOAL_RESPONSE.on(), at(1.2), m.GoalResponse(goal_id="x", accepted=True))]
    first, second = summarize_run(decoded(items)).goals
    assert goal_line(first) == "goal x: accepted; failure (replaced by goal 'x'); final error 20.00 cm; task time -"
    assert goal_line(second) == "goal x: accepted; none yet; final error -; task time -"
    assert second.tolerance_m == 0.01


# -- the command, on real MCAP files --


def write_recording(path: Path, items, garbage_on: str | None = None, finish: bool = True) -> Path:
    """The items through the recorder's own classification into an MCAP file (a .mcap.part if not `finish`)."""
    f = McapFile(path, chunk_bytes=10_000_000, metadata={"test": "plot"})
    for key, t_ns, msg in items:
        f.write(classify(key, msg.to_json_bytes(), receive_ns=t_ns))
    if garbage_on:
        f.write(classify(garbage_on, b"\x00 not json", receive_ns=items[-1][1] + 1))
    if finish:
        return f.finish()
    f.sync()
    return f.part_path


def plot(*args: str):
    return CliRunner().invoke(record, ["plot", *args])


@pytest.mark.slow
def test_plot_writes_a_png_next_to_the_file_and_prints_one_line_per_goal(tmp_path):
    path = write_recording(tmp_path / "run.mcap", scenario(), garbage_on=GOAL.on())
    result = plot(str(path))
    assert result.exit_code == 0, result.output
    png = tmp_path / "run.png"
    assert png.read_bytes().startswith(PNG_SIGNATURE)
    assert result.stdout.splitlines() == [
        G1_LINE, G2_LINE,
        "6 ControllerStatus, 4 VelocityCommand, 2 goals; skipped 1 invalid record (invalid/dlo/sim/goal 1)",
        f"plot: {png}"]


def test_a_directory_is_read_in_time_order_and_a_part_file_as_far_as_it_was_flushed(tmp_path):
    items = scenario()
    write_recording(tmp_path / "dlo-1-000.mcap", items[:6])
    write_recording(tmp_path / "dlo-1-001.mcap", items[6:])
    part = write_recording(tmp_path / "dlo-1-002.mcap", [(CONTROLLER_STATUS.on(), at(2), status(0.3))], finish=False)
    out = tmp_path / "out" / "run.png"
    out.parent.mkdir()
    result = plot(str(tmp_path), "--out", str(out))
    assert result.exit_code == 0, result.output
    assert result.stdout.splitlines()[:2] == [G1_LINE, G2_LINE] and out.read_bytes().startswith(PNG_SIGNATURE)
    assert f"left out: {part.name}" in result.stderr and "dlo record recover" in result.stderr

    result = plot(str(part))
    assert result.exit_code == 0, result.output
    assert "1 ControllerStatus, 0 VelocityCommand, 0 goals" in result.stdout and "no goal was recorded" in result.stdout
    assert f"{part.name} is unfinished" in result.stderr
    assert (tmp_path / "dlo-1-002.png").read_bytes().startswith(PNG_SIGNATURE)


def test_without_controller_status_the_rest_is_still_plotted_with_a_note(tmp_path):
    path = write_recording(tmp_path / "run.mcap", [i for i in scenario() if i[0] != CONTROLLER_STATUS.on()])
    result = plot(str(path))
    assert result.exit_code == 0, result.output
    assert result.stdout.splitlines()[:2] == [G1_LINE, G2_LINE]
    assert "no ControllerStatus on dlo/sim/controller/status" in result.stderr


def test_bad_input_fails_with_a_message_and_no_traceback(tmp_path):
    garbage = tmp_path / "garbage.mcap"
    garbage.write_bytes(b"this is not an MCAP file" * 10)
    lab = write_recording(tmp_path / "lab.mcap", scenario("lab"))
    (tmp_path / "empty").mkdir()
    for args, expected in [
        ([str(garbage)], f"Error: {garbage} is not an MCAP file"),
        ([str(lab)], "nothing to plot: no controller status, goal or velocity command of rig 'sim' in lab.mcap; "
                     "the recording has rig lab: try --rig lab"),
        ([str(tmp_path / "empty")], "no .mcap files in"),
        ([str(tmp_path / "missing.mcap")], "does not exist"),
    ]:
        result = plot(*args)
        assert result.exit_code != 0 and expected in result.output, result.output
        assert isinstance(result.exception, SystemExit) and "Traceback" not in result.output
    assert not list(tmp_path.glob("*.png"))
    assert plot(str(lab), "--rig", "lab").exit_code == 0


def test_info_refuses_a_file_that_is_not_mcap_instead_of_counting_nothing(tmp_path):
    garbage = tmp_path / "garbage.mcap"
    garbage.write_bytes(b"this is not an MCAP file" * 10)
    result = CliRunner().invoke(record, ["info", str(garbage)])
    assert result.exit_code == 1 and f"not an MCAP file: {garbage}" in result.output
    good = CliRunner().invoke(record, ["info", str(write_recording(tmp_path / "run.mcap", scenario()))])
    assert good.exit_code == 0 and "messages in 1 file(s)" in good.output
