"""The paper's two offline studies (§IV-A) on twin data, written as PNG plots, Markdown tables and JSON.

(a) `samples`: shape prediction error after 10 steps against the number of training samples, for the
    RBFN Jacobian model and two forward models (MLP, biLSTM), trained and tested on one object. The
    Jacobian model rolls out x̂[t+1] = x̂[t] + Δt Ĵ(φ(x̂[t])) ṙ[t]; the forward models x̂ += Δt f(x̂, ṙ). End
    poses and ṙ along the way are the recorded ones; the error is ‖x̂[t+10] − x[t+10]‖ over the stacked
    features (m), averaged over start steps of held-out episodes.
(b) `representation` (Table I): relative error ‖ẋ − Ĵṙ‖ / ‖ẋ‖ of the RBFN with the absolute input [x; r]
    and the relative input φ, cross-validated over the training objects (train on the others, test on
    the one left out), with and without a 0.2 m translation of the test scene along every axis.
"""

from __future__ import annotations

import json
import math
import subprocess
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from services.estimator.forward_models import ForwardConfig, ForwardModel
from services.estimator.samples import Samples, load_samples
from services.estimator.training import TrainConfig, evaluate, train_rbfn
from services.processes import DLO_COMMAND
from services.provenance import made_with

HORIZON = 10
TRANSLATION_M = 0.2
PAPER_TABLE_I = {"2d": {"absolute": (0.300, 0.545), "relative": (0.259, 0.259)},
                 "3d": {"absolute": (0.411, 0.814), "relative": (0.362, 0.362)}}
MODEL_LABELS = {"rbfn": "RBFN Jacobian (ours)", "mlp": "MLP forward model", "bilstm": "biLSTM forward model"}


def rollout_starts(samples: Samples, horizon: int = HORIZON) -> np.ndarray:
    """Indices i with samples i … i + horizon − 1 consecutive steps of one run."""
    linked = np.zeros(len(samples), dtype=bool)
    linked[samples.chained()] = True                       # i → i + 1 continues the run
    need = horizon - 1
    if need == 0:
        return np.arange(len(samples))
    run = np.convolve(linked.astype(int), np.ones(need, dtype=int), mode="full")[need - 1:len(samples) + need - 1]
    return np.flatnonzero(run == need)


def rollout_error(model, samples: Samples, starts: np.ndarray, horizon: int = HORIZON) -> np.ndarray:
    """‖x̂[t+h] − x[t+h]‖ (m, features stacked) per start t, predicting with `model.predict_x_dot`."""
    x_hat = samples.x[starts].copy()
    for h in range(horizon):
        i = starts + h
        x_hat = x_hat + samples.dt_s * model.predict_x_dot(x_hat, samples.ends_pos[i], samples.ends_quat[i], samples.r_dot[i])
    last = starts + horizon - 1
    truth = samples.x[last] + samples.dt_s * samples.x_dot[last]
    return np.linalg.norm((x_hat - truth).reshape(len(starts), -1), axis=1)


def _rbfn_config(n_samples: int, seed: int, epochs: int, representation: str = "relative", min_steps: int = 0) -> TrainConfig:
    batches = math.ceil(n_samples / 512)
    return TrainConfig(seed=seed, representation=representation, epochs=max(epochs, math.ceil(min_steps / batches)))


def study_samples(pool: Samples, test: Samples, sizes: list[int], epochs: int, seed: int, steps: int = 3000) -> dict:
    """Train on random subsets of `pool`, test 10-step rollouts on `test` (both of one object). Each model
    gets at least `steps` gradient steps, so small training sets are not under-trained."""
    starts = rollout_starts(test)
    rng = np.random.default_rng(seed)
    sizes = [s for s in sizes if s <= len(pool)]
    rows = []
    for n in tqdm(sizes, desc="study (a): training-set sizes", unit="size"):
        train = pool.subset(np.sort(rng.choice(len(pool), n, replace=False)))
        row = {"train_samples": n}
        for name in ("rbfn", "mlp", "bilstm"):
            t0 = time.perf_counter()
            if name == "rbfn":
                model, _ = train_rbfn(train, _rbfn_config(n, seed, epochs, min_steps=steps), progress=False)
            else:
                model = ForwardModel(ForwardConfig(kind=name, seed=seed, steps=steps)).fit(train)
            err = rollout_error(model, test, starts)
            row[name] = {"mean_m": float(err.mean()), "median_m": float(np.median(err)),
                         "train_s": round(time.perf_counter() - t0, 1)}
        rows.append(row)
    return {"object": (pool.source.get("objects") or [{}])[0].get("name"), "data": pool.source.get("file"),
            "test_data": test.source.get("file"), "pool_samples": len(pool), "test_samples": len(test),
            "test_starts": int(len(starts)), "horizon_steps": HORIZON, "rows": rows}


