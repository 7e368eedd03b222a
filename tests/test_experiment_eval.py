"""`dlo eval` end to end on a few short cases: every output file, the same outcome in process and
through the real services, and a controller service that runs the same start phase as the harness."""

from __future__ import annotations

import json
import shlex
import shutil
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from services.experiment.cli import eval_command, report_command
from services.robot_io.goals import load_goals, make_goals
from services.robot_io.twin.catalogue import resolve_one


@pytest.fixture(scope="module")
def goals_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("goals") / "goals-2d.json"
    make_goals("2d", resolve_one("test"), count=2, seed=7, motion_s=(3.0, 4.0)).save(path)
    return path


def run_eval(*args) -> None:
    result = CliRunner().invoke(eval_command, [*args, "--quiet"], catch_exceptions=False)
    assert result.exit_code == 0, result.output


def read_cases(out):
    return [json.loads(line) for line in (out / "cases.jsonl").read_text().splitlines()]


@pytest.mark.slow
def test_a_small_eval_writes_every_file(goals_file, tmp_path):
    out = tmp_path / "ours"
    run_eval("--task", "2d", "--method", "ours", "--goals", str(goals_file), "--out", str(out),
             "--workers", "2", "--budget-s", "4", "--eta2", "60")
    assert {p.name for p in out.iterdir()} >= {"cases.jsonl", "summary.json", "table.md", "errors.png"}
    cases = read_cases(out)
    assert [c["index"] for c in cases] == [0, 1]
    for c in cases:
        assert len(c["errors_m"]) == 41                        # t = 0, 0.1, …, 4 s
        assert c["final_error_m"] == pytest.approx(c["errors_m"][-1], abs=1e-6)
        assert c["errors_m"][-1] < c["initial_error_m"]        # it controls toward the goal
        assert 0 < c["start_phase_s"] <= 3.0                   # planar: the start phase ran first
    summary = json.loads((out / "summary.json").read_text())
    assert summary["task"] == "2d" and summary["method"] == "ours" and summary["cases"] == 2
    assert summary["successes"] == sum(c["success"] for c in cases)
    assert summary["offline_samples"] > 0
    assert summary["parameters"]["online"]["eta2"] == 60       # a flag reaches the method
    for key in ("avg_task_error_cm", "avg_task_time_s"):
        assert key in summary
    assert "| Ours (twin) |" in (out / "table.md").read_text()
    assert (out / "errors.png").read_bytes()[:4] == b"\x89PNG"
    # the recorded rerun command carries the effective settings (η2 = 60 is in the summary, not in its flags)
    rerun = shlex.split(summary["rerun_command"])
    assert "--eta2" not in rerun and rerun[:2] == ["dlo", "eval"]
    run_eval(*rerun[2:])
    again = json.loads(Path(f"{out}-rerun", "summary.json").read_text())
    assert again["parameters"] == summary["parameters"]
    assert [c["errors_m"] for c in read_cases(Path(f"{out}-rerun"))] == [c["errors_m"] for c in cases]


def test_wls_and_replay_run_without_a_model(goals_file, tmp_path):
    for method, budget in (("wls", "6"), ("replay", "3")):
        run_eval("--task", "2d", "--method", method, "--goals", str(goals_file), "--out", str(tmp_path / method),
                 "--cases", "1-1", "--workers", "1", "--budget-s", budget)
        assert json.loads((tmp_path / method / "summary.json").read_text())["offline_samples"] == 0
    (wls,), (replay,) = read_cases(tmp_path / "wls"), read_cases(tmp_path / "replay")
    assert len(wls["errors_m"]) == 61
    assert wls["probe_end_s"] == pytest.approx(wls["start_phase_s"] + 2 * 2 * 6 * 0.1)  # each DoF in turn, + then −
    goal = load_goals(goals_file).goals[1]
    start = load_goals(goals_file).start
    before = np.linalg.norm(np.subtract(start.ends_pos, goal.ends_pos))
    assert np.linalg.norm(np.subtract(replay["final_ends_pos"], goal.ends_pos)) < 0.5 * before  # heading there

    table = CliRunner().invoke(report_command, [str(tmp_path / "wls"), str(tmp_path / "replay")])
    assert table.exit_code == 0, table.output
    rows = {line.split(" | ")[0]: line for line in table.output.splitlines()}
    assert set(rows) >= {"| WLS (twin)", "| Replay (end poses) (twin)", "| Ours (paper, Obi)"}
    assert f"| {sum(c['success'] for c in (wls,))}/1 |" in rows["| WLS (twin)"]
    per_run = CliRunner().invoke(report_command, ["--runs", str(tmp_path / "wls"), str(tmp_path / "replay")])
    assert "| wls | 2d | wls |" in per_run.output and "| replay | 2d | replay |" in per_run.output
    shutil.copytree(tmp_path / "wls", tmp_path / "wls-again")
    twice = CliRunner().invoke(report_command, [str(tmp_path / "wls"), str(tmp_path / "wls-again")])
    assert twice.exit_code == 2 and "--runs" in twice.output             # two rows of one method: refused
    assert "no summary.json" in CliRunner().invoke(report_command, [str(tmp_path)]).output


