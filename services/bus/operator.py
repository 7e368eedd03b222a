"""How an operator tool (`dlo status`, `dlo goal ...`, `dlo robot clear`) opens the bus: a session, or one
line that says which endpoint it tried and what to do, and exit status EXIT_NO_BUS. Never a traceback.

Exit status of every operator tool: 0 done, 1 no answer or the goal failed, 2 goal rejected,
3 no bus (no router at the endpoint, or the endpoint is malformed).
"""

from __future__ import annotations

import re
import sys

import click
import zenoh

from services.bus.config import BusConfig

EXIT_NO_BUS = 3
FIX = "start the stack with `dlo up`, or point --connect (env DLO_CONNECT) at its router"


def explain_open_error(endpoints: list[str], error: str) -> str:
    """One line for a failed `zenoh.open`: what was tried, what went wrong, what to do."""
    where = ", ".join(endpoints) or "no endpoint"
    if "Endpoints must be of the form" in error or "Json5Err" in error:
        return f"{where} is not an endpoint: write it as tcp/HOST:PORT (e.g. tcp/127.0.0.1:7447)"
    if "Unable to connect" in error:
        return f"no dlo router answers at {where}: {FIX}"
    first = re.sub(r" at /\S+\.rs:\d+\.?", "", error.strip().splitlines()[0] if error.strip() else "unknown error")
    return f"cannot open the bus at {where} ({first[:200]}): {FIX}"


def open_session(bus_config: BusConfig) -> zenoh.Session:
    """The tool's session; on failure the one-line explanation on stderr and exit status EXIT_NO_BUS."""
    try:
        return zenoh.open(bus_config.zenoh_config())
    except Exception as e:  # noqa: BLE001 - ZError carries no kind: its text says what went wrong
        click.echo(explain_open_error(bus_config.connect, str(e)), err=True)
        sys.exit(EXIT_NO_BUS)


def no_service(service: str, bus_config: BusConfig, what: str) -> str:
    """The line for a bus that is up but where `service` does not answer (a dead or half-started stack)."""
    return (f"{what} on {', '.join(bus_config.connect)} (rig {bus_config.rig}): is `dlo {service}` running? "
            f"`dlo up` starts the stack, `dlo status` shows what runs")
