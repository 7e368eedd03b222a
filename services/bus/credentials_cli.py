"""`dlo credentials`: a secure stack's credentials made ahead (for Docker Compose; `dlo up --secure` makes its own),
operators added by name, a password rotated, a user revoked."""

from __future__ import annotations

from pathlib import Path

import click

from services.bus.config import ca_dir_of, role_config_file
from services.bus.credentials import add_operator as add_named_operator, ensure_credentials, issue, revoke as revoke_user
from services.bus.exposure import host_of

dir_option = click.option("--dir", "directory", type=click.Path(file_okay=False, path_type=Path), required=True,
                          help="The credentials folder (its CA is kept beside it, in DIR-ca).")


@click.group()
def credentials():
    """The CA, TLS certificate, passwords and per-role Zenoh configurations of a secure stack.

    Each role's folder (DIR/<role>/) is all its process needs: give each service its own folder alone (the compose
    file mounts it so; `dlo up --secure` shows each process only its own). The CA key stays in DIR-ca, which no
    service needs. A running `dlo router` notices a change within a second and starts again with it (clients
    reconnect by themselves; a revoked one is refused).
    """


@credentials.command()
@dir_option
@click.option("--connect", required=True, help="The router's endpoint, as clients reach it: tls/HOST:PORT.")
@click.option("--host", "hosts", multiple=True, help="Further names or addresses the router is reached by (repeat).")
@click.option("--mtls", is_flag=True, help="Mutual TLS: a client certificate per user (CN = the user, signed by the "
                                           "stack's CA), inline in its zenoh.json5; the router refuses a client without one.")
def make(directory: Path, connect: str, hosts: tuple[str, ...], mtls: bool):
    """Make them, or say where they are; prints paths only, never a key or password.

    \b
    Examples:
      dlo credentials make --dir /srv/dlo/credentials --connect tls/router:7447 --host 10.0.0.5
      dlo credentials make --dir /srv/dlo/credentials --connect tls/router:7447 --mtls
    """
    if not connect.startswith("tls/"):
        raise click.BadParameter("a secure endpoint is tls/HOST:PORT", param_hint="--connect")
    try:
        made = ensure_credentials(directory, connect, sorted({host_of(connect), *hosts, "localhost", "127.0.0.1"}), mtls)
    except ValueError as e:
        raise click.ClickException(str(e)) from None
    click.echo(f"{'made' if made else 'kept the'} credentials in {directory}: <role>/zenoh.json5 for each role; "
               f"the CA in {ca_dir_of(directory)}")


def _has_router(directory: Path) -> None:
    if not role_config_file(directory, "router").exists():
        raise click.ClickException(f"no credentials in {directory} (dlo credentials make)")


@credentials.command()
@dir_option
@click.argument("role")
def rotate(directory: Path, role: str):
    """Give ROLE (or an operator added by name) a new password (and, with --mtls credentials, a new client
    certificate): its zenoh.json5 is rewritten, the old one refused.

    \b
    Example:  dlo credentials rotate --dir /srv/dlo/credentials vision
    """
    _has_router(directory)
    if not role_config_file(directory, role).exists():
        raise click.ClickException(f"no user {role!r} in {directory} (an operator of their own: add-operator)")
    click.echo(f"new password for {role}: {issue(directory, role)}")


@credentials.command()
@dir_option
@click.argument("name")
def revoke(directory: Path, name: str):
    """Remove NAME (an operator added by name, or a role) from the router's passwords and rights and delete its
    file: refused at its next connection (the router drops every connection as it starts again with the change).

    \b
    Example:  dlo credentials revoke --dir /srv/dlo/credentials alice
    """
    _has_router(directory)
    if not revoke_user(directory, name):
        raise click.ClickException(f"no user {name!r} in {directory}")
    click.echo(f"revoked {name}")


@credentials.command("add-operator")
@dir_option
@click.argument("name")
@click.option("--rig", "rigs", multiple=True, help="A rig NAME may act on and read (repeat; default: every rig).")
def add_operator(directory: Path, name: str, rigs: tuple[str, ...]):
    """Credentials of NAME's own: the operator's rights (goals, cancel, home, reset, clear; reading), on the
    rigs given only. Hand NAME their DIR/NAME/zenoh.json5; revoke it by name.

    \b
    Example:  dlo credentials add-operator --dir /srv/dlo/credentials alice --rig cell-a
    """
    _has_router(directory)
    try:
        path = add_named_operator(directory, name, list(rigs) or ["*"])
    except ValueError as e:
        raise click.BadParameter(str(e)) from None
    click.echo(f"operator {name} on {', '.join(rigs) or 'every rig'}: {path}")
