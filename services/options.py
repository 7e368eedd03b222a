"""Command-line options every service shares: how to join the bus."""

from __future__ import annotations

import functools
from pathlib import Path

import click

from services.bus.config import DEFAULT_CONNECT, BusConfig, stack_role_file
from services.core.choices import DEFAULT_PHYSICS, PHYSICS
from services.flags import given


ray_option = click.option(
    "--ray", "ray_address", metavar="ADDRESS", default=None,
    help="Run the jobs on a Ray cluster instead of local processes: local (start one on this machine with "
         "--workers CPUs), auto (join this machine's cluster) or ray://host:port. Same seeds, same results. "
         "Needs pip install 'dlo[ray]'.")


realtime_option = click.option(
    "--realtime/--no-realtime", envvar="DLO_REALTIME", default=False, show_default=True,
    help="A process of the 10 Hz loop: ask for SCHED_FIFO and, with 4+ cores, a core of its own; the log says "
         "what the system allowed (env DLO_REALTIME; `dlo up --realtime` sets it for the loop).")


PHYSICS_HELP = ("The engine that simulates the twin's object: pybullet, or mujoco (its cable model: a second, "
                "independent physics, services/robot_io/twin_mujoco/PHYSICS.md; it has no camera).")


def physics_option(default: str | None = DEFAULT_PHYSICS, default_text: str | None = None):
    """--physics pybullet|mujoco, passed as `physics` (None where `default` is None and the flag was not given)."""
    return click.option("--physics", type=click.Choice(PHYSICS), default=default, show_default=default_text or True,
                        help=PHYSICS_HELP)


def check_twin_physics(physics: str, camera: bool) -> None:
    """Only the PyBullet twin renders camera frames: BadParameter for a camera on another engine."""
    if camera and physics != "pybullet":
        raise click.BadParameter(f"the twin's camera renders PyBullet's scene; --physics {physics} has none "
                                 "(use the twin's features)", param_hint="--physics")


def check_twin_cameras(task: str, cameras: int) -> None:
    """The twin renders a second view (CameraSetup.side_for_task) of the hanging object only: BadParameter otherwise."""
    if cameras > 1 and task != "3d":
        raise click.BadParameter("--cameras 2 is for --task 3d (the twin's side view of the hanging object)",
                                 param_hint="--cameras")


def bus_options(func=None, *, default_mode: str = "peer"):
    """Adds --connect, --rig, --mode and --bus-config, and passes `bus_config: BusConfig` to the command.

    Long-running services default to peer mode; short-lived tools (`@bus_options(default_mode="client")`)
    route through the router, which already knows every subscriber, so a message they put and then exit
    after reaches all of them (the recorder too), not only the first peer that was discovered.
    """
    if func is None:
        return functools.partial(bus_options, default_mode=default_mode)

    @click.option("--connect", envvar="DLO_CONNECT", default=DEFAULT_CONNECT, show_default=True,
                  help="Zenoh endpoint of the router (env DLO_CONNECT).")
    @click.option("--rig", envvar="DLO_RIG", default="sim", show_default=True,
                  help="Namespace of the keys: dlo/<rig>/... (env DLO_RIG).")
    @click.option("--mode", type=click.Choice(["peer", "client"]), default=None,
                  help=f"[default: {default_mode}, or the --bus-config file's] peer: talk directly to other services once the router introduced them; "
                       "client: route everything through the router (needed when it enforces access control).")
    @click.option("--bus-config", type=click.Path(exists=True, dir_okay=False, path_type=Path), default=None,
                  help="JSON file with BusConfig fields (see deploy/bus/), or a secure stack's "
                       "credentials/<role>/zenoh.json5; command-line flags win.")
    @functools.wraps(func)
    def wrapper(*args, connect, rig, mode, bus_config, **kwargs):
        bus_config = bus_config or stack_role_file()
        if bus_config is not None:
            try:
                cfg = BusConfig.from_file(bus_config, connect=[connect] if given("connect") else None, rig=rig,
                                          mode=mode)
            except Exception as e:  # noqa: BLE001 - a bad file is a usage error, whatever Zenoh raises
                raise click.BadParameter(str(e), param_hint="--bus-config") from None
        else:
            cfg = BusConfig(connect=[connect], rig=rig, mode=mode or default_mode)
        return func(*args, bus_config=cfg, **kwargs)

    return wrapper
