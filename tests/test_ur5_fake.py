"""The fakes cannot drift from the installed ur-rtde, and the real library fails fast with no robot.

ur-rtde is a pybind11 module: `inspect.signature` does not see its methods, but each docstring starts
with the full signature, `name(self: Cls, arg: type = default, ...) -> ret`, which is parsed here.
"""

from __future__ import annotations

import ast
import inspect
import re
import time
from pathlib import Path

import dashboard_client
import numpy as np
import pytest
import rtde_control
import rtde_receive

import ur5_fake
from schemas.tasks import task_spec
from services.robot_io.ur5 import shadow
from services.robot_io.ur5.backend import UR5Robot
from services.robot_io.ur5.config import ArmFrame, FixedEnd, TableFile, UR5Config
from services.robot_io.ur5.driver import RobotUnreachable, RtdeDriver

REAL_CONTROL = rtde_control.RTDEControlInterface
REAL_RECEIVE = rtde_receive.RTDEReceiveInterface
REAL_DASHBOARD = dashboard_client.DashboardClient
PAIRS = [  # (fake, real, compare the constructor too)
    (ur5_fake.FakeControl, REAL_CONTROL, True),
    (ur5_fake.FakeReceive, REAL_RECEIVE, True),
    (ur5_fake.FakeDashboard, REAL_DASHBOARD, True),
    (shadow.ShadowControl, REAL_CONTROL, False),
    (shadow.ShadowReceive, REAL_RECEIVE, False),
]
UR5_SOURCES = [Path(__file__).resolve().parents[1] / "services/robot_io/ur5" / f for f in ("backend.py", "driver.py")]


def _split_top_level(text: str) -> list[str]:
    parts, depth, cur = [], 0, ""
    for ch in text:
        depth += ch in "[(<"
        depth -= ch in "])>"
        if ch == "," and depth == 0:
            parts.append(cur.strip())
            cur = ""
        else:
            cur += ch
    return [p for p in [*parts, cur.strip()] if p]


def _default(text: str):
    enum = re.fullmatch(r"<[\w.]+: (-?\d+)>", text)  # pybind11 enums print as <Flags.FLAG_X: 1>
    return int(enum.group(1)) if enum else ast.literal_eval(text)


def real_signatures(cls, name: str) -> list[tuple[list[tuple[str, str, object]], str]]:
    """Every overload of `cls.name` as ([(param, annotation, default or EMPTY)], return annotation)."""
    doc = getattr(cls, name).__doc__ or ""
    out = []
    for m in re.finditer(rf"^(?:\d+\. )?{name}\((.*)\) -> (.+)$", doc, re.M):
        params = []
        for p in _split_top_level(m.group(1))[1:]:  # drop self
            head, _, default = p.partition(" = ")
            pname, _, ann = head.partition(": ")
            params.append((pname, ann, _default(default) if default else inspect.Parameter.empty))
        out.append((params, m.group(2).strip()))
    assert out, f"no signature in the docstring of {cls.__name__}.{name}"
    return out


def fake_signature(func) -> tuple[list[tuple[str, str, object]], str]:
    sig = inspect.signature(func)
    params = [(p.name, p.annotation, p.default) for p in list(sig.parameters.values())[1:]]
    return params, sig.return_annotation


def same(fake, real) -> bool:
    (fp, fret), (rp, rret) = fake, real
    if fret != rret or len(fp) != len(rp):
        return False
    for (fname, fann, fdef), (rname, rann, rdef) in zip(fp, rp):
        positional_only = re.fullmatch(r"arg\d+", rname) is not None  # pybind11 names unnamed arguments argN
        if (fname != rname and not positional_only) or fann != rann or fdef != rdef:
            return False
    return True


def public_methods(cls) -> list[str]:
    return [n for n, v in vars(cls).items() if callable(v) and not n.startswith("_")]


@pytest.mark.parametrize("fake,real,with_init", PAIRS, ids=lambda x: getattr(x, "__name__", ""))
def test_fake_methods_match_the_library(fake, real, with_init):
    names = public_methods(fake) + (["__init__"] if with_init else [])
    for name in names:
        assert hasattr(real, name), f"{real.__name__} has no {name}: the fake invents it"
        ours = fake_signature(getattr(fake, name))
        theirs = real_signatures(real, name)
        assert any(same(ours, t) for t in theirs), f"{fake.__name__}.{name}{ours} differs from ur-rtde: {theirs}"


def test_the_backend_calls_only_what_the_fakes_have():
    used = {"control": set(), "receive": set(), "dashboard": set()}
    for path in UR5_SOURCES:
        text = path.read_text()
        for iface in used:
            used[iface] |= set(re.findall(rf"\b{iface}\.([A-Za-z]\w*)\b", text))
        used["control"] |= set(re.findall(r"iface\.(\w+)\(", text))
        used["receive"] |= set(re.findall(r"iface\.(\w+)\(", text))
    used["control"] -= {"host"}
    assert {"speedL", "speedStop", "stopScript", "setWatchdog", "kickWatchdog", "isPoseWithinSafetyLimits"} <= used["control"]
    for iface, fakes in (("control", [ur5_fake.FakeControl, shadow.ShadowControl]),
                         ("receive", [ur5_fake.FakeReceive, shadow.ShadowReceive]),
                         ("dashboard", [ur5_fake.FakeDashboard])):
        for fake in fakes:
            missing = used[iface] - set(public_methods(fake))
            assert not missing, f"the backend calls {sorted(missing)} on {iface}, which {fake.__name__} lacks"


def _real2d_config(host: str) -> UR5Config:
    return UR5Config(hosts=[host], table=TableFile(arms=[ArmFrame()], fixed_ends=[FixedEnd(end=1, pos_m=[0, 0, 0])]))


@pytest.mark.parametrize("precheck", [True, False], ids=["tcp-precheck", "library-only"])
def test_real_library_with_no_robot_fails_fast_with_a_reason(precheck):
    robot = UR5Robot(_real2d_config("127.0.0.1"), task_spec("real2d"), driver=RtdeDriver(precheck_tcp=precheck))
    t0 = time.monotonic()
    with pytest.raises(RobotUnreachable) as err:
        robot.connect()
    assert time.monotonic() - t0 < 3.0
    assert "127.0.0.1" in str(err.value) and "Remote Control" in str(err.value)
    assert not robot.is_connected
    np.testing.assert_array_equal(robot.send_action(np.array([0.01, 0, 0])).r_dot, 0.0)
