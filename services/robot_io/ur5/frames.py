"""Frames of the real rig, as pure functions: rotation vectors, the table frame and the twist mapping.

Conventions
- A UR pose is [x, y, z, rx, ry, rz]: position in m and a rotation vector (axis × angle, rad), in the
  robot's base frame. `speedL` takes the TCP twist [vx, vy, vz, wx, wy, wz] in the base frame too (m/s,
  rad/s): the linear velocity of the TCP point and the angular velocity about it.
- The table frame is the world frame of the task (schemas.tasks): x, y in the table plane, z up.
  `base_from_table` is the table frame's pose in the base frame, T_base_table.
- A grasped end's frame (services/core/kinematics.py: x along the object's tangent) is the TCP's,
  turned by `tcp_from_end` (R_tcp_end): with the default (π about x) a TCP pointing straight down onto
  the table, tool x along the object, gives an end frame with x along the object and z up.
- Quaternions are x, y, z, w. ṙ ↔ per-end twists: services/core/kinematics.py (end_twists, task_vector).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from schemas.tasks import TaskSpec
from services.core.kinematics import integrate_pose, quat_from_rotvec, rotvec_from_quat

_SMALL_ANGLE_RAD = 1e-9


def skew(v: Sequence[float]) -> np.ndarray:
    x, y, z = v
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def rotvec_to_matrix(rotvec: Sequence[float]) -> np.ndarray:
    """Rodrigues: rotation vector (rad) → 3×3 rotation matrix."""
    r = np.asarray(rotvec, dtype=float)
    angle = float(np.linalg.norm(r))
    if angle < _SMALL_ANGLE_RAD:
        return np.eye(3) + skew(r)
    k = skew(r / angle)
    return np.eye(3) + np.sin(angle) * k + (1.0 - np.cos(angle)) * (k @ k)


def matrix_to_rotvec(rotation: np.ndarray) -> np.ndarray:
    """3×3 rotation matrix → rotation vector (rad), angle in [0, π]; exact near π as well."""
    return rotvec_from_quat(matrix_to_quat(rotation))


def matrix_to_quat(rotation: np.ndarray) -> np.ndarray:
    """3×3 rotation matrix → unit quaternion x y z w with w ≥ 0 (Shepperd's method)."""
    m = np.asarray(rotation, dtype=float)
    trace = np.trace(m)
    diag = np.diag(m)
    if trace >= diag.max():
        w = np.sqrt(max(1.0 + trace, 0.0)) / 2.0
        q = np.array([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1], 4.0 * w * w]) / (4.0 * w)
    else:
        i = int(np.argmax(diag))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = np.sqrt(max(1.0 + m[i, i] - m[j, j] - m[k, k], 0.0)) * 2.0
        q = np.empty(4)
        q[i] = s / 4.0
        q[j] = (m[j, i] + m[i, j]) / s
        q[k] = (m[k, i] + m[i, k]) / s
        q[3] = (m[k, j] - m[j, k]) / s
    q /= np.linalg.norm(q)
    return q if q[3] >= 0 else -q


def quat_to_matrix(quat_xyzw: Sequence[float]) -> np.ndarray:
    x, y, z, w = np.asarray(quat_xyzw, dtype=float) / np.linalg.norm(quat_xyzw)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def pose_to_matrix(pose: Sequence[float]) -> np.ndarray:
    """UR pose [x, y, z, rx, ry, rz] → 4×4 homogeneous transform."""
    p = np.asarray(pose, dtype=float)
    if p.shape != (6,):
        raise ValueError(f"a pose has 6 numbers (x y z rx ry rz), got shape {p.shape}")
    t = np.eye(4)
    t[:3, :3] = rotvec_to_matrix(p[3:])
    t[:3, 3] = p[:3]
    return t


def matrix_to_pose(transform: np.ndarray) -> np.ndarray:
    return np.concatenate([transform[:3, 3], matrix_to_rotvec(transform[:3, :3])])


def invert_transform(transform: np.ndarray) -> np.ndarray:
    r, p = transform[:3, :3], transform[:3, 3]
    inv = np.eye(4)
    inv[:3, :3] = r.T
    inv[:3, 3] = -r.T @ p
    return inv


