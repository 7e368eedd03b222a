"""`dlo robot`: commissioning and operating the real arms (UR5 over RTDE) — the table frame and the fault clear."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import click
import numpy as np

from schemas.keys import ROBOT_CLEAR, ROBOT_UNLOCK
from services.robot_io.requests_cli import home, reset
from schemas.messages import ClearFault, RobotFault, UnlockProtectiveStop
from services.bus import Bus, Invalid
from services.bus.operator import no_service, open_session
from services.options import bus_options
from services.robot_io.ur5.config import ArmFrame, FixedEnd, TableFile, UR5Config, now_iso
from services.robot_io.ur5.driver import RobotUnreachable, RtdeDriver
from services.robot_io.ur5.frames import rotvec_to_matrix, table_frame_from_points, tcp_pose_to_end_pose

def ur5_robot(task: str, hosts: tuple[str, ...], table_frame: Path | None, dry_run: bool, config_file: Path | None,
              clock: str, dlo, features: int, ur_sim: str | None = None):
    """The UR5Robot `dlo robot-io --backend ur5` drives, from its options; a click error says what is missing.

    `ur_sim`: comma-separated addresses of `dlo ur-sim` stand-ins; the first one per driven end is used, on the
    stand-in rig's table frame, with the twin playing the object (services/robot_io/ur5/stand_in_rig.py)."""
    from pydantic import ValidationError

    from services.robot_io.backends import make_robot
    from services.robot_io.twin import TwinConfig

    if clock != "wall" and not dry_run:
        raise click.UsageError("a real arm runs on wall time: drop --clock sim (or add --dry-run)")
    if ur_sim and (dry_run or table_frame is not None or hosts):
        raise click.UsageError("--ur-sim brings its own arms and table frame: drop --dry-run, --table-frame and --host")
    if not dry_run and not ur_sim and table_frame is None:
        raise click.UsageError("give --table-frame table.json (record it with `dlo robot table-frame`), or --dry-run")
    try:
        fields = json.loads(config_file.read_text()) if config_file else {}
        if hosts:
            fields["hosts"] = list(hosts)
        if table_frame is not None:
            fields["table"] = TableFile.load(table_frame)
        if dry_run:
            fields.update(dry_run=True, twin=TwinConfig(task=task, dlo=dlo, features=features))
        if ur_sim:
            from schemas.tasks import task_spec
            from services.robot_io.ur5.frames import moving_ends
            from services.robot_io.ur5.stand_in_rig import backend_fields

            stand_ins = [h.strip() for h in ur_sim.split(",") if h.strip()]
            needed = len(moving_ends(task_spec(task)))
            if len(stand_ins) < needed:
                raise click.UsageError(f"task {task} drives {needed} arm(s): give as many --ur-sim addresses")
            fields.update(backend_fields(task, stand_ins[:needed], TwinConfig(task=task, dlo=dlo, features=features)))
        return make_robot("ur5", task, **fields)
    except (ValidationError, ValueError) as e:
        raise click.ClickException(f"UR5 configuration: {e}") from None


POINTS = (("origin", "the table ORIGIN"), ("x_axis", "a point on the table's +x axis, 20-50 cm from the origin"),
          ("xy_plane", "a point on the table's +y side, 20-50 cm from the origin"))


@click.group()
def robot():
    """The rig: drive it home, reset the twin's object; the real arms (UR5 over RTDE): record the table
    frame, clear a latched fault, unlock a protective stop.

    \b
    Commissioning a rig, step by step:
      dlo robot table-frame --host 192.168.1.10 --out table.json                 touch 3 points on the table
      dlo robot table-frame --host 192.168.1.10 --fixed-end 1 --out table.json   touch the clamped end
      dlo robot-io --backend ur5 --task real2d --table-frame table.json --dry-run   shadow: logs speedL, twin moves
      dlo robot-io --backend ur5 --task real2d --host 192.168.1.10 --table-frame table.json
      dlo robot clear                                        after a stop, once its cause is gone
      dlo robot unlock                                       a protective stop from afar (the safety role)
      dlo robot home                                         between goals: the ends back to the home pose
    Two arms (tasks 2d, 3d): record each with --arm 0 / --arm 1 into the same table.json.
    """


