"""`dlo up`, `dlo down` and `dlo demo`: the stack of deploy/compose.yaml as supervised local processes."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import click

from schemas.keys import DEFAULT_RIG
from services.bus import BusConfig
from services.launcher.compose import DEFAULT_COMPOSE
from services.launcher.stack import (StackError, default_run_dir, features_variables, make_plan, robot_variables,
                                    security_variables, start_detached, stop_stack)
from services.launcher.supervisor import ROOT, Supervisor
from services.options import bus_options, check_twin_cameras, check_twin_physics, physics_option
from services.processes import DLO_COMMAND
from services.core.choices import CLOCKS, FEATURE_SOURCES

compose_option = click.option("--compose", "compose_path", type=click.Path(exists=True, dir_okay=False, path_type=Path),
                              default=DEFAULT_COMPOSE, show_default=False, help="Stack description (default deploy/compose.yaml).")
features_option = click.option("--features", "features_source", type=click.Choice(FEATURE_SOURCES), default="twin",
                               show_default=True,
                               help="vision: vision in the loop, robot_io renders camera frames, `dlo vision` detects the "
                                    "markers and the controller follows its features instead of the twin's ground truth "
                                    "(compose profile \"vision\").")
cameras_option = click.option("--cameras", type=click.IntRange(1, 2), default=1, show_default=True,
                              help="--features vision, 3d: 2 renders the side view too, and `dlo vision` fuses both.")
run_dir_option = click.option("--run-dir", type=click.Path(file_okay=False, path_type=Path), envvar="DLO_RUN_DIR", default=None,
                              help="State and logs of the stack (default ~/.local/state/dlo/<rig>-<host>-<port>).")


def object_name(dlo_name: str, dlo_seed: int | None) -> str:
    """The --dlo every service of the stack gets: the name given, or random-N for --dlo-seed N; checked here,
    so a typo fails before anything starts."""
    from services.robot_io.twin.catalogue import resolve_one

    name = dlo_name if dlo_seed is None else f"random-{dlo_seed}"
    try:
        resolve_one(name)
    except ValueError as e:
        raise click.BadParameter(str(e), param_hint="--dlo") from None
    return name


def _run_dir(run_dir: Path | None, cfg: BusConfig) -> Path:
    return run_dir or default_run_dir(cfg.connect[0], cfg.rig)


def print_state(state: dict) -> None:
    click.echo(f"stack on {state['endpoint']} (rig {state['rig']}): {state['state']}")
    for name, svc in state["services"].items():
        click.echo(f"  {name:11s} pid {svc['pid'] or '-':>7}  {svc['state']:9s} log {svc['log']}")
    click.echo(f"  recordings in {state['record_dir']}; state in {state['run_dir']}")


@click.command()
@click.option("--task", type=click.Choice(["2d", "3d", "real2d"]), default="2d", show_default=True)
@click.option("--clock", type=click.Choice(CLOCKS), default="wall", show_default=True,
              help="wall: real time at 10 Hz; sim: the twin steps in lockstep with the controller.")
@click.option("--dlo", "dlo_name", default="test", show_default=True, help="The twin's object (see `dlo goals make --help`).")
@click.option("--dlo-seed", type=click.IntRange(0), default=None,
              help="The twin's object drawn from the training distribution with this seed, as `dlo goals make "
                   "--dlo-seed N` draws it (overrides --dlo; the same as --dlo random-N).")
@click.option("--record-dir", type=click.Path(file_okay=False, path_type=Path), default=Path("runs/recordings"),
              show_default=True, help="Where the recorder writes its MCAP files.")
@click.option("--foreground", is_flag=True, help="Supervise from this terminal until Ctrl-C (default: in the background).")
@click.option("--timeout-s", type=float, default=120.0, show_default=True, help="How long the stack may take to come up, s.")
@click.option("--secure", is_flag=True,
              help="TLS, a password per role and the router's access control (needs --connect tls/HOST:PORT); "
                   "credentials are made on first use under RUN_DIR/credentials/.")
@click.option("--mtls", is_flag=True,
              help="With --secure: every client also shows a certificate of the stack's CA (mutual TLS), made with "
                   "the credentials (`dlo credentials make --mtls`).")
@click.option("--insecure", is_flag=True, help="Let the router listen off loopback without TLS and authentication.")
@click.option("--realtime", is_flag=True,
              help="Give robot_io, the estimator and the controller real-time scheduling (SCHED_FIFO) and, with 4+ "
                   "cores, a core each (the other services keep to the rest); each one's log says what the system "
                   "allowed (`grep realtime RUN_DIR/logs/*.log`).")
@click.option("--robot", type=click.Choice(["twin", "ur-sim"]), default="twin", show_default=True,
              help="ur-sim: the real-arm path without an arm: a `dlo ur-sim` UR controller stand-in per end the task "
                   "drives (DLO_UR_SIM_HOST_0/_1, default 127.0.0.2/.3), robot_io's UR5 backend on them through the "
                   "real ur-rtde, the twin playing the object and its camera (wall clock only).")
@features_option
@cameras_option
@physics_option()
@compose_option
@run_dir_option
@bus_options
def up(task, clock, dlo_name, dlo_seed, record_dir, foreground, timeout_s, secure, mtls, insecure, realtime, robot,
       features_source, cameras, physics, compose_path, run_dir, bus_config: BusConfig):
    """Start the stack: router, recorder, robot_io (twin), estimator, controller (and vision with
    --features vision).

    The services and their order, readiness and restart policy come from deploy/compose.yaml (the same
    file Docker Compose runs). The router listens where --connect / DLO_CONNECT points, so two stacks
    can run side by side on different ports. Each service logs to RUN_DIR/logs/<service>.log.

    \b
    Examples:
      dlo up --task 2d                                 real time, on tcp/127.0.0.1:7447
      dlo up --task 2d --clock sim --record-dir runs/a
      dlo up --task 3d --dlo-seed 7                    another object: goals from `dlo goals make --dlo-seed 7`
      dlo up --task 2d --features vision               the controller follows the camera, not ground truth
      dlo up --task 3d --features vision --cameras 2   two cameras, fused
      dlo up --task 2d --realtime                      the loop at real-time priority (see its logs)
      dlo up --task 3d --physics mujoco                the twin's object in MuJoCo
      dlo up --task 3d --robot ur-sim                  two UR stand-ins, the UR5 backend, the real ur-rtde
      dlo up --connect tcp/127.0.0.1:7500              a second stack beside the first
      dlo up --secure --connect tls/10.0.0.5:7447      TLS, passwords and access control per role
      dlo up --secure --mtls --connect tls/10.0.0.5:7447   and a client certificate per role (mutual TLS)
      dlo down                                         (with the same --connect)
    """
    run_dir = _run_dir(run_dir, bus_config)
    endpoint = bus_config.connect[0]
    dlo_name = object_name(dlo_name, dlo_seed)
    try:
        security = security_variables(endpoint, run_dir, secure, insecure, mtls)
        check_twin_cameras(task, cameras)
        check_twin_physics(physics, features_source == "vision")
        features = features_variables(features_source, cameras)
        robot_vars = robot_variables(robot, task, clock)
        if robot != "twin" and physics != "pybullet":
            raise StackError("--robot ur-sim: the twin that plays the object for the arms is PyBullet's; leave --physics out")
        if robot != "twin" and features_source == "vision":
            raise StackError("--features vision renders the twin's camera in robot_io's twin backend: use it with --robot twin")
    except StackError as e:
        click.echo(str(e), err=True)
        sys.exit(2)
    profiles = ",".join(p for p in (features.pop("profiles"), robot_vars.pop("profiles")) if p)
    plan = make_plan(compose_path, endpoint, bus_config.rig, run_dir, record_dir, profiles=profiles,
                     task=task, clock=clock, dlo=dlo_name, physics=physics, realtime="1" if realtime else "",
                     **features, **robot_vars, **security)
    if foreground:
        stop = threading.Event()
        for s in (signal.SIGINT, signal.SIGTERM):
            signal.signal(s, lambda *_: stop.set())
        from services.bus.lifecycle import setup_logging

        setup_logging()
        run_dir.mkdir(parents=True, exist_ok=True)
        sys.exit(Supervisor(plan, stop).run())
    try:
        state = start_detached(plan, timeout_s)
    except StackError as e:
        click.echo(str(e), err=True)
        sys.exit(1)
    print_state(state)
    if secure:
        click.echo(f"  secure: each role's Zenoh configuration in {run_dir / 'credentials'}/<role>/zenoh.json5 "
                   f"(operator tools: --bus-config {run_dir / 'credentials' / 'operator' / 'zenoh.json5'})")
    connect = "" if bus_config.connect[0] == "tcp/127.0.0.1:7447" else f" --connect {bus_config.connect[0]}"
    click.echo(f"stop it with: dlo down{connect}")


@click.command()
@click.option("--timeout-s", type=float, default=60.0, show_default=True, help="How long the supervisor may take, s.")
@run_dir_option
@bus_options
def down(timeout_s, run_dir, bus_config: BusConfig):
    """Stop the stack `dlo up` started on this --connect endpoint: SIGTERM, then SIGKILL after a grace period.

    \b
      dlo down
      dlo down --connect tcp/127.0.0.1:7500
    """
    for line in stop_stack(_run_dir(run_dir, bus_config), timeout_s):
        click.echo(line)


def _dlo(*args: str, timeout_s: float, connect: str, check: bool = True) -> subprocess.CompletedProcess:
    cmd = [*DLO_COMMAND, *args]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=timeout_s,
                          env={**os.environ, "DLO_CONNECT": connect, "PYTHONUNBUFFERED": "1"})
    if check and proc.returncode != 0:
        raise StackError(f"`dlo {' '.join(args)}` failed ({proc.returncode}):\n{proc.stdout}{proc.stderr}")
    return proc


def _free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


@click.command()
@click.option("--task", type=click.Choice(["2d", "3d", "real2d"]), default="2d", show_default=True)
@click.option("--clock", type=click.Choice(CLOCKS), default="wall", show_default=True)
@click.option("--dlo", "dlo_name", default="test", show_default=True, help="The twin's object.")
@click.option("--dlo-seed", type=click.IntRange(0), default=None,
              help="The twin's object drawn with this seed (as `dlo up --dlo-seed`; overrides --dlo).")
@click.option("--seed", type=int, default=2, show_default=True, help="Seed of the goal `dlo goals make` draws.")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path), default=Path("runs/demo"),
              show_default=True, help="Goals file, recordings and logs of the run.")
@click.option("--connect", default=None, help="Endpoint of the demo's router (default: a free loopback port).")
@click.option("--timeout-s", type=float, default=120.0, show_default=True, help="How long the goal may take, s.")
@features_option
@cameras_option
@compose_option
def demo(task, clock, dlo_name, dlo_seed, seed, out_dir, connect, timeout_s, features_source, cameras, compose_path):
    """The whole system once: up, a feasible goal, wait for success, report, down (< 3 minutes).

    \b
    1. `dlo goals make` draws a goal from the test object's own random motion (so it is feasible);
    2. `dlo up` starts router, recorder, robot_io (twin), estimator and controller (with --features vision: also
       vision, and the controller follows the markers it sees in the twin's camera frames);
    3. `dlo goal send` puts the goal on the bus, `dlo goal wait` waits for its outcome;
    4. prints the final task error, the task time, the MCAP file of the run and a plot of it, then
       `dlo down`.

    \b
    Examples:
      dlo demo                                         real time, ground-truth features
      dlo demo --features vision --clock sim           vision in the loop, lockstep
    """
    dlo_name = object_name(dlo_name, dlo_seed)
    try:
        check_twin_cameras(task, cameras)
        features = features_variables(features_source, cameras)
    except StackError as e:
        raise click.UsageError(str(e)) from None
    t0 = time.monotonic()
    out_dir = out_dir.resolve()
    out_dir.mkdir(parents=True, exist_ok=True)
    endpoint = connect or _free_endpoint()
    goals = out_dir / "goals.json"
    say = lambda text: click.echo(f"[{time.monotonic() - t0:5.1f} s] {text}")  # noqa: E731
    say(f"making a goal: dlo goals make --task {task} --dlo {dlo_name} --count 1 --seed {seed}")
    maker = subprocess.Popen([*DLO_COMMAND, "goals", "make", "--task", task, "--dlo", dlo_name,
                              "--count", "1", "--seed", str(seed), "--out", str(goals)], cwd=ROOT,
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    run_dir = out_dir / "stack"
    plan = make_plan(compose_path, endpoint, "sim", run_dir, out_dir / "recordings", task=task, clock=clock, dlo=dlo_name,
                     **features)
    outcome, code = None, 1
    try:
        say(f"starting the stack on {endpoint} (clock {clock}, features from "
            f"{'vision, ' + str(cameras) + ' camera(s)' if features_source == 'vision' else 'the twin'})")
        print_state(start_detached(plan))
        made, _ = maker.communicate(timeout=120)
        if maker.returncode != 0:
            raise StackError(f"`dlo goals make` failed:\n{made}")
        say(f"sending goal 0 of {goals}")
        goal_id = time.strftime("demo-%Y%m%d-%H%M%S")  # a new id: the estimator starts from its offline weights
        sent = _dlo("goal", "send", str(goals), "--index", "0", "--goal-id", goal_id, timeout_s=30, connect=endpoint,
                    check=False)
        click.echo(sent.stdout.strip() or sent.stderr.strip())
        if sent.returncode != 0:
            raise StackError("the goal was not accepted")
        say("waiting for the outcome")
        waited = _dlo("goal", "wait", "--goal-id", goal_id, "--quiet", "--timeout-s", str(timeout_s),
                      timeout_s=timeout_s + 30, connect=endpoint, check=False)
        outcome = waited.stdout.strip() or waited.stderr.strip()
        code = waited.returncode
    except (StackError, subprocess.TimeoutExpired) as e:
        click.echo(str(e), err=True)
    finally:
        if maker.poll() is None:
            maker.kill()
        say("stopping the stack")
        for line in stop_stack(run_dir):
            click.echo(f"  {line}")
    files = sorted((out_dir / "recordings").glob("*.mcap"), key=lambda p: p.stat().st_mtime)
    click.echo("")
    if outcome:
        click.echo(outcome)
    if files:
        from services.recorder.reader import read_messages

        kinds = Counter(m.message.get("kind", "?") for m in read_messages(files[-1]))
        click.echo(f"recording: {files[-1]} ({sum(kinds.values())} messages: "
                   + ", ".join(f"{k.split('.', 1)[-1]} {n}" for k, n in sorted(kinds.items())) + ")")
        from services.recorder.plot import RecordingError, plot_recording

        try:
            png = plot_recording([files[-1]], os.environ.get("DLO_RIG", DEFAULT_RIG)).png
            click.echo(f"plot: {png} (task error, goal and velocity commands: `dlo record plot`)")
        except RecordingError as e:
            click.echo(f"no plot: {e}", err=True)
    else:
        click.echo("no recording was written", err=True)
        code = code or 1
    say(f"done: {'success' if code == 0 else 'FAILED'}")
    sys.exit(code)