def test_resume_keeps_the_finished_cases_and_runs_the_others(goals_file, tmp_path):
    args = ["--task", "2d", "--method", "replay", "--goals", str(goals_file), "--workers", "1", "--budget-s", "4"]
    run_eval(*args, "--out", str(tmp_path / "whole"))
    whole = read_cases(tmp_path / "whole")
    out = tmp_path / "resumed"
    out.mkdir()
    kept = {**whole[0], "final_error_m": 0.123}  # marked: a kept case is taken as it is, not run again
    (out / "cases.partial.jsonl").write_text(json.dumps(kept) + "\n" + json.dumps(whole[1])[:40])  # cut off
    run_eval(*args, "--out", str(out), "--resume")
    resumed = read_cases(out)
    assert [c["index"] for c in resumed] == [0, 1]
    timing = {"wall_s", "command_ms_mean", "command_ms_max"}
    same = lambda a, b: {k: v for k, v in a.items() if k not in timing} == {k: v for k, v in b.items() if k not in timing}  # noqa: E731
    assert resumed[0]["final_error_m"] == 0.123 and same(resumed[1], whole[1])  # the cut-off case ran again
    summary = json.loads((out / "summary.json").read_text())
    assert summary["resumed_cases"] == 1 and summary["cases"] == 2 and not (out / "cases.partial.jsonl").exists()


@pytest.mark.stack
def test_via_bus_reaches_the_same_outcome_as_in_process(goals_file, tmp_path):
    # updates at any error (in 3 s the error stays over the 10 cm the planar default waits for), and a step
    # cap other than the default: both must reach the services
    args = ["--task", "2d", "--method", "ours", "--goals", str(goals_file), "--cases", "1", "--budget-s", "3",
            "--online-below-m", "inf", "--max-step-gain", "0.5"]
    run_eval(*args, "--out", str(tmp_path / "local"), "--workers", "1")
    run_eval(*args, "--out", str(tmp_path / "bus"), "--via-bus")
    (local,), (bus,) = read_cases(tmp_path / "local"), read_cases(tmp_path / "bus")
    assert bus["via_bus"] and bus["success"] == local["success"]
    assert bus["final_error_m"] == pytest.approx(local["final_error_m"], abs=1e-6)
    assert bus["updates"] == local["updates"] > 0              # the online update acted the same number of times
    assert json.loads((tmp_path / "bus" / "summary.json").read_text())["parameters"]["online"]["max_step_gain"] == 0.5
    assert np.allclose(bus["errors_m"], local["errors_m"], atol=1e-6)


@pytest.mark.slow
def test_eval_with_vision_in_the_loop(tmp_path):
    goals = tmp_path / "goals-3d.json"
    make_goals("3d", resolve_one("test"), count=2, seed=7, motion_s=(2.0, 3.0)).save(goals)
    truth, seen = tmp_path / "twin", tmp_path / "vision"
    for out, features in ((truth, "twin"), (seen, "vision")):
        run_eval("--task", "3d", "--method", "ours", "--goals", str(goals), "--out", str(out), "--workers", "1",
                 "--budget-s", "2", "--features", features)
    by_truth, by_vision = read_cases(truth), read_cases(seen)
    for t, v in zip(by_truth, by_vision):
        assert v["features"] == "vision" and t["features"] == "twin"
        assert v["vision_frames"] == 20 and v["vision_held_steps"] == 0   # every tick saw every feature
        assert v["vision_mean_error_mm"] < 5.0                            # what the controller saw, against the truth
        assert v["initial_error_m"] == pytest.approx(t["initial_error_m"])  # scored on the true shape, both
        assert v["errors_m"] != t["errors_m"]                             # but steered by what the camera saw
        assert v["errors_m"][-1] < v["initial_error_m"]                   # toward the goal
    summary = json.loads((seen / "summary.json").read_text())
    assert summary["features"] == "vision" and summary["vision_frames"] == 40
    assert summary["parameters"]["features"] == "vision"
