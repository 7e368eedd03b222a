"""`dlo ur-sim`: a UR controller stand-in that the unmodified ur-rtde library connects to."""

from __future__ import annotations

import json
import logging
import signal
import threading
from pathlib import Path

import click

from schemas.tasks import TASKS
from services.options import realtime_option
from services.robot_io.options import dlo_options
from services.ur_sim.server import FAULT_PORT, FAULTS, send_fault

FAULT_HELP = "\n".join(f"  {name:<24}{what}" for name, what in FAULTS.items())


@click.group(invoke_without_command=True, context_settings={"max_content_width": 110})
@click.option("--host", default="127.0.0.2", show_default=True,
              help="the address to serve UR's ports on; one address per arm (127.0.0.2, 127.0.0.3, ...)")
@click.option("--config", "config_file", type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="UrSimConfig as JSON: model, controller (e-series|cb3), initial_q_rad, joint limits, "
                   "tool_speed_limit_m_s, safety_planes, ...")
@click.option("--tcp-pose", nargs=6, type=float, default=None, metavar="X Y Z RX RY RZ",
              help="start with the TCP here (base frame, m and rotation vector; solved for the joints)")
@click.option("--cb3", is_flag=True, help="a CB3 controller (3.15, RTDE at 125 Hz) instead of an e-Series (500 Hz)")
@click.option("--task", type=click.Choice(list(TASKS)), default=None,
              help="stand in for an arm of the stand-in rig of this task (services/robot_io/ur5/stand_in_rig.py): its base on the "
                   "twin's table, its TCP holding an end of the twin's object at the start, the table a safety plane")
@click.option("--arm", type=click.IntRange(0, 1), default=0, show_default=True,
              help="with --task: which arm (in the order of the ends it holds)")
@dlo_options(default="test")
@realtime_option
@click.pass_context
def ur_sim(ctx, host: str, config_file: Path | None, tcp_pose, cb3: bool, task: str | None, arm: int, dlo,
           realtime: bool):
    """A stand-in for a UR controller (UR5e by default): ur-rtde's RTDEControlInterface,
    RTDEReceiveInterface and DashboardClient connect to it unmodified, on UR's own ports of --host.

    \b
    It serves the dashboard (29999), the script ports (30002, 30003: ur-rtde 1.6 sends its control
    script to 30003; the stand-in runs that script's register handshake: speedL, speedStop, stopL, setWatchdog and the watchdog's stop,
    isPoseWithinSafetyLimits, stopScript) and RTDE (30004, protocol 2, data at 500 Hz). Behind it a
    UR5e: speedL integrated every cycle with its acceleration, a protective stop at a joint limit, a
    joint or tool speed limit or a safety plane (default: the base's floor), and the status bits and
    modes RTDE reports. UR's rules hold: no unlock within 5 s of a protective stop, no script and no
    motion command from the dashboard in local mode.

    \b
    The two arms of the stand-in rig of task 3d, then the UR5 backend against them, the twin playing the
    object (`dlo up --robot ur-sim` starts all of it):
      dlo ur-sim --host 127.0.0.2 --task 3d --arm 0 &   dlo ur-sim --host 127.0.0.3 --task 3d --arm 1 &
      dlo robot-io --backend ur5 --task 3d --ur-sim 127.0.0.2,127.0.0.3

    \b
    Faults and readings, on the stand-in's own port 29998 of the same address:
      dlo ur-sim --host 127.0.0.2 fault protective-stop
      dlo ur-sim --host 127.0.0.2 fault status
    """
    ctx.ensure_object(dict)
    ctx.obj["host"] = host
    if ctx.invoked_subcommand is not None:
        return
    from pydantic import ValidationError

    from services.ur_sim.config import UrSimConfig
    from services.ur_sim.server import UrSim

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    if task is not None and (config_file or tcp_pose):
        raise click.UsageError("--task places the arm on the stand-in rig: drop --config and --tcp-pose")
    try:
        if task is not None:
            from services.robot_io.ur5.stand_in_rig import twin_config
            from services.ur_sim.rig import stand_in

            config, tcp_pose = stand_in(task, arm, twin_config(task, dlo))
            if cb3:
                config = config.model_copy(update={"controller": "cb3"})
        else:
            fields = json.loads(config_file.read_text()) if config_file else {}
            if cb3:
                fields["controller"] = "cb3"
            config = UrSimConfig.model_validate(fields)
    except (ValidationError, ValueError) as e:
        raise click.ClickException(f"ur-sim configuration: {e}") from None
    sim = UrSim(host, config)
    if tcp_pose is not None:
        try:
            sim.arm.place(tcp_pose)
        except ValueError as e:
            raise click.ClickException(str(e)) from None
    if realtime:  # a controller is a real-time system; its threads, started next, inherit the priority
        from services.realtime import enter_realtime

        for line in enter_realtime("ur_sim"):
            logging.getLogger("dlo.ur-sim").info("--realtime: %s", line)
    try:
        sim.start()
    except OSError as e:
        raise click.ClickException(str(e)) from None
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    try:
        while not done.wait(0.2):
            pass
    except KeyboardInterrupt:
        pass
    finally:
        if realtime:
            from services.realtime import leave_realtime

            leave_realtime()
        sim.close()


@ur_sim.command(help=f"Inject a fault into the stand-in on --host, or read it (status), and print its state as "
                     f"JSON.\n\n\b\n{FAULT_HELP}")
@click.argument("command", type=click.Choice(list(FAULTS)))
@click.argument("args", nargs=-1)
@click.pass_context
def fault(ctx, command: str, args: tuple[str, ...]):
    try:
        click.echo(json.dumps(send_fault(ctx.obj["host"], command, *args, port=FAULT_PORT), indent=2))
    except OSError as e:
        raise click.ClickException(f"no controller stand-in on {ctx.obj['host']}:{FAULT_PORT} ({e})") from None
    except ValueError as e:
        raise click.ClickException(str(e)) from None
