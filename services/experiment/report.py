"""The outputs of an evaluation: cases.jsonl, summary.json, table.md (the layout of the paper's Table II)
and errors.png (task error against time).

The paper's definitions (Results): final task error = error at the end of the 30 s; success = final error
under 5 cm; average task error = mean final error over the successful cases; average task time = mean,
over the successful cases, of the first time the error fell under 5 cm.

    dlo report results/control-*               # one combined Table II
    dlo report --runs results/ablations/*      # a row per run
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from schemas.paper import CONTROL_PERIOD_S, TOLERANCE_M
from services.experiment.config import METHOD_LABELS, METHODS
from services.provenance import made_with

PAPER_TABLE_II = {  # the paper's simulation results: (samples, successes of 100, avg error cm, avg time s)
    "2d": {"FKM+MPC": ("180k", 82, 1.662, 10.488), "WLS": ("-", 85, 0.992, 14.351), "SAC": ("1000k", 42, 3.185, 6.486),
           "Ours (w/o online)": ("30k", 94, 0.461, 8.568), "Ours": ("30k", 97, 0.457, 8.512)},
    "3d": {"FKM+MPC": ("180k", 52, 3.298, 14.275), "WLS": ("-", 55, 1.940, 20.214), "SAC": ("1000k", 10, 3.412, 8.070),
           "Ours (w/o online)": ("30k", 69, 1.446, 9.521), "Ours": ("30k", 92, 1.254, 9.529)},
}
TASK_TITLES = {"2d": "2D tasks", "3d": "3D tasks", "real2d": "real2d tasks (one arm, on the twin)"}


def _mean(values) -> float | None:
    values = [v for v in values if v is not None]
    return float(np.mean(values)) if values else None


def summarize(cases: list[dict], **extra) -> dict:
    """The run's figures, the paper's way, plus the authors' journal scoring (last-second error) and diagnostics."""
    ok = [c for c in cases if c["success"]]
    journal = [c for c in cases if c.get("journal_success")]
    finals = [c["final_error_m"] for c in cases if c.get("final_error_m") is not None]
    sides = [c["same_side"] for c in cases if c.get("same_side") is not None]
    summary = {
        "cases": len(cases),
        "successes": len(ok),
        "success_rate": len(ok) / len(cases) if cases else None,
        "avg_task_error_cm": None if not ok else 100 * _mean(c["final_error_m"] for c in ok),
        "avg_task_time_s": _mean(c["task_time_s"] for c in ok),
        "median_final_error_cm": None if not finals else 100 * float(np.median(finals)),
        "journal_successes": len(journal),
        "journal_avg_task_error_cm": None if not journal else 100 * _mean(c["last_second_mean_m"] for c in journal),
        "same_side_cases": sum(sides) if sides else None,
        "failed_indices": [c["index"] for c in cases if not c["success"]],
        "undone_steps": sum(c.get("undone_steps", 0) for c in cases),
        "crossings": sum(bool(c.get("crossed")) for c in cases),
        "recoveries": sum(c.get("recoveries", 0) for c in cases),
        "avg_case_wall_s": _mean(c.get("wall_s") for c in cases),
    }
    vision = [c for c in cases if c.get("features") == "vision"]
    if vision:
        frames = sum(c.get("vision_frames", 0) for c in vision)
        summary.update({
            "features": "vision",
            "vision_frames": frames,
            "vision_held_steps": sum(c.get("vision_held_steps", 0) for c in vision),
            "vision_predicted_frames": sum(c.get("vision_predicted_frames", 0) for c in vision),
            "vision_mean_error_mm": _mean(c.get("vision_mean_error_mm") for c in vision),
        })
    return {**extra, **summary}


def _fmt(v, digits: int) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


def _samples(n) -> str:
    return "-" if not n else (f"{n / 1000:g}k" if n >= 1000 else str(n))


def row_label(summary: dict) -> str:
    """The table row of a run: its method, and whether its goals ran in sequence (no reset between them)."""
    label = METHOD_LABELS[summary["method"]]
    return f"{label}, goals in sequence" if summary.get("sequence") else label


def table_rows(summaries: list[dict]) -> dict[str, dict[str, tuple]]:
    """task → row label → (offline samples, 'k/N', error cm, time s), in method order, sequence runs last."""
    out: dict[str, dict[str, tuple]] = {}
    order = {m: i for i, m in enumerate(METHODS)}
    for s in sorted(summaries, key=lambda s: (bool(s.get("sequence")), order.get(s["method"], 99))):
        out.setdefault(s["task"], {})[row_label(s)] = (
            _samples(s.get("offline_samples")), f"{s['successes']}/{s['cases']}",
            _fmt(s["avg_task_error_cm"], 3), _fmt(s["avg_task_time_s"], 3))
    return out


