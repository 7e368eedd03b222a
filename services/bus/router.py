"""`dlo router`: the Zenoh router of a host, the Python binding in router mode."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from services.bus.config import DEFAULT_CONNECT, BusConfig, stack_role_file
from services.bus.exposure import authenticates, exposure_refusal
from services.bus.lifecycle import run_service, setup_logging
from services.options import given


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

    Off loopback it refuses to start without TLS and authentication, unless --insecure.

    \b
    Examples:
      dlo router --listen tcp/127.0.0.1:7447
      dlo router --listen tls/10.0.0.5:7447 --bus-config RUN_DIR/credentials/router/zenoh.json5
    Stop with Ctrl-C or SIGTERM.
    """
    setup_logging()
    bus_config = bus_config or stack_role_file()
    if bus_config is not None:
        cfg = BusConfig.from_file(bus_config, listen=[listen] if given("listen") else None, rig=rig)
    else:
        cfg = BusConfig(mode="router", listen=[listen], rig=rig)
    refusal = exposure_refusal(cfg.listen, authenticates(cfg.zenoh_config()), insecure)
    if refusal:
        click.echo(f"dlo router: {refusal}", err=True)
        sys.exit(2)
    with run_service("router", cfg) as svc:
        svc.log.info("listening on %s%s", ",".join(cfg.listen), " (TLS, authenticated, access control)"
                     if bus_config is not None else "")
        svc.wait()
