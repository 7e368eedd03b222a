"""`dlo robot-io`, `dlo collect` and `dlo goals`: the commands of robot_io (heavy imports happen inside)."""

from __future__ import annotations

import shlex
import sys
import time
from pathlib import Path

import click

from schemas.tasks import DEFAULT_FEATURES, TASKS
from services.options import bus_options, check_twin_cameras, check_twin_physics, physics_option, ray_option, realtime_option
from services.robot_io.goals import MOTION_S
from services.robot_io.options import dlo_options
from services.core.choices import CLOCKS

TASK = click.Choice(list(TASKS))


@click.command("robot-io")
@bus_options
@click.option("--backend", default="twin", show_default=True, help="Robot backend (see services/robot_io/backends.py).")
@click.option("--task", type=TASK, default="2d", show_default=True)
@click.option("--clock", type=click.Choice(CLOCKS), default="wall", show_default=True,
              help="wall: a 10 Hz loop with a 0.25 s deadman (and a stop when the controller dies); sim: one 0.1 s step per command (lockstep).")
@click.option("--feature-count", "m", type=click.IntRange(1, 64), default=DEFAULT_FEATURES, show_default=True,
              help="m, the features (markers) along the object (twin)")
@click.option("--camera/--no-camera", default=False, show_default=True,
              help="twin: also publish camera frames of each state on dlo/<rig>/camera/frame (for `dlo vision`).")
@click.option("--camera-hz", type=click.FloatRange(min=0.1, max=60), default=10.0, show_default=True,
              help="camera frame rate in simulated time.")
@click.option("--cameras", type=click.IntRange(1, 2), default=1, show_default=True,
              help="with --camera, 3d: 2 adds the side view (above the front camera), each frame naming its camera.")
@dlo_options(default="test")
@physics_option()
@click.option("--host", "hosts", multiple=True, help="ur5: IP of each arm, in end order (repeat for two arms).")
@click.option("--table-frame", type=click.Path(exists=True, dir_okay=False, path_type=Path), default=None,
              help="ur5: table.json from `dlo robot table-frame`.")
@click.option("--dry-run", is_flag=True, help="ur5: contact no robot; log each speedL while the twin plays the object.")
@click.option("--ur5-config", type=click.Path(exists=True, dir_okay=False, path_type=Path), default=None,
              help="ur5: JSON of UR5Config fields (limits, accelerations, watchdog, ...).")
@click.option("--ur-sim", "ur_sim", envvar="DLO_UR_SIM", default=None, metavar="HOST[,HOST]",
              help="ur5: the arms are `dlo ur-sim` stand-ins at these addresses (the first one per driven end), on "
                   "the stand-in rig's table frame; the twin plays the object, its ends following the arms.")
@click.option("--insecure", is_flag=True, envvar="DLO_INSECURE",
              help="ur5: drive real arms from a bus that does not authenticate its clients (a network you trust; "
                   "`dlo up --insecure` sets it). Without it they are driven only from a secure stack's bus.")