def study_representation(train: Samples, folds: int, test_samples: int, epochs: int, seed: int) -> dict:
    every = train.objects()
    objects = [every[i] for i in sorted(set(np.linspace(0, len(every) - 1, min(folds, len(every))).round().astype(int)))]
    names = train.source.get("objects") or []
    rounds = []
    for obj in tqdm(objects, desc="study (b): cross-validation rounds", unit="round"):
        fit = train.subset(np.flatnonzero(train.dlo_id != obj))
        held = train.subset(np.flatnonzero(train.dlo_id == obj)[:test_samples])
        entry = {"object": obj, "name": names[obj].get("name", str(obj)) if obj < len(names) else str(obj),
                 "length_m": names[obj].get("length_m") if obj < len(names) else None,
                 "train_samples": len(fit), "test_samples": len(held)}
        for rep in ("absolute", "relative"):
            model, _ = train_rbfn(fit, _rbfn_config(len(fit), seed, epochs, rep), progress=False)
            entry[rep] = {"new": evaluate(model, held)["relative_error"],
                          "translated": evaluate(model, held.translated(TRANSLATION_M))["relative_error"]}
        rounds.append(entry)
    mean = {rep: {k: float(np.mean([r[rep][k] for r in rounds])) for k in ("new", "translated")}
            for rep in ("absolute", "relative")}
    return {"data": train.source.get("file"), "folds": len(rounds), "translation_m": TRANSLATION_M,
            "rounds": rounds, "mean": mean}


def _pct(v: float) -> str:
    return f"{100 * v:.1f} %"


def write_samples_report(task: str, result: dict, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = result["rows"]
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    for name, style in (("rbfn", "o-"), ("mlp", "s--"), ("bilstm", "^-.")):
        ax.plot([r["train_samples"] for r in rows], [100 * r[name]["mean_m"] for r in rows], style, label=MODEL_LABELS[name])
    ax.set_xscale("log")
    ax.set_xlabel("training samples (one object)")
    ax.set_ylabel(f"shape error after {HORIZON} steps (cm)")
    ax.set_title(f"{task}: prediction error vs training data")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "samples.png", dpi=120)
    plt.close(fig)
    lines = [f"# Study (a), task {task}: shape prediction error after {HORIZON} steps", "",
             f"Object `{result['object']}`: training subsets drawn from `{result['data']}` ({result['pool_samples']} "
             f"samples), tested on `{result['test_data']}` ({result['test_samples']} samples, {result['test_starts']} "
             f"rollout starts; separately collected runs). Error: mean ‖x̂ − x‖ over the "
             f"stacked features after {HORIZON} steps of 0.1 s, cm (median in brackets).", "",
             "| training samples | " + " | ".join(MODEL_LABELS[k] for k in ("rbfn", "mlp", "bilstm")) + " |",
             "|---:|---:|---:|---:|"]
    for r in rows:
        cells = [f"{100 * r[k]['mean_m']:.2f} ({100 * r[k]['median_m']:.2f})" for k in ("rbfn", "mlp", "bilstm")]
        lines.append(f"| {r['train_samples']} | " + " | ".join(cells) + " |")
    lines += ["", "![error vs samples](samples.png)", ""]
    (out / "samples.md").write_text("\n".join(lines))


