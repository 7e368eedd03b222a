"""How far the two twins' physics are apart: one object driven identically in PyBullet and MuJoCo.

    traj = end_trajectory("2d", dlo, steps=600, seed=0)         # ṙ per 0.1 s step, from the ends' kinematics alone
    runs = {p: drive(make_twin(p, "2d", dlo=dlo), traj) for p in ("pybullet", "mujoco")}
    report = gap_report(runs, traj, dt_s=0.1, model=load_checkpoint(...))

The end trajectory is the training data's random motion (`RandomMotion`, `dlo collect`'s) through the safety
layer, integrated without any physics, so both engines get the very same ṙ and their grippers the very same
poses (a step the health check undoes in one engine only would break that: `undone` counts them). Measured:
the features' distance between the engines over time, and for the local models the relative error of one
engine's ẋ = J·ṙ against the other's ẋ (the realised Δx/Δt of the same step), and of the shipped offline RBFN's
Ĵ(x)·ṙ against each engine's ẋ (how wrong the PyBullet-trained model is on each).
"""

from __future__ import annotations

import numpy as np

from schemas.paper import CONTROL_PERIOD_S
from schemas.tasks import task_spec
from services.core.kinematics import end_twists, integrate_pose
from services.robot_io.motion import RandomMotion
from services.robot_io.safety import apply_safety
from services.robot_io.twin.catalogue import DLOParams

MIN_SPEED_M_S = 0.002
"""Steps whose features move slower than this (RMS over features, m/s) are left out of the relative errors:
there ẋ is mostly settling and the ratio means little."""


def end_trajectory(task: str, dlo: DLOParams, steps: int, seed: int, dt_s: float = CONTROL_PERIOD_S) -> np.ndarray:
    """(steps, n) ṙ of the random motion from the straight start, after the twin's safety layer."""
    from services.robot_io.twin.config import TwinConfig
    from services.robot_io.twin.robot import TwinRobot

    robot = TwinRobot(TwinConfig(task=task, dlo=dlo))  # not connected: only its start pose and limits
    spec = task_spec(task)
    pos, quat = robot.start_pose()
    motion = RandomMotion(spec, dlo.length_m, np.random.default_rng([seed, 0x6A9]))
    out = np.zeros((steps, spec.n))
    for k in range(steps):
        out[k], _ = apply_safety(spec, motion.next(pos, quat, dt_s), pos, robot.limits, dt_s)
        pos, quat = integrate_pose(pos, quat, end_twists(spec, out[k]), dt_s)
    return out


def drive(robot, r_dots: np.ndarray, dt_s: float = CONTROL_PERIOD_S) -> dict[str, np.ndarray]:
    """Connect `robot`, apply each ṙ for dt_s; features (steps+1, m, l), end poses, undone steps, wall s per step."""
    import time

    robot.connect()
    state = robot.get_state()
    x, pos, quat, undone, wall = [state.features], [state.ends_pos], [state.ends_quat], [], []
    for r_dot in r_dots:
        t0 = time.perf_counter()
        robot.send_action(r_dot, dt_s)
        wall.append(time.perf_counter() - t0)
        undone.append(bool(robot.last_problem))
        state = robot.get_state()
        x.append(state.features), pos.append(state.ends_pos), quat.append(state.ends_quat)
    robot.disconnect()
    return {"x": np.array(x), "ends_pos": np.array(pos), "ends_quat": np.array(quat), "undone": np.array(undone),
            "wall_s": np.array(wall)}


def feature_distances(xa: np.ndarray, xb: np.ndarray) -> np.ndarray:
    """(steps, m) distance of each feature between two runs, m."""
    return np.linalg.norm(xa - xb, axis=-1)


def relative_errors(predicted: np.ndarray, actual: np.ndarray) -> np.ndarray:
    """(steps,) ‖predicted − actual‖ / ‖actual‖ over all features of each step."""
    num = np.linalg.norm((predicted - actual).reshape(len(actual), -1), axis=1)
    return num / np.maximum(np.linalg.norm(actual.reshape(len(actual), -1), axis=1), 1e-12)


def moving(x_dot: np.ndarray) -> np.ndarray:
    """(steps,) whether the features move fast enough for a relative error to mean something."""
    rms = np.sqrt((x_dot.reshape(len(x_dot), -1) ** 2).sum(axis=1) / (x_dot.shape[1]))
    return rms > MIN_SPEED_M_S


def _stats(values: np.ndarray) -> dict:
    if values.size == 0:
        return {"median": None, "mean": None, "p90": None, "steps": 0}
    return {"median": round(float(np.median(values)), 4), "mean": round(float(np.mean(values)), 4),
            "p90": round(float(np.percentile(values, 90)), 4), "steps": int(values.size)}


