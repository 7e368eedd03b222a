"""Ĵ pushed: the request the controller's next tick will make, built here the moment its state and features
arrive, and answered ahead of the query (JacobianServer.speculate).

The controller puts a JacobianContext after every tick: the goal (targets, desired positions), where the next
transition starts, its online settings and the tick number to come. With the newest state and features, paired
as the controller pairs them (services/core/pairing.py), that is the whole of the next request, built by the same
function (services/core/sample.jacobian_request). The controller uses the push only when it asks exactly what
the push answered (JacobianRequest.asks_same), and says so in its next context (`used_push`): only then is the
push's online update applied (`commit`), so the weights change once per request as with queries alone. No bus
inside: the estimator service feeds it the messages and puts what it returns.
"""

from __future__ import annotations

import threading
import time

import numpy as np
from pydantic import ValidationError

from schemas.messages import EndEffectorState, FeaturePositions, JacobianContext, JacobianPush, JacobianReply, JacobianRequest
from services.core.pairing import StateHistory
from services.core.sample import Sample, jacobian_request, sample_of
from services.estimator.jacobian_server import JacobianServer


def sample_from(record) -> Sample:
    """The Sample of a TickSample (the context's `prev`)."""
    return Sample(positions=np.asarray(record.positions, dtype=float), ends_pos=np.asarray(record.ends_pos, dtype=float),
                  ends_quat=np.asarray(record.ends_quat, dtype=float),
                  r_dot_applied=np.asarray(record.r_dot_applied, dtype=float), time_s=record.time_s, step=record.step,
                  state_step=record.state_step)


def next_request(context: JacobianContext, state: EndEffectorState, features: FeaturePositions) -> JacobianRequest:
    """The request of the controller's tick on `state` and `features` under `context` (ValueError or
    ValidationError where the controller would not ask)."""
    sample = sample_of(state, features, np.asarray(features.positions, dtype=float), context.clock, context.period_s)
    prev = sample_from(context.prev) if context.prev is not None else None
    return jacobian_request(context.task, context.goal_id, list(context.targets), np.asarray(context.desired, dtype=float),
                            prev, sample, context.period_s, context.online, context.online_below_m,
                            tick=context.next_tick)


class Pusher:
    """Contexts, states and features in (from any thread); a JacobianPush out when they make a new request."""

    def __init__(self, server: JacobianServer):
        self.server = server
        self.history = StateHistory()
        self.context: JacobianContext | None = None
        self.features: dict[str, FeaturePositions] = {}  # the newest of each source
        self.pushed = self.used = 0
        self._answered: tuple[int, int, int] | None = None  # (context, state, features) seqs last answered
        self._lock = threading.Lock()

    def on_context(self, context: JacobianContext) -> tuple[JacobianRequest, JacobianReply] | None:
        """Take the controller's new context; the request and reply its last tick used, once applied."""
        with self._lock:
            self.context = context
        if context.used_push is None:
            return None
        used = self.server.commit(context.used_push)
        self.used += used is not None
        return used

    def on_state(self, state: EndEffectorState) -> None:
        self.history.add(state)

    def on_features(self, features: FeaturePositions) -> None:
        with self._lock:
            self.features[features.source] = features

    def push(self) -> JacobianPush | None:
        """Ĵ of the controller's next request, if the newest messages make one not answered yet."""
        with self._lock:
            context = self.context
            if context is None or not context.goal_id or not context.targets:
                return None
            features = self.features.get(context.features_source)
            if features is None or not features.valid:
                return None
            # the controller's tick acts on the state of the features' own step (twin) or of their capture time
            state = self.history.of_step(features.step) if features.step is not None else \
                self.history.pair(features, context.period_s)[0]
            if state is None or state.fault or (context.after_state_seq is not None and state.seq <= context.after_state_seq):
                return None
            key = (context.seq, state.seq, features.seq)
            if key == self._answered:
                return None
            self._answered = key
            try:
                request = next_request(context, state, features)
            except (ValueError, ValidationError):
                return None
            self.pushed += 1
            seq = self.pushed
        t_ns = time.perf_counter_ns()
        reply = self.server.speculate(request, seq)
        if reply is None:
            return None
        reply.compute_ms = (time.perf_counter_ns() - t_ns) / 1e6
        return JacobianPush(seq=seq, context_seq=context.seq, state_seq=state.seq, features_seq=features.seq,
                            request=request, reply=reply)