def _read_tcp(receive) -> np.ndarray:
    """Mean of a few TCP samples (m, rad) over 0.1 s: the arm stands still while touching."""
    samples = []
    for _ in range(10):
        samples.append(receive.getActualTCPPose())
        time.sleep(0.01)
    poses = np.array(samples)
    return np.concatenate([poses[:, :3].mean(axis=0), poses[-1, 3:]])


def _touch(receive, what: str) -> np.ndarray:
    click.prompt(f"Jog the TCP (freedrive) to {what}, then press Enter", default="", show_default=False,
                 prompt_suffix=" ")
    pose = _read_tcp(receive)
    click.echo(f"  TCP at {np.round(pose[:3], 4).tolist()} m (base frame)")
    return pose


@robot.command("table-frame")
@click.option("--host", help="The arm whose TCP touches the points. Only read: it is never commanded.")
@click.option("--arm", "arm_index", type=click.IntRange(0, 1), default=0, show_default=True,
              help="Which arm this is: 0 holds the task's first driven end, 1 the second.")
@click.option("--points", type=click.Path(exists=True, dir_okay=False, path_type=Path), default=None,
              help='JSON instead of touching: {"origin": [x,y,z], "x_axis": [...], "xy_plane": [...]} in the base '
                   'frame (m); with --fixed-end also "fixed_end_tcp_pose": [x,y,z,rx,ry,rz].')
@click.option("--fixed-end", type=click.IntRange(0, 1), default=None,
              help="Record where clamped end E is instead (tool x along the object), with the arm's frame already in --out.")
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), default=Path("table.json"), show_default=True,
              help="The table file; other arms and ends in it are kept.")
def table_frame(host: str | None, arm_index: int, points: Path | None, fixed_end: int | None, out: Path):
    """Record the table frame of an arm by touching three points with its TCP, or from a file.

    \b
    The three points: the origin, one on +x, one on the +y side; z then points up out of the table.
    Examples:
      dlo robot table-frame --host 192.168.1.10 --out table.json
      dlo robot table-frame --points touched.json --out table.json
      dlo robot table-frame --host 192.168.1.10 --fixed-end 1 --out table.json
    """
    table = TableFile.load(out) if out.exists() else TableFile()
    if points is None and host is None:
        raise click.UsageError("give --host HOST to touch the points with the arm, or --points FILE")
    data, receive = {}, None
    if points is not None:
        data = json.loads(points.read_text())
    else:
        try:
            receive = RtdeDriver().open_receive(host, -1.0, 2.0)
        except RobotUnreachable as e:
            raise click.ClickException(str(e)) from None
    try:
        if fixed_end is None:
            touched = {k: (np.asarray(data[k], float) if receive is None else _touch(receive, what)[:3])
                       for k, what in POINTS}
            frame = _record_frame(touched)
            table = table.with_arm(arm_index, frame)
            _describe(frame)
        else:
            if arm_index >= len(table.arms):
                raise click.ClickException(f"{out} has no frame for arm {arm_index}: record it first (without --fixed-end)")
            tcp = (np.asarray(data["fixed_end_tcp_pose"], float) if receive is None
                   else _touch(receive, f"clamped end {fixed_end}, tool x along the object"))
            pos, quat = tcp_pose_to_end_pose(tcp, table.arms[arm_index].base_from_table, UR5Config().tcp_from_end_rotvec)
            table = table.with_fixed_end(FixedEnd(end=fixed_end, pos_m=pos.tolist(), quat_xyzw=quat.tolist()))
            click.echo(f"clamped end {fixed_end} at {np.round(pos, 4).tolist()} m in the table frame")
    except KeyError as e:
        raise click.ClickException(f"{points} lacks {e.args[0]!r}") from None
    finally:
        if receive is not None:
            receive.disconnect()
    table.save(out)
    click.echo(f"written {out}")


