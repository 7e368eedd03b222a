"""The stand-in's side of the stand-in rig (services/robot_io/ur5/stand_in_rig.py): each arm's controller
config, with the table as a safety plane, and its start TCP pose."""

from __future__ import annotations

import numpy as np

from schemas.tasks import task_spec
from services.robot_io.twin import TwinConfig
from services.robot_io.ur5.frames import end_pose_to_tcp_pose, invert_transform, matrix_to_pose, moving_ends
from services.robot_io.ur5.stand_in_rig import TCP_FROM_END_ROTVEC, base_pose_in_table, start_pose
from services.ur_sim.config import SafetyPlane, UrSimConfig


def stand_in(task: str, arm: int, twin: TwinConfig) -> tuple[UrSimConfig, np.ndarray]:
    """Arm `arm`'s controller config (the table as a safety plane) and its start TCP pose (base frame)."""
    driven = moving_ends(task_spec(task))
    if not 0 <= arm < len(driven):
        raise ValueError(f"task {task} has {len(driven)} arm(s) (--arm 0{' or 1' if len(driven) > 1 else ''})")
    pos, quat = start_pose(twin)
    end = driven[arm]
    base = base_pose_in_table(task, arm, pos[end])
    tcp = end_pose_to_tcp_pose(pos[end], quat[end], matrix_to_pose(invert_transform(base)), TCP_FROM_END_ROTVEC)
    table = SafetyPlane(name="table", normal=[0.0, 0.0, 1.0], offset_m=float(-base[2, 3]))
    return UrSimConfig(safety_planes=[table]), tcp
