"""Offline training: k-means, learning a known Jacobian field, reproducibility, checkpoints, the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from services.cli import main
from services.estimator.adaptive import load_adaptive
from services.estimator.model import load_checkpoint, save_checkpoint
from services.estimator.samples import save_samples
from services.estimator.synthetic import JacobianField, synthetic_samples
from services.estimator.training import TrainConfig, evaluate, kmeans, split, train_rbfn

SMALL = dict(q=64, epochs=20, lr=0.02, kmeans_iters=20, threads=1)


def test_kmeans_finds_separated_clusters():
    rng = np.random.default_rng(0)
    truth = np.array([[0.0, 0.0], [5.0, 5.0], [-5.0, 5.0]])
    data = np.concatenate([c + rng.normal(0, 0.1, (100, 2)) for c in truth])
    centres, labels = kmeans(torch.tensor(data, dtype=torch.float32), 3, 50, 2, torch.Generator().manual_seed(0))
    found = sorted(map(tuple, np.round(centres.numpy()).tolist()))
    assert found == sorted(map(tuple, truth.tolist()))
    assert len(set(labels.tolist())) == 3


@pytest.fixture(scope="module")
def field_2d():
    return JacobianField("2d", seed=5)


@pytest.fixture(scope="module")
def trained_2d(field_2d):
    data = synthetic_samples("2d", 3000, seed=1, field=field_2d, noise_m_s=1e-3)
    train, val = split(data, 0.1, seed=0)
    model, report = train_rbfn(train, TrainConfig(**SMALL), val=val, progress=False)
    return model, report


def test_training_learns_a_known_field_and_generalises_to_new_objects(trained_2d, field_2d):
    model, report = trained_2d
    assert report["train"]["relative_error"] < 0.3
    assert report["val"]["relative_error"] < 0.3
    # a longer object elsewhere in the workspace: φ ignores both the scale and the translation
    other = synthetic_samples("2d", 500, seed=9, field=field_2d, length_m=1.0).translated(0.2)
    assert evaluate(model, other)["relative_error"] < 0.3


def test_relative_model_ignores_translation_absolute_does_not(trained_2d, field_2d):
    model, _ = trained_2d
    test = synthetic_samples("2d", 400, seed=11, field=field_2d)
    assert evaluate(model, test.translated(0.2))["relative_error"] == pytest.approx(evaluate(model, test)["relative_error"], abs=1e-9)
    absolute, _ = train_rbfn(synthetic_samples("2d", 2000, seed=1, field=field_2d),
                             TrainConfig(**SMALL, representation="absolute"), progress=False)
    # the wide units make [x; r] forgiving of small shifts; a 1 m shift leaves the training workspace
    here, moved = evaluate(absolute, test)["relative_error"], evaluate(absolute, test.translated(1.0))["relative_error"]
    assert moved > here + 0.03


def test_same_seed_same_model():
    data = synthetic_samples("3d", 600, seed=2)
    cfg = TrainConfig(q=8, epochs=2, kmeans_iters=5, threads=1, seed=3)
    a, _ = train_rbfn(data, cfg, progress=False)
    b, _ = train_rbfn(data, cfg, progress=False)
    np.testing.assert_array_equal(a.weights, b.weights)
    np.testing.assert_array_equal(a.centres, b.centres)
    c, _ = train_rbfn(data, cfg.model_copy(update={"seed": 4}), progress=False)
    assert not np.array_equal(a.centres, c.centres)


def test_checkpoint_round_trip_is_weights_only(trained_2d, tmp_path):
    model, _ = trained_2d
    path = save_checkpoint(model, tmp_path / "m.pt")
    raw = torch.load(path, weights_only=True)
    assert raw["meta"]["task"] == "2d" and raw["meta"]["config"]["q"] == 64
    assert raw["meta"]["data"]["file"].startswith("synthetic-2d")
    back = load_checkpoint(path)
    assert back.version == model.version and back.representation == "relative"
    test = synthetic_samples("2d", 50, seed=12)
    np.testing.assert_allclose(back.jacobians(test.x, test.ends_pos, test.ends_quat),
                               model.jacobians(test.x, test.ends_pos, test.ends_quat), atol=1e-6)
    est = load_adaptive("2d", path)
    assert est.version == model.version and est.jacobian(test.x[0], test.ends_pos[0], test.ends_quat[0], [0, 1]).shape == (4, 6)
    with pytest.raises(ValueError):
        load_adaptive("3d", path)
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(Exception):
        load_checkpoint(tmp_path / "junk.pt")


def test_train_and_eval_commands(tmp_path, field_2d):
    train_file = save_samples(tmp_path / "train-2d.npz", synthetic_samples("2d", 1500, seed=1, field=field_2d))
    test_file = save_samples(tmp_path / "test-2d.npz", synthetic_samples("2d", 300, seed=2, field=field_2d))
    out = tmp_path / "rbfn-2d.pt"
    runner = CliRunner()
    r = runner.invoke(main, ["train", "--data", str(train_file), "--out", str(out), "--q", "16", "--epochs", "5",
                             "--threads", "1", "--quiet"])
    assert r.exit_code == 0, r.output
    assert "train relative error" in r.output and "validation relative error" in r.output
    meta = torch.load(out, weights_only=True)["meta"]
    assert meta["data"]["file"] == "train-2d.npz" and len(meta["data"]["sha256"]) == 64
    assert meta["train_samples"] == 1350                        # 10 % held out
    held = runner.invoke(main, ["train", "--data", str(train_file), "--val-data", str(test_file), "--out",
                                str(tmp_path / "held.pt"), "--q", "16", "--epochs", "2", "--threads", "1", "--quiet"])
    assert held.exit_code == 0, held.output  # a validation file of its own: all 1500 samples train
    assert torch.load(tmp_path / "held.pt", weights_only=True)["meta"]["train_samples"] == 1500
    r = runner.invoke(main, ["model", "eval", "--task", "2d", "--model", str(out), "--data", str(test_file)])
    assert r.exit_code == 0, r.output
    result = json.loads(r.output.strip().splitlines()[-1])
    assert result["samples"] == 300 and 0 < result["relative_error"] < 1.0
    moved = json.loads(runner.invoke(main, ["model", "eval", "--task", "2d", "--model", str(out), "--data", str(test_file),
                                            "--translate-m", "0.2"]).output.strip().splitlines()[-1])
    assert moved["relative_error"] == pytest.approx(result["relative_error"], abs=1e-9)
    r = runner.invoke(main, ["model", "eval", "--task", "3d", "--model", str(out), "--data", str(test_file)])
    assert r.exit_code != 0 and "2d" in r.output


def test_models_build_collects_then_trains_then_evaluates(tmp_path, monkeypatch):
    import services.estimator.cli as cli

    calls = []
    monkeypatch.setattr(cli, "_dlo", lambda *args: calls.append(args))
    (tmp_path / "train-3d.npz").write_bytes(b"")
    r = CliRunner().invoke(main, ["models", "build", "--task", "3d", "--data-dir", str(tmp_path), "--out-dir",
                                  str(tmp_path / "m"), "--reuse-data", "--seed", "4"])
    assert r.exit_code == 0, r.output
    assert [c[:2] for c in calls] == [("collect", "--task"), ("train", "--data"), ("model", "eval")]
    collect = calls[0]
    assert collect[collect.index("--dlo") + 1] == "test" and collect[collect.index("--seed") + 1] == "5"
    assert str(tmp_path / "m" / "rbfn-3d.pt") in calls[1] and "--width-scale" in calls[1]


def test_models_build_on_mujoco_names_its_files_apart_from_the_shipped_ones(tmp_path, monkeypatch):
    import services.estimator.cli as cli

    calls = []
    monkeypatch.setattr(cli, "_dlo", lambda *args: calls.append(args))
    r = CliRunner().invoke(main, ["models", "build", "--task", "2d", "--physics", "mujoco", "--data-dir", str(tmp_path),
                                  "--out-dir", str(tmp_path / "m")])
    assert r.exit_code == 0, r.output
    collects = [c for c in calls if c[0] == "collect"]
    assert [c[c.index("--physics") + 1] for c in collects] == ["mujoco", "mujoco"]
    assert [c[c.index("--out") + 1] for c in collects] == [str(tmp_path / "train-2d-mujoco.npz"),
                                                           str(tmp_path / "test-2d-mujoco.npz")]
    train = next(c for c in calls if c[0] == "train")
    assert train[train.index("--out") + 1] == str(tmp_path / "m" / "rbfn-2d-mujoco.pt")
