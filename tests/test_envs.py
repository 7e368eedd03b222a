"""The twin's Gymnasium environment: Gymnasium's own checker, seeded resets, reward, termination, truncation."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from services.envs.shape_control import ShapeControlEnv, velocity_bounds
from services.robot_io.goals import load_goals

ROOT = Path(__file__).resolve().parents[1]
GOALS_2D = ROOT / "results" / "goals-2d.json"


def test_the_environment_passes_gymnasiums_checker():
    env = ShapeControlEnv(task="2d", goals=GOALS_2D)
    try:
        check_env(env, skip_render_check=True)
    finally:
        env.close()


def test_import_gymnasium_alone_registers_the_ids_through_the_entry_point(tmp_path):
    # a fresh interpreter outside the repository: only the installed package's `gymnasium.envs` entry point
    # can have registered the ids before make
    snippet = ("import sys, gymnasium\n"
               "assert 'services.envs' in sys.modules, 'the plugin did not load'\n"
               "env = gymnasium.make('dlo/ShapeControl2D-v0')\n"
               "obs, info = env.reset(seed=3)\n"
               "print(env.spec.id, obs['features'].shape, info['object'])\n")
    out = subprocess.run([sys.executable, "-c", snippet], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split()[:3] == ["dlo/ShapeControl2D-v0", "(8,", "2)"], out.stdout
    assert out.stdout.split()[3].startswith("train-")          # a training object, never the held-out one


def test_the_ids_make_the_tasks_environments():
    env = gymnasium.make("dlo/ShapeControl3D-v0", goals=str(ROOT / "results" / "goals-3d.json"))
    try:
        obs, info = env.reset(seed=1, options={"index": 4})
        assert obs["features"].shape == (8, 3) and obs["goal"].shape == (8, 3) and obs["ends_quat"].shape == (2, 4)
        assert env.action_space.shape == (12,)
        np.testing.assert_allclose(env.action_space.high, velocity_bounds("3d"))
        assert info["goal_index"] == 4
        goal = load_goals(ROOT / "results" / "goals-3d.json").goals[4]
        np.testing.assert_allclose(obs["goal"], goal.positions, atol=1e-6)
        obs, reward, terminated, truncated, info = env.step(np.zeros(12, dtype=np.float32))
        assert reward == pytest.approx(-info["task_error_m"] / 0.05)
        assert info["task_error_m"] == pytest.approx(float(np.linalg.norm(obs["features"] - obs["goal"])), rel=1e-5)
    finally:
        env.close()


def test_a_seeded_reset_draws_the_same_object_goal_and_start():
    env = ShapeControlEnv(task="2d", dlo="train", goal_motion_s=(1.0, 2.0))
    try:
        first, info_a = env.reset(seed=5)
        again, info_b = env.reset(seed=5)
        other, info_c = env.reset(seed=6)
        assert info_a == info_b
        for key in first:
            np.testing.assert_array_equal(first[key], again[key])
        assert not np.allclose(first["goal"], other["goal"])     # another seed, another goal
        # the goal is a shape the object reached, not its straight start
        assert info_a["task_error_m"] > 0.005
    finally:
        env.close()


def test_it_truncates_at_the_budget_and_terminates_once_the_goal_is_held(tmp_path):
    gf = load_goals(GOALS_2D)
    gf.goals[0].positions = gf.start.positions        # a goal the straight start already meets
    gf.save(tmp_path / "goals.json")
    env = ShapeControlEnv(task="2d", goals=tmp_path / "goals.json", time_budget_s=2.0)
    try:
        env.reset(seed=0, options={"index": 0})
        ends = [env.step(np.zeros(6, dtype=np.float32))[2:4] for _ in range(10)]
        assert ends[:9] == [(False, False)] * 9 and ends[9] == (True, False)   # under 5 cm for 1 s: held
        env.reset(seed=0, options={"index": 1})                                 # a real goal: the clock runs out
        ends = [env.step(np.zeros(6, dtype=np.float32))[2:4] for _ in range(20)]
        assert ends[:19] == [(False, False)] * 19 and ends[19] == (False, True)
    finally:
        env.close()


def test_the_readme_example_runs_as_written():
    readme = (ROOT / "README.md").read_text()
    rest = readme[readme.index("### As an RL researcher"):]
    snippet = re.search(r"```python\n(.*?)```", rest, re.S).group(1)
    out = subprocess.run([sys.executable, "-c", snippet], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert re.search(r"task error \d+\.\d cm", out.stdout), out.stdout
