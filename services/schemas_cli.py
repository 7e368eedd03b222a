"""`dlo schemas`: the message models as JSON Schema files."""

from __future__ import annotations

from pathlib import Path

import click


@click.group()
def schemas():
    """The bus messages as JSON Schema, for clients in any language."""


@schemas.command("export")
@click.argument("out_dir", type=click.Path(file_okay=False, path_type=Path))
def export(out_dir: Path):
    """Write one <Message>.schema.json per message model into OUT_DIR."""
    from schemas.export import export_schemas

    for path in export_schemas(out_dir):
        click.echo(path)
