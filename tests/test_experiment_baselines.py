"""The paper's other rows, end to end: `dlo eval --method fkm-mpc|sac` on 2 cases with the shipped models,
the biLSTM checkpoint round trip, and a short SAC training that writes a loadable policy."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from services.estimator.forward_models import ForwardConfig, ForwardModel, load_forward, save_forward, shipped_fkm_path
from services.estimator.synthetic import JacobianField, synthetic_samples
from services.experiment.cli import eval_command
from services.baselines.sac import SACTrainConfig, load_policy, read_record, shipped_policy_path, train_sac

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
@pytest.mark.parametrize("method, model", [("fkm-mpc", shipped_fkm_path("2d")), ("sac", shipped_policy_path("2d"))])
def test_a_two_case_eval_runs_end_to_end(method, model, tmp_path):
    out = tmp_path / method
    result = CliRunner().invoke(eval_command, ["--task", "2d", "--method", method, "--goals",
                                               str(ROOT / "results" / "goals-2d.json"), "--out", str(out),
                                               "--cases", "2", "--workers", "1", "--budget-s", "2", "--quiet"],
                                catch_exceptions=False)
    assert result.exit_code == 0, result.output
    cases = [json.loads(line) for line in (out / "cases.jsonl").read_text().splitlines()]
    assert [c["index"] for c in cases] == [0, 1]
    for c in cases:
        assert c["method"] == method and len(c["errors_m"]) == 21      # t = 0, 0.1, …, 2 s
        # no start phase, crossing or recovery: the method's own command from the first tick
        assert c["start_phase_s"] is None and not c["crossed"] and c["recoveries"] == 0
        assert c["stages"] == [[0.0, "end-to-end"]]
        assert c["command_ms_mean"] > 0
        assert c["errors_m"][-1] != c["errors_m"][0]                   # it moved the object
    summary = json.loads((out / "summary.json").read_text())
    trained = (load_forward(model).meta["train_samples"] if method == "fkm-mpc"
               else read_record(model)["steps"])
    assert summary["offline_samples"] == trained > 0
    assert summary["model_version"].startswith(("bilstm-2d@", "sac-2d@"))
    label = {"fkm-mpc": "FKM+MPC", "sac": "SAC"}[method]
    assert f"| {label} (twin) |" in (out / "table.md").read_text()


def test_a_model_of_another_task_is_refused(tmp_path):
    result = CliRunner().invoke(eval_command, ["--task", "3d", "--method", "fkm-mpc", "--goals",
                                               str(ROOT / "results" / "goals-3d.json"), "--out", str(tmp_path / "x"),
                                               "--cases", "1", "--workers", "1", "--model", str(shipped_fkm_path("2d")),
                                               "--quiet"])
    assert result.exit_code == 1 and "is a fkm-mpc model of task 2d, not 3d" in result.output


def test_the_forward_model_checkpoint_predicts_as_the_trained_model(tmp_path):
    samples = synthetic_samples("3d", 400, seed=0, field=JacobianField("3d", seed=0))
    model = ForwardModel(ForwardConfig(kind="bilstm", hidden=16, steps=20)).fit(samples)
    back = load_forward(save_forward(model, tmp_path / "f.pt"))
    args = (samples.x[:7], samples.ends_pos[:7], samples.ends_quat[:7], samples.r_dot[:7])
    np.testing.assert_allclose(back.predict_x_dot(*args), model.predict_x_dot(*args), atol=1e-5)
    assert back.meta["train_samples"] == 400 and back.meta["task"] == "3d"


@pytest.mark.slow
def test_a_short_sac_training_writes_a_policy_that_acts_within_the_bounds(tmp_path):
    record = train_sac(SACTrainConfig(task="2d", steps=160, envs=1, learning_starts=100, batch_size=32,
                                      net_arch=[32, 32], dlo="train-3"), tmp_path / "p.pt", progress=False)
    assert record["steps"] == 160 and record["wall_s"] > 0
    policy = load_policy(tmp_path / "p.pt")
    obs = {k: np.asarray(v, np.float32) for k, v in policy.observation_space.sample().items()}
    action, _ = policy.predict(obs, deterministic=True)
    assert action.shape == (6,) and np.all(np.abs(action) <= policy.action_space.high + 1e-6)
    assert (tmp_path / "p.pt").stat().st_size < 100_000