@realtime_option
def robot_io(bus_config, backend, task, clock, m, camera, camera_hz, cameras, dlo, physics, hosts, table_frame, dry_run,
             ur5_config, ur_sim, insecure, realtime):
    """Drive a robot from velocity commands on the bus and publish its state (and, on the twin, the
    ground-truth features).

    \b
    Examples:
      dlo robot-io --task 2d                         twin, 10 Hz of wall time
      dlo robot-io --task 3d --clock sim             twin in lockstep: one step per command
      dlo robot-io --task 2d --dlo train-3           another object; --dlo-seed 7 draws a new one
      dlo robot-io --task 3d --physics mujoco        the object in MuJoCo instead of PyBullet
      dlo robot-io --task 2d --camera                also camera frames at 10 Hz, for `dlo vision`
      dlo robot-io --task 3d --camera --cameras 2    front and side views, for `dlo vision --cameras 2`
      dlo robot-io --backend ur5 --task real2d --host 192.168.1.10 --table-frame table.json \\
          --bus-config credentials/robot_io/zenoh.json5   the real arm, from a secure stack's bus
      dlo robot-io --backend ur5 --task real2d --dry-run   shadow mode: logs each speedL, the twin moves
      dlo robot-io --backend ur5 --task real2d --ur-sim 127.0.0.2   real ur-rtde, a `dlo ur-sim` arm, twin object
    Subscribes dlo/<rig>/robot/command; publishes dlo/<rig>/robot/state and dlo/<rig>/features/twin.
    """
    from services.bus.lifecycle import setup_logging
    from services.robot_io.backends import make_robot
    from services.realtime import Realtime
    from services.robot_io.service import ServiceConfig, serve

    setup_logging()
    rt = Realtime() if realtime else None
    if ur_sim and backend != "ur5":
        raise click.UsageError("--ur-sim (DLO_UR_SIM) is for --backend ur5")
    if backend == "ur5":
        if physics != "pybullet":
            raise click.BadParameter("--physics is for --backend twin (a dry run's twin is PyBullet's)",
                                     param_hint="--physics")
        from services.robot_io.ur5.cli import ur5_robot
        from services.robot_io.ur5.driver import UR5SetupError

        robot = ur5_robot(task, hosts, table_frame, dry_run, ur5_config, clock, dlo, m, ur_sim)
        if not dry_run and not ur_sim:  # real arms (a dry run and the stand-ins move nothing real)
            from services.bus.exposure import arm_refusal

            why = arm_refusal(bus_config.zenoh_config(), insecure)
            if why:
                raise click.UsageError(why)
        try:
            serve(robot, ServiceConfig(clock=clock), bus_config, realtime=rt)
        except UR5SetupError as e:  # no robot, or the table file lacks what the task needs: exit 1, say why
            raise click.ClickException(str(e)) from None
        return
    check_twin_cameras(task, cameras)
    check_twin_physics(physics, camera)
    if cameras > 1 and not camera:
        raise click.BadParameter("--cameras 2 is for --camera", param_hint="--cameras")
    robot = make_robot(backend, task, physics=physics, dlo=dlo, features=m)
    serve(robot, ServiceConfig(clock=clock, camera=camera, camera_hz=camera_hz, cameras=cameras), bus_config,
          realtime=rt)


@click.command()
@click.option("--task", type=TASK, required=True)
@dlo_options(default="train", many=True)
@click.option("--samples-per-dlo", type=click.IntRange(1), default=3000, show_default=True)
@click.option("--seed", type=click.IntRange(0), default=0, show_default=True, help="Same seed, same data.")
@click.option("--workers", type=click.IntRange(1, 64), default=2, show_default=True, help="Spawned processes.")
@ray_option
@click.option("--episode-steps", type=click.IntRange(1), default=300, show_default=True,
              help="Control steps (0.1 s) from each straight start.")
@click.option("--feature-count", "m", type=click.IntRange(1, 64), default=DEFAULT_FEATURES, show_default=True,
              help="m, the features (markers) along the object")
@physics_option()
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), required=True,
              help="Output .npz (written under a .part name and renamed when complete).")