def table_frame_from_points(origin: Sequence[float], on_x_axis: Sequence[float], in_xy_plane: Sequence[float],
                            min_spacing_m: float = 0.05) -> np.ndarray:
    """base_from_table pose from three TCP points touched on the table (base frame, m).

    `origin` becomes the table origin, `on_x_axis` lies on +x, `in_xy_plane` on the +y side of the x axis;
    z = x × (in_xy_plane - origin) points up out of the table.
    """
    o, px, py = (np.asarray(p, dtype=float) for p in (origin, on_x_axis, in_xy_plane))
    ex, ey = px - o, py - o
    if np.linalg.norm(ex) < min_spacing_m or np.linalg.norm(ey) < min_spacing_m:
        raise ValueError(f"touch points at least {min_spacing_m * 100:.0f} cm from the origin "
                         f"(got {np.linalg.norm(ex):.3f} m and {np.linalg.norm(ey):.3f} m)")
    x = ex / np.linalg.norm(ex)
    z = np.cross(x, ey)
    sin_angle = np.linalg.norm(z) / np.linalg.norm(ey)
    if sin_angle < np.sin(np.radians(20.0)):
        raise ValueError("the three points are nearly on one line (less than 20° apart seen from the origin); "
                         "touch the third point well off the x axis")
    z /= np.linalg.norm(z)
    y = np.cross(z, x)
    t = np.eye(4)
    t[:3, :3] = np.column_stack([x, y, z])
    t[:3, 3] = o
    return matrix_to_pose(t)


def twist_table_to_base(twist_table: Sequence[float], base_from_table: Sequence[float]) -> np.ndarray:
    """A TCP twist written in the table frame → the same twist in the base frame (the `speedL` vector).

    Both linear and angular parts only rotate: the linear part is the velocity of the TCP point itself,
    so where the table's origin lies does not enter.
    """
    tw = np.asarray(twist_table, dtype=float)
    r = rotvec_to_matrix(np.asarray(base_from_table, dtype=float)[3:])
    return np.concatenate([r @ tw[:3], r @ tw[3:]])


def twist_base_to_table(twist_base: Sequence[float], base_from_table: Sequence[float]) -> np.ndarray:
    tw = np.asarray(twist_base, dtype=float)
    r = rotvec_to_matrix(np.asarray(base_from_table, dtype=float)[3:])
    return np.concatenate([r.T @ tw[:3], r.T @ tw[3:]])


def tcp_pose_to_end_pose(tcp_pose_base: Sequence[float], base_from_table: Sequence[float],
                         tcp_from_end_rotvec: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """TCP pose in the base frame → the grasped end's position (m) and quaternion (xyzw) in the table frame."""
    table_tcp = invert_transform(pose_to_matrix(base_from_table)) @ pose_to_matrix(tcp_pose_base)
    rotation = table_tcp[:3, :3] @ rotvec_to_matrix(tcp_from_end_rotvec)
    return table_tcp[:3, 3].copy(), matrix_to_quat(rotation)


def end_pose_to_tcp_pose(end_pos_table: Sequence[float], end_quat_table: Sequence[float],
                         base_from_table: Sequence[float], tcp_from_end_rotvec: Sequence[float]) -> np.ndarray:
    """The inverse of `tcp_pose_to_end_pose`: an end pose in the table frame → the UR TCP pose in the base frame."""
    table_tcp = np.eye(4)
    table_tcp[:3, :3] = quat_to_matrix(end_quat_table) @ rotvec_to_matrix(tcp_from_end_rotvec).T
    table_tcp[:3, 3] = np.asarray(end_pos_table, dtype=float)
    return matrix_to_pose(pose_to_matrix(base_from_table) @ table_tcp)


def predict_tcp_pose(tcp_pose_base: Sequence[float], twist_base: Sequence[float], dt_s: float) -> np.ndarray:
    """Where `speedL(twist)` takes the TCP after `dt_s`: position + v·dt, orientation turned by ω·dt (base frame)."""
    pose = np.asarray(tcp_pose_base, dtype=float)
    pos, quat = integrate_pose(pose[:3], quat_from_rotvec(pose[3:]), twist_base, dt_s)
    return np.concatenate([pos, rotvec_from_quat(quat)])


def moving_ends(task: TaskSpec) -> list[int]:
    """The ends a task drives (each held by one arm), in end order."""
    return [end for end, axes in enumerate(task.end_axes) if axes]
