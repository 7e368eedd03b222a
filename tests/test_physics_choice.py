"""`--physics pybullet|mujoco` reaches the twin from every command that builds one, and the Gymnasium ids' kwarg."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from services.cli import main
from services.robot_io.backends import make_robot
from services.robot_io.goals import load_goals
from services.robot_io.physics import make_twin, twin_class
from services.robot_io.twin import TwinRobot, resolve_one
from services.robot_io.twin_mujoco import MujocoTwinRobot


def test_the_choice_names_each_engine_once_and_refuses_others():
    assert twin_class("pybullet") is TwinRobot and twin_class("mujoco") is MujocoTwinRobot
    with pytest.raises(ValueError, match="unknown physics"):
        twin_class("bullet")
    assert isinstance(make_robot("twin", "3d", physics="mujoco", features=4), MujocoTwinRobot)
    with pytest.raises(ValueError, match="is for the twin"):
        make_robot("ur5", "real2d", physics="mujoco")


def test_robot_io_serves_the_twin_of_the_engine_it_is_given(monkeypatch):
    served = []
    monkeypatch.setattr("services.robot_io.service.serve", lambda robot, *a, **k: served.append(robot))
    for physics, cls in (("mujoco", MujocoTwinRobot), ("pybullet", TwinRobot)):
        result = CliRunner().invoke(main, ["robot-io", "--task", "3d", "--physics", physics, "--dlo", "train-2"])
        assert result.exit_code == 0, result.output
        assert type(served[-1]) is cls and served[-1].config.dlo.name == "train-2"
    result = CliRunner().invoke(main, ["robot-io", "--task", "2d", "--physics", "mujoco", "--camera"])
    assert result.exit_code == 2 and "PyBullet" in result.output


def test_collect_records_the_engine_and_its_data_come_from_it(tmp_path):
    runs = {}
    for physics in ("pybullet", "mujoco"):
        out = tmp_path / f"{physics}.npz"
        result = CliRunner().invoke(main, ["collect", "--task", "2d", "--dlo", "train-1", "--samples-per-dlo", "20",
                                           "--episode-steps", "20", "--workers", "1", "--physics", physics,
                                           "--out", str(out), "--quiet"])
        assert result.exit_code == 0, result.output
        with np.load(out) as z:
            runs[physics] = (json.loads(str(z["meta"])), z["x"].copy(), z["r_dot"].copy())
    assert runs["mujoco"][0]["physics"] == "mujoco" and runs["pybullet"][0]["physics"] == "pybullet"
    # the same commands (same seed), different engines: the shapes differ
    assert np.array_equal(runs["mujoco"][2], runs["pybullet"][2])
    assert np.abs(runs["mujoco"][1] - runs["pybullet"][1]).max() > 1e-4
    robot = make_twin("mujoco", "2d", dlo=resolve_one("train-1"))
    robot.connect()
    assert np.array_equal(robot.get_state().features, runs["mujoco"][1][0])  # the first sample: MuJoCo's start


def test_goals_made_on_an_engine_say_so_and_eval_and_sweep_run_on_it(tmp_path, monkeypatch):
    import services.experiment.runner as runner

    asked = []
    real = runner.cached_twin
    monkeypatch.setattr(runner, "cached_twin", lambda *a: asked.append(a[-1]) or real(*a))
    goals = tmp_path / "goals.json"
    result = CliRunner().invoke(main, ["goals", "make", "--task", "2d", "--dlo", "test", "--count", "1", "--workers", "1",
                                       "--motion-s", "1", "2", "--physics", "mujoco", "--out", str(goals)])
    assert result.exit_code == 0, result.output
    gf = load_goals(goals)
    assert gf.physics == "mujoco"
    run = ["eval", "--task", "2d", "--method", "ours-offline", "--goals", str(goals), "--workers", "1", "--budget-s", "0.3",
           "--quiet"]
    assert CliRunner().invoke(main, [*run, "--out", str(tmp_path / "a")]).exit_code == 0
    assert CliRunner().invoke(main, [*run, "--physics", "pybullet", "--out", str(tmp_path / "b")]).exit_code == 0
    assert asked == ["mujoco", "pybullet"]  # the goals file's engine, unless told otherwise
    assert json.loads((tmp_path / "b" / "summary.json").read_text())["parameters"]["physics"] == "pybullet"
    asked.clear()
    out = tmp_path / "sweep"
    result = CliRunner().invoke(main, ["sweep", "--task", "2d", "--objects", "1", "--goals-per-object", "1", "--workers", "1",
                                       "--methods", "ours-offline", "--budget-s", "0.3", "--physics", "mujoco", "--quiet",
                                       "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert asked == ["mujoco"] and load_goals(out / "objects" / "obj-0" / "goals.json").physics == "mujoco"
    assert json.loads((out / "summary.json").read_text())["physics"] == "mujoco"


def test_dlo_up_hands_the_engine_to_robot_io(tmp_path, monkeypatch):
    from services.launcher.compose import load_plan
    from services.launcher.stack import StackError

    plans = []

    def start(plan, timeout_s):
        plans.append(plan)
        raise StackError("not started in this test")

    monkeypatch.setattr("services.launcher.cli.start_detached", start)
    result = CliRunner().invoke(main, ["up", "--task", "3d", "--physics", "mujoco", "--run-dir", str(tmp_path),
                                       "--connect", "tcp/127.0.0.1:9"])
    assert result.exit_code == 1 and plans
    robot_io = {p.name: p for p in load_plan(plans[0].compose, plans[0].variables)}["robot_io"]
    assert robot_io.command[robot_io.command.index("--physics") + 1] == "mujoco"
    default = {p.name: p for p in load_plan(plans[0].compose, {})}["robot_io"]
    assert default.command[default.command.index("--physics") + 1] == "pybullet"
    result = CliRunner().invoke(main, ["up", "--physics", "mujoco", "--features", "vision", "--run-dir", str(tmp_path)])
    assert result.exit_code == 2 and "PyBullet" in result.output


def test_the_gymnasium_ids_take_the_engine():
    import gymnasium

    env = gymnasium.make("dlo/ShapeControl2D-v0", dlo="train-0", physics="mujoco", goal_motion_s=(0.5, 1.0))
    env.reset(seed=0)
    assert isinstance(env.unwrapped.robot, MujocoTwinRobot)
    env.close()
    env = gymnasium.make("dlo/ShapeControl2D-v0", dlo="train-0", goal_motion_s=(0.5, 1.0))
    env.reset(seed=0)
    assert type(env.unwrapped.robot) is TwinRobot
    env.close()
