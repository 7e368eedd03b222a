"""`dlo record plot`: read a run from MCAP files, summarize it (run_summary.py) and draw it into one PNG.

    plotted = plot_recording([Path("runs/demo/recordings")], rig="sim")
    plotted.png, plotted.run.goals, plotted.notes     # notes: files read in part or left out, empty panels

Unreadable input raises RecordingError with a message for the user, never a traceback.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

from schemas.keys import CONTROLLER_STATUS
from services.recorder.mcap_file import PART_SUFFIX
from services.recorder.reader import Recorded, Repeats, is_mcap, message_counts, read_messages, recording_files
from services.recorder.run_summary import (GoalSummary, RunSummary, Series, plural, response_text,
                                           run_topics, summarize_run)


class RecordingError(Exception):
    """The paths cannot be plotted; the message says why and what to do."""


@dataclass
class Plotted:
    run: RunSummary
    files: list[Path]
    png: Path
    notes: list[str]
    """what the user should know: files read only in part, files left out, a panel without data"""


def unrecovered_parts(directory: Path) -> list[Path]:
    """The .mcap.part files of `directory` whose finished .mcap does not exist (not recovered)."""
    return [p for p in sorted(directory.glob("*.mcap" + PART_SUFFIX))
            if not p.with_name(p.name.removesuffix(PART_SUFFIX)).exists()]


def recording_inputs(paths: list[Path]) -> tuple[list[Path], list[str]]:
    """The MCAP files of `paths`, each once (a directory gives its *.mcap in name = time order), and notes on
    the unrecovered .mcap.part files of directories, which are left out."""
    files: list[Path] = []
    notes: list[str] = []
    for path in paths:
        parts = unrecovered_parts(path) if path.is_dir() else []
        hint = (f"{', '.join(p.name for p in parts)} in {path} is unfinished (a crashed recorder): pass it as a "
                f"PATH to read it up to its last flushed chunk, or run `dlo record recover` on it")
        found = recording_files(path)
        if not found:
            raise RecordingError(f"no .mcap files in {path}" + (f"; {hint}" if parts else ""))
        if parts:
            notes.append(f"left out: {hint}")
        seen = {f.resolve() for f in files}
        files += [f for f in found if f.resolve() not in seen]
    for f in files:
        if not is_mcap(f):
            raise RecordingError(f"{f} is not an MCAP file" + (" (it is empty)" if f.stat().st_size == 0 else
                                                               " (it does not start with the MCAP magic bytes)"))
    return files, notes


def run_records(files: list[Path], rig: str, problems: dict[Path, str]) -> Iterator[Recorded]:
    """The records of the run on `rig` in `files`, file by file; see reader.iter_file for `problems`."""
    repeats = Repeats()
    for file in files:
        try:
            yield from read_messages(file, run_topics(rig), problems, repeats)
        except ValueError as e:  # a payload that is not JSON: not written by `dlo record`
            raise RecordingError(f"{file}: a message is not JSON ({e}); is it a dlo recording?") from None


def problem_note(file: Path, why: str) -> str:
    if file.name.endswith(PART_SUFFIX):
        return (f"{file.name} is unfinished: read up to its last complete chunk "
                f"(`dlo record recover` makes a finished .mcap of it)")
    return f"{file.name}: reading stopped early at a cut-off or corrupt record ({why}); the rest is left out"


def recorded_rigs(files: list[Path]) -> list[str]:
    """The rigs whose keys (dlo/<rig>/...) have messages in `files`."""
    topics = set().union(*(message_counts(f) for f in files))
    return sorted({t.split("/")[1] for t in topics if t.startswith("dlo/") and t.count("/") >= 2})


def nothing_to_plot(files: list[Path], rig: str) -> str:
    names = files[0].name if len(files) == 1 else f"{len(files)} files"
    message = f"nothing to plot: no controller status, goal or velocity command of rig {rig!r} in {names}"
    others = [r for r in recorded_rigs(files) if r != rig]
    return message + (f"; the recording has rig {', '.join(others)}: try --rig {others[0]}" if others else "")


def default_png(file: Path) -> Path:
    """Next to `file`: NAME.png for NAME.mcap or NAME.mcap.part."""
    return file.with_name(file.name.removesuffix(PART_SUFFIX)).with_suffix(".png")


def run_title(run: RunSummary, files: list[Path]) -> str:
    names = files[0].name + (f" + {len(files) - 1} more" if len(files) > 1 else "")
    succeeded = sum(bool(g.success) for g in run.goals)
    return f"{names} · rig {run.rig} · {plural(len(run.goals), 'goal')}, {succeeded} succeeded"


def plot_recording(paths: list[Path], rig: str, png: Path | None = None) -> Plotted:
    """Read the run on `rig` from `paths` and draw it into `png` (default: next to the first file)."""
    problems: dict[Path, str] = {}
    try:
        files, notes = recording_inputs(paths)
        run = summarize_run(run_records(files, rig, problems), rig)
        if run.empty:
            raise RecordingError(nothing_to_plot(files, rig))
    except OSError as e:
        raise RecordingError(f"cannot read the recording: {e}") from None
    notes += [problem_note(f, why) for f, why in problems.items()]
    if not run.status_count:
        notes.append(f"no ControllerStatus on {CONTROLLER_STATUS.on(rig)}: the task error panel shows only the goals")
    png = png or default_png(files[0])
    try:
        plot_run(run, png, run_title(run, files))
    except OSError as e:
        raise RecordingError(f"cannot write {png}: {e}") from None
    return Plotted(run, files, png, notes)


def goal_colour(goal: GoalSummary) -> str:
    """Green: succeeded; red: failed or rejected; gray: no outcome yet."""
    if goal.accepted is False or goal.success is False:
        return "tab:red"
    return "tab:green" if goal.success else "tab:gray"


def _error_panel(ax, run: RunSummary) -> None:
    """‖Δx‖ in cm (log), the tolerances dashed, each goal's arrival and answer, each outcome's final error."""
    from matplotlib.ticker import LogFormatter

    e = run.task_error_m
    if e.t_s:
        ax.plot(e.t_s, [v * 100 for v in e.values], lw=1.2, color="tab:blue", label="task error (ControllerStatus)")
    else:
        ax.text(0.5, 0.5, "no ControllerStatus recorded", transform=ax.transAxes, ha="center", color="gray")
    for tolerance_m in sorted({g.tolerance_m for g in run.goals if g.tolerance_m is not None}):
        ax.axhline(tolerance_m * 100, ls="--", color="gray", lw=1, label=f"tolerance {tolerance_m * 100:g} cm")
    labelled: set[str] = set()

    def once(label: str) -> str | None:
        """The legend gets one entry per kind of mark."""
        if label in labelled:
            return None
        labelled.add(label)
        return label

    for i, g in enumerate(run.goals):
        colour = goal_colour(g)
        if g.arrival_s is not None:
            ax.axvline(g.arrival_s, color=colour, lw=1, alpha=0.8, label=once("goal arrives (id, response)"))
            right_half = g.arrival_s > run.end_s / 2  # label towards the middle, so it stays inside the axes
            label = ax.annotate(f"{g.goal_id}\n{response_text(g)}", xy=(g.arrival_s, 1),
                                xycoords=("data", "axes fraction"), xytext=(-3 if right_half else 3, -3 - 20 * (i % 2)),
                                textcoords="offset points", ha="right" if right_half else "left", va="top",
                                fontsize=7, color=colour)
            label.set_in_layout(False)
        if g.outcome_s is not None and g.final_error_m is not None:
            kind = "success" if g.success else "failure"
            ax.plot(g.outcome_s, g.final_error_m * 100, ls="none", marker="o" if g.success else "X", ms=8,
                    color=colour, label=once(f"outcome: {kind} (final error)"))
            label = ax.annotate(f"{kind}\n{g.final_error_m * 100:.2f} cm",  # why it failed: in the printed lines
                                xy=(g.outcome_s, g.final_error_m * 100), xytext=(-4, 8), textcoords="offset points",
                                ha="right", fontsize=7, color=colour)
            label.set_in_layout(False)
    ax.set_yscale("log")
    low, high = ax.get_ylim()
    ax.set_ylim(low, high * (high / low) ** 0.3)  # headroom for the goal labels (two staggered rows) at the top
    ax.yaxis.set_major_formatter(LogFormatter())
    ax.yaxis.set_minor_formatter(LogFormatter(labelOnlyBase=False))
    ax.set_ylabel("task error ‖Δx‖ (cm)")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="lower left", fontsize=7)
    ax.grid(True, which="both", alpha=0.3)


def _velocity_panel(ax, series: dict[str, Series], run: RunSummary, ylabel: str) -> None:
    """The commanded velocity per axis, held for each command's duration (steps)."""
    for name, s in series.items():
        ax.plot(s.t_s, s.values, lw=1, drawstyle="steps-post", label=name)
    for g in run.goals:
        if g.arrival_s is not None:
            ax.axvline(g.arrival_s, color="gray", lw=0.8, alpha=0.5)
    if series:
        ax.legend(loc="upper right", fontsize=7, ncol=min(len(series), 6), title="VelocityCommand r_dot",
                  title_fontsize=7)
    else:
        ax.text(0.5, 0.5, "no VelocityCommand recorded", transform=ax.transAxes, ha="center", color="gray")
    ax.axhline(0, color="black", lw=0.5)
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)


def plot_run(run: RunSummary, path: Path, title: str) -> None:
    """Three panels against time (s from the first record): the task error with the goals, then the
    commanded ṙ, linear axes (m/s) and angular axes (rad/s)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_error, ax_linear, ax_angular) = plt.subplots(
        3, 1, sharex=True, figsize=(9, 7.5), dpi=110, gridspec_kw={"height_ratios": [2, 1, 1]})
    _error_panel(ax_error, run)
    _velocity_panel(ax_linear, run.velocity_of(angular=False), run, "linear ṙ (m/s)")
    _velocity_panel(ax_angular, run.velocity_of(angular=True), run, "angular ṙ (rad/s)")
    ax_angular.set_xlabel("time since the first message (s)")
    ax_error.set_title(title)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