def _record_frame(touched: dict[str, np.ndarray]) -> ArmFrame:
    try:
        pose = table_frame_from_points(touched["origin"], touched["x_axis"], touched["xy_plane"])
    except ValueError as e:
        raise click.ClickException(str(e)) from None
    return ArmFrame(base_from_table=pose.tolist(), touched_points_base_m={k: v.tolist() for k, v in touched.items()},
                    recorded_at=now_iso())


def _describe(frame: ArmFrame) -> None:
    pose = np.asarray(frame.base_from_table)
    axes = rotvec_to_matrix(pose[3:])
    click.echo(f"table origin {np.round(pose[:3], 4).tolist()} m in the base frame")
    for i, name in enumerate("xyz"):
        click.echo(f"  table {name} axis = base {np.round(axes[:, i], 4).tolist()}")
    tilt = np.degrees(np.arccos(np.clip(axes[2, 2], -1.0, 1.0)))
    click.echo(f"  table normal is {tilt:.1f}° from the base z axis")


def _fault_command(func):
    """A `dlo robot` command that asks robot_io's UR5 backend about its fault: bus options, who asks, how long."""
    func = click.option("--wait-s", type=click.FloatRange(0.1, 60.0), default=5.0, show_default=True,
                        help="How long to look for robot_io on the bus.")(func)
    func = click.option("--operator", default=lambda: os.environ.get("USER", ""), help="Your name, for the record.")(func)
    return robot.command()(bus_options(default_mode="client")(func))


@_fault_command
def clear(bus_config, operator: str, wait_s: float):
    """Clear robot_io's latched fault, once the cause is gone: a protective or emergency stop, a lost
    connection or an error. Nothing moves at the clear itself; the arm moves on the next command.

    \b
    Examples:
      dlo robot clear                  after unlocking the protective stop on the pendant
      dlo robot unlock                 unlock it from afar instead (the safety role), which also clears
    Exit status: 0 cleared, 1 refused (the reason is printed), 2 no robot_io answered, 3 no bus.
    """
    _ask_robot_io(bus_config, ROBOT_CLEAR, ClearFault(operator=operator[:100]), wait_s)


@_fault_command
def unlock(bus_config, operator: str, wait_s: float):
    """Unlock a UR protective stop through the arm's dashboard server, then clear: the safety role's right
    (its credentials in --bus-config on a secure bus), not the operator's. UR allows it 5 s after the stop;
    sooner, robot_io refuses and says how long to wait. Who unlocked goes on robot/fault, so it is recorded.

    \b
    Examples:
      dlo robot unlock --operator alice --bus-config DIR/safety/zenoh.json5
    Exit status: 0 unlocked and cleared, 1 refused (the reason is printed), 2 no robot_io answered, 3 no bus.
    """
    if not operator.strip():
        raise click.UsageError("--operator NAME: who unlocks, for the record")
    _ask_robot_io(bus_config, ROBOT_UNLOCK, UnlockProtectiveStop(operator=operator.strip()[:100]), wait_s)


def _ask_robot_io(bus_config, key, request, wait_s: float) -> None:
    """Query robot_io's fault service `key` and report its RobotFault; exits 1 refused, 2 no answer."""
    with open_session(bus_config) as session:
        bus = Bus(session, bus_config.rig)
        deadline = time.monotonic() + wait_s
        reply = None
        while reply is None and time.monotonic() < deadline:  # a fresh session learns of robot_io within ms
            reply = bus.query(key, request, timeout_s=max(wait_s, 10.0))
            if reply is None:
                time.sleep(0.1)
    if reply is None:
        click.echo(no_service("robot-io --backend ur5", bus_config, f"no robot_io answers on {key.on(bus_config.rig)}"),
                   err=True)
        raise SystemExit(2)
    if isinstance(reply, Invalid) or not isinstance(reply, RobotFault):
        click.echo(f"robot_io failed: {reply.error if isinstance(reply, Invalid) else reply}", err=True)
        raise SystemExit(1)
    if reply.fault:
        click.echo(f"still latched: {reply.fault}\n  {reply.detail}", err=True)
        raise SystemExit(1)
    click.echo(reply.detail or "cleared")


robot.add_command(home)
robot.add_command(reset)
