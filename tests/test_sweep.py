"""`dlo sweep`: objects, the interval across them, pooled figures, resuming, and Ray giving the same results."""

from __future__ import annotations

import json

import numpy as np
import pytest

from services.experiment.config import EvalConfig
from services.experiment.runner import run_cases, run_sequence
from services.experiment.sweep import (SweepConfig, interval_across_objects, method_figures, run_sweep,
                                       sweep_objects)
from services.robot_io.goals import make_goals
from services.robot_io.parallel import WorkerPool
from services.robot_io.twin.catalogue import HELD_OUT, TRAIN, resolve_one


def test_objects_are_the_same_for_the_same_seed_and_ood_ones_leave_the_training_ranges():
    a, b = sweep_objects("random", 3, 5), sweep_objects("random", 3, 5)
    assert a == b and len({o.name for o in a}) == 3
    assert sweep_objects("random", 3, 6) != a
    assert sweep_objects("held-out", 10, 0) == list(HELD_OUT)
    lengths = [o.length_m for o in TRAIN]
    for o in sweep_objects("ood", 8, 1):
        assert not min(lengths) <= o.length_m <= max(lengths)
        assert abs(o.rest_curvature_1_m) * o.length_m >= 1.0


def test_interval_across_objects_brackets_the_mean_and_is_repeatable():
    assert interval_across_objects([0.9]) == (0.9, 0.9)
    assert interval_across_objects([1.0, 1.0, 1.0]) == (1.0, 1.0)
    lo, hi = interval_across_objects([0.8, 0.9, 1.0, 0.7])
    assert 0.7 <= lo < 0.85 < hi <= 1.0
    assert interval_across_objects([0.8, 0.9, 1.0, 0.7]) == (lo, hi)
    # wider objects' spread, wider interval
    lo2, hi2 = interval_across_objects([0.4, 0.9, 1.0, 0.5])
    assert hi2 - lo2 > hi - lo


def test_method_figures_pool_cases_and_weight_errors_by_successes():
    runs = [{"object": "a", "cases": 10, "successes": 10, "success_rate": 1.0, "avg_task_error_cm": 1.0, "avg_task_time_s": 5.0},
            {"object": "b", "cases": 10, "successes": 5, "success_rate": 0.5, "avg_task_error_cm": 4.0, "avg_task_time_s": 8.0},
            {"object": "c", "cases": 10, "successes": 0, "success_rate": 0.0, "avg_task_error_cm": None, "avg_task_time_s": None}]
    f = method_figures(runs)
    assert f["success_rate"] == pytest.approx(0.5)
    assert f["avg_task_error_cm"] == pytest.approx((10 * 1.0 + 5 * 4.0) / 15)
    assert f["avg_task_time_s"] == pytest.approx((10 * 5.0 + 5 * 8.0) / 15)
    lo, hi = f["success_rate_spread"]
    assert 0.0 <= lo < 0.5 < hi <= 1.0
    assert [o["object"] for o in f["objects"]] == ["a", "b", "c"]


def test_a_sweep_writes_its_summary_and_an_interrupted_one_runs_only_what_is_missing(tmp_path):
    cfg = SweepConfig(task="2d", objects=1, goals_per_object=1, methods=["replay", "ours-offline"], seed=2, workers=1,
                      time_budget_s=3.0)
    ran, cases = [], []
    summary = run_sweep(cfg, tmp_path, on_run=lambda m, o, s: ran.append((m, o)),
                        on_case=lambda m, o, c: cases.append((m, o, c["index"])))
    assert summary["objects"] == 1 and list(summary["methods"]) == ["replay", "ours-offline"]
    assert [m for m, _ in ran] == ["replay", "ours-offline"]
    assert [(m, i) for m, _, i in cases] == [("replay", 0), ("ours-offline", 0)]
    f = summary["methods"]["ours-offline"]
    assert f["cases"] == 1 and len(f["objects"]) == 1
    assert json.loads((tmp_path / "summary.json").read_text())["methods"]["replay"]["cases"] == 1
    assert (tmp_path / "table.md").exists() and (tmp_path / "success.png").exists()
    run = json.loads((tmp_path / "runs" / "replay" / "obj-0" / "summary.json").read_text())
    assert run["command"].startswith("dlo eval --task 2d --method replay --goals ")
    # interrupted before the second run ended: only that one is made again
    kept = tmp_path / "runs" / "replay" / "obj-0" / "cases.jsonl"
    mtime = kept.stat().st_mtime_ns
    (tmp_path / "runs" / "ours-offline" / "obj-0" / "summary.json").unlink()
    cases.clear()
    again = run_sweep(cfg, tmp_path, on_case=lambda m, o, c: cases.append(m))
    assert kept.stat().st_mtime_ns == mtime and cases == ["ours-offline"]
    assert (tmp_path / "runs" / "ours-offline" / "obj-0" / "summary.json").exists()
    assert again["methods"] == summary["methods"]


