"""`dlo credentials make`: a secure stack's credentials made ahead (for Docker Compose; `dlo up --secure` makes its own)."""

from __future__ import annotations

from pathlib import Path

import click

from services.bus.credentials import ensure_credentials
from services.bus.exposure import host_of


@click.group()
def credentials():
    """The CA, TLS certificate, passwords and per-role Zenoh configurations of a secure stack."""


@credentials.command()
@click.option("--dir", "directory", type=click.Path(file_okay=False, path_type=Path), required=True,
              help="Folder to make them in (kept if it has them already).")
@click.option("--connect", required=True, help="The router's endpoint, as clients reach it: tls/HOST:PORT.")
@click.option("--host", "hosts", multiple=True, help="Further names or addresses the router is reached by (repeat).")
def make(directory: Path, connect: str, hosts: tuple[str, ...]):
    """Make them, or say where they are; prints paths only, never a key or password.

    \b
    Example:  dlo credentials make --dir /srv/dlo/credentials --connect tls/router:7447 --host 10.0.0.5
    """
    if not connect.startswith("tls/"):
        raise click.BadParameter("a secure endpoint is tls/HOST:PORT", param_hint="--connect")
    try:
        made = ensure_credentials(directory, connect, sorted({host_of(connect), *hosts, "localhost", "127.0.0.1"}))
    except ValueError as e:
        raise click.ClickException(str(e)) from None
    click.echo(f"{'made' if made else 'kept the'} credentials in {directory}: <role>/zenoh.json5 for each role")
