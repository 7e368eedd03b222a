"""`dlo controller` (the service) and the operator commands `dlo goal send|cancel|wait` and `dlo status`."""

from __future__ import annotations

import json
import sys
import time
import uuid
from pathlib import Path

import click
import zenoh

from schemas import keys
from schemas.base import settings_record
from schemas.messages import ControllerStatus, GoalCancel, GoalOutcome, GoalResponse, GoalShape
from services.bus import Bus, BusConfig
from services.bus.inbox import Inbox
from services.bus.lifecycle import run_service, setup_logging
from services.bus.operator import no_service, open_session
from services.controller.config import ControlLaw, ControllerConfig
from services.controller.validation import goal_id_of
from services.flags import given, given_fields
from services.options import bus_options, realtime_option
from services.realtime import Realtime
from services.tuned import controller_settings, merged
from services.core.choices import CLOCKS, FEATURE_SOURCES

EXIT_ACCEPTED, EXIT_FAILED, EXIT_REJECTED = 0, 1, 2
CONTROLLER_FLAGS = {"clock": "clock", "features_source": "features_source", "alpha": "law.alpha",
                    "max_linear_m_s": "law.max_linear_m_s", "max_angular_rad_s": "law.max_angular_rad_s",
                    "offline": "online", "stop_when": "stop_when"}
"""`dlo controller`'s options → the ControllerConfig fields they set (when given: else the --config file's)."""


def _floats(text: str, count: int, name: str) -> tuple[float, ...]:
    values = tuple(float(v) for v in text.split(","))
    if len(values) != count:
        raise click.BadParameter(f"{name} needs {count} comma-separated numbers")
    return values


@click.command()
@click.option("--task", type=click.Choice(["2d", "3d", "real2d"]), default="2d", show_default=True)
@click.option("--clock", type=click.Choice(CLOCKS), default="wall", show_default=True,
              help="wall: real time, a tick per robot_io sample at 10 Hz; sim: lockstep with the twin.")
@click.option("--features", "features_source", type=click.Choice(FEATURE_SOURCES), default="twin", show_default=True,
              help="Which feature positions to follow.")
@click.option("--alpha", type=float, default=ControlLaw().alpha, show_default=True, help="Gain α of eq. 13, 1/s.")
@click.option("--max-linear-m-s", type=float, default=ControlLaw().max_linear_m_s, show_default=True)
@click.option("--max-angular-rad-s", type=float, default=ControlLaw().max_angular_rad_s, show_default=True)
@click.option("--offline", is_flag=True, help="Do not ask the estimator for the online update (ours-offline).")
@click.option("--start-phase/--no-start-phase", default=None,
              help="Planar tasks: bend toward the goal's branch before eq. 13 (default: as --config, else on for "
                   "planar tasks).")
@click.option("--crossing/--no-crossing", default=None,
              help="Planar tasks: snap the object to the goal's side of its chord first (default: as --config, else on "
                   "for planar tasks).")
@click.option("--approach/--no-approach", default=None,
              help="Planar tasks: drive the ends to the poses the goal's shape implies when the object is bent to the "
                   "goal's side, instead of the start phase (default: as --config, else on for planar tasks).")
@click.option("--recovery/--no-recovery", default=None,
              help="Recover when the error stops falling far from the goal (default: as --config, else on).")
@click.option("--stop-when", type=click.Choice(["settled", "budget"]), default="settled", show_default=True,
              help="settled: end a goal once its error settled under the tolerance; budget: run the whole budget.")
@click.option("--dlo-length-m", type=float, default=None,
              help="Object length for goal validation, m (default: that of --dlo, else measured on the observed shape).")
@click.option("--dlo", "dlo_name", default=None, help="The twin's object (as `dlo robot-io --dlo`), for its length.")
@click.option("--dlo-seed", type=int, default=None, help="With --dlo: the object drawn with this seed.")
@click.option("--workspace", default=None, metavar="XMIN,YMIN,ZMIN,XMAX,YMAX,ZMAX",
              help="Workspace box goals must lie in, m.")
