"""The estimator service: answers JacobianRequest with JacobianReply on the JACOBIAN queryable.

Each request may carry the last transition; the service learns from it (eq. 14) before it computes Ĵ^c,
resets to the offline weights when a new goal id appears (configurable), republishes every request and
reply for the recorder, and keeps the adapted weights in a state file (saved periodically and on exit,
resumed on start when they belong to the same offline model).
"""

from __future__ import annotations

import os
import queue
import threading
import time
from pathlib import Path

import numpy as np
from pydantic import BaseModel, Field

from schemas import keys
from schemas.base import settings_record
from schemas.messages import JacobianReply, JacobianRequest
from schemas.tasks import TaskName
from services.bus.config import BusConfig
from services.bus.lifecycle import run_service
from services.bus.typed import Invalid
from services.estimator.adaptive import AdaptiveJacobian, OnlineConfig, load_adaptive
from services.realtime import Realtime, Rehearsal


def default_state_file(rig: str, task: str) -> Path:
    root = Path(os.environ.get("XDG_STATE_HOME") or Path.home() / ".local" / "state")
    return root / "dlo" / f"estimator-{rig}-{task}.npz"


class EstimatorConfig(BaseModel):
    task: TaskName
    model_path: Path | None = Field(None, description="checkpoint; None: the shipped model of the task")
    online: OnlineConfig = Field(default_factory=OnlineConfig)
    reset_on_new_goal: bool = Field(True, description="a request with a new non-empty goal_id restores the offline weights")
    state_file: Path | None = Field(None, description="adapted weights are kept here; None: "
                                                      "$XDG_STATE_HOME/dlo/estimator-<rig>-<task>.npz")
    resume: bool = Field(True, description="start from the state file when it belongs to the same model")
    save_period_s: float = Field(10.0, gt=0, description="save the adapted weights this often when they changed, s")
    service_name: str = "estimator"


class JacobianServer:
    """Request → reply, with the online update and goal resets; thread-safe. No bus inside."""

    def __init__(self, estimator: AdaptiveJacobian, reset_on_new_goal: bool = True):
        self.est = estimator
        self.reset_on_new_goal = reset_on_new_goal
        self.goal_id = ""
        self.dirty = False
        self.served = 0
        self.refused = 0
        self._lock = threading.Lock()
        self._last: tuple[JacobianRequest, JacobianReply] | None = None  # the last request served and its reply

    def rehearse(self) -> None:
        """A dry run of the last request: decode, Ĵ at its state computed in full, encode; nothing learnt,
        nothing kept (services/realtime.py Rehearsal: the next request then runs with warmer caches)."""
        if self._last is None:
            return
        last, reply = self._last
        request = JacobianRequest.model_validate_json(last.to_json_bytes())
        with self._lock:
            self.est.dry_run(request.positions, request.ends_pos, request.ends_quat, request.targets)
        reply.to_json_bytes()

    def _refuse(self, error: str) -> JacobianReply:
        self.refused += 1
        return JacobianReply(ok=False, error=error[:1000], model_version=self.est.version,
                             update_count=self.est.update_count)

    def handle(self, request: JacobianRequest | Invalid) -> JacobianReply:
        if isinstance(request, Invalid):
            return self._refuse(f"malformed request: {request.error}")
        est = self.est
        if request.task != est.task:
            return self._refuse(f"this estimator serves task {est.task!r}, not {request.task!r}")
        if len(request.positions) != est.m:
            return self._refuse(f"{len(request.positions)} features; model {est.version} has m = {est.m}")
        if not request.targets:
            return self._refuse("no target features")
        with self._lock:
            try:
                return self._serve(request)
            except Exception as e:  # noqa: BLE001 - any bad input becomes an error reply, never a crash
                return self._refuse(f"{type(e).__name__}: {e}" if not isinstance(e, ValueError) else str(e))

    def _serve(self, request: JacobianRequest) -> JacobianReply:
        est = self.est
        reset = False
        if request.goal_id and request.goal_id != self.goal_id:
            if self.reset_on_new_goal:
                est.reset()
                reset = self.dirty = True
            self.goal_id = request.goal_id
        updated, skipped = False, ""
        state = (np.asarray(request.positions, dtype=float), np.asarray(request.ends_pos, dtype=float),
                 np.asarray(request.ends_quat, dtype=float))
        if request.online and request.transition is not None:
            t = request.transition
            task_error = request.task_error if request.task_error is not None else np.zeros((len(request.targets), est.l))
            updated = est.update(*state, request.targets, t.x_dot, t.r_dot, task_error, dt_s=t.dt_s)
            skipped = "" if updated else est.last_skip_reason
            self.dirty |= updated
        J = est.jacobian(*state, request.targets)
        if not np.isfinite(J).all():
            raise ValueError("the Jacobian is not finite at this state")
        self.served += 1
        # 1e-7 (m/s)/(m/s) is far below the model's accuracy and halves the reply's JSON
        reply = JacobianReply(targets=list(request.targets), jacobian=np.round(J, 7).tolist(), model_version=est.version,
                              update_count=est.update_count, updated=updated, update_skipped=skipped[:500], reset=reset,
                              tick=request.tick)
        self._last = (request, reply)
        return reply

    # --- the state file -------------------------------------------------------------------------------
    def save(self, path: Path) -> None:
        with self._lock:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(path.name + ".part.npz")
            np.savez(tmp, weights=self.est.weights, update_count=self.est.update_count,
                     elapsed_s=self.est.elapsed_s, goal_id=self.goal_id, model_version=self.est.version)
            tmp.replace(path)
            self.dirty = False

    def load(self, path: Path) -> str:
        """Resume from `path`; returns what happened (for the log)."""
        if not path.exists():
            return f"no state file at {path}: starting from the offline weights"
        try:
            with np.load(path, allow_pickle=False) as z:
                if str(z["model_version"]) != self.est.version:
                    return f"state file {path} belongs to {z['model_version']}, not {self.est.version}: ignored"
                with self._lock:
                    self.est.restore(z["weights"], int(z["update_count"]), float(z["elapsed_s"]))
                    self.goal_id = str(z["goal_id"])
        except (OSError, KeyError, ValueError) as e:
            return f"state file {path} unreadable ({e}): starting from the offline weights"
        return f"resumed {path}: goal {self.goal_id!r}, {self.est.update_count} updates"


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
            return server.handle(request)

        def logged(request, reply):
            if isinstance(request, Invalid):
                svc.log.warning("refused: %s", reply.error)
                request = None
            to_log.put((request, reply))

        logger = threading.Thread(target=publish_logs, name="estimator-logs")
        logger.start()
        threading.Thread(target=rehearsal.run, args=(svc.stop,), name="estimator-rehearsal", daemon=True).start()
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
            svc.log.info("saved %s (%d served, %d refused, %d updates)", state_file, server.served,
                         server.refused, est.update_count)
