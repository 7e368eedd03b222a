"""Realism knobs of the harness: noisy features the loop sees (scored on the true ones), a late arm."""

from __future__ import annotations

import numpy as np
import pytest

from services.experiment.config import EvalConfig
from services.experiment.realism import DelayLine, Realism, seen_features
from services.experiment.runner import run_case
from services.robot_io.goals import make_goals
from services.robot_io.twin.catalogue import resolve_one


def test_a_delay_line_gives_each_command_back_the_given_steps_later():
    line = DelayLine(2, 3)
    outs = [line.push(np.full(3, k)) for k in (1.0, 2.0, 3.0, 4.0)]
    np.testing.assert_array_equal(np.array(outs)[:, 0], [0.0, 0.0, 1.0, 2.0])
    np.testing.assert_array_equal(DelayLine(0, 3).push(np.ones(3)), np.ones(3))


def test_seen_features_are_the_true_ones_without_noise_and_seeded_with_it():
    x = np.arange(16.0).reshape(8, 2)
    assert seen_features(x, 0.0, Realism().rng(0)) is x
    a = seen_features(x, 0.001, Realism(seed=3).rng(5))
    b = seen_features(x, 0.001, Realism(seed=3).rng(5))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, seen_features(x, 0.001, Realism(seed=3).rng(6)))
    many = seen_features(np.zeros((20000, 2)), 0.001, Realism().rng(0))
    assert many.std() == pytest.approx(0.001, rel=0.03)


@pytest.fixture(scope="module")
def goals_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("realism") / "goals.json"
    make_goals("2d", resolve_one("test"), count=1, seed=4).save(path)
    return path


def test_noise_reaches_the_loop_not_the_score_and_a_delay_holds_the_first_step(goals_path):
    from services.robot_io.goals import load_goals

    gf = load_goals(goals_path)
    plain = run_case(EvalConfig.build("2d", "replay", time_budget_s=1.0), gf, 0)
    # replay ignores the features, so noise on them changes nothing that is scored on the true shape
    noisy = run_case(EvalConfig.build("2d", "replay", time_budget_s=1.0, realism={"feature_noise_m": 0.01}), gf, 0)
    assert noisy["errors_m"] == plain["errors_m"]
    # eq. 13 acts on what it sees: with noise its trajectory differs
    ours = run_case(EvalConfig.build("2d", "ours-offline", start_phase=False, time_budget_s=1.0), gf, 0)
    ours_noisy = run_case(EvalConfig.build("2d", "ours-offline", start_phase=False, time_budget_s=1.0,
                                           realism={"feature_noise_m": 0.002}), gf, 0)
    assert ours_noisy["errors_m"][0] == ours["errors_m"][0] and ours_noisy["errors_m"][-1] != ours["errors_m"][-1]
    # one step late: the first step applies nothing (the object only settles a little), the second the first command
    late = run_case(EvalConfig.build("2d", "replay", time_budget_s=1.0, realism={"actuation_delay_steps": 1}), gf, 0)
    e, p = late["errors_m"], plain["errors_m"]
    assert abs(e[1] - e[0]) < 0.1 * abs(p[1] - p[0])
    assert abs(e[2] - e[1]) > 0.5 * abs(p[1] - p[0])


def test_a_delayed_command_is_not_taken_for_a_refused_one(goals_path):
    from services.robot_io.goals import load_goals

    gf = load_goals(goals_path)
    # the first step applies the delay line's zeros for a non-zero command: that is the delay, not a refusal
    late = run_case(EvalConfig.build("2d", "ours", time_budget_s=0.5, realism={"actuation_delay_steps": 1}), gf, 0)
    assert late["refused_steps"] == 0 and late["clipped_steps"] == 0
