"""The one rule for settings: a config file first, then the flags that were given on top; a flag that was
not given never overrides the file. Click only: no bus, no service."""

from __future__ import annotations

import click


def given(name: str) -> bool:
    """Whether option `name` of the running command came from the command line or its environment variable."""
    source = click.get_current_context().get_parameter_source(name)
    return source not in (None, click.core.ParameterSource.DEFAULT)


def given_fields(values: dict[str, object], paths: dict[str, str]) -> dict:
    """The config fields of the options that were given, nested by their dotted paths: with paths
    {"alpha": "law.alpha"}, a given --alpha 0.5 is {"law": {"alpha": 0.5}}. Lay it over a --config file's
    fields: a flag that was not given never overrides the file."""
    out: dict = {}
    for name, path in paths.items():
        if given(name):
            *parents, leaf = path.split(".")
            tree = out
            for p in parents:
                tree = tree.setdefault(p, {})
            tree[leaf] = values[name]
    return out
