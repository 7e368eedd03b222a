"""`dlo replay play|rerun`: a recording back on the bus, or through today's cores."""

from __future__ import annotations

import json
import sys
import threading
from pathlib import Path

import click

from schemas.keys import ACTING_KEYS, DEFAULT_RIG, SERVICES
from services.flags import given
from services.options import bus_options

EXIT_SAME, EXIT_DIFFERS, EXIT_NOT_RERUNNABLE = 0, 1, 2

paths_argument = click.argument("paths", metavar="PATH...", nargs=-1, required=True,
                                type=click.Path(exists=True, path_type=Path))


@click.group()
def replay():
    """Play a recording back onto the bus, or re-run it through today's controller and estimator.

    PATH is a .mcap file, a directory of them (in time order) or a .mcap.part left by a crashed recorder;
    several PATHs are read one after the other as one recording.
    """


@replay.command("play")
@paths_argument
@click.option("--rate", type=float, default=1.0, show_default=True,
              help="Speed against the recorded timing (2: twice as fast; 0: as fast as the bus takes them).")
@click.option("--topics", "pattern", default="**", show_default=True,
              help="Zenoh key expression of the recorded keys to put, e.g. 'robot/**' or 'features/*' (under any "
                   "rig), or a full one such as dlo/sim/robot/state.")
@click.option("--loop", is_flag=True, help="Start again at the end, until Ctrl-C.")
@click.option("--allow", "allowed", multiple=True, metavar="KEY",
              type=click.Choice([k.suffix for k in ACTING_KEYS]),
              help="Put this key onto a running rig all the same (repeat): otherwise commands, states, features, "
                   "goals, home and reset are refused there.")
@click.option("--quiet", is_flag=True, help="No progress line.")
@bus_options(default_mode="client")
def play_command(paths, rate, pattern, loop, allowed, quiet, bus_config):
    """Put the recorded messages back onto the bus with their recorded timing (like `ros2 bag play`).

    The keys keep their recorded rig unless --rig (or DLO_RIG) is given: then dlo/<recorded>/... goes out as
    dlo/RIG/..., so a service or tool can run against a real recording beside a live stack. Payloads go out
    byte for byte as recorded (invalid ones as they were received, on their key), never dropped: a
    subscriber gets every message of the chosen topics, in order. Liveliness tokens and queries are not
    replayed. Prints the messages put per key.

    Onto a rig that runs (a service's liveliness token, alive/robot_io for one, is on the bus) it refuses, before putting anything,
    to put what the loop there acts on (robot/command, robot/state, features/*, goal, goal/cancel,
    robot/home, robot/reset) unless each is named with --allow; use --rig for a rig of its own, or --topics.

    \b
    Examples:
      dlo replay play runs/rec --rig replay                 the whole run under dlo/replay/...
      dlo replay play runs/rec --topics 'robot/**' --rate 4 states and commands, 4x as fast
      dlo replay play runs/rec/dlo-20250101-120000-000.mcap --rig lab --loop
    """
    from services.bus.lifecycle import stop_on_signals
    from services.bus.operator import open_session
    from services.replay.play import PlayPlan, key_pattern, planned_keys, play, refused_on_live, rig_of

    if rate < 0:
        raise click.BadParameter("must be 0 or more", param_hint="--rate")
    plan = PlayPlan(rig=bus_config.rig if given("rig") else None, rate=rate, pattern=pattern, loop=loop)
    stop = threading.Event()
    put = [0]

    def progress(key: str) -> None:
        put[0] += 1
        if not quiet and put[0] % 1000 == 0:
            click.echo(f"\r{put[0]} messages put", nl=False, err=True)

    try:
        key_pattern(pattern)
    except Exception as e:  # noqa: BLE001 - zenoh raises its own error for a malformed expression
        raise click.BadParameter(f"not a key expression: {e}", param_hint="--topics") from None
    with stop_on_signals(stop), open_session(bus_config) as session:
        tokens = [str(r.ok.key_expr) for r in session.liveliness().get("dlo/*/alive/*", timeout=2.0) if r.ok is not None]
        live = {rig_of(t) for t in tokens if t.rsplit("/", 1)[-1] in SERVICES}
        refused = refused_on_live(planned_keys(paths, plan), live, set(allowed))
        if refused:
            click.echo(f"refusing to play: rig {', '.join(sorted({rig_of(k) for k in refused}))} is running, and "
                       f"this would put {', '.join(refused)} there. Play it under a rig of its own (--rig), leave "
                       f"those keys out (--topics), or name each one to put all the same (--allow KEY)", err=True)
            sys.exit(2)
        counts = play(session, list(paths), plan, stop, progress)
    if not quiet and put[0] >= 1000:
        click.echo(err=True)
    for key, n in sorted(counts.items()):
        click.echo(f"{key}  {n}")
    click.echo(f"put {sum(counts.values())} messages on {len(counts)} keys" + (" (stopped)" if stop.is_set() else ""))
    if not counts:
        click.echo(f"no recorded message matches --topics {pattern!r}", err=True)
        sys.exit(1)


