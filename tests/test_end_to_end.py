"""The whole stack over a real router in sim clock: `dlo up`, a goal from `dlo goals make`, `dlo down`.

The goal must succeed, a bad goal must be refused without moving the robot, and the MCAP of the run must
hold every kind of message the stack exchanges.
"""

from __future__ import annotations

import re

import pytest
import zenoh

from conftest import dlo, free_port, wait_until
from schemas import keys
from schemas.messages import EndEffectorState, VelocityCommand
from services.bus import Bus, BusConfig
from services.recorder.reader import read_messages

KINDS = {"FeaturePositions", "EndEffectorState", "VelocityCommand", "GoalShape", "GoalCancel", "GoalResponse",
         "GoalOutcome", "JacobianRequest", "JacobianReply", "ControllerStatus", "ServiceHealth", "InvalidMessage"}


@pytest.mark.stack
def test_a_goal_from_goals_make_succeeds_and_the_run_is_recorded(tmp_path, goal_2d_file):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    goals, run_dir, rec = goal_2d_file, tmp_path / "run", tmp_path / "rec"
    up = dlo("up", "--task", "2d", "--clock", "sim", "--run-dir", str(run_dir), "--record-dir", str(rec), endpoint=endpoint)
    try:
        assert up.returncode == 0, up.stdout + up.stderr
        with zenoh.open(BusConfig(connect=[endpoint]).zenoh_config()) as session:
            bus = Bus(session, "sim")
            commands, states = [], []
            bus.subscribe(keys.ROBOT_COMMAND, commands.append)
            state_box = bus.latest(keys.ROBOT_STATE)
            bus.subscribe(keys.ROBOT_STATE, states.append)
            first: EndEffectorState = state_box.wait_for(lambda s: True, 10)
            assert first is not None

            bad = dlo("goal", "send", "--positions", "[[5.0, 5.0]]", "--targets", "[0]", "--goal-id", "bad",
                      endpoint=endpoint)
            assert bad.returncode == 2 and "outside the workspace" in bad.stderr, bad.stdout + bad.stderr
            # Put once from this peer session, it must reach the recorder, which this session may not have
            # discovered yet (the controller's subscriber would match the goal key alone): only the
            # recorder's dlo/** matches this probe key.
            probe = session.declare_publisher("dlo/sim/test/recorder-probe")
            assert wait_until(lambda: probe.matching_status.matching, 10), "the recorder's subscriber is not known"
            probe.undeclare()
            session.put(bus.key(keys.GOAL), b"not json at all")  # recorded as invalid, refused
            cancel = dlo("goal", "cancel", endpoint=endpoint)  # nothing runs: ignored
            assert cancel.returncode == 0, cancel.stderr
            idle = dlo("status", "--once", endpoint=endpoint)
            assert idle.returncode == 0 and idle.stdout.startswith("idle"), idle.stdout + idle.stderr
            assert commands == [] and all(s.step == first.step for s in states)  # no motion from any of it

            sent = dlo("goal", "send", str(goals), "--index", "0", "--goal-id", "e2e", endpoint=endpoint)
            assert sent.returncode == 0, sent.stdout + sent.stderr
            waited = dlo("goal", "wait", "--goal-id", "e2e", "--quiet", "--timeout-s", "90", endpoint=endpoint, timeout=120)
            bus.undeclare_all()
        assert waited.returncode == 0, waited.stdout + waited.stderr
        final_cm = float(re.search(r"final task error ([\d.]+) cm", waited.stdout).group(1))
        assert final_cm < 5.0
        # `dlo goal wait` after the end still reports the outcome (from the controller's status)
        late = dlo("goal", "wait", "--quiet", endpoint=endpoint)
        assert late.returncode == 0 and "goal 'e2e' succeeded" in late.stdout, late.stdout + late.stderr
        moving = [c for c in commands if isinstance(c, VelocityCommand) and c.goal_id == "e2e"]
        assert len(moving) > 5
    finally:
        down = dlo("down", "--run-dir", str(run_dir), endpoint=endpoint)
    assert down.returncode == 0, down.stderr
    files = list(rec.glob("*.mcap"))
    assert files, f"no finished MCAP in {rec}: {list(rec.iterdir())}"
    recorded = list(read_messages(rec))
    kinds = {m.message.get("kind", "").split(".", 1)[-1].split("/")[0] for m in recorded}
    assert KINDS <= kinds, f"missing kinds: {KINDS - kinds}"
    outcomes = [m.message for m in recorded if m.message.get("kind", "").startswith("dlo.GoalOutcome")]
    assert [o["goal_id"] for o in outcomes if o["success"]] == ["e2e"]
    # lockstep: every command of the goal produced one state that names it
    cmd_seqs = {m.message["seq"] for m in recorded if m.topic.endswith("robot/command")}
    answered = {m.message.get("command_seq") for m in recorded if m.topic.endswith("robot/state")}
    assert cmd_seqs <= answered
