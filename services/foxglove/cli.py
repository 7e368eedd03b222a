"""`dlo foxglove bridge|convert`: the live bus in the Foxglove app, and recordings with the 3D scene added."""

from __future__ import annotations

import logging
import threading
from pathlib import Path

import click

from schemas.keys import DEFAULT_RIG
from services.options import bus_options
from services.core.choices import FEATURE_SOURCES

LAYOUT = Path(__file__).resolve().parents[2] / "deploy" / "foxglove" / "dlo-layout.json"
features_option = click.option("--features", type=click.Choice(FEATURE_SOURCES), default="twin", show_default=True,
                               help="Which feature positions the 3D scene draws.")


@click.group()
def foxglove():
    """Look at the loop in Foxglove (https://foxglove.dev): live, or from recordings.

    The layout deploy/foxglove/dlo-layout.json (import it in the app: Layouts, Import from file) shows the
    shape against the goal in 3D (dlo/<rig>/foxglove/scene), the task error, the commands and the
    controller's status; `dlo foxglove layout` writes it for another rig or task.
    """


def viewer_of(bus_config):
    """In a secure stack (a tls/ endpoint) without --bus-config: the stack's viewer credentials that `dlo up
    --secure` made for this endpoint, or UsageError."""
    from services.bus.config import BusConfig, role_config_file
    from services.launcher.stack import default_run_dir

    endpoint = bus_config.connect[0]
    viewer = role_config_file(default_run_dir(endpoint, bus_config.rig) / "credentials", "viewer")
    if not viewer.exists():
        raise click.UsageError(f"{endpoint} is a secure stack's: give the bridge its viewer's credentials, "
                               f"--bus-config RUN_DIR/credentials/viewer/zenoh.json5 (none at {viewer})")
    return BusConfig.from_file(viewer, connect=[endpoint], rig=bus_config.rig)


@foxglove.command("bridge")
@click.option("--host", default="127.0.0.1", show_default=True,
              help="Address the WebSocket server listens on (loopback: this machine only; the server asks nobody "
                   "who they are, so anyone who reaches another address sees the whole rig).")
@click.option("--port", type=int, default=8765, show_default=True, help="Its port (Foxglove's default).")
@features_option
@bus_options
def bridge_command(host, port, features, bus_config):
    """Serve the running bus to the Foxglove app over its WebSocket protocol, until Ctrl-C.

    Every message on dlo/<rig>/** becomes a message on a channel of the same name (JSON, with its JSON
    Schema); each feature sample also updates dlo/<rig>/foxglove/scene, the 3D view of the shape against the
    goal. In the app: Open connection, Foxglove WebSocket, ws://HOST:PORT. On a secure stack it joins as the
    viewer (it only reads): --bus-config RUN_DIR/credentials/viewer/zenoh.json5, or nothing on this machine,
    where the one `dlo up --secure` made for the --connect endpoint is used.

    \b
    Examples:
      dlo foxglove bridge                               then ws://127.0.0.1:8765 in the app
      dlo foxglove bridge --connect tls/127.0.0.1:7447  a secure stack of this machine, as its viewer
      dlo foxglove bridge --host 0.0.0.0 --port 8766    reachable from other machines (and by anyone there)
    """
    import foxglove as fg

    from services.bus.exposure import host_of, is_loopback
    from services.bus.lifecycle import run_service, setup_logging
    from services.foxglove.channels import FoxgloveFeed

    if bus_config.zenoh_file is None and bus_config.connect[0].startswith("tls/"):
        bus_config = viewer_of(bus_config)
    setup_logging()
    if not is_loopback(host_of(f"tcp/{host}:{port}")):
        logging.getLogger("dlo.foxglove").warning("serving the rig, unauthenticated, to anyone who reaches %s:%d",
                                                  host, port)
    context = fg.Context()
    feed = FoxgloveFeed(context, features)
    lock = threading.Lock()
    try:
        server = fg.start_server(name="dlo", host=host, port=port, context=context)
    except Exception as e:  # noqa: BLE001 - the SDK raises its own error for a busy port
        raise click.ClickException(f"cannot listen on {host}:{port}: {e}") from None
    try:
        with run_service("foxglove", bus_config, announce=False) as svc:  # a viewer: no token, no health
            def on_sample(sample) -> None:
                with lock:
                    try:
                        feed.log(str(sample.key_expr), sample.payload.to_bytes(), _log_time_ns())
                    except Exception:  # noqa: BLE001 - one bad sample must not end the bridge
                        svc.log.exception("could not forward a sample on %s", sample.key_expr)

            svc.bus.session.declare_subscriber(f"dlo/{bus_config.rig}/**", on_sample)
            svc.log.info("serving dlo/%s/** on ws://%s:%d (Foxglove WebSocket)", bus_config.rig, host, server.port)
            svc.wait()
            svc.log.info("forwarded %d messages", feed.logged)
    finally:
        server.stop()


def _log_time_ns() -> int:
    import time

    return time.time_ns()


@foxglove.command("layout")
@click.option("--rig", envvar="DLO_RIG", default=DEFAULT_RIG, show_default=True, help="Rig whose topics it shows.")
@click.option("--task", type=click.Choice(["2d", "3d", "real2d"]), default="2d", show_default=True,
              help="Task whose DoF the commands panel names.")
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="File to write (default: print it).")
def layout_command(rig, task, out):
    """The Foxglove layout for a rig and task (deploy/foxglove/dlo-layout.json is that of rig sim, task 2d).

    \b
    Example:  dlo foxglove layout --rig lab --task 3d --out lab-3d-layout.json
    """
    from services.foxglove.layout import layout_json

    text = layout_json(rig, task)
    if out is None:
        click.echo(text, nl=False)
    else:
        out.write_text(text)
        click.echo(f"layout of rig {rig}, task {task} -> {out}")


@foxglove.command("convert")
@click.argument("paths", metavar="PATH...", nargs=-1, required=True, type=click.Path(exists=True, path_type=Path))
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), required=True, help="MCAP file to write.")
@click.option("--rig", envvar="DLO_RIG", default=DEFAULT_RIG, show_default=True, help="Rig drawn in 3D (env DLO_RIG).")
@features_option
def convert_command(paths, out, rig, features):
    """Write recordings into one MCAP for Foxglove, with the 3D scene (the shape against the goal) added.

    The recorded channels are kept as they are (the layout's task error and command panels work on the
    raw recordings too); dlo/RIG/foxglove/scene is derived from the features, goals and robot states.

    \b
    Example:  dlo foxglove convert runs/rec --out run-foxglove.mcap
    """
    import foxglove as fg

    from services.foxglove.channels import FoxgloveFeed, rig_of
    from services.recorder.reader import Repeats, unique_messages

    context = fg.Context()
    feed = FoxgloveFeed(context, features)
    repeats = Repeats()  # the paths are one recording: a message written twice goes in once
    with fg.open_mcap(out, allow_overwrite=True, context=context):
        for path in paths:
            for channel, message in unique_messages(path, repeats=repeats):
                if rig_of(channel.topic) == rig:  # invalid/ and gap/ records are left out
                    feed.log(channel.topic, message.data, message.log_time)
    click.echo(f"{feed.logged} messages and their 3D scene -> {out} (layout: {LAYOUT})")
