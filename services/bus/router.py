"""`dlo router`: the Zenoh router of a host, the Python binding in router mode."""

from __future__ import annotations

import json
import sys
import threading
from pathlib import Path

import click

from services.bus.config import DEFAULT_CONNECT, BusConfig, stack_role_file
from services.bus.exposure import authenticates, exposure_refusal
from services.bus.lifecycle import run_service, setup_logging
from services.flags import given


@click.command()
@click.option("--listen", envvar="DLO_CONNECT", default=DEFAULT_CONNECT, show_default=True,
              help="Endpoint to listen on; services --connect here (env DLO_CONNECT).")
@click.option("--rig", envvar="DLO_RIG", default="sim", show_default=True, help="Rig namespace for its health messages.")
@click.option("--bus-config", type=click.Path(exists=True, dir_okay=False, path_type=Path), default=None,
              help="The router's zenoh.json5 of a secure stack (credentials/router/): TLS, passwords, access control.")
@click.option("--insecure", is_flag=True, envvar="DLO_INSECURE",
              help="Listen off loopback without TLS and authentication (a network you trust only).")
def router(listen: str, rig: str, bus_config: Path | None, insecure: bool):
    """Run the bus router. Peers that connect to it discover each other and then talk directly.

    Off loopback it refuses to start without TLS and authentication, unless --insecure. With a secure stack's
    configuration it watches it and its passwords: when `dlo credentials` changes them (an operator added, a
    password rotated, a user revoked) it starts again with them within a second; every client reconnects by
    itself, and one whose credentials are gone is refused.

    \b
    Examples:
      dlo router --listen tcp/127.0.0.1:7447
      dlo router --listen tls/10.0.0.5:7447 --bus-config RUN_DIR/credentials/router/zenoh.json5
    Stop with Ctrl-C or SIGTERM.
    """
    setup_logging()
    bus_config = bus_config or stack_role_file()
    overrides = dict(listen=[listen] if given("listen") else None, rig=rig)
    while True:
        if bus_config is not None:
            cfg = BusConfig.from_file(bus_config, **overrides)
        else:
            cfg = BusConfig(mode="router", listen=[listen], rig=rig)
        refusal = exposure_refusal(cfg.listen, authenticates(cfg.zenoh_config()), insecure)
        if refusal:
            click.echo(f"dlo router: {refusal}", err=True)
            sys.exit(2)
        stamp, changed = files_stamp(cfg), False
        with run_service("router", cfg, threading.Event()) as svc:
            svc.log.info("listening on %s%s", ",".join(cfg.listen), " (TLS, authenticated, access control)"
                         if bus_config is not None else "")
            while not svc.wait(1.0):
                if bus_config is not None and files_stamp(cfg) != stamp:
                    changed = True
                    svc.log.info("its credentials changed: starting again with them")
                    break
        if not changed:
            return


def files_stamp(cfg: BusConfig) -> tuple:
    """When the router's configuration and its password dictionary last changed (nothing without a file)."""
    if cfg.zenoh_file is None:
        return ()
    dictionary = json.loads(cfg.zenoh_config().get_json("transport/auth/usrpwd/dictionary_file"))
    stamps = []
    for path in (cfg.zenoh_file, dictionary):
        try:
            stamps.append(Path(path).stat().st_mtime_ns if path else None)
        except OSError:
            stamps.append(None)
    return tuple(stamps)
