"""`dlo record`: record the bus into MCAP files; `dlo record recover|info|examples`."""

from __future__ import annotations

import sys
from pathlib import Path

import click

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
@bus_options
@click.pass_context
def record(ctx, out_dir, keys, prefix, flush_interval_s, max_file_mb, max_file_s, bus_config):
    """Record every message on the bus into MCAP files (Foxglove opens them).

    One channel per key, JSON messages with the model's JSON Schema, log_time = receive time,
    publish_time = the message's stamp_ns, ZSTD chunks. The file is written as NAME.mcap.part, flushed
    and fsynced every second, and renamed to NAME.mcap when finished (SIGINT/SIGTERM, or rotation by
    size and time). Payloads that fail validation are kept, as dlo.InvalidMessage on topic invalid/<key>.
    At exit it prints the messages written per channel and the final file.

    \b
    Examples:
      dlo record --out runs/rec                  record dlo/** until Ctrl-C or SIGTERM
      dlo record --out runs/rec --max-file-s 600 a new file every 10 minutes
      dlo record recover runs/rec/dlo-20250101-120000-000.mcap.part   after a crash
      dlo record info runs/rec                   messages per channel
    """
    if ctx.invoked_subcommand is not None:
        return
    from services.bus.lifecycle import setup_logging
    from services.recorder.recorder import Recorder
    from services.recorder.service import record_until_stopped

    setup_logging()
    config = RecorderConfig(out_dir=out_dir, keys=keys, prefix=prefix, flush_interval_s=flush_interval_s,
                            max_file_mb=max_file_mb, max_file_s=max_file_s)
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
    from services.recorder.reader import message_counts, recording_files

    counts = message_counts(path)
    for topic, n in sorted(counts.items()):
        click.echo(f"{topic}  {n}")
    click.echo(f"{sum(counts.values())} messages in {len(recording_files(path))} file(s)")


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