def gap_report(runs: dict[str, dict], r_dots: np.ndarray, dt_s: float = CONTROL_PERIOD_S, model=None) -> dict:
    """The gap between runs["pybullet"] and runs["mujoco"] (the same ṙ): time series and their summaries."""
    a, b = runs["pybullet"], runs["mujoco"]
    dist = feature_distances(a["x"], b["x"])
    x_dot = {p: np.diff(r["x"], axis=0) / dt_s for p, r in runs.items()}
    both = moving(x_dot["pybullet"]) & moving(x_dot["mujoco"])
    cross = {"pybullet_vs_mujoco": relative_errors(x_dot["pybullet"], x_dot["mujoco"]),
             "mujoco_vs_pybullet": relative_errors(x_dot["mujoco"], x_dot["pybullet"])}
    series = {"t_s": (np.arange(len(dist)) * dt_s).tolist(), "feature_mean_mm": (1000 * dist.mean(axis=1)).tolist(),
              "feature_max_mm": (1000 * dist.max(axis=1)).tolist(), "moving": both.tolist(),
              **{f"rel_{k}": v.tolist() for k, v in cross.items()}}
    summary = {
        "steps": len(r_dots), "dt_s": dt_s,
        "undone_steps": {p: int(r["undone"].sum()) for p, r in runs.items()},
        "ends_identical": bool(np.array_equal(a["ends_pos"], b["ends_pos"])),
        "feature_distance_mm": {"mean": round(float(1000 * dist.mean()), 2), "median": round(float(1000 * np.median(dist)), 2),
                                "p90": round(float(1000 * np.percentile(dist, 90)), 2), "max": round(float(1000 * dist.max()), 2),
                                "at_start_mean": round(float(1000 * dist[0].mean()), 2)},
        "relative_error": {k: _stats(v[both]) for k, v in cross.items()},
        "wall_ms_per_step": {p: round(float(1000 * np.mean(r["wall_s"])), 2) for p, r in runs.items()},
    }
    if model is not None:
        model_err = {}
        for p, r in runs.items():
            l = model.l
            pred = model.predict_x_dot(r["x"][:-1, :, :l], r["ends_pos"][:-1], r["ends_quat"][:-1], r_dots)
            err = relative_errors(pred, x_dot[p])
            model_err[p] = _stats(err[moving(x_dot[p])])
            series[f"rel_model_vs_{p}"] = err.tolist()
        summary["offline_model"] = {"version": model.version, "relative_error": model_err}
    return {"summary": summary, "series": series}


def gap_table(report: dict) -> str:
    """The summary as markdown."""
    s = report["summary"]
    f = s["feature_distance_mm"]
    lines = [f"Feature distance between the engines (mm, all features and steps): mean {f['mean']}, median {f['median']}, "
             f"p90 {f['p90']}, max {f['max']}; at the start {f['at_start_mean']}.",
             f"Ends identical in both: {s['ends_identical']}; steps undone by the health check: "
             + ", ".join(f"{p} {n}" for p, n in s["undone_steps"].items()) + ".",
             "", "| relative error of ẋ (steps with moving features) | median | mean | p90 | steps |", "| --- | --- | --- | --- | --- |"]
    rows = {"PyBullet's J·ṙ against MuJoCo's ẋ": s["relative_error"]["pybullet_vs_mujoco"],
            "MuJoCo's J·ṙ against PyBullet's ẋ": s["relative_error"]["mujoco_vs_pybullet"]}
    if "offline_model" in s:
        for p, v in s["offline_model"]["relative_error"].items():
            rows[f"offline RBFN's Ĵ·ṙ against {p}'s ẋ"] = v
    for name, v in rows.items():
        lines.append(f"| {name} | {v['median']} | {v['mean']} | {v['p90']} | {v['steps']} |")
    w = s["wall_ms_per_step"]
    lines += ["", "Wall time per 0.1 s control step: " + ", ".join(f"{p} {ms} ms" for p, ms in w.items())
              + " (one process; a shared machine)."]
    return "\n".join(lines) + "\n"


def plot_gap(report: dict, path, title: str) -> None:
    """Feature distance and relative errors against time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = report["series"]
    t = np.array(s["t_s"])
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
    top.plot(t, s["feature_mean_mm"], label="mean over features")
    top.plot(t, s["feature_max_mm"], label="worst feature", alpha=0.7)
    top.set_ylabel("PyBullet ↔ MuJoCo (mm)")
    top.legend(loc="upper left")
    top.grid(alpha=0.3)
    mask = np.array(s["moving"])
    tt = t[1:]
    for key, label in (("rel_pybullet_vs_mujoco", "PyBullet's J·ṙ vs MuJoCo's ẋ"),
                       ("rel_model_vs_pybullet", "offline RBFN vs PyBullet's ẋ"),
                       ("rel_model_vs_mujoco", "offline RBFN vs MuJoCo's ẋ")):
        if key in s:
            bottom.plot(tt[mask], np.array(s[key])[mask], ".", ms=3, label=label, alpha=0.7)
    bottom.set_yscale("log")
    bottom.set_ylabel("relative error of ẋ")
    bottom.set_xlabel("time (s)")
    bottom.legend(loc="upper left", fontsize=8)
    bottom.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