def markdown_table(summaries: list[dict], with_paper: bool = True) -> str:
    """Table II's layout: a row per method, per task the offline samples, success rate, average task
    error (cm) and average task time (s); the paper's rows for reference below ours."""
    rows = table_rows(summaries)
    tasks = [t for t in ("2d", "3d", "real2d") if t in rows]
    header = "| Methods | " + " | ".join(f"{TASK_TITLES[t]}: offline training samples | success rate | "
                                          f"average task error (cm) | average task time (s)" for t in tasks) + " |"
    lines = [header, "|---|" + "---|---|---|---|" * len(tasks)]
    labels = list(dict.fromkeys(label for t in tasks for label in rows[t]))
    for label in labels:
        cells = [" | ".join(rows[t].get(label, ("",) * 4)) for t in tasks]
        lines.append(f"| {label} (twin) | " + " | ".join(cells) + " |")
    if with_paper and any(t in PAPER_TABLE_II for t in tasks):
        for label in PAPER_TABLE_II["2d"]:
            cells = []
            for t in tasks:
                p = PAPER_TABLE_II.get(t, {}).get(label)
                cells.append(" | ".join((p[0], f"{p[1]}/100", f"{p[2]:.3f}", f"{p[3]:.3f}")) if p else " |  |  | ")
            lines.append(f"| {label} (paper, Obi) | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot_errors(cases: list[dict], path: Path, title: str, tolerance_m: float = TOLERANCE_M) -> None:
    """Task error against time for every case (thin), their median (thick), and the tolerance."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.2), dpi=110)
    curves = [np.asarray(c["errors_m"]) * 100 for c in cases if c.get("errors_m")]
    for c in cases:
        if c.get("errors_m"):
            e = np.asarray(c["errors_m"]) * 100
            ax.plot(np.arange(len(e)) * c.get("period_s", CONTROL_PERIOD_S), e, lw=0.6, alpha=0.35,
                    color="tab:blue" if c["success"] else "tab:red")
    if curves:
        n = max(len(e) for e in curves)
        padded = np.array([np.pad(e, (0, n - len(e)), mode="edge") for e in curves])
        period_s = cases[0].get("period_s", CONTROL_PERIOD_S)
        ax.plot(np.arange(n) * period_s, np.median(padded, axis=0), lw=2.2, color="black",
                label="median")
    ax.axhline(tolerance_m * 100, ls="--", color="gray", lw=1, label=f"tolerance {tolerance_m * 100:g} cm")
    ax.set_yscale("log")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("task error ‖Δx‖ (cm)")
    ax.set_title(title)
    ax.plot([], [], color="tab:blue", lw=1, label="success")
    ax.plot([], [], color="tab:red", lw=1, label="failure")
    ax.legend(loc="upper right", fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def write_outputs(out_dir: Path, cases: list[dict], summary: dict) -> None:
    """cases.jsonl, summary.json (with what it was made with: commit, packages, processor), table.md,
    errors.png in `out_dir`."""
    summary = {**summary, "made_with": made_with()}
    out_dir.mkdir(parents=True, exist_ok=True)
    with open(out_dir / "cases.jsonl", "w") as f:
        for c in cases:
            f.write(json.dumps(c) + "\n")
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    (out_dir / "table.md").write_text(markdown_table([summary]))
    title = f"{summary['task']} · {row_label(summary)}: {summary['successes']}/{summary['cases']} succeeded"
    plot_errors(cases, out_dir / "errors.png", title, summary.get("tolerance_m", TOLERANCE_M))


def runs_table(runs: dict[str, dict]) -> str:
    """One row per run directory (name → summary): for ablations, where the method alone does not tell them apart."""
    lines = ["| run | task | method | success rate | average task error (cm) | average task time (s) | "
             "last-second success | finals bulging to the other side |", "|---|---|---|---|---|---|---|---|"]
    runs = {name: {**s, "method": row_label(s)} if s.get("sequence") else s for name, s in runs.items()}
    for name, s in runs.items():
        mirror = "-" if s.get("same_side_cases") is None else str(s["cases"] - s["same_side_cases"])
        lines.append(f"| {name} | {s['task']} | {s['method']} | {s['successes']}/{s['cases']} | "
                     f"{_fmt(s['avg_task_error_cm'], 3)} | {_fmt(s['avg_task_time_s'], 2)} | "
                     f"{s['journal_successes']}/{s['cases']} | {mirror} |")
    return "\n".join(lines) + "\n"
