"""`dlo robot-io --backend ur5` as a process over a real router: dry run (shadow mode) and the exit paths."""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from conftest import ROOT, dlo_process, stop_process, wait_until
from schemas.keys import FEATURES_TWIN, ROBOT_COMMAND, ROBOT_STATE
from schemas.messages import VelocityCommand
from services.robot_io.ur5.config import ArmFrame, FixedEnd, TableFile

TURNED = [0.5, -0.2, 0.1, 0.0, 0.0, np.pi / 2]  # table x = base y, table y = base -x
SPEEDL = re.compile(r"dry-run arm0 speedL\(xd=\[([^\]]*)\], acceleration=([\d.]+)")


def drive(bus, r_dot, count: int, task: str = "real2d", period_s: float = 0.1) -> None:
    """Stream commands like the controller does: one every control period."""
    pub = bus.publisher(ROBOT_COMMAND)
    assert pub.wait_matched(10), "robot_io never subscribed to commands"  # else the first commands are lost
    for seq in range(count):
        pub.put(VelocityCommand(task=task, seq=seq, r_dot=list(r_dot)))
        time.sleep(period_s)


def test_dry_run_logs_speedl_and_the_twin_moves(router, bus, tmp_path):
    table = tmp_path / "table.json"
    TableFile(arms=[ArmFrame(base_from_table=TURNED)]).save(table)
    log = tmp_path / "robot_io.log"
    state = bus.latest(ROBOT_STATE)
    features = bus.latest(FEATURES_TWIN)
    with log.open("w") as out:
        proc = dlo_process("robot-io", "--backend", "ur5", "--task", "real2d", "--dry-run", "--table-frame", str(table),
                           "--connect", router, stdout=out, stderr=subprocess.STDOUT)
    try:
        assert wait_until(lambda: state.value is not None and features.value is not None, 30), log.read_text()
        start_end, start_features = np.array(state.value.ends_pos[0]), np.array(features.value.positions)
        r_dot = [0.03, 0.01, 0.1]  # toward the clamp faster than an over-stretched start is brought in
        drive(bus, r_dot, 12)
        assert wait_until(lambda: state.value.r_dot_applied == pytest.approx(r_dot), 5)
        moved = np.array(state.value.ends_pos[0]) - start_end
        assert moved[0] > 0.015 and moved[1] > 0.005  # about 1.2 s at 3 and 1 cm/s
        assert np.max(np.abs(np.array(features.value.positions) - start_features)) > 0.005
    finally:
        code = stop_process(proc)
    text = log.read_text()
    assert code == 0, text
    calls = [(np.array([float(v) for v in m.group(1).split(",")]), float(m.group(2))) for m in SPEEDL.finditer(text)]
    assert len(calls) >= 8, text
    for xd, acc in calls:  # the table twist in the base frame of the turned table
        np.testing.assert_allclose(xd, [-0.01, 0.03, 0, 0, 0, 0.1], atol=1e-4)
        assert acc == 0.5
    tail = text[text.rindex("speedL("):]
    assert tail.index("speedStop(") < tail.index("stopScript()")  # and on the way out


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_a_signal_stops_then_stops_the_script(router, bus, tmp_path, sig):
    table = tmp_path / "table.json"
    TableFile(arms=[ArmFrame()], fixed_ends=[FixedEnd(end=1, pos_m=[0.3, 0.0, 0.0])]).save(table)
    calls = tmp_path / "calls.json"
    state = bus.latest(ROBOT_STATE)
    proc = subprocess.Popen([sys.executable, str(ROOT / "tests" / "ur5_fake.py"), str(calls), "ur-signal",
                             "robot-io", "--backend", "ur5", "--task", "real2d", "--host", "ur-signal",
                             "--table-frame", str(table), "--connect", router, "--insecure"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert wait_until(lambda: state.value is not None, 30)
        drive(bus, [0.01, 0.0, 0.0], 5)
        assert wait_until(lambda: state.value.r_dot_applied[0] == pytest.approx(0.01), 5)
        proc.send_signal(sig)
        out, _ = proc.communicate(timeout=15)
    finally:
        stop_process(proc)
    assert proc.returncode == 0, out
    names = json.loads(calls.read_text())["ur-signal"]
    assert "speedL" in names and names[-3:] == ["speedStop", "stopScript", "disconnect"], names[-8:]


def test_no_robot_reachable_exits_non_zero_within_seconds(router, tmp_path):
    table = tmp_path / "table.json"
    TableFile(arms=[ArmFrame()], fixed_ends=[FixedEnd(end=1, pos_m=[0.3, 0.0, 0.0])]).save(table)
    t0 = time.monotonic()
    proc = dlo_process("robot-io", "--backend", "ur5", "--task", "real2d", "--host", "127.0.0.1",
                       "--table-frame", str(table), "--connect", router, "--insecure", stdout=subprocess.PIPE,
                       stderr=subprocess.PIPE, text=True)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 1 and time.monotonic() - t0 < 10, err
    assert "UR arm at 127.0.0.1 is not reachable" in err and "Traceback" not in err


@pytest.mark.parametrize("args,why", [
    (["--host", "10.0.0.1"], "give --table-frame"),
    (["--dry-run", "--clock", "sim", "--host", "a", "--host", "b"], "drives 1 end(s): give 1 --host"),
    (["--table-frame", "TABLE", "--clock", "sim"], "a real arm runs on wall time"),
    (["--table-frame", "TABLE", "--host", "10.0.0.1"], "refusing to drive real arms from a bus that does not authenticate"),
])
def test_setup_mistakes_are_explained(router, tmp_path, args, why):
    table = tmp_path / "table.json"
    TableFile().save(table)
    args = [str(table) if a == "TABLE" else a for a in args]
    proc = dlo_process("robot-io", "--backend", "ur5", "--task", "real2d", "--connect", router, *args,
                       stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode != 0 and why in err and "Traceback" not in err, err
