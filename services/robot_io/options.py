"""The --dlo / --dlo-seed options every command that picks a simulated object shares."""

from __future__ import annotations

import functools

import click

from services.robot_io.twin.catalogue import CATALOGUE, resolve_dlo

DLO_HELP = ("Object: train (the 10 training objects), test (the held-out object), held-out (all held-out "
            f"objects), one of {', '.join(CATALOGUE)}, random-N (the object --dlo-seed N draws) or ood-N (the "
            "object `dlo sweep --dlo ood` draws with seed N).")


def dlo_options(default: str = "test", many: bool = False):
    """Adds --dlo NAME and --dlo-seed N; passes `dlo` (one DLOParams), or `dlos` (a list) when `many`.

    --dlo-seed N draws a new object from the training distribution instead (same N, same object)."""

    def decorate(func):
        @click.option("--dlo", "dlo_name", default=default, show_default=True, help=DLO_HELP)
        @click.option("--dlo-seed", type=int, default=None,
                      help="Draw a new random object from the training distribution with this seed (overrides --dlo).")
        @functools.wraps(func)
        def wrapper(*args, dlo_name, dlo_seed, **kwargs):
            try:
                objects = resolve_dlo(dlo_name, dlo_seed)
            except ValueError as e:
                raise click.BadParameter(str(e), param_hint="--dlo") from None
            if many:
                return func(*args, dlos=objects, **kwargs)
            if len(objects) != 1:
                raise click.BadParameter(f"{dlo_name} means {len(objects)} objects; name one", param_hint="--dlo")
            return func(*args, dlo=objects[0], **kwargs)

        return wrapper

    return decorate
