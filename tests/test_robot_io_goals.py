"""`dlo goals make`: feasible goals from the test object's own random motion, from the straight start."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import dlo
from schemas.messages import GoalShape
from services.robot_io.goals import load_goals, make_goals, run_goal
from services.robot_io.twin import resolve_one


@pytest.fixture(scope="module")
def goals_2d():
    return make_goals("2d", resolve_one("test"), count=3, seed=4, motion_s=(2.0, 4.0))


def test_goals_start_straight_and_end_somewhere_else(goals_2d):
    dlo = goals_2d.object
    start = np.array(goals_2d.start.positions)
    assert np.allclose(start[:, 1], 0) and np.allclose(np.diff(start[:, 0]), dlo.length_m / 9)
    for g in goals_2d.goals:
        pos, ends = np.array(g.positions), np.array(g.ends_pos)
        assert pos.shape == (8, 2) and g.targets == list(range(8)) and 2.0 <= g.motion_s <= 4.0
        assert np.linalg.norm(pos - start) > 0.05  # not trivial
        sep = np.linalg.norm(ends[1] - ends[0])
        assert 0.25 * dlo.length_m - 0.01 < sep < 0.92 * dlo.length_m + 0.001


def test_a_goal_is_an_equilibrium_of_its_end_poses(goals_2d):
    """Holding the recorded end poses longer does not move the shape: the goal is a settled, reachable shape."""
    g = goals_2d.goals[0]
    again = make_goals("2d", goals_2d.object, count=1, seed=4, motion_s=(2.0, 4.0)).goals[0]
    assert again == g  # same seed, same goal
    settled = run_goal("2d", goals_2d.object, 8, 4, 0, (2.0, 4.0), settle_s=2.0)
    assert np.abs(np.array(settled.positions) - np.array(g.positions)).max() < 0.002


def test_goals_file_round_trip_and_goal_message(goals_2d, tmp_path):
    path = goals_2d.save(tmp_path / "goals.json")
    loaded = load_goals(path)
    assert loaded == goals_2d
    msg = loaded.goal_message(1, goal_id="case-1")
    assert isinstance(msg, GoalShape) and msg.goal_id == "case-1"
    assert msg.targets == list(range(8)) and msg.positions == loaded.goals[1].positions
    assert msg.ends_pos == loaded.goals[1].ends_pos
    assert GoalShape.from_json_bytes(msg.to_json_bytes()) == msg


@pytest.mark.slow
def test_dlo_goals_make_cli(tmp_path):
    out = tmp_path / "g.json"
    res = dlo("goals", "make", "--task", "real2d", "--dlo-seed", "3", "--count", "2", "--motion-s", "1", "2",
              "--out", str(out), timeout=60)
    assert res.returncode == 0, res.stderr
    gf = load_goals(out)
    assert gf.task == "real2d" and gf.object.name == "random-3" and len(gf.goals) == 2
    assert all(g.ends_pos[1] == gf.start.ends_pos[1] for g in gf.goals)  # end 1 stays fixed
