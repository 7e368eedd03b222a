"""`dlo up --features vision`: the compose profile "vision", and vision in the loop end to end over a real router.

In sim clock a goal from `dlo goals make` must succeed with the controller following vision's features,
each tick acting on the features vision found in the frame of the very step the robot is at.
"""

from __future__ import annotations

import re

import numpy as np
import pytest

from conftest import dlo, free_port
from services.launcher.compose import DEFAULT_COMPOSE, load_plan
from services.launcher.stack import StackError, features_variables
from services.recorder.reader import read_messages


def compose_env(features: str, cameras: int = 1) -> dict[str, str]:
    v = features_variables(features, cameras)
    return {"COMPOSE_PROFILES": v["profiles"], "DLO_FEATURES": v["features"], "DLO_CAMERA_FLAG": v["camera_flag"],
            "DLO_CAMERAS": v["cameras"]}


def test_the_vision_profile_adds_vision_and_switches_camera_and_features():
    with_vision = {p.name: p for p in load_plan(DEFAULT_COMPOSE, compose_env("vision"))}
    assert list(with_vision) == ["router", "recorder", "robot_io", "vision", "estimator", "controller"]
    assert with_vision["vision"].command[:3] == ["dlo", "vision", "--source"]
    assert with_vision["robot_io"].command[-3:] == ["--camera", "--cameras", "1"]
    assert with_vision["controller"].command[-2:] == ["--features", "vision"]
    assert with_vision["vision"].supervision.ready == "alive"
    two = {p.name: p for p in load_plan(DEFAULT_COMPOSE, compose_env("vision", 2))}  # robot_io renders, vision fuses
    assert two["robot_io"].command[-3:] == ["--camera", "--cameras", "2"] and two["vision"].command[-2:] == ["--cameras", "2"]
    for env in (compose_env("twin"), {}):  # without the profile (and with Docker's defaults): ground truth, no frames
        plain = {p.name: p for p in load_plan(DEFAULT_COMPOSE, env)}
        assert "vision" not in plain
        assert plain["robot_io"].command[-3:] == ["--no-camera", "--cameras", "1"]
        assert plain["controller"].command[-2:] == ["--features", "twin"]
    with pytest.raises(StackError, match="--cameras is for --features vision"):
        features_variables("twin", 2)
    assert "vision" in [p.name for p in load_plan(DEFAULT_COMPOSE, {"COMPOSE_PROFILES": "*"})]


def test_depending_on_a_service_of_an_inactive_profile_says_so(tmp_path):
    f = tmp_path / "c.yaml"
    f.write_text("services:\n  a: {command: [x], profiles: [extra]}\n  b: {command: [y], depends_on: [a]}\n")
    with pytest.raises(ValueError, match="depends on a, which runs only with profile extra"):
        load_plan(f)
    assert [p.name for p in load_plan(f, {"COMPOSE_PROFILES": "other, extra"})] == ["a", "b"]


@pytest.mark.stack
def test_with_vision_in_the_loop_a_goal_from_goals_make_succeeds(tmp_path, goal_2d_file):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    goals, run_dir, rec = goal_2d_file, tmp_path / "run", tmp_path / "rec"
    up = dlo("up", "--task", "2d", "--clock", "sim", "--features", "vision", "--run-dir", str(run_dir), "--record-dir", str(rec),
             endpoint=endpoint)
    try:
        assert up.returncode == 0, up.stdout + up.stderr
        assert re.search(r"vision +pid +\d+ +running", up.stdout), up.stdout
        sent = dlo("goal", "send", str(goals), "--index", "0", "--goal-id", "seen", endpoint=endpoint)
        assert sent.returncode == 0, sent.stdout + sent.stderr
        waited = dlo("goal", "wait", "--goal-id", "seen", "--quiet", "--timeout-s", "90", endpoint=endpoint, timeout=120)
    finally:
        down = dlo("down", "--run-dir", str(run_dir), endpoint=endpoint)
    assert down.returncode == 0, down.stderr
    assert waited.returncode == 0, waited.stdout + waited.stderr
    assert float(re.search(r"final task error ([\d.]+) cm", waited.stdout).group(1)) < 5.0

    recorded = list(read_messages(rec))
    on = lambda suffix: [m.message for m in recorded if m.topic.endswith(suffix)]  # noqa: E731
    vision = {f["step"]: f for f in on("features/vision")}
    twin = {f["step"]: f for f in on("features/twin")}
    states = {s["step"]: s for s in on("robot/state")}
    commands = [c for c in on("robot/command") if c["goal_id"] == "seen"]
    requests = [r for r in on("estimator/log/request") if r["goal_id"] == "seen"]
    assert len(commands) > 5 and len(requests) >= len(commands)
    assert len(on("camera/frame")) >= len(commands)  # robot_io rendered a frame of every step
    # Vision saw the markers where they are (the twin's ground truth), within the 2 mm of its quality target.
    valid = [s for s, f in vision.items() if f["valid"] and s in twin]
    assert len(valid) >= 0.95 * len(vision)
    error_m = [np.linalg.norm(np.subtract(vision[s]["positions"], np.asarray(twin[s]["positions"])[:, :2]), axis=1).mean()
               for s in valid]
    assert 0 < np.mean(error_m) < 0.002
    # Lockstep: every tick acted on vision's features of the step the robot was at (its state gives the ends),
    # not on an older frame, and not on the ground truth.
    for r in requests:
        seen_at = {s for s, f in vision.items() if f["positions"] == r["positions"]}
        robot_at = {s for s, st in states.items() if st["ends_pos"] == r["ends_pos"]}
        assert seen_at & robot_at, f"features of step(s) {sorted(seen_at)}, robot at step(s) {sorted(robot_at)}"
        assert all(twin[s]["positions"] != r["positions"] for s in seen_at)
    # ... so the estimator got a transition (contiguous steps, features of the state's step) nearly every tick
    assert sum(r["transition"] is not None for r in requests) >= 0.9 * len(requests)