@click.option("--quiet", is_flag=True, help="No progress bar.")
def collect(task, dlos, samples_per_dlo, seed, workers, ray_address, episode_steps, m, physics, out, quiet):
    """Random end motions on the twin, recorded at 10 Hz, into a dataset for `dlo train`.

    \b
    Examples:
      dlo collect --task 2d --dlo train --samples-per-dlo 3000 --seed 0 --workers 2 --out data/train-2d.npz
      dlo collect --task 3d --dlo test --samples-per-dlo 10000 --seed 1 --out data/test-3d.npz
      dlo collect --task 2d --dlo train --physics mujoco --out data/train-2d-mujoco.npz
    Arrays: x, x_dot (N, m, l), r_dot (N, n), ends_pos (N, 2, 3), ends_quat (N, 2, 4), dlo_id (N,),
    episode, step, grip_error_m, max_bend_rad; dt_s; meta (JSON). See services/robot_io/dataset.py.
    """
    from services.robot_io.collect import CollectConfig
    from services.robot_io.collect import collect as run
    from services.robot_io.dataset import check_dataset

    cfg = CollectConfig(task=task, samples_per_dlo=samples_per_dlo, seed=seed, workers=workers,
                        episode_steps=episode_steps, features=m, physics=physics)
    started = time.perf_counter()
    ds = run(cfg, dlos, out, progress=not quiet, command=shlex.join(["dlo", "collect", *sys.argv[2:]]), ray=ray_address)
    problems = check_dataset(ds)
    click.echo(f"{out}: {len(ds)} samples of {len(dlos)} object(s) in {time.perf_counter() - started:.1f} s"
               + ("" if not problems else "; PROBLEMS: " + "; ".join(problems)))
    if problems:
        sys.exit(1)


@click.group()
def goals():
    """Goal shapes for the twin: make them, look at them."""


@goals.command("make")
@click.option("--task", type=TASK, required=True)
@dlo_options(default="test")
@click.option("--count", type=click.IntRange(1), default=100, show_default=True)
@click.option("--seed", type=click.IntRange(0), default=0, show_default=True)
@click.option("--feature-count", "m", type=click.IntRange(1, 64), default=DEFAULT_FEATURES, show_default=True,
              help="m, the features (markers) along the object")
@click.option("--motion-s", type=(float, float), default=MOTION_S, show_default=True,
              help="Range of the random motion before each goal, s.")
@click.option("--workers", type=click.IntRange(1, 64), default=2, show_default=True,
              help="Spawned processes (the goals do not depend on it).")
@physics_option()
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), required=True)
def goals_make(task, dlo, count, seed, m, motion_s, workers, physics, out):
    """Feasible goals from the object's own random motion, each from the straight start.

    \b
    Examples:
      dlo goals make --task 2d --dlo test --count 100 --seed 1 --out goals-2d.json
      dlo goals make --task 3d --dlo-seed 5 --count 20 --out goals-3d-random.json
      dlo goals make --task 3d --dlo test --physics mujoco --count 20 --out goals-3d-mujoco.json
    """
    from tqdm import tqdm

    from services.robot_io.goals import make_goals
    from services.robot_io.parallel import WorkerPool

    with tqdm(total=count, unit="goal", desc=f"goals {task}") as bar, WorkerPool(min(workers, count)) as pool:
        gf = make_goals(task, dlo, count, seed=seed, m=m, motion_s=motion_s, pool=pool,
                        on_goal=lambda g: bar.update(1), physics=physics)
    gf.save(out)
    start = gf.start.positions
    errors = [sum((a - b) ** 2 for g_row, s_row in zip(g.positions, start) for a, b in zip(g_row, s_row)) ** 0.5
              for g in gf.goals]
    click.echo(f"{out}: {count} goals of {dlo.name} ({dlo.length_m} m, {physics}); error from the start "
               f"{min(errors) * 100:.0f}-{max(errors) * 100:.0f} cm (median {sorted(errors)[len(errors) // 2] * 100:.0f})")


@goals.command("show")
@click.argument("path", type=click.Path(exists=True, dir_okay=False, path_type=Path))
def goals_show(path):
    """Summarise a goals file."""
    from services.robot_io.goals import load_goals

    gf = load_goals(path)
    click.echo(f"task {gf.task} ({gf.physics}), m = {gf.m}, object {gf.object.name} ({gf.object.length_m} m), seed {gf.seed}, "
               f"{len(gf.goals)} goals")
    for g in gf.goals[:10]:
        click.echo(f"  {g.index}: after {g.motion_s:.1f} s, ends at {[[round(v, 3) for v in p] for p in g.ends_pos]}")