@click.option("--config", "config_path", type=click.Path(exists=True, dir_okay=False, path_type=Path), default=None,
              help="JSON file with ControllerConfig fields, over the task's reported settings (services/tuned.py); "
                   "the flags above that are given win, the others keep the file's values.")
@realtime_option
@bus_options
def controller(task, clock, features_source, alpha, max_linear_m_s, max_angular_rad_s, offline, start_phase, crossing,
               approach, recovery, stop_when,
               dlo_length_m, dlo_name, dlo_seed, workspace, config_path, realtime, bus_config: BusConfig):
    """Run the shape controller at 10 Hz: ṙ = −α Ĵ⁺ Δx towards the goals put on dlo/<rig>/goal (eq. 13).

    Each tick it reads the newest state and features, asks the estimator for Ĵ (one query, with the last
    transition so the estimator can learn online), and publishes ṙ = −α Ĵ⁺ Δx, bounded per axis.
    Stale input or a silent estimator: zero velocity, and the reason in dlo/<rig>/controller/status.
    Defaults are the settings of the reported results (results/README.md, services/tuned.py): the start
    phase on planar tasks, refused steps avoided, online updates near the goal only on planar tasks, and
    damped least squares in 3D.

    \b
    Examples:
      dlo controller --task 2d                        real time, with `dlo robot-io --clock wall`
      dlo controller --task 2d --clock sim            lockstep with `dlo robot-io --clock sim`
      dlo controller --task 2d --dlo test             goals checked against the twin's test object
      dlo controller --task 2d --dlo-length-m 0.55 --workspace -1,-1,0,1,1,1
    """
    setup_logging()
    file = json.loads(config_path.read_text()) if config_path else {}
    task = task if given("task") else file.get("task", task)
    flags = given_fields({"clock": clock, "features_source": features_source, "alpha": alpha,
                          "max_linear_m_s": max_linear_m_s, "max_angular_rad_s": max_angular_rad_s,
                          "offline": not offline, "stop_when": stop_when}, CONTROLLER_FLAGS)
    base = merged(controller_settings(task), file)
    cfg = {**merged(base, flags), "task": task}
    for field, flag in (("start", start_phase), ("crossing", crossing), ("approach", approach),
                        ("stuck", recovery)):
        if flag is not None:
            cfg[field] = {**base[field], "enabled": flag}
    if dlo_length_m is None and (dlo_name is not None or dlo_seed is not None):
        from services.robot_io.twin.catalogue import resolve_one

        dlo_length_m = resolve_one(dlo_name or "test", dlo_seed).length_m
    if dlo_length_m is not None:
        cfg["dlo_length_m"] = dlo_length_m
    if workspace:
        box = _floats(workspace, 6, "--workspace")
        cfg["workspace_min_m"], cfg["workspace_max_m"] = box[:3], box[3:]
    serve(ControllerConfig.model_validate(cfg), bus_config, realtime)


def serve(config: ControllerConfig, bus_config: BusConfig, realtime: bool) -> None:
    """The controller service with `config` until it is stopped."""
    from services.controller.service import ControllerService

    with run_service("controller", bus_config, announce=False, realtime=Realtime() if realtime else None) as svc:
        service = ControllerService(svc, config)
        svc.announce(settings=settings_record(config))  # a replay re-runs the goals with these
        svc.log.info("task %s, clock %s, α = %g, bounds %g m/s / %g rad/s", config.task, config.clock,
                     config.law.alpha, config.law.max_linear_m_s, config.law.max_angular_rad_s)
        service.serve()


# -- operator commands -----------------------------------------------------------------------------------------

def _open(bus_config: BusConfig):
    return open_session(bus_config)


@click.group()
def goal():
    """Send, cancel and wait for goal shapes.

    \b
      dlo goals make --task 2d --dlo test --count 5 --out goals.json
      dlo goal send goals.json --index 3         exit 0 accepted, 2 rejected (reason printed)
      dlo goal wait                              exit 0 success, 1 failure or timeout
      dlo goal cancel
    """


def new_goal_id(index: int | None = None) -> str:
    """A fresh goal id (a new id makes the estimator start from its offline weights); with the index of a
    goals file's goal in it, so logs and plots say which goal it was."""
    return f"goal-{index}-{uuid.uuid4().hex[:4]}" if index is not None else f"goal-{uuid.uuid4().hex[:8]}"