@pytest.mark.slow
def test_ray_gives_the_results_the_local_pool_gives(tmp_path):
    pytest.importorskip("ray")
    path = tmp_path / "goals.json"
    make_goals("2d", resolve_one("test"), count=1, seed=9).save(path)
    cfg = EvalConfig.build("2d", "ours", time_budget_s=3.0)
    local = run_cases(cfg, path, [0])
    with WorkerPool(1, ray="local") as pool:
        on_ray = run_cases(cfg, path, [0], pool)
    for a, b in zip(local, on_ray):
        assert a["index"] == b["index"]
        np.testing.assert_array_equal(a["errors_m"], b["errors_m"])
        assert a["final_positions"] == b["final_positions"]


@pytest.mark.slow
def test_a_pool_kept_across_batches_gives_what_this_process_gives(tmp_path):
    """The sweep's one pool: goals made in its workers, then cases run on the twins those workers keep."""
    dlo = resolve_one("test")
    cfg = EvalConfig.build("2d", "ours", time_budget_s=2.0)
    here = make_goals("2d", dlo, count=2, seed=3, motion_s=(1.0, 2.0))
    with WorkerPool(2) as pool:
        pooled = make_goals("2d", dlo, count=2, seed=3, motion_s=(1.0, 2.0), pool=pool)
        assert pooled.goals == here.goals
        pooled.save(tmp_path / "goals.json")
        on_pool = run_cases(cfg, tmp_path / "goals.json", [0, 1], pool)
    for a, b in zip(run_cases(cfg, tmp_path / "goals.json", [0, 1]), on_pool):
        np.testing.assert_array_equal(a["errors_m"], b["errors_m"])
        assert a["final_positions"] == b["final_positions"]


def test_a_sequence_sweep_runs_each_objects_goals_one_after_another_side_by_side(tmp_path):
    """--sequence: per object, the cases `dlo eval --sequence` gives (the second goal starts where the first
    left the object, not from the straight start), with the objects on two workers."""
    cfg = SweepConfig(task="2d", objects=2, goals_per_object=2, methods=["replay"], seed=4, workers=2,
                      time_budget_s=2.0, sequence=True)
    seen = []
    summary = run_sweep(cfg, tmp_path, on_case=lambda m, o, c: seen.append((o, c["index"])))
    assert summary["sequence"] is True and summary["methods"]["replay"]["cases"] == 4
    assert sorted(seen) == sorted((o.name, i) for o in sweep_objects("random", 2, 4) for i in (0, 1))
    eval_cfg = EvalConfig.build("2d", "replay", time_budget_s=2.0)
    for k in range(2):
        goals = tmp_path / "objects" / f"obj-{k}" / "goals.json"
        run = tmp_path / "runs" / "replay" / f"obj-{k}"
        record = json.loads((run / "summary.json").read_text())
        assert record["sequence"] is True and "--sequence" in record["command"].split()
        swept = [json.loads(line) for line in (run / "cases.jsonl").read_text().splitlines()]
        here = run_sequence(eval_cfg, goals, [0, 1])
        fresh = run_cases(eval_cfg, goals, [1])[0]
        for a, b in zip(swept, here):
            np.testing.assert_array_equal(a["errors_m"], b["errors_m"])
        assert swept[1]["errors_m"][0] != fresh["errors_m"][0]  # not from the straight start
