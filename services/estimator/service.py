"""The estimator service: answers JacobianRequest with JacobianReply on the JACOBIAN queryable, and (`push`) puts
Ĵ of the controller's next request on JACOBIAN_PUSH the moment its state and features arrive
(services/estimator/pusher.py).

The answers are services/estimator/jacobian_server.py's (the online update, then Ĵ^c; resets on a new goal
id); this shell times each answer (JacobianReply.compute_ms), republishes every request and reply for the
recorder, rehearses the next request, and keeps the adapted weights in a state file (saved periodically and
on exit, resumed on start when they belong to the same offline model).
"""

from __future__ import annotations

import os
import queue
import threading
import time
from pathlib import Path

from pydantic import BaseModel, Field

from schemas import keys
from schemas.base import settings_record
from schemas.messages import EndEffectorState, FeaturePositions, JacobianContext, JacobianReply, JacobianRequest
from schemas.tasks import TaskName
from services.bus.config import BusConfig
from services.bus.lifecycle import run_service
from services.bus.typed import Invalid
from services.core.choices import FEATURE_SOURCES
from services.estimator.adaptive import OnlineConfig, load_adaptive
from services.estimator.jacobian_server import JacobianServer
from services.estimator.pusher import Pusher
from services.realtime import Realtime, Rehearsal


def default_state_file(rig: str, task: str) -> Path:
    root = Path(os.environ.get("XDG_STATE_HOME") or Path.home() / ".local" / "state")
    return root / "dlo" / f"estimator-{rig}-{task}.npz"


def timed_answer(server: JacobianServer, request: JacobianRequest | Invalid) -> JacobianReply:
    """`server`'s reply to `request`, saying how long `server.handle` took (compute_ms, by
    time.perf_counter_ns): what the controller's query took beyond it is the transport and the scheduling."""
    t_ns = time.perf_counter_ns()
    reply = server.handle(request)
    reply.compute_ms = (time.perf_counter_ns() - t_ns) / 1e6
    return reply


class EstimatorConfig(BaseModel):
    task: TaskName
    model_path: Path | None = Field(None, description="checkpoint; None: the shipped model of the task")
    online: OnlineConfig = Field(default_factory=OnlineConfig)
    reset_on_new_goal: bool = Field(True, description="a request with a new non-empty goal_id restores the offline weights")
    state_file: Path | None = Field(None, description="adapted weights are kept here; None: "
                                                      "$XDG_STATE_HOME/dlo/estimator-<rig>-<task>.npz")
    resume: bool = Field(True, description="start from the state file when it belongs to the same model")
    save_period_s: float = Field(10.0, gt=0, description="save the adapted weights this often when they changed, s")
    push: bool = Field(True, description="build the controller's next request from its context, the robot state and "
                                         "the features, and put Ĵ of it before it is asked (the query stays the fallback)")
    service_name: str = "estimator"


def serve(cfg: EstimatorConfig, bus_config: BusConfig, stop: threading.Event | None = None,
          realtime: Realtime | None = None) -> None:
    """Run until SIGINT/SIGTERM (or `stop`); `realtime`: see services/realtime.py."""
    import torch

    torch.set_num_threads(1)  # only small operations here; a second thread adds latency spikes
    est = load_adaptive(cfg.task, cfg.model_path, cfg.online)
    server = JacobianServer(est, cfg.reset_on_new_goal)
    state_file = cfg.state_file or default_state_file(bus_config.rig, cfg.task)
    with run_service(cfg.service_name, bus_config, stop, announce=False, realtime=realtime) as svc:
        svc.log.info("model %s (m=%d, l=%d, n=%d, q=%d)", est.version, est.m, est.l, est.n, est.model.q)
        if cfg.resume:
            svc.log.info(server.load(state_file))
        request_log = svc.bus.publisher(keys.JACOBIAN_REQUEST_LOG)
        reply_log = svc.bus.publisher(keys.JACOBIAN_REPLY_LOG)
        # the logs are published from a thread of their own, so a query's reply does not wait for them
        to_log: queue.SimpleQueue = queue.SimpleQueue()

        def publish_logs():
            while (item := to_log.get()) is not None:
                request, reply = item
                try:
                    if request is not None:
                        request_log.put(request)
                    reply_log.put(reply)
                except Exception:  # noqa: BLE001 - a failed log put must not end the logging
                    svc.log.exception("publishing the request/reply log failed")

        rehearsal = Rehearsal(server.rehearse)

        def served(request):
            rehearsal.arrived(time.monotonic())
            return timed_answer(server, request)

        def logged(request, reply):
            if isinstance(request, Invalid):
                svc.log.warning("refused: %s", reply.error)
                request = None
            to_log.put((request, reply))

        logger = threading.Thread(target=publish_logs, name="estimator-logs")
        logger.start()
        threading.Thread(target=rehearsal.run, args=(svc.stop,), name="estimator-rehearsal", daemon=True).start()
        if cfg.push:
            pusher = Pusher(server)
            push_pub = svc.bus.publisher(keys.JACOBIAN_PUSH)

            def push() -> None:
                pushed = pusher.push()
                if pushed is not None:
                    push_pub.put(pushed)
                    rehearsal.arrived(time.monotonic())

            def on_context(context: JacobianContext) -> None:
                if (used := pusher.on_context(context)) is not None:
                    to_log.put(used)
                elif context.used_push is not None:
                    svc.log.warning("the controller used push %d, which is no longer pending: its update is lost",
                                    context.used_push)
                push()

            def on_state(state: EndEffectorState) -> None:
                pusher.on_state(state)
                push()

            def on_features(features: FeaturePositions) -> None:
                pusher.on_features(features)
                push()

            svc.bus.subscribe(keys.JACOBIAN_CONTEXT, on_context)
            svc.bus.subscribe(keys.ROBOT_STATE, on_state)
            for source in FEATURE_SOURCES:
                svc.bus.subscribe(keys.features_key(source), on_features)
        try:
            svc.bus.queryable(keys.JACOBIAN, served, after=logged)
            # liveliness and health only once the queryable answers; the settings let a replay re-run this estimator
            svc.announce(settings={**settings_record(cfg), "model_version": est.version})
            last_save = time.monotonic()
            while not svc.wait(min(1.0, cfg.save_period_s)):
                if server.dirty and time.monotonic() - last_save >= cfg.save_period_s:
                    server.save(state_file)
                    last_save = time.monotonic()
        finally:
            to_log.put(None)
            logger.join()
            server.save(state_file)
            svc.log.info("saved %s (%d served, %d refused, %d updates; %d pushed, %d of them used)", state_file,
                         server.served, server.refused, est.update_count, pusher.pushed if cfg.push else 0,
                         pusher.used if cfg.push else 0)
