"""One valid example of every message, for tests, demos and a first look at a recording.

    example(FeaturePositions, 3)     # the 4th example: counters and values vary with i
    example(ROBOT_STATE.message)     # what a key carries

The examples use the 2d task (n = 6, l = 2) with m = 8 features.
"""

from __future__ import annotations

import base64
import math
import struct
import zlib
from typing import Callable

from schemas import messages as m
from schemas.keys import Key
from schemas.tasks import DEFAULT_FEATURES, task_spec

TASK = "2d"
_SPEC = task_spec(TASK)


def _positions(i: int, count: int = DEFAULT_FEATURES) -> list[list[float]]:
    """A gently bent cable on the table, moving a little with i (m)."""
    return [[0.05 * k, 0.01 * math.sin(0.3 * k + 0.1 * i)] for k in range(count)]


def _ends(i: int) -> tuple[list[list[float]], list[list[float]]]:
    pos = [[-0.05, 0.001 * i, 0.0], [0.40, -0.001 * i, 0.0]]
    quat = [[0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 1.0]]
    return pos, quat


def _r_dot(i: int) -> list[float]:
    return [0.001 * ((i + k) % 5) for k in range(_SPEC.n)]


def tiny_png(width: int = 2, height: int = 2) -> bytes:
    """A grey RGB PNG image, built without an image library."""
    def chunk(tag: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data))

    rows = b"".join(b"\x00" + b"\x80" * (3 * width) for _ in range(height))
    header = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(rows)) + chunk(b"IEND", b"")


def _transition(i: int) -> m.Transition:
    return m.Transition(x_dot=[[0.001 * i, 0.0] for _ in range(DEFAULT_FEATURES)], r_dot=_r_dot(i))


_TARGETS = [1, 4, 6]

_FACTORIES: dict[type[m.Message], Callable[[int], m.Message]] = {
    m.FeaturePositions: lambda i: m.FeaturePositions(source="twin", seq=i, step=i, sim_time_s=0.1 * i, positions=_positions(i)),
    m.EndEffectorState: lambda i: m.EndEffectorState(
        task=TASK, seq=i, step=i, sim_time_s=0.1 * i, ends_pos=_ends(i)[0], ends_quat=_ends(i)[1],
        r_dot_applied=_r_dot(i), command_seq=i),
    m.VelocityCommand: lambda i: m.VelocityCommand(task=TASK, seq=i, goal_id="example", r_dot=_r_dot(i)),
    m.GoalShape: lambda i: m.GoalShape(goal_id=f"example-{i}", positions=_positions(i + 10)),
    m.GoalCancel: lambda i: m.GoalCancel(goal_id=f"example-{i}"),
    m.GoalResponse: lambda i: m.GoalResponse(goal_id=f"example-{i}", accepted=i % 2 == 0,
                                             reason="" if i % 2 == 0 else "example rejection"),
    m.GoalOutcome: lambda i: m.GoalOutcome(goal_id=f"example-{i}", success=True, final_error_m=0.01,
                                           task_time_s=2.0 + i, elapsed_s=3.0 + i),
    m.Transition: _transition,
    m.JacobianRequest: lambda i: m.JacobianRequest(
        task=TASK, goal_id="example", positions=_positions(i), ends_pos=_ends(i)[0], ends_quat=_ends(i)[1],
        targets=_TARGETS, task_error=[[0.01, -0.01]] * len(_TARGETS), transition=_transition(i)),
    m.JacobianReply: lambda i: m.JacobianReply(
        targets=_TARGETS, model_version="example", update_count=i,
        jacobian=[[0.1 * ((r + c + i) % 3) for c in range(_SPEC.n)] for r in range(len(_TARGETS) * _SPEC.l)]),
    m.JacobianContext: lambda i: m.JacobianContext(
        seq=i, task=TASK, goal_id="example", targets=_TARGETS, desired=_positions(i + 10)[:len(_TARGETS)],
        prev=m.TickSample(positions=_positions(i), ends_pos=_ends(i)[0], ends_quat=_ends(i)[1], r_dot_applied=_r_dot(i),
                          time_s=0.1 * i, step=i, state_step=i),
        next_tick=i + 1, after_state_seq=i),
    m.JacobianPush: lambda i: m.JacobianPush(seq=i, context_seq=i, state_seq=i + 1, features_seq=i + 1,
                                             request=_FACTORIES[m.JacobianRequest](i + 1),
                                             reply=_FACTORIES[m.JacobianReply](i + 1)),
    m.ControllerStatus: lambda i: m.ControllerStatus(phase="running", goal_id="example", task_error_m=0.1 / (i + 1),
                                                     elapsed_s=0.1 * i, tick=i, tick_period_s=0.1),
    m.CameraFrame: lambda i: m.CameraFrame(
        seq=i, width=2, height=2, encoding="png", data_b64=base64.b64encode(tiny_png()).decode(),
        intrinsics=[[500.0, 0.0, 1.0], [0.0, 500.0, 1.0], [0.0, 0.0, 1.0]],
        world_from_camera=[[1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 0.0], [0.0, 0.0, -1.0, 1.0], [0.0, 0.0, 0.0, 1.0]]),
    m.ServiceHealth: lambda i: m.ServiceHealth(service="examples", state="running", detail=f"example {i}"),
    m.RobotFault: lambda i: m.RobotFault(backend="ur5", fault="" if i % 2 else "192.168.1.10: protective stop"),
    m.ClearFault: lambda i: m.ClearFault(operator=f"example-{i}"),
    m.UnlockProtectiveStop: lambda i: m.UnlockProtectiveStop(operator=f"example-{i}"),
    m.RobotRequest: lambda i: m.RobotRequest(request_id=f"home-{i}", operator=f"example-{i}"),
    m.RobotResponse: lambda i: m.RobotResponse(request_id=f"home-{i}", operation="home", accepted=True, done=i % 2 == 1,
                                               reason="home reached after 3.2 s" if i % 2 else "driving the ends home"),
    m.InvalidMessage: lambda i: m.InvalidMessage(key="dlo/sim/robot/command", error="example: not JSON",
                                                 payload_b64=base64.b64encode(b"\x00garbage").decode()),
    m.RecordingGap: lambda i: m.RecordingGap(key="dlo/sim/robot/state", source="EntityGlobalId { zid: 1, eid: 6 }",
                                             first_sn=10 * i, last_sn=10 * i + 4, count=5),
}


def example(model: type[m.Message], i: int = 0) -> m.Message:
    """The i-th example of `model` (valid; counters and values vary with i)."""
    try:
        return _FACTORIES[model](i)
    except KeyError:
        raise KeyError(f"no example for {model.__name__}: add one to schemas/examples.py") from None


def concrete_suffix(key: Key) -> str:
    """The key's suffix with a wildcard filled in (health/* -> health/examples)."""
    return key.suffix.replace("*", "examples")
