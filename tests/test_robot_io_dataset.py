"""`dlo collect`: the same seed gives the same data whatever the workers, the file is sound, and x_dot
agrees with the motion of x; no sample has an end torn off or a joint bent past its limit."""

from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import dlo
from services.robot_io.collect import CollectConfig, collect, work_units
from services.robot_io.dataset import check_dataset, load_dataset, save_dataset
from services.robot_io.twin import resolve_dlo


@pytest.fixture(scope="module")
def small_2d():
    """Two training objects (0.4 and 1.0 m), 80 samples each in episodes of 40 steps, with 2 workers."""
    objects = [resolve_dlo("train")[i] for i in (0, 9)]
    cfg = CollectConfig(task="2d", samples_per_dlo=80, episode_steps=40, seed=5, workers=2)
    return cfg, objects, collect(cfg, objects, progress=False)


def test_work_is_cut_into_episodes_that_cover_every_sample():
    units = work_units(2, 700, 300)
    assert units == [(0, 0, 300), (0, 1, 300), (0, 2, 100), (1, 0, 300), (1, 1, 300), (1, 2, 100)]


@pytest.mark.slow
def test_same_seed_same_data_whatever_the_number_of_workers(small_2d):
    cfg, objects, ds = small_2d
    one = collect(cfg.model_copy(update={"workers": 1}), objects, progress=False)
    for k in ("x", "x_dot", "r_dot", "ends_pos", "ends_quat", "dlo_id", "step"):
        assert np.array_equal(getattr(ds, k), getattr(one, k)), k
    other = collect(cfg.model_copy(update={"seed": 6, "samples_per_dlo": 40}), objects[:1], progress=False)
    assert not np.allclose(other.r_dot, ds.r_dot[:40])


def test_the_dataset_is_sound(small_2d):
    cfg, objects, ds = small_2d
    assert ds.x.shape == (160, 8, 2) and ds.x_dot.shape == (160, 8, 2) and ds.r_dot.shape == (160, 6)
    assert ds.ends_pos.shape == (160, 2, 3) and ds.ends_quat.shape == (160, 2, 4)
    assert list(np.unique(ds.dlo_id)) == [0, 1] and ds.meta["objects"][1]["length_m"] == 1.0
    assert check_dataset(ds) == []
    # x_dot is the motion of x over the step wherever the next sample continues the run
    chained = ds.chained()
    assert len(chained) > 100
    assert np.allclose(ds.x[chained] + ds.x_dot[chained] * ds.dt_s, ds.x[chained + 1], atol=1e-12)
    lengths = np.array([o["length_m"] for o in ds.meta["objects"]])[ds.dlo_id]
    # ends attached: the first and last features within L/9 of their ends, grippers holding
    gap = lengths / 9
    assert np.all(np.linalg.norm(ds.x[:, 0] - ds.ends_pos[:, 0, :2], axis=1) <= gap + 0.004)
    assert np.all(np.linalg.norm(ds.x[:, -1] - ds.ends_pos[:, 1, :2], axis=1) <= gap + 0.004)
    assert ds.grip_error_m.max() < 0.004 and ds.max_bend_rad.max() <= 0.8
    # the motion really explores: end separations span a good part of the allowed range
    sep = np.linalg.norm(ds.ends_pos[:, 1] - ds.ends_pos[:, 0], axis=1) / lengths
    assert sep.min() < 0.85 and sep.max() > 0.95 and np.abs(ds.r_dot).max() > 0.04


def test_check_dataset_finds_broken_samples(small_2d, tmp_path):
    _, _, ds = small_2d
    path = save_dataset(tmp_path / "d.npz", ds)
    broken = load_dataset(path)
    assert np.array_equal(broken.x, ds.x) and broken.meta == json.loads(json.dumps(ds.meta))
    broken.x_dot[10, 3, 0] += 0.01
    broken.grip_error_m[20, 1] = 0.01
    broken.x[30, 0] += 1.0  # first feature far from its end
    problems = check_dataset(broken)
    assert len(problems) == 3, problems


def test_an_object_in_3d_is_collected_sound():
    cfg = CollectConfig(task="3d", samples_per_dlo=50, episode_steps=50, seed=1, workers=1)
    ds = collect(cfg, resolve_dlo("test"), progress=False)
    assert ds.x.shape == (50, 8, 3) and ds.r_dot.shape == (50, 12)
    assert check_dataset(ds) == []
    assert np.ptp(ds.x[:, :, 2]) > 0.05 and np.ptp(ds.ends_pos[:, :, 2]) > 0.02  # it moves in 3D


@pytest.mark.slow
def test_dlo_collect_writes_the_file_only_when_complete(tmp_path):
    out = tmp_path / "real.npz"
    res = dlo("collect", "--task", "real2d", "--dlo", "train-2", "--samples-per-dlo", "30", "--workers", "1", "--quiet",
              "--out", str(out), timeout=60)
    assert res.returncode == 0, res.stderr
    assert out.exists() and not (tmp_path / "real.npz.part").exists()
    ds = load_dataset(out)
    assert ds.r_dot.shape == (30, 3) and ds.meta["task"] == "real2d" and ds.meta["objects"][0]["name"] == "train-2"
    assert np.allclose(ds.ends_pos[:, 1], ds.ends_pos[0, 1])  # end 1 is fixed
