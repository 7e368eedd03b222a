"""The estimator's core behind the bus: a JacobianRequest in, a JacobianReply out, with the online update
(eq. 14) before Ĵ^c, a reset to the offline weights on a new goal id, and the adapted weights in a state
file. No bus inside: `dlo estimator` serves it, and the in-process harness and the replay's re-run call it.

A pushed Ĵ (services/estimator/pusher.py) is answered ahead of the request: `speculate` computes the reply with
its update planned, not applied; `commit` applies it once the controller says it used it, and a query of the
same request gets that reply and applies it then. So the weights change once per request, whichever way it was
answered, exactly as `handle` alone would change them.
"""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np

from schemas.messages import JacobianReply, JacobianRequest
from services.bus.typed import Invalid
from services.estimator.adaptive import AdaptiveJacobian, PlannedUpdate


MAX_PENDING = 4
"""Speculated answers kept at once (a controller uses one of them per tick)."""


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
        self._pending: dict[int, tuple[JacobianRequest, PlannedUpdate | None, JacobianReply]] = {}  # by push seq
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

    def _check(self, request: JacobianRequest) -> str:
        """Why this estimator cannot answer `request` ("": it can)."""
        est = self.est
        if request.task != est.task:
            return f"this estimator serves task {est.task!r}, not {request.task!r}"
        if len(request.positions) != est.m:
            return f"{len(request.positions)} features; model {est.version} has m = {est.m}"
        if not request.targets:
            return "no target features"
        return ""

    def handle(self, request: JacobianRequest | Invalid) -> JacobianReply:
        if isinstance(request, Invalid):
            return self._refuse(f"malformed request: {request.error}")
        if why := self._check(request):
            return self._refuse(why)
        with self._lock:
            for seq, (pending, _, _) in self._pending.items():
                if pending.asks_same(request):
                    return self._commit(seq)
            self._pending.clear()
            try:
                return self._serve(request)
            except Exception as e:  # noqa: BLE001 - any bad input becomes an error reply, never a crash
                return self._refuse(f"{type(e).__name__}: {e}" if not isinstance(e, ValueError) else str(e))

    def speculate(self, request: JacobianRequest, seq: int) -> JacobianReply | None:
        """The reply `handle(request)` would give, its online update planned and kept pending under `seq` until
        `commit(seq)` or a query asking the same (any other answer drops it); nothing changes now. None where
        only a query may answer: a new goal (its reset), a request this estimator refuses, a state it fails on."""
        if self._check(request) or request.goal_id != self.goal_id:
            return None
        with self._lock:
            try:
                planned, J = self._answer(request)
            except Exception:  # noqa: BLE001 - the query of the same request gets the error reply
                return None
            if not np.isfinite(J).all():
                return None
            updated, skipped = (planned.learns, planned.skip_reason) if planned else (False, "")
            reply = self._reply(request, J, self.est.update_count + updated, updated, skipped, reset=False)
            self._pending[seq] = (request, planned, reply)
            while len(self._pending) > MAX_PENDING:
                del self._pending[next(iter(self._pending))]
            return reply

    def commit(self, seq: int) -> tuple[JacobianRequest, JacobianReply] | None:
        """Apply the speculated answer `seq` (the controller used it) and drop every other; the request and the
        reply, or None when it is no longer pending (answered since, or dropped)."""
        with self._lock:
            if seq not in self._pending:
                self._pending.clear()
                return None
            request = self._pending[seq][0]
            return request, self._commit(seq)

    def _commit(self, seq: int) -> JacobianReply:
        request, planned, reply = self._pending.pop(seq)
        self._pending.clear()
        if planned is not None:
            self.est.apply(planned)
            self.dirty |= planned.learns
        self.served += 1
        self._last = (request, reply)
        return reply

    def _serve(self, request: JacobianRequest) -> JacobianReply:
        est = self.est
        reset = False
        if request.goal_id and request.goal_id != self.goal_id:
            if self.reset_on_new_goal:
                est.reset()
                reset = self.dirty = True
            self.goal_id = request.goal_id
        planned, J = self._answer(request)
        updated, skipped = False, ""
        if planned is not None:
            est.apply(planned)
            updated, skipped = planned.learns, planned.skip_reason
            self.dirty |= updated
        if not np.isfinite(J).all():
            raise ValueError("the Jacobian is not finite at this state")
        self.served += 1
        reply = self._reply(request, J, est.update_count, updated, skipped, reset)
        self._last = (request, reply)
        return reply

    def _answer(self, request: JacobianRequest) -> tuple[PlannedUpdate | None, np.ndarray]:
        """The online update `request` asks for, planned (None: it asks for none), and Ĵ^c as that update leaves
        it; the weights untouched (caller holds the lock)."""
        est = self.est
        state = (np.asarray(request.positions, dtype=float), np.asarray(request.ends_pos, dtype=float),
                 np.asarray(request.ends_quat, dtype=float))
        planned = None
        if request.online and request.transition is not None:
            t = request.transition
            task_error = request.task_error if request.task_error is not None else np.zeros((len(request.targets), est.l))
            planned = est.plan_update(*state, request.targets, t.x_dot, t.r_dot, task_error, dt_s=t.dt_s)
        return planned, est.jacobian_after(planned, *state, request.targets)

    def _reply(self, request: JacobianRequest, J: np.ndarray, update_count: int, updated: bool, skipped: str,
               reset: bool) -> JacobianReply:
        # 1e-7 (m/s)/(m/s) is far below the model's accuracy and halves the reply's JSON
        return JacobianReply(targets=list(request.targets), jacobian=np.round(J, 7).tolist(),
                             model_version=self.est.version, update_count=update_count, updated=updated,
                             update_skipped=skipped[:500], reset=reset, tick=request.tick)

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