def write_representation_report(task: str, result: dict, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    mean, rounds = result["mean"], result["rounds"]
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    for j, (rep, colour) in enumerate((("absolute", "tab:orange"), ("relative", "tab:blue"))):
        for i, k in enumerate(("new", "translated")):
            xpos = i + (j - 0.5) * 0.36
            ax.bar(xpos, 100 * mean[rep][k], width=0.34, color=colour, label=f"{rep} state input" if i == 0 else None)
            ax.scatter(np.full(len(rounds), xpos), [100 * r[rep][k] for r in rounds], s=10, color="k", zorder=3)
    ax.set_xticks([0, 1], ["new object", f"new object + {TRANSLATION_M} m translation"])
    ax.set_ylabel("relative error ‖ẋ − Ĵṙ‖/‖ẋ‖ (%)")
    ax.set_title(f"{task}: absolute vs relative input ({result['folds']}-fold, dots: rounds)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "representation.png", dpi=120)
    plt.close(fig)
    paper = PAPER_TABLE_I.get(task)
    lines = [f"# Study (b), task {task}: absolute vs relative state input (Table I)", "",
             f"Data: `{result['data']}`. Each round trains on all samples of the other objects and tests on the one "
             f"left out ({rounds[0]['train_samples']} / {rounds[0]['test_samples']} samples in round 1); mean of "
             f"{result['folds']} rounds.", "",
             "| relative error | new object | new object + translation |" + (" paper: new | paper: + translation |" if paper else ""),
             "|---|---:|---:|" + ("---:|---:|" if paper else "")]
    for rep in ("absolute", "relative"):
        row = f"| {rep} state input | {_pct(mean[rep]['new'])} | {_pct(mean[rep]['translated'])} |"
        if paper:
            row += f" {_pct(paper[rep][0])} | {_pct(paper[rep][1])} |"
        lines.append(row)
    lines += ["", "Per round:", "", "| left-out object | length (m) | absolute | absolute + transl. | relative | relative + transl. |",
              "|---|---:|---:|---:|---:|---:|"]
    for r in rounds:
        lines.append(f"| {r['name']} | {r['length_m']} | {_pct(r['absolute']['new'])} | {_pct(r['absolute']['translated'])} | "
                     f"{_pct(r['relative']['new'])} | {_pct(r['relative']['translated'])} |")
    lines += ["", "![absolute vs relative](representation.png)", ""]
    (out / "representation.md").write_text("\n".join(lines))


def write_readme(task: str, out: Path) -> None:
    parts = [(out / f).read_text() for f in ("representation.md", "samples.md") if (out / f).exists()]
    (out / "README.md").write_text(
        f"# Offline studies of the deformation model, task {task}\n\nMade with `dlo offline-eval --task {task} "
        f"--out {out}/` (services/estimator/offline_eval.py; options as recorded in results.json); raw numbers "
        f"in results.json. The RBFN is trained with the authors' settings throughout (q = 256, σ × 10, plain "
        f"J(φ)), not with the per-task settings of the shipped models (services/estimator/models/README.md).\n\n"
        + "\n".join(p.replace("# Study", "## Study", 1) for p in parts))


def run_offline_eval(task: str, out: Path, data_path: Path | None = None, test_data: Path | None = None,
                     single_data: Path | None = None, study: str = "all",
                     sizes: list[int] = (100, 300, 1000, 3000, 10000), test_samples: int = 10_000,
                     folds: int = 10, epochs: int = 50, seed: int = 0, steps: int = 3000) -> dict:
    """Run the studies; default files: data/train-<task>.npz (b), data/test-<task>.npz (the test runs of (a))
    and data/single-<task>.npz (its training pool: the test file's object, collected when missing)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    results_file = out / "results.json"
    results = json.loads(results_file.read_text()) if results_file.exists() else {}
    results["task"] = task
    if study in ("all", "samples"):
        test = load_samples(Path(test_data or f"data/test-{task}.npz"))
        test = test.subset(np.arange(min(len(test), test_samples)))
        single_data = Path(single_data or f"data/single-{task}.npz")
        if not single_data.exists():
            name = (test.source.get("objects") or [{}])[0].get("name", "test")
            args = ["collect", "--task", task, "--dlo", name, "--samples-per-dlo", str(max(sizes)), "--seed",
                    str(seed + 2), "--workers", "2", "--out", str(single_data)]
            print("$ dlo " + " ".join(args), flush=True)
            subprocess.run([*DLO_COMMAND, *args], check=True)
        results["samples"] = study_samples(load_samples(single_data), test, list(sizes), epochs, seed, steps)
        write_samples_report(task, results["samples"], out)
    if study in ("all", "representation"):
        train = load_samples(Path(data_path or f"data/train-{task}.npz"))
        results["representation"] = study_representation(train, folds, test_samples, epochs, seed)
        write_representation_report(task, results["representation"], out)
    results["made_with"] = made_with()
    results_file.write_text(json.dumps(results, indent=1))
    write_readme(task, out)
    print(f"wrote {out}/", flush=True)
    return results
