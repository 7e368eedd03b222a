"""`dlo robot home` and `dlo robot reset` over a real router: the twin goes home at bounded speed and
resets at once; a real rig (the UR5 backend in its dry run) refuses the reset and, without a home pose
in its config, the home."""

from __future__ import annotations

import subprocess

import numpy as np
import pytest

from conftest import dlo_process, stop_process, wait_until
from conftest import dlo as shared_dlo
from schemas import keys
from schemas.messages import RobotResponse, VelocityCommand
from services.bus.inbox import Inbox
from services.robot_io.twin import TwinConfig, TwinRobot
from services.robot_io.ur5.config import ArmFrame, TableFile
from test_robot_io_service import Recorder, robot_io


def dlo(*args: str, router: str) -> subprocess.CompletedProcess:
    """The shared `dlo` with `--connect ROUTER` appended after the command's own arguments."""
    return shared_dlo(*args, "--connect", router)


def test_home_drives_the_twin_home_at_bounded_speed_and_reset_straightens_it(router, bus):
    rec = Recorder(bus)
    answers = Inbox()
    bus.subscribe(keys.ROBOT_RESPONSE, answers.add)
    home_pos, home_quat = TwinRobot(TwinConfig(task="2d")).home_pose()
    with robot_io(router, "--clock", "sim"):
        assert wait_until(lambda: rec.states, timeout_s=20)
        start = rec.states[-1]
        pub = bus.publisher(keys.ROBOT_COMMAND)
        assert pub.wait_matched(10)
        for k in range(1, 11):  # bend it: both ends in, end 0 turning
            pub.put(VelocityCommand(task="2d", seq=k, r_dot=[0.05, 0.02, 0.3, -0.05, 0.0, 0.0]))
            assert wait_until(lambda: rec.with_command(k), timeout_s=5)
        bent = rec.with_command(10)[0]
        assert np.linalg.norm(np.subtract(bent.ends_pos, home_pos)) > 0.03

        homed = dlo("robot", "home", "--operator", "test", router=router)
        assert homed.returncode == 0, homed.stderr
        assert "home reached" in homed.stdout
        with rec.lock:
            after = [s for s in rec.states if s.step > bent.step]
        np.testing.assert_allclose(after[-1].ends_pos, home_pos, atol=0.002)
        np.testing.assert_allclose(np.abs(after[-1].ends_quat), np.abs(home_quat), atol=0.01)
        assert len(after) > 5 and all(s.command_seq is None for s in after)  # robot_io's own steps
        for a, b in zip(after, after[1:]):  # bounded speed: 0.05 m/s per axis, 0.1 s steps
            assert np.abs(np.subtract(b.ends_pos, a.ends_pos)).max() <= 0.005 + 1e-9

        reset = dlo("robot", "reset", router=router)
        assert reset.returncode == 0, reset.stderr
        assert wait_until(lambda: rec.states[-1].ends_pos == start.ends_pos, timeout_s=5)
        features = rec.features[-1].positions
        assert np.abs(np.array(features)[:, 1]).max() < 1e-3  # straight again
    done = [r for r in answers.items if r.done]
    assert [r.operation for r in done] == ["home", "reset"] and all(r.accepted for r in answers.items)


def test_a_real_rig_refuses_reset_and_a_home_it_does_not_have(router, bus, tmp_path):
    table = tmp_path / "table.json"
    TableFile(arms=[ArmFrame()]).save(table)
    answers = Inbox()
    bus.subscribe(keys.ROBOT_RESPONSE, answers.add)
    state = bus.latest(keys.ROBOT_STATE)
    proc = dlo_process("robot-io", "--backend", "ur5", "--task", "real2d", "--dry-run", "--table-frame", str(table),
                       "--connect", router, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        assert wait_until(lambda: state.value is not None, 30)
        before = state.value.ends_pos
        reset = dlo("robot", "reset", router=router)
        assert reset.returncode == 2 and "software cannot reset" in reset.stderr, reset.stderr
        home = dlo("robot", "home", router=router)
        assert home.returncode == 2 and "no home pose in the UR5 config" in home.stderr, home.stderr
        assert state.value.ends_pos == before
    finally:
        assert stop_process(proc) == 0
    refused: list[RobotResponse] = answers.items
    assert [(r.operation, r.accepted) for r in refused] == [("reset", False), ("home", False)]


def test_no_robot_io_is_a_sentence_and_exit_1(router):
    out = dlo("robot", "reset", "--timeout-s", "1", router=router)
    assert out.returncode == 1 and "no robot_io listens on dlo/sim/robot/reset" in out.stderr


@pytest.mark.parametrize("payload", [b"{", b'{"kind": "dlo.RobotRequest/v1", "request_id": ""}'])
def test_a_bad_request_is_answered_and_moves_nothing(router, bus, payload):
    rec = Recorder(bus)
    answers = Inbox()
    bus.subscribe(keys.ROBOT_RESPONSE, answers.add)
    with robot_io(router, "--clock", "sim"):
        assert wait_until(lambda: rec.states, timeout_s=20)
        pub = bus.publisher(keys.ROBOT_RESET)
        assert pub.wait_matched(10)
        bus.session.put(keys.ROBOT_RESET.on(bus.rig), payload)
        answer = answers.wait(lambda r: True, 5)
    assert answer is not None and not answer.accepted and "not a RobotRequest" in answer.reason
    assert all(s.step == 0 for s in rec.states)
