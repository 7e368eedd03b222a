"""`dlo router`: the Zenoh router of a host, the Python binding in router mode."""

from __future__ import annotations

import click

from services.bus.config import DEFAULT_CONNECT, BusConfig
from services.bus.lifecycle import run_service, setup_logging


@click.command()
@click.option("--listen", envvar="DLO_CONNECT", default=DEFAULT_CONNECT, show_default=True,
              help="Endpoint to listen on; services --connect here (env DLO_CONNECT).")
@click.option("--rig", envvar="DLO_RIG", default="sim", show_default=True, help="Rig namespace for its health messages.")
def router(listen: str, rig: str):
    """Run the bus router. Peers that connect to it discover each other and then talk directly.

    \b
    Example:  dlo router --listen tcp/127.0.0.1:7447
    Stop with Ctrl-C or SIGTERM.
    """
    setup_logging()
    cfg = BusConfig(mode="router", listen=[listen], rig=rig)
    with run_service("router", cfg) as svc:
        svc.log.info("listening on %s", listen)
        svc.wait()