@replay.command("rerun")
@paths_argument
@click.option("--model", "model_path", type=click.Path(exists=True, dir_okay=False, path_type=Path), default=None,
              help="Estimator checkpoint to re-run with (default: the recorded one, else the task's shipped model).")
@click.option("--config", "config_path", type=click.Path(exists=True, dir_okay=False, path_type=Path), default=None,
              help="JSON file of ControllerConfig fields (as `dlo controller --config`) laid over the recorded "
                   "settings; an \"estimator\" object in it holds OnlineConfig fields (eta1, eta2, ...).")
@click.option("--rig", envvar="DLO_RIG", default=DEFAULT_RIG, show_default=True,
              help="Rig whose keys (dlo/RIG/...) are re-run (env DLO_RIG).")
@click.option("--json", "as_json", is_flag=True, help="One JSON line instead of the text report.")
def rerun_command(paths, model_path, config_path, rig, as_json):
    """Re-run a recording through today's estimator and controller, tick by tick, and compare.

    Every recorded controller tick is fed what it computed from (the robot state and features it acted on,
    the goal's time; the estimator learns from the recorded transitions) to the same cores the services
    run, built with the recorded settings (each service's running health holds them) unless --model or
    --config say otherwise; the commands and Jacobians are compared with the recorded ones. With the same
    code, model and settings they are identical, on sim-clock and wall-clock recordings alike; otherwise it
    says where the decisions first diverge and by how much: regression testing of a new model or new
    settings on real data. The motion stays the recorded one (open loop).

    --json prints one line: ticks, commands, max_command_diff (m/s or rad/s), max_jacobian_diff,
    identical, first_divergence (goal_id, tick, goal_time_s, what, by how much), goals_not_rerun,
    goal_time_s, wall_s, cpu_s, goals (the same per goal) and notes. Exit status: 0 identical (every goal re-run,
    nothing differs), 1 they differ or a goal could not be re-run (its GoalShape was not recorded),
    2 not re-runnable at all (recorded before tick inputs were, or no goal ran).

    \b
    Examples:
      dlo replay rerun runs/rec                              should be identical
      dlo replay rerun runs/rec --model models/new-2d.pt     where the new model changes the decisions
      echo '{"law": {"alpha": 0.5}}' > a.json && dlo replay rerun runs/rec --config a.json --json
    """
    from services.replay.rerun import NotRerunnable, rerun

    over: dict = {}
    if config_path is not None:
        try:
            over = json.loads(config_path.read_text())
        except ValueError as e:
            raise click.BadParameter(f"not JSON: {e}", param_hint="--config") from None
        if not isinstance(over, dict):
            raise click.BadParameter("must hold a JSON object", param_hint="--config")
    online_over = over.pop("estimator", {})
    try:
        report = rerun(list(paths), rig, controller_over=over, model_path=model_path, online_over=online_over)
    except NotRerunnable as e:
        click.echo(f"cannot re-run: {e}", err=True)
        sys.exit(EXIT_NOT_RERUNNABLE)
    except ValueError as e:  # settings that do not validate
        raise click.ClickException(str(e)) from None
    if as_json:
        click.echo(json.dumps(report.as_json()))
    else:
        for line in report.lines():
            click.echo(line)
    sys.exit(EXIT_SAME if report.identical else EXIT_DIFFERS)
