"""`dlo record`: record the bus into MCAP files; `dlo record recover|info|plot|examples`."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from schemas.keys import DEFAULT_RIG
from services.options import bus_options
from services.recorder.config import RecorderConfig

_D = {name: field.default for name, field in RecorderConfig.model_fields.items()}


@click.group(invoke_without_command=True)
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path), default=_D["out_dir"],
              show_default=True, help="Directory of the recordings (created if missing).")
@click.option("--keys", default=_D["keys"], show_default=True, help="Key expression to record.")
@click.option("--prefix", default=_D["prefix"], show_default=True, help="File names: PREFIX-<start>-<index>.mcap.")
@click.option("--flush-interval-s", type=float, default=_D["flush_interval_s"], show_default=True,
              help="Flush and fsync this often, s; a SIGKILL loses at most about this much.")
@click.option("--max-file-mb", type=float, default=_D["max_file_mb"], show_default=True,
              help="Start a new file after about this many MB.")
@click.option("--max-file-s", type=float, default=_D["max_file_s"], show_default=True,
              help="Start a new file after this many seconds.")
@click.option("--invalid-quota-mb", type=float, default=_D["invalid_quota_mb"], show_default=True,
              help="Write invalid payloads up to this many MB in all; past it they are only counted.")
@bus_options
@click.pass_context
def record(ctx, out_dir, keys, prefix, flush_interval_s, max_file_mb, max_file_s, invalid_quota_mb, bus_config):
    """Record every message on the bus into MCAP files (Foxglove opens them).

    One channel per key, JSON messages with the model's JSON Schema, log_time = receive time,
    publish_time = the message's stamp_ns, ZSTD chunks. The file is written as NAME.mcap.part, flushed
    and fsynced every second, and renamed to NAME.mcap when finished (SIGINT/SIGTERM, or rotation by
    size and time). Payloads that fail validation are kept, as dlo.InvalidMessage on topic invalid/<key>, up
    to --invalid-quota-mb (then counted, and said so; every valid message is still written).
    At exit it prints the messages written per channel and the final file.

    \b
    Examples:
      dlo record --out runs/rec                  record dlo/** until Ctrl-C or SIGTERM
      dlo record --out runs/rec --max-file-s 600 a new file every 10 minutes
      dlo record recover runs/rec/dlo-20250101-120000-000.mcap.part   after a crash
      dlo record info runs/rec                   messages per channel
      dlo record plot runs/rec                   task error, goals and commands in a PNG
    """
    if ctx.invoked_subcommand is not None:
        return
    from services.bus.lifecycle import setup_logging
    from services.recorder.recorder import Recorder
    from services.recorder.service import record_until_stopped

    setup_logging()
    config = RecorderConfig(out_dir=out_dir, keys=keys, prefix=prefix, flush_interval_s=flush_interval_s,
                            max_file_mb=max_file_mb, max_file_s=max_file_s, invalid_quota_mb=invalid_quota_mb)
    try:
        recorder = record_until_stopped(Recorder(config), bus_config)
    except OSError as e:
        raise click.ClickException(f"cannot record into {out_dir}: {e}") from None
    click.echo(recorder.summary())
    if recorder.error is not None:
        sys.exit(1)


@record.command("recover")
@click.argument("file", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("--out", "output", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Output file (default: FILE without .part, or FILE-recovered.mcap).")
def recover_command(file: Path, output: Path | None):
    """Rebuild a finished .mcap from a .mcap.part left by a killed recorder.

    Everything flushed before the crash (all but about the last second) is kept; the source stays.

    \b
    Example:  dlo record recover runs/rec/dlo-20250101-120000-000.mcap.part
    """
    from services.recorder.recover import recover

    try:
        result = recover(file, output)
    except FileExistsError as e:
        raise click.ClickException(str(e)) from None
    for topic, n in sorted(result.counts.items()):
        click.echo(f"{topic}  {n}")
    click.echo(f"recovered {sum(result.counts.values())} messages into {result.output}")
    if result.stopped_at:
        click.echo(f"the source ends in a torn record ({result.stopped_at}); that tail is dropped")


@record.command("info")
@click.argument("path", type=click.Path(exists=True, path_type=Path))
def info_command(path: Path):
    """Messages per channel of a recording (a .mcap, a .mcap.part or a directory of .mcap files).

    \b
    Example:  dlo record info runs/rec
    """
    from services.recorder.reader import is_mcap, message_counts, recording_files

    not_mcap = [str(f) for f in recording_files(path) if not is_mcap(f)]
    if not_mcap:
        raise click.ClickException(f"not an MCAP file: {', '.join(not_mcap)}")
    counts = message_counts(path)
    for topic, n in sorted(counts.items()):
        click.echo(f"{topic}  {n}")
    click.echo(f"{sum(counts.values())} messages in {len(recording_files(path))} file(s)")


@record.command("plot")
@click.argument("paths", metavar="PATH...", nargs=-1, required=True, type=click.Path(exists=True, path_type=Path))
@click.option("--out", "png", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="PNG to write (default: next to the first file, NAME.png).")
@click.option("--rig", envvar="DLO_RIG", default=DEFAULT_RIG, show_default=True,
              help="Rig whose keys (dlo/RIG/...) are plotted (env DLO_RIG).")
def plot_command(paths: tuple[Path, ...], png: Path | None, rig: str):
    """Plot a recorded run into one PNG and print how each goal went.

    PATH is a .mcap file, a directory (all its *.mcap, in time order) or a .mcap.part left by a crashed
    recorder (read up to its last flushed chunk); several PATHs are plotted as one run. The x axis is the
    time in s since the first message read.

    \b
    Panels, top to bottom:
      1. task error ‖Δx‖ (cm, log scale) from dlo/RIG/controller/status; a vertical line where each goal
         arrived, labelled with its id and the controller's answer (accepted, or rejected and why); the
         outcome at its final error (o success, X failure); each goal's tolerance dashed
      2. the velocity commands sent on dlo/RIG/robot/command, linear axes (m/s), e.g. end0.vx
      3. the same commands, angular axes (rad/s), e.g. end0.wz

    Then one line per goal: id; accepted or rejected (why); success, failure (why) or none yet; final error
    (cm); task time (s): the time until the error first fell under the tolerance. Invalid records are
    skipped and counted. A recording without ControllerStatus is still plotted (with a note); the exit
    status is 1, with the reason, only when no PNG can be made (not MCAP, nothing of RIG in it).

    \b
    Examples:
      dlo record plot runs/demo/recordings/
      dlo record plot runs/rec/dlo-20250101-120000-000.mcap --out run.png
      dlo record plot runs/rec/dlo-20250101-120000-001.mcap.part --rig lab
    """
    from services.recorder.plot import RecordingError, plot_recording
    from services.recorder.run_summary import counts_line, goal_line

    try:
        plotted = plot_recording(list(paths), rig, png)
    except RecordingError as e:
        raise click.ClickException(str(e)) from None
    for note in plotted.notes:
        click.echo(f"note: {note}", err=True)
    for goal in plotted.run.goals:
        click.echo(goal_line(goal))
    if not plotted.run.goals:
        click.echo("no goal was recorded")
    click.echo(counts_line(plotted.run))
    click.echo(f"plot: {plotted.png}")


@record.command("report")
@click.argument("paths", metavar="PATH...", nargs=-1, required=True, type=click.Path(exists=True, path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="A JSON list of objects, one per goal.")
@click.option("--csv", "as_csv", is_flag=True, help="CSV with a header line.")
@click.option("--rig", envvar="DLO_RIG", default=DEFAULT_RIG, show_default=True,
              help="Rig whose keys (dlo/RIG/...) are reported (env DLO_RIG).")
def report_command(paths: tuple[Path, ...], as_json: bool, as_csv: bool, rig: str):
    """One row per goal across any number of recordings: how it ended and how the loop ran meanwhile.

    Columns: recording; goal_id; outcome (succeeded, failed, preempted, cancelled, rejected, or running when
    no outcome was recorded); success; final_error_cm; task_time_s (until the error first fell under the
    tolerance); ticks and commands of the goal; clipped_steps (the safety layer changed the command);
    refused_steps (zero velocity applied for a non-zero command); faults (robot faults latched while it
    ran); latency_p50_ms and latency_p99_ms (robot state to command); tick_jitter_ms (standard deviation of
    the tick period); reason. Each PATH (a .mcap, a .mcap.part or a directory) is one recording, read as a
    stream: memory stays flat however large the recordings are.

    \b
    Examples:
      dlo record report runs/rec
      dlo record report runs/day1/ runs/day2/ --csv > goals.csv
      dlo record report runs/rec --json | python -m json.tool
    """
    import csv
    import json

    from services.recorder.goal_report import COLUMNS, goal_rows, report_topics
    from services.recorder.reader import is_mcap, read_messages, recording_files

    if as_json and as_csv:
        raise click.UsageError("--json and --csv exclude each other")
    not_mcap = [str(f) for p in paths for f in recording_files(p) if not is_mcap(f)]
    if not_mcap:
        raise click.ClickException(f"not an MCAP file: {', '.join(not_mcap)}")
    topics = report_topics(rig)
    rows = (row for p in paths for row in goal_rows(read_messages(p, topics=topics), rig, recording=str(p)))
    if as_json:
        click.echo(json.dumps(list(rows)))
    elif as_csv:
        writer = csv.DictWriter(sys.stdout, fieldnames=COLUMNS, lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
    else:
        count = 0
        for row in rows:
            count += 1
            cells = [f"{k}={'-' if row[k] is None else row[k]}" for k in COLUMNS[2:-1]]
            click.echo(f"{row['recording']} {row['goal_id']}: " + " ".join(cells)
                       + (f" ({row['reason'][:80]})" if row["reason"] else ""))
        if not count:
            click.echo(f"no goal on rig {rig} in {', '.join(map(str, paths))}")


@record.command("examples")
@click.option("--count", type=int, default=10, show_default=True, help="Examples per key.")
@click.option("--rate-hz", type=float, default=0.0, show_default=True, help="Rounds per second (0: as fast as possible).")
@click.option("--wait-for", default=None, help="Wait for this service (e.g. recorder) and for subscribers first.")
@click.option("--timeout-s", type=float, default=10.0, show_default=True, help="How long to wait, s.")
@bus_options
def examples_command(count, rate_hz, wait_for, timeout_s, bus_config):
    """Publish COUNT example messages on every key (a smoke test of a recording or a stack).

    \b
    Example:  dlo record examples --count 20 --wait-for recorder
    """
    import zenoh

    from services.bus import Bus
    from services.recorder.examples import publish_examples

    with zenoh.open(bus_config.zenoh_config()) as session:
        bus = Bus(session, bus_config.rig)
        try:
            sent = publish_examples(bus, count, rate_hz=rate_hz, wait_for=wait_for, timeout_s=timeout_s)
        except TimeoutError as e:
            raise click.ClickException(str(e)) from None
        finally:
            bus.undeclare_all()
    click.echo(f"published {sum(sent.values())} messages on {len(sent)} keys")
