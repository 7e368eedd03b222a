"""`dlo estimator` over a real router: replies, online updates, goal resets, logs, bad input, resume."""

from __future__ import annotations

import subprocess
import threading

import numpy as np
import pytest

from schemas import keys
from schemas.messages import JacobianReply, JacobianRequest, Transition
from services.bus.typed import Invalid
from services.estimator import core
from services.estimator.model import RBFNModel, save_checkpoint
from services.estimator.synthetic import random_states
from tests.conftest import dlo_process, stop_process, wait_for


@pytest.fixture(scope="module")
def model_file(tmp_path_factory):
    rng = np.random.default_rng(0)
    x, p, q = random_states("2d", 200, rng)
    phi = core.state_representation(x, p, q)
    model = RBFNModel(task="2d", representation="relative", centres=phi[:16], widths=np.full(16, 10.0),
                      weights=rng.normal(0, 0.02, (8, 12, 16)), meta={"l": 2})
    return save_checkpoint(model, tmp_path_factory.mktemp("model") / "rbfn-2d.pt"), model


def request(goal_id="g1", transition=True, **kw) -> JacobianRequest:
    x, p, q = random_states("2d", 1, np.random.default_rng(1))
    fields = dict(task="2d", goal_id=goal_id, positions=x[0].tolist(), ends_pos=p[0].tolist(), ends_quat=q[0].tolist(),
                  targets=[0, 3, 7], task_error=[[0.01, 0.0]] * 3)
    if transition:
        fields["transition"] = Transition(x_dot=[[0.002, -0.001]] * 8, r_dot=[0.01, 0.0, 0.05, 0.0, 0.01, 0.0])
    fields.update(kw)
    return JacobianRequest(**fields)


def wait_reply(bus, req, deadline_s=30.0):
    reply = wait_for(lambda: bus.query(keys.JACOBIAN, req, timeout_s=1.0), deadline_s, poll_s=0.1)
    if reply is None:
        raise TimeoutError("the estimator never answered")
    return reply


def start(router, model_path, state_file, *extra):
    return dlo_process("estimator", "--task", "2d", "--model", str(model_path), "--state-file", str(state_file),
                       "--hold-off-s", "0", "--connect", router, *extra,
                       stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


@pytest.mark.slow
def test_estimator_serves_learns_resets_logs_and_resumes(router, bus, model_file, tmp_path):
    path, model = model_file
    state_file = tmp_path / "state.npz"
    logged = {"request": [], "reply": []}
    got = threading.Condition()

    def keep(kind):
        def on(msg):
            with got:
                logged[kind].append(msg)
                got.notify_all()
        return on

    bus.subscribe(keys.JACOBIAN_REQUEST_LOG, keep("request"))
    bus.subscribe(keys.JACOBIAN_REPLY_LOG, keep("reply"))
    proc = start(router, path, state_file)
    try:
        first = wait_reply(bus, request(transition=False))
        assert isinstance(first, JacobianReply) and first.ok, first
        assert first.model_version == model.version and first.targets == [0, 3, 7]
        J = np.array(first.jacobian)
        assert J.shape == (6, 6)
        req = request(transition=False)
        theta = core.rbf_features(core.state_representation(np.array(req.positions), np.array(req.ends_pos),
                                                            np.array(req.ends_quat)), model.centres, model.widths)
        expected = core.target_jacobian(core.feature_jacobians(theta, model.weights, 2), [0, 3, 7])
        np.testing.assert_allclose(J, expected, atol=1e-5)

        learned = bus.query(keys.JACOBIAN, request())
        assert learned.ok and learned.updated and learned.update_count == 1
        assert not np.allclose(learned.jacobian, first.jacobian)
        still = bus.query(keys.JACOBIAN, request(online=False))
        assert still.ok and not still.updated and still.update_count == 1

        # malformed or mismatched requests get error replies, and the service carries on
        raw = list(bus.session.get(bus.key(keys.JACOBIAN), payload=b"{not json", timeout=2.0))
        bad = JacobianReply.model_validate_json(raw[0].ok.payload.to_bytes())
        assert not bad.ok and "malformed" in bad.error
        wrong_task = bus.query(keys.JACOBIAN, JacobianRequest(task="3d", positions=[[0.0, 0.0, 0.0]] * 8,
                                                               ends_pos=[[0.0, 0, 0], [1.0, 0, 0]],
                                                               ends_quat=[[0, 0, 0, 1.0]] * 2, targets=[0]))
        assert not wrong_task.ok and "task" in wrong_task.error
        too_few = bus.query(keys.JACOBIAN, request(positions=[[0.1, 0.2]] * 5, targets=[0], task_error=None, transition=None))
        assert not too_few.ok and "m = 8" in too_few.error
        coincident = bus.query(keys.JACOBIAN, request(ends_pos=[[0.0, 0, 0], [0.0, 0, 0]], transition=None))
        assert not coincident.ok and "coincide" in coincident.error
        assert bus.query(keys.JACOBIAN, request(transition=False)).ok

        with got:
            assert got.wait_for(lambda: len(logged["reply"]) >= 8 and len(logged["request"]) >= 6, 5.0), logged
        assert any(not r.ok for r in logged["reply"]) and logged["request"][1].transition is not None

        # restart: the adapted weights come back with the goal
        assert stop_process(proc) == 0, proc.stderr.read()
        assert state_file.exists()
        proc = start(router, path, state_file)
        resumed = wait_reply(bus, request(transition=False))
        assert resumed.ok and resumed.update_count == 1 and not resumed.reset
        np.testing.assert_allclose(resumed.jacobian, still.jacobian, atol=1e-9)

        fresh = bus.query(keys.JACOBIAN, request(goal_id="g2", transition=False))
        assert fresh.ok and fresh.reset and fresh.update_count == 0
        np.testing.assert_allclose(fresh.jacobian, first.jacobian, atol=1e-9)
    finally:
        stop_process(proc)


def test_invalid_query_payload_is_refused_in_process(model_file):
    from services.estimator.adaptive import AdaptiveJacobian
    from services.estimator.jacobian_server import JacobianServer

    _, model = model_file
    server = JacobianServer(AdaptiveJacobian(model))
    reply = server.handle(Invalid("k", "JacobianRequest: positions: field required", b""))
    assert not reply.ok and "positions" in reply.error
    nan_state = request(ends_pos=[[0.0, 0, 0], [0.0, 0, 0]], positions=[[0.0, 0.0]] * 8, transition=None)
    assert not server.handle(nan_state).ok
    assert server.handle(request()).ok and server.refused == 2
