"""The offline studies: rollouts on exactly chaining synthetic runs, and the report files."""

from __future__ import annotations

import json

import numpy as np
from click.testing import CliRunner
import pytest

from services.cli import main
from services.estimator.core import predict_feature_velocities
from services.estimator.offline_eval import rollout_error, rollout_starts
from services.estimator.samples import save_samples
from services.estimator.synthetic import JacobianField, synthetic_trajectory


class FieldModel:
    """The true field as a model: its rollouts must be exact."""

    def __init__(self, field):
        self.field = field

    def predict_x_dot(self, x, ends_pos, ends_quat, r_dot):
        return predict_feature_velocities(self.field(x, ends_pos, ends_quat), r_dot)


class Still:
    def predict_x_dot(self, x, ends_pos, ends_quat, r_dot):
        return np.zeros_like(x)


def test_rollouts_are_exact_for_the_true_field_and_start_within_runs():
    field = JacobianField("2d", seed=3)
    runs = synthetic_trajectory("2d", 30, field, seed=1, episodes=3)
    starts = rollout_starts(runs, 10)
    assert len(starts) == 3 * 21 and 21 not in starts and 30 in starts
    assert rollout_error(FieldModel(field), runs, starts).max() < 1e-12
    still = rollout_error(Still(), runs, starts)
    moved = np.linalg.norm((runs.x[starts + 9] + 0.1 * runs.x_dot[starts + 9] - runs.x[starts]).reshape(len(starts), -1), axis=1)
    np.testing.assert_allclose(still, moved)


@pytest.mark.slow
def test_offline_eval_writes_plots_and_tables(tmp_path):
    field = JacobianField("2d", seed=4)
    single = save_samples(tmp_path / "single-2d.npz", synthetic_trajectory("2d", 100, field, seed=2, episodes=4))
    test = save_samples(tmp_path / "test-2d.npz", synthetic_trajectory("2d", 100, field, seed=3, episodes=2))
    objects = [synthetic_trajectory("2d", 100, field, seed=10 + k, episodes=1) for k in range(3)]
    for k, o in enumerate(objects):
        o.dlo_id[:] = k
        o.episode[:] = k
    combined = objects[0].subset(np.arange(100))
    for name in ("x", "x_dot", "r_dot", "ends_pos", "ends_quat", "dlo_id", "episode", "step"):
        setattr(combined, name, np.concatenate([getattr(o, name) for o in objects]))
    train = save_samples(tmp_path / "train-2d.npz", combined,
                         meta={"objects": [{"name": f"o{k}", "length_m": 0.6} for k in range(3)]})
    out = tmp_path / "offline"
    r = CliRunner().invoke(main, ["offline-eval", "--task", "2d", "--out", str(out), "--data", str(train),
                                  "--single-data", str(single), "--test-data", str(test), "--sizes", "50,300", "--test-samples", "200",
                                  "--folds", "2", "--epochs", "3", "--steps", "40"])
    assert r.exit_code == 0, r.output
    for f in ("samples.png", "samples.md", "representation.png", "representation.md", "results.json", "README.md"):
        assert (out / f).stat().st_size > 0, f
    results = json.loads((out / "results.json").read_text())
    assert [row["train_samples"] for row in results["samples"]["rows"]] == [50, 300]
    assert results["representation"]["folds"] == 2
    assert results["made_with"]["packages"]["torch"].startswith("2.13.0")  # what it was made with
    assert all(results["samples"]["rows"][0][k]["mean_m"] > 0 for k in ("rbfn", "mlp", "bilstm"))
    assert "| relative state input |" in (out / "representation.md").read_text()
