"""The operator commands as a person runs them: `dlo goal send|wait|cancel`, `dlo status`, exit codes."""

from __future__ import annotations

import json
import re
import subprocess

import numpy as np
import pytest

from conftest import dlo as shared_dlo
from services.controller.cli import new_goal_id
from test_controller_service import controller_thread, make_plant


def dlo(*args, endpoint, timeout=60) -> subprocess.CompletedProcess:
    """The shared `dlo` with DLO_CONNECT=`endpoint` (required here) and a 60 s timeout by default, not 120."""
    return shared_dlo(*args, endpoint=endpoint, timeout=timeout)


@pytest.mark.slow
def test_send_wait_status_and_their_exit_codes(router, bus_config, bus):
    nobody = dlo("goal", "send", "--positions", "[[0, 0]]", "--targets", "[0]", "--timeout-s", "1", endpoint=router)
    assert nobody.returncode == 1 and "no controller" in nobody.stderr

    plant, rng = make_plant(bus, "sim")
    goal = (plant.x + plant.J @ rng.normal(scale=0.1, size=6)).reshape(8, 2)
    with controller_thread(bus_config, clock="sim", law={"alpha": 1.0}):
        plant.start()
        never = dlo("goal", "wait", "--timeout-s", "5", endpoint=router)
        assert never.returncode == 1 and "no goal has run" in never.stderr

        bad = dlo("goal", "send", "--raw", '{"goal_id": "raw", "positions": [[1e9, 0]], "targets": [0]}', endpoint=router)
        assert bad.returncode == 2 and "goal 'raw' rejected" in bad.stderr and "outside the workspace" in bad.stderr

        sent = dlo("goal", "send", "--positions", json.dumps(goal.tolist()), "--tolerance-m", "0.02", "--goal-id", "ok",
                   endpoint=router)
        assert sent.returncode == 0 and "goal 'ok' accepted" in sent.stdout, sent.stdout + sent.stderr
        waited = dlo("goal", "wait", "--quiet", endpoint=router)
        assert waited.returncode == 0, waited.stdout + waited.stderr
        assert "goal 'ok' succeeded: final task error" in waited.stdout and "task time" in waited.stdout

        # the goal ended before these commands started: the status still knows its outcome
        again = dlo("goal", "wait", "--goal-id", "ok", "--quiet", endpoint=router)
        assert again.returncode == 0 and "succeeded" in again.stdout
        status = dlo("status", "--once", endpoint=router)
        assert status.returncode == 0 and status.stdout.startswith("succeeded") and "ok" in status.stdout
        raw = dlo("status", "--once", "--json", endpoint=router)
        assert json.loads(raw.stdout)["last_outcome"]["goal_id"] == "ok"
        unknown = dlo("goal", "wait", "--goal-id", "other", "--timeout-s", "5", endpoint=router)
        assert unknown.returncode == 1 and "not the controller's" in unknown.stderr

        far = (plant.x.reshape(8, 2) + np.array([0.0, 0.3])).tolist()
        slow = dlo("goal", "send", "--positions", json.dumps(far), "--goal-id", "far", "--time-budget-s", "3600",
                   endpoint=router)
        assert slow.returncode == 0
        cancel = dlo("goal", "cancel", endpoint=router)
        assert cancel.returncode == 0
        cancelled = dlo("goal", "wait", "--goal-id", "far", "--quiet", "--timeout-s", "10", endpoint=router)
        assert cancelled.returncode == 1 and "cancelled by the operator" in cancelled.stdout
    plant.close()


def test_generated_goal_ids_are_fresh_and_name_the_goal_of_a_file():
    assert re.fullmatch(r"goal-3-[0-9a-f]{4}", new_goal_id(3)) and re.fullmatch(r"goal-[0-9a-f]{8}", new_goal_id())
    assert len({new_goal_id(3) for _ in range(20)}) > 1
