"""Replay analysis of a real recording: `dlo replay rerun|play`, `dlo record report`, `dlo model eval --mcap`.

One sim-clock goal is recorded through `dlo up` once for the module; the report's two goals and fault are
hand-made records written to an MCAP file without a bus.
"""

from __future__ import annotations

import json
import time

import pytest
import zenoh

from conftest import dlo, free_port, wait_until
from schemas import keys
from schemas import messages as m
from services.bus import BusConfig
from services.recorder.mcap_file import McapFile
from services.recorder.reader import read_messages, unique_messages
from services.recorder.records import classify

T0_NS = 1_700_000_000 * 10**9


def record_one_goal(tmp, goals, clock: str, budget_s: float):
    """The MCAP directory of one 2D goal (of the goals file `goals`) run with `clock` by the stack of `dlo up`."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    run_dir, rec = tmp / "run", tmp / "rec"
    up = dlo("up", "--task", "2d", "--clock", clock, "--run-dir", str(run_dir), "--record-dir", str(rec),
             endpoint=endpoint)
    try:
        assert up.returncode == 0, up.stdout + up.stderr
        sent = dlo("goal", "send", str(goals), "--goal-id", "g0", "--time-budget-s", str(budget_s), endpoint=endpoint)
        assert sent.returncode == 0, sent.stdout + sent.stderr
        waited = dlo("goal", "wait", "--goal-id", "g0", "--quiet", "--timeout-s", "90", endpoint=endpoint)
        assert waited.returncode in (0, 1) and "goal 'g0'" in waited.stdout, waited.stdout + waited.stderr
    finally:
        down = dlo("down", "--run-dir", str(run_dir), endpoint=endpoint)
    assert down.returncode == 0, down.stderr
    assert list(rec.glob("*.mcap")), list(rec.iterdir())
    return rec


@pytest.fixture(scope="module")
def sim_recording(tmp_path_factory, goal_2d_file):
    """One 2D goal (8 s budget) in sim clock."""
    return record_one_goal(tmp_path_factory.mktemp("replay"), goal_2d_file, "sim", 8)


@pytest.mark.stack
def test_rerun_of_a_sim_goal_is_identical_and_a_changed_gain_differs_from_the_first_tick(sim_recording, tmp_path):
    same = dlo("replay", "rerun", str(sim_recording), "--json")
    assert same.returncode == 0, same.stdout + same.stderr
    report = json.loads(same.stdout)
    assert report["ticks"] > 50 and report["commands"] > 50
    assert report["max_command_diff"] == 0 and report["max_jacobian_diff"] == 0 and report["first_divergence"] is None
    assert report["goals"][0]["goal_id"] == "g0" and report["goals"][0]["stage_mismatches"] == 0
    how = [s["message"]["inputs"]["jacobian"] for s in _statuses(sim_recording) if s["message"]["inputs"]]
    assert how.count("pushed") > 0.8 * len(how), how  # the loop used the estimator's pushes, and re-runs the same

    # the gains of eq. 13 and of the start phase (the first stage of a planar goal), ten times smaller
    gains = tmp_path / "gains.json"
    gains.write_text(json.dumps({"law": {"alpha": 0.03}, "start": {"gain_1_s": 0.2}}))
    changed = dlo("replay", "rerun", str(sim_recording), "--config", str(gains), "--json")
    assert changed.returncode == 1, changed.stdout + changed.stderr
    diverged = json.loads(changed.stdout)
    first_tick = min(s["message"]["tick"] for s in _statuses(sim_recording) if s["message"]["inputs"])
    first = diverged["first_divergence"]
    assert (first["tick"], first["goal_time_s"], first["what"]) == (first_tick, 0.0, "command")
    assert first["max_abs_diff"] > 1e-3 and diverged["max_command_diff"] >= first["max_abs_diff"]
    assert diverged["max_jacobian_diff"] == 0  # the estimator learnt from the same recorded transitions


@pytest.mark.stack
def test_rerun_of_a_wall_clock_goal_is_identical_too(tmp_path, goal_2d_file):
    rec = record_one_goal(tmp_path, goal_2d_file, "wall", 15)
    learnt = [r.message for r in read_messages(rec, topics={keys.JACOBIAN_REPLY_LOG.on()}) if r.message.get("updated")]
    assert learnt, "the goal never reached the online updates: nothing to compare"
    same = dlo("replay", "rerun", str(rec), "--json")
    assert same.returncode == 0, same.stdout + same.stderr
    report = json.loads(same.stdout)
    assert report["max_command_diff"] == 0 and report["max_jacobian_diff"] == 0 and report["first_divergence"] is None
    how = [s["message"]["inputs"]["jacobian"] for s in _statuses(rec) if s["message"]["inputs"]]
    assert how.count("pushed") > 0.8 * len(how), how  # the loop used the estimator's pushes, and re-runs the same


def _statuses(rec):
    return [{"message": r.message} for r in read_messages(rec, topics={keys.CONTROLLER_STATUS.on()})
            if r.message.get("goal_id") == "g0"]


@pytest.mark.stack
def test_model_eval_scores_the_model_on_the_recorded_transitions(sim_recording):
    out = dlo("model", "eval", "--task", "2d", "--mcap", str(sim_recording))
    assert out.returncode == 0, out.stdout + out.stderr
    result = json.loads(out.stdout)
    requests = [r for r in read_messages(sim_recording, topics={keys.JACOBIAN_REQUEST_LOG.on()})
                if r.message.get("transition")]
    # every transition but those of the first ticks (no previous request of the goal) is a sample
    assert 0 < result["samples"] + result["samples_below_floor"] <= len(requests)
    assert result["samples"] + result["samples_below_floor"] >= len(requests) - 2
    assert 0 < result["relative_error"] < 1


@pytest.mark.stack
def test_train_from_mcap_makes_a_model_of_the_recorded_motion(sim_recording, tmp_path):
    model = tmp_path / "rig-2d.pt"
    out = dlo("train", "--from-mcap", str(sim_recording), "--task", "2d", "--out", str(model), "--q", "8",
              "--epochs", "2", "--quiet")
    assert out.returncode == 0 and model.exists(), out.stdout + out.stderr
    assert "training samples" in out.stdout and str(sim_recording) in out.stdout
    # in process from here (no interpreter start-up): the new model on the recording, and a re-run with it
    from services.estimator.model import load_checkpoint
    from services.estimator.recorded import recorded_samples
    from services.estimator.training import evaluate
    from services.replay.rerun import rerun

    assert evaluate(load_checkpoint(model), recorded_samples([sim_recording], "2d"))["samples"] > 50
    report = rerun([sim_recording], model_path=model)
    assert report.max_jacobian_diff > 0 and not report.identical and report.goals[0].ticks > 50


@pytest.mark.stack
def test_replay_play_under_another_rig_delivers_every_message_of_the_topics_in_order(sim_recording, router):
    recorded = [(r.topic, r.log_time_ns) for r in read_messages(sim_recording)
                if r.topic.startswith("dlo/sim/robot/")]
    payloads: dict[str, list[bytes]] = {}
    for channel, msg in unique_messages(sim_recording):
        if channel.topic.startswith("dlo/sim/robot/"):
            payloads.setdefault(channel.topic, []).append(bytes(msg.data))
    assert len(recorded) > 100 and {"dlo/sim/robot/state", "dlo/sim/robot/command"} <= set(payloads)
    span_s = (recorded[-1][1] - recorded[0][1]) / 1e9
    rate = max(span_s / 1.0, 1.0)  # about a second of playing
    got: dict[str, list[bytes]] = {}
    with zenoh.open(BusConfig(connect=[router]).zenoh_config()) as session:
        sub = session.declare_subscriber("dlo/other/**", lambda s: got.setdefault(str(s.key_expr), []).append(
            bytes(s.payload.to_bytes())))
        others = session.declare_subscriber("dlo/sim/robot/**", lambda s: got.setdefault("sim", []).append(b""))
        t0 = time.monotonic()
        played = dlo("replay", "play", str(sim_recording), "--rig", "other", "--topics", "robot/**",
                     "--rate", f"{rate:.3f}", "--quiet", endpoint=router)
        took_s = time.monotonic() - t0
        expected = {k.replace("dlo/sim/", "dlo/other/"): v for k, v in payloads.items()}
        complete = wait_until(lambda: {k: len(v) for k, v in got.items()} == {k: len(v) for k, v in expected.items()}, 10)
        sub.undeclare()
        others.undeclare()
    assert played.returncode == 0, played.stdout + played.stderr
    assert complete, ({k: len(v) for k, v in got.items()}, {k: len(v) for k, v in expected.items()})
    assert got == expected  # every message, byte for byte, in the recorded order, and nothing of rig sim
    assert took_s >= span_s / rate * 0.9  # the recorded timing, sped up by --rate


# -- record report on hand-made records --


def _write(path, items) -> None:
    f = McapFile(path, 1 << 20, {"test": "report"})
    for key, t_s, msg in items:
        f.write(classify(key.on(), msg.to_json_bytes(), T0_NS + round(t_s * 1e9)))
    f.finish()


def _state(seq: int, applied: list[float], clipped: bool = False, fault: str = "", command_seq: int | None = None):
    return m.EndEffectorState(task="2d", seq=seq, ends_pos=[[0, 0, 0], [0.5, 0, 0]], ends_quat=[[0, 0, 0, 1]] * 2,
                              r_dot_applied=applied, clipped=clipped, fault=fault, command_seq=command_seq)


def _status(goal_id: str, tick: int, latency_s: float, period_s: float) -> m.ControllerStatus:
    return m.ControllerStatus(phase="running", goal_id=goal_id, tick=tick, tick_latency_s=latency_s,
                              tick_period_s=period_s, task_error_m=0.1)


def _command(seq: int, goal_id: str, r_dot: list[float]) -> m.VelocityCommand:
    return m.VelocityCommand(task="2d", seq=seq, goal_id=goal_id, r_dot=r_dot)


def test_record_report_has_a_row_per_goal_with_its_faults_and_latencies(tmp_path):
    move, zero = [0.01, 0, 0, 0, 0, 0], [0.0] * 6
    shape = [[0.0, 0.1], [0.1, 0.1]]
    items = [
        (keys.GOAL, 0.0, m.GoalShape(goal_id="a", positions=shape, targets=[1, 2])),
        (keys.GOAL_RESPONSE, 0.01, m.GoalResponse(goal_id="a", accepted=True)),
        # latencies 1, 2, 3, 4 ms; periods 0.1, 0.1, 0.12, 0.08 s (std 14.142 ms)
        *[(keys.CONTROLLER_STATUS, 0.1 * (i + 1), _status("a", i + 1, 0.001 * (i + 1), p))
          for i, p in enumerate([0.1, 0.1, 0.12, 0.08])],
        (keys.ROBOT_COMMAND, 0.11, _command(1, "a", move)),
        (keys.ROBOT_STATE, 0.15, _state(1, move, clipped=True, command_seq=1)),
        (keys.ROBOT_COMMAND, 0.21, _command(2, "a", move)),
        (keys.ROBOT_STATE, 0.25, _state(2, zero, command_seq=2)),          # refused
        (keys.GOAL_OUTCOME, 0.5, m.GoalOutcome(goal_id="a", success=True, final_error_m=0.0123, task_time_s=0.3,
                                               result="succeeded", reason="settled")),
        (keys.GOAL, 1.0, m.GoalShape(goal_id="b", positions=shape, targets=[1, 2])),
        (keys.GOAL_RESPONSE, 1.01, m.GoalResponse(goal_id="b", accepted=True)),
        (keys.CONTROLLER_STATUS, 1.1, _status("b", 6, 0.005, 0.1)),
        (keys.ROBOT_COMMAND, 1.11, _command(3, "b", move)),
        (keys.ROBOT_STATE, 1.15, _state(3, zero, fault="protective stop", command_seq=3)),
        (keys.ROBOT_STATE, 1.25, _state(4, zero, fault="protective stop")),  # the same latch: one fault
        (keys.ROBOT_FAULT, 1.26, m.RobotFault(backend="twin", fault="")),
        (keys.GOAL_OUTCOME, 1.3, m.GoalOutcome(goal_id="b", success=False, final_error_m=0.2, result="failed",
                                               reason="robot fault: protective stop")),
    ]
    path = tmp_path / "two-goals.mcap"
    _write(path, items)
    out = dlo("record", "report", str(path), "--json")
    assert out.returncode == 0, out.stdout + out.stderr
    a, b = json.loads(out.stdout)
    assert {k: a[k] for k in ("goal_id", "outcome", "success", "final_error_cm", "task_time_s", "ticks", "commands",
                              "clipped_steps", "refused_steps", "faults")} == {
        "goal_id": "a", "outcome": "succeeded", "success": True, "final_error_cm": 1.23, "task_time_s": 0.3,
        "ticks": 4, "commands": 2, "clipped_steps": 1, "refused_steps": 1, "faults": 0}
    assert a["latency_p50_ms"] == pytest.approx(2.5) and a["latency_p99_ms"] == pytest.approx(3.97)
    assert a["tick_jitter_ms"] == pytest.approx(14.1421, abs=1e-3)
    assert (b["goal_id"], b["outcome"], b["success"], b["faults"], b["refused_steps"]) == ("b", "failed", False, 1, 1)
    assert b["latency_p50_ms"] == pytest.approx(5.0) and b["tick_jitter_ms"] is None  # one period: no spread
    csv_out = dlo("record", "report", str(path), str(path), "--csv")
    lines = csv_out.stdout.strip().splitlines()
    assert csv_out.returncode == 0 and len(lines) == 5 and lines[0].startswith("recording,goal_id,outcome,success")

    # a recording older than the tick inputs cannot be re-run, and says why
    old = dlo("replay", "rerun", str(path))
    assert old.returncode == 2 and "ControllerStatus.inputs" in old.stderr, old.stdout + old.stderr


def test_replay_play_onto_a_running_rig_refuses_what_its_loop_acts_on_unless_named(tmp_path, router):
    _write(tmp_path / "rec.mcap", [(keys.ROBOT_COMMAND, 0.0, _command(1, "g", [0.01] + [0.0] * 5)),
                                   (keys.CONTROLLER_STATUS, 0.1, _status("g", 1, 0.001, 0.1))])
    got: list[str] = []
    with zenoh.open(BusConfig(connect=[router]).zenoh_config()) as session:
        session.declare_subscriber("dlo/sim/**", lambda s: got.append(str(s.key_expr)))
        token = session.liveliness().declare_token("dlo/sim/alive/robot_io")  # rig sim runs
        play = lambda *a: dlo("replay", "play", str(tmp_path / "rec.mcap"), "--rate", "0", *a, endpoint=router)  # noqa: E731
        refused = play()
        assert refused.returncode == 2, refused.stdout + refused.stderr
        assert "rig sim is running" in refused.stderr and "dlo/sim/robot/command" in refused.stderr
        assert "controller/status" not in refused.stderr
        other = play("--rig", "bench")  # a rig of its own
        status_only = play("--topics", "controller/**")
        assert wait_until(lambda: "dlo/sim/controller/status" in got, 5)
        assert "dlo/sim/robot/command" not in got  # nothing of the refused play was put
        named = play("--allow", "robot/command")
        assert wait_until(lambda: "dlo/sim/robot/command" in got, 5)
        token.undeclare()
        assert wait_until(lambda: not list(session.liveliness().get("dlo/sim/alive/robot_io", timeout=1.0)), 5)
        assert play("--topics", "robot/**").returncode == 0  # nothing runs there now
    for done in (other, status_only, named):
        assert done.returncode == 0, done.stdout + done.stderr