def _goal_from_options(goals_file, index, positions, targets, goal_id) -> GoalShape:
    if goals_file is not None:
        from services.robot_io.goals import load_goals

        msg = load_goals(goals_file).goal_message(index, goal_id=goal_id)
        return msg if isinstance(msg, GoalShape) else GoalShape.model_validate(msg)
    if positions is None:
        raise click.UsageError("give a goals file (dlo goals make), --positions or --raw")
    try:
        rows = json.loads(positions)
        tgt = json.loads(targets) if targets else None
        return GoalShape(goal_id=goal_id, positions=rows, targets=tgt)
    except Exception as e:  # noqa: BLE001 - the user's text: say what is wrong, do not trace back
        raise click.BadParameter(f"not a goal: {e}") from None


@goal.command("send")
@click.argument("goals_file", required=False, type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("--index", type=int, default=0, show_default=True, help="Which goal of the file.")
@click.option("--positions", default=None, help="Desired positions as JSON rows, m: '[[x, y], ...]'.")
@click.option("--targets", default=None, help="Feature indices of those rows as JSON, e.g. '[0, 3, 7]' (default: all).")
@click.option("--tolerance-m", type=float, default=None, help="Success below this task error, m (default 0.05).")
@click.option("--time-budget-s", type=float, default=None, help="Give up after this long, s (default 30).")
@click.option("--raw", default=None, help="Put this text on the goal key as it is (any client's JSON).")
@click.option("--goal-id", default=None, help="Name of the goal (default: generated, unique: goal-INDEX-xxxx for a file's goal).")
@click.option("--timeout-s", type=float, default=5.0, show_default=True, help="How long to wait for the answer, s.")
@bus_options(default_mode="client")
def goal_send(goals_file, index, positions, targets, tolerance_m, time_budget_s, raw, goal_id, timeout_s,
              bus_config: BusConfig):
    """Put a goal shape on dlo/<rig>/goal and print the controller's answer.

    \b
    Examples:
      dlo goal send goals.json --index 3
      dlo goal send --positions '[[0.1, 0.0], [0.2, 0.05]]' --targets '[2, 5]'
      dlo goal send --raw '{"goal_id": "g1", "positions": [[0.1, 0.0]], "targets": [4]}'
    Exit status: 0 accepted, 2 rejected (the reason is printed), 1 no controller answered, 3 no bus.
    """
    if raw is not None:
        payload, gid = raw.encode(), goal_id_of(raw.encode())
    else:
        gid = goal_id or new_goal_id(index if goals_file else None)
        msg = _goal_from_options(goals_file, index, positions, targets, gid)
        updates = {k: v for k, v in (("tolerance_m", tolerance_m), ("time_budget_s", time_budget_s)) if v is not None}
        if updates:
            msg = GoalShape.model_validate({**msg.model_dump(), **updates})
        payload, gid = msg.to_json_bytes(), msg.goal_id
    with _open(bus_config) as session:
        bus = Bus(session, bus_config.rig)
        answers = Inbox()
        bus.subscribe(keys.GOAL_RESPONSE, answers.add)
        # The status repeats the latest answer: a reply put before the controller learnt of our subscriber
        # is read there. A first status also shows the controller -> us path works before we send.
        bus.subscribe(keys.CONTROLLER_STATUS, lambda s: s.last_response is not None and answers.add(s.last_response))
        statuses = bus.latest(keys.CONTROLLER_STATUS)
        pub = bus.publisher(keys.GOAL)
        if not pub.wait_matched(timeout_s) or statuses.wait_for(lambda s: True, timeout_s) is None:
            click.echo(no_service("controller", bus_config, f"no controller listens on {bus.key(keys.GOAL)}"), err=True)
            bus.undeclare_all()
            sys.exit(EXIT_FAILED)
        seen_before = statuses.value.last_response
        session.put(bus.key(keys.GOAL), payload, encoding=zenoh.Encoding.APPLICATION_JSON,
                    congestion_control=zenoh.CongestionControl.BLOCK)
        answer: GoalResponse | None = answers.wait(lambda r: r.goal_id == gid and r != seen_before, timeout_s)
        bus.undeclare_all()
    if answer is None:
        click.echo(f"no answer to goal {gid!r} within {timeout_s:g} s", err=True)
        sys.exit(EXIT_FAILED)
    if answer.accepted:
        click.echo(f"goal {gid!r} accepted: {answer.reason}")
        sys.exit(EXIT_ACCEPTED)
    click.echo(f"goal {gid!r} rejected: {answer.reason}", err=True)
    sys.exit(EXIT_REJECTED)


@goal.command("cancel")
@click.option("--goal-id", default="", help="Cancel only this goal (default: whatever runs).")
@bus_options(default_mode="client")
def goal_cancel(goal_id, bus_config: BusConfig):
    """Stop the running goal: the controller commands zero and reports the goal as cancelled.

    Exit status: 0 sent, 1 no controller listens, 3 no bus."""
    with _open(bus_config) as session:
        bus = Bus(session, bus_config.rig)
        pub = bus.publisher(keys.GOAL_CANCEL)
        if not pub.wait_matched(3.0):
            click.echo(no_service("controller", bus_config, "no controller listens for cancels"), err=True)
            bus.undeclare_all()
            sys.exit(EXIT_FAILED)
        pub.put(GoalCancel(goal_id=goal_id))
        bus.undeclare_all()
    click.echo(f"cancel sent{' for ' + goal_id if goal_id else ''}")


def describe_outcome(o: GoalOutcome) -> str:
    err = f"{o.final_error_m * 100:.2f} cm" if o.final_error_m is not None else "n/a"
    tt = f"{o.task_time_s:.1f} s" if o.task_time_s is not None else "never under tolerance"
    recovered = f", {o.recoveries} recoveries" if o.recoveries else ""
    return (f"goal {o.goal_id!r} {o.result or ('succeeded' if o.success else 'failed')}: final task error {err}, "
            f"task time {tt}, elapsed {o.elapsed_s:.1f} s{recovered} ({o.reason})")


def wait_outcome(bus: Bus, goal_id: str | None, timeout_s: float, progress=None) -> GoalOutcome | str:
    """The outcome of `goal_id` (None: the controller's latest goal), or why there is none."""
    outcomes, statuses = Inbox(), Inbox()
    bus.subscribe(keys.GOAL_OUTCOME, outcomes.add)
    bus.subscribe(keys.CONTROLLER_STATUS, statuses.add)
    first: ControllerStatus | None = statuses.wait(lambda s: True, min(timeout_s, 5.0))
    if first is None:
        return f"no controller status on {bus.key(keys.CONTROLLER_STATUS)} (is `dlo controller` running?)"
    if goal_id is None:
        if first.phase in ("running", "holding"):
            goal_id = first.goal_id
        elif first.last_outcome is not None:
            return first.last_outcome
        else:
            return "no goal has run on this controller yet"

    def ended(msg) -> GoalOutcome | None:
        o = msg if isinstance(msg, GoalOutcome) else msg.last_outcome
        return o if o is not None and o.goal_id == goal_id else None

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        found = outcomes.wait(lambda o: ended(o) is not None, 0.0) or statuses.wait(lambda s: ended(s) is not None, 0.0)
        if found is not None:
            return ended(found)
        latest = statuses.items[-1]
        if latest.goal_id != goal_id:  # neither running nor the last to end: replaced long ago, or never sent
            return f"goal {goal_id!r} is not the controller's current or last goal ({latest.phase} {latest.goal_id!r})"
        if progress is not None:
            progress(latest)
        outcomes.wait(lambda o: ended(o) is not None, min(1.0, max(0.0, deadline - time.monotonic())))
    return f"goal {goal_id!r} did not end within {timeout_s:g} s"


@goal.command("wait")
@click.option("--goal-id", default=None, help="Wait for this goal (default: the controller's latest).")
@click.option("--timeout-s", type=float, default=120.0, show_default=True)
@click.option("--quiet", is_flag=True, help="Print only the outcome.")
@bus_options(default_mode="client")
def goal_wait(goal_id, timeout_s, quiet, bus_config: BusConfig):
    """Wait for the latest goal to end; print its final task error and task time.

    Works also when the goal ended before this command started (from the controller's status).
    Exit status: 0 success, 1 failure, cancellation or timeout, 3 no bus.
    """
    def progress(s: ControllerStatus) -> None:
        if not quiet:
            err = f"{s.task_error_m * 100:.1f} cm" if s.task_error_m is not None else "-"
            click.echo(f"  {s.phase:8s} {s.stage or '-':10s} {s.elapsed_s:5.1f} s  task error {err}  {s.reason}", err=True)

    with _open(bus_config) as session:
        bus = Bus(session, bus_config.rig)
        result = wait_outcome(bus, goal_id, timeout_s, progress)
        bus.undeclare_all()
    if isinstance(result, str):
        click.echo(result, err=True)
        sys.exit(EXIT_FAILED)
    click.echo(describe_outcome(result))
    sys.exit(0 if result.success else EXIT_FAILED)


def describe_status(s: ControllerStatus) -> str:
    err = f"{s.task_error_m * 100:6.2f} cm" if s.task_error_m is not None else "      - "
    period = f"{s.tick_period_s * 1000:5.1f} ms" if s.tick_period_s is not None else "    - "
    latency = f"{s.tick_latency_s * 1000:5.2f} ms" if s.tick_latency_s is not None else "    - "
    line = f"{s.phase:9s} goal {s.goal_id or '-':20s} error {err}  t {s.elapsed_s:5.1f} s  tick {period}  latency {latency}"
    if s.stage:
        line += f"  stage {s.stage}" + (f" ({s.stage_reason})" if s.stage_reason else "")
    return line + (f"  {s.reason}" if s.reason else "")


@click.command()
@click.option("--once", is_flag=True, help="Print one status and exit (1 when no controller answers).")
@click.option("--json", "as_json", is_flag=True, help="Print the raw ControllerStatus JSON.")
@click.option("--timeout-s", type=float, default=3.0, show_default=True, help="With --once: how long to wait, s.")
@bus_options(default_mode="client")
def status(once, as_json, timeout_s, bus_config: BusConfig):
    """Live view of the controller: phase, goal, task error, tick timing, and why it holds.

    \b
      dlo status              refreshes until Ctrl-C
      dlo status --once       one line, for scripts
    Exit status (--once): 0 a status was printed, 1 no controller answered, 3 no bus.
    """
    with _open(bus_config) as session:
        bus = Bus(session, bus_config.rig)
        box = bus.latest(keys.CONTROLLER_STATUS)
        box.wait_for(lambda v: True, timeout_s)  # by then the peers are linked and answer for their tokens
        alive = sorted(str(r.ok.key_expr).rsplit("/", 1)[-1]
                       for r in session.liveliness().get(f"dlo/{bus_config.rig}/{keys.ALIVE}/*", timeout=1.0) if r.ok)
        if once and box.value is None:  # a dead or half-started stack: one line, with what does run
            running = ", ".join(alive) or "none"
            click.echo(no_service("controller", bus_config, f"no controller status (services alive: {running})"), err=True)
            bus.undeclare_all()
            sys.exit(EXIT_FAILED)
        click.echo(f"services alive on rig {bus_config.rig}: {', '.join(alive) or 'none'}", err=True)
        try:
            seen = 0
            while True:
                s = box.wait_for(lambda v, n=seen: box.count > n, timeout_s if once else 1.0)
                if s is None:
                    if once:
                        click.echo(no_service("controller", bus_config, "no controller status"), err=True)
                        bus.undeclare_all()
                        sys.exit(EXIT_FAILED)
                    continue
                seen = box.count
                text = s.model_dump_json() if as_json else describe_status(s)
                if once:
                    click.echo(text)
                    break
                click.echo(("\r" + text.ljust(140)) if sys.stdout.isatty() and not as_json else text, nl=not sys.stdout.isatty() or as_json)
        except KeyboardInterrupt:
            click.echo()
        finally:
            bus.undeclare_all()
