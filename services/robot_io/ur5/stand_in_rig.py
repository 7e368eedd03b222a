"""The stand-in rig: where each `dlo ur-sim` arm stands on the twin's table, so that the arms hold the ends of
the twin's object at its straight start. One arm per driven end (real2d: one, 2d and 3d: two), each on its
own loopback address; `dlo robot-io --backend ur5 --ur-sim` reads it here, `dlo ur-sim --task --arm` through
services/ur_sim/rig.py (the stand-in's own side of it)."""

from __future__ import annotations

import numpy as np

from schemas.tasks import task_spec
from services.core.rig_limits import RigLimits, twin_rig
from services.robot_io.twin import TwinConfig, TwinRobot
from services.robot_io.twin.catalogue import DLOParams
from services.robot_io.ur5.config import ArmFrame, FixedEnd, TableFile
from services.robot_io.ur5.frames import invert_transform, matrix_to_pose, moving_ends

STAND_IN_HOSTS = ("127.0.0.2", "127.0.0.3")
TCP_FROM_END_ROTVEC = (np.pi, 0.0, 0.0)  # the UR5 backend's default: the TCP points down at a level end
# each end's start position in its arm's base frame: in front of the base, where the UR5e's home pose has its TCP
END_IN_BASE_XY_M = (-0.45, -0.133)
PEDESTAL_3D_M = 0.6  # the arms of the spatial task stand this high over the table; the planar ones on it


def twin_config(task: str, dlo: DLOParams | None = None, features: int | None = None) -> TwinConfig:
    fields = {"task": task, **({"dlo": dlo} if dlo is not None else {}), **({"features": features} if features else {})}
    return TwinConfig(**fields)


def start_pose(twin: TwinConfig) -> tuple[np.ndarray, np.ndarray]:
    return TwinRobot(twin).start_pose()


def base_pose_in_table(task: str, arm: int, end_pos: np.ndarray) -> np.ndarray:
    """T_table_base (4×4): arm 0 stands beyond end 0 facing +x, arm 1 beyond end 1 facing -x."""
    yaw = np.pi if arm == 0 else 0.0
    rot = np.array([[np.cos(yaw), -np.sin(yaw), 0.0], [np.sin(yaw), np.cos(yaw), 0.0], [0.0, 0.0, 1.0]])
    base_z = PEDESTAL_3D_M if task_spec(task).l == 3 else 0.0
    offset = rot @ np.array([*END_IN_BASE_XY_M, 0.0])
    transform = np.eye(4)
    transform[:3, :3] = rot
    transform[:3, 3] = [end_pos[0] - offset[0], end_pos[1] - offset[1], base_z]
    return transform


def table_file(task: str, twin: TwinConfig) -> TableFile:
    """What `dlo robot table-frame` would have recorded on this rig."""
    pos, quat = start_pose(twin)
    driven = moving_ends(task_spec(task))
    arms = [ArmFrame(base_from_table=matrix_to_pose(invert_transform(base_pose_in_table(task, i, pos[end]))).tolist())
            for i, end in enumerate(driven)]
    fixed = [FixedEnd(end=e, pos_m=pos[e].tolist(), quat_xyzw=quat[e].tolist()) for e in range(2) if e not in driven]
    return TableFile(arms=arms, fixed_ends=fixed)


def rig_limits(task: str) -> RigLimits:
    """The stand-in rig bounds motion as the twin's rig does (its box and speeds), with a real arm's accelerations."""
    return twin_rig(task)


def home_pose(task: str, twin: TwinConfig) -> tuple[np.ndarray, np.ndarray]:
    """The straight start with the ends 1 % inside the rig's largest separation, a clamped end where it is."""
    pos, quat = start_pose(twin)
    lo, hi = rig_limits(task).separation_m(twin.dlo.length_m)
    scale = min(1.0, 0.99 * hi / float(np.linalg.norm(pos[1] - pos[0])))
    driven = moving_ends(task_spec(task))
    anchor = pos.mean(axis=0) if len(driven) == 2 else pos[1 - driven[0]]
    return anchor + scale * (pos - anchor), quat


def backend_fields(task: str, hosts: list[str], twin: TwinConfig) -> dict:
    """UR5Config fields for the UR5 backend on the stand-ins at `hosts` (one per driven end, in end order)."""
    home_pos, home_quat = home_pose(task, twin)
    return {"hosts": hosts, "table": table_file(task, twin), "twin_object": True, "twin": twin,
            "limits": rig_limits(task), "object_length_m": twin.dlo.length_m,
            "home_ends_pos_m": home_pos.tolist(), "home_ends_quat_xyzw": home_quat.tolist(),
            "tcp_from_end_rotvec": list(TCP_FROM_END_ROTVEC)}
