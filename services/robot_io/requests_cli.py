"""`dlo robot home` and `dlo robot reset`: operator requests to robot_io over the bus, answered on
dlo/<rig>/robot/response (and so recorded, like goals)."""

from __future__ import annotations

import os
import sys
import uuid

import click

from schemas.keys import ROBOT_HOME, ROBOT_RESET, ROBOT_RESPONSE, Key
from schemas.messages import RobotRequest, RobotResponse
from services.bus import Bus, BusConfig
from services.bus.inbox import Inbox
from services.bus.operator import no_service, open_session
from services.options import bus_options

EXIT_FAILED, EXIT_REFUSED = 1, 2  # 0: done; EXIT_NO_BUS (3): services/bus/operator.py


def _request(key: Key, operation: str, bus_config: BusConfig, operator: str, timeout_s: float) -> None:
    request = RobotRequest(request_id=f"{operation}-{uuid.uuid4().hex[:8]}", operator=operator[:100])
    with open_session(bus_config) as session:
        bus = Bus(session, bus_config.rig)
        answers = Inbox()
        bus.subscribe(ROBOT_RESPONSE, answers.add)
        pub = bus.publisher(key)
        if not pub.wait_matched(min(timeout_s, 5.0)):
            click.echo(no_service("robot-io", bus_config, f"no robot_io listens on {bus.key(key)}"), err=True)
            bus.undeclare_all()
            sys.exit(EXIT_FAILED)
        pub.put(request)
        mine = lambda r: r.request_id == request.request_id  # noqa: E731
        first: RobotResponse | None = answers.wait(mine, min(timeout_s, 5.0))
        final = first
        if first is not None and first.accepted and not first.done:
            click.echo(first.reason)
            final = answers.wait(lambda r: mine(r) and r is not first, timeout_s)  # done, or not reached
        bus.undeclare_all()
    if final is None:
        click.echo(f"no {'answer' if first is None else 'end'} to {operation} {request.request_id!r} within "
                   f"{timeout_s:g} s", err=True)
        sys.exit(EXIT_FAILED)
    if not final.accepted:
        click.echo(f"{operation} refused: {final.reason}", err=True)
        sys.exit(EXIT_REFUSED)
    if not final.done:
        click.echo(f"{operation} failed: {final.reason}", err=True)
        sys.exit(EXIT_FAILED)
    click.echo(final.reason or f"{operation} done")


def _request_command(func):
    """A `dlo robot` request command: the operator tools' bus options and the operator's name."""
    func = click.option("--operator", default=lambda: os.environ.get("USER", ""), help="Your name, for the record.")(func)
    return click.command()(bus_options(default_mode="client")(func))


@_request_command
@click.option("--timeout-s", type=click.FloatRange(0.1, 600.0), default=90.0, show_default=True,
              help="How long to wait for the ends to get home, s.")
def home(bus_config: BusConfig, operator: str, timeout_s: float):
    """Drive the ends to the rig's home pose at bounded speed (0.05 m/s, 0.5 rad/s).

    The running goal ends as cancelled, and robot_io ignores velocity commands until the ends are home.
    The twin's home is the task's straight start (the ends as far apart as the safety layer allows); a
    UR5's is `home_ends_pos_m` in its config, in the table frame.

    \b
    Examples:
      dlo robot home
      dlo robot home --rig lab --connect tcp/10.0.0.2:7447
    Exit status: 0 home reached, 1 no answer or not reached in time, 2 refused (the reason is printed), 3 no bus.
    """
    _request(ROBOT_HOME, "home", bus_config, operator, timeout_s)


@_request_command
@click.option("--timeout-s", type=click.FloatRange(0.1, 60.0), default=10.0, show_default=True,
              help="How long to wait for the answer, s.")
def reset(bus_config: BusConfig, operator: str, timeout_s: float):
    """Put the twin's object back to its straight start at once (between goals: a fresh start).

    The running goal ends as cancelled. A real rig refuses, with the reason: software cannot straighten
    a real cable (`dlo robot home`, then by hand).

    \b
    Examples:
      dlo robot reset
    Exit status: 0 reset, 1 no answer, 2 refused (the reason is printed), 3 no bus.
    """
    _request(ROBOT_RESET, "reset", bus_config, operator, timeout_s)
