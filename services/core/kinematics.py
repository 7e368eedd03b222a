"""Pure pose arithmetic shared by every backend: quaternions (x y z w), task vectors ṙ <-> end twists.

A gripper's frame is the object's material frame at the end it holds: its x axis is the object's tangent,
pointing from end 0 towards end 1 when the object is straight.
"""

from __future__ import annotations

import numpy as np

from schemas.tasks import TaskSpec

AXIS_INDEX = {"vx": 0, "vy": 1, "vz": 2, "wx": 3, "wy": 4, "wz": 5}


def end_twists(task: TaskSpec, r_dot: np.ndarray) -> np.ndarray:
    """(2, 6) [vx vy vz wx wy wz] per end, world frame, from ṙ in the task's DoF order (missing axes: 0)."""
    r_dot = np.asarray(r_dot, dtype=float)
    if r_dot.shape != (task.n,):
        raise ValueError(f"r_dot has shape {r_dot.shape}; task {task.name} needs ({task.n},)")
    twists = np.zeros((2, 6))
    i = 0
    for end, axes in enumerate(task.end_axes):
        for axis in axes:
            twists[end, AXIS_INDEX[axis]] = r_dot[i]
            i += 1
    return twists


def task_vector(task: TaskSpec, twists: np.ndarray) -> np.ndarray:
    """ṙ in the task's DoF order from (2, 6) end twists (the inverse of `end_twists` on the task's axes)."""
    return np.array([twists[end, AXIS_INDEX[a]] for end, axes in enumerate(task.end_axes) for a in axes])


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b of two 3-vectors: the products and differences np.cross forms, so the same bits, without its
    generality's overhead (about 30 µs a call; the twist's parallel transport makes ten a tick)."""
    a0, a1, a2 = a
    b0, b1, b2 = b
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a ⊗ b of x y z w quaternions (broadcasts over leading axes)."""
    ax, ay, az, aw = np.moveaxis(np.asarray(a, dtype=float), -1, 0)
    bx, by, bz, bw = np.moveaxis(np.asarray(b, dtype=float), -1, 0)
    return np.stack([
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ], axis=-1)


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    return np.concatenate([-q[..., :3], q[..., 3:]], axis=-1)


def quat_from_rotvec(rotvec: np.ndarray) -> np.ndarray:
    """Quaternion of the rotation by |rotvec| rad about rotvec (broadcasts)."""
    rotvec = np.asarray(rotvec, dtype=float)
    angle = np.linalg.norm(rotvec, axis=-1, keepdims=True)
    half = 0.5 * angle
    # sin(half)/angle → 1/2 as angle → 0
    scale = np.where(angle > 1e-12, np.sin(half) / np.where(angle > 1e-12, angle, 1.0), 0.5)
    return np.concatenate([rotvec * scale, np.cos(half)], axis=-1)


def rotvec_from_quat(q: np.ndarray) -> np.ndarray:
    """Rotation vector (axis × angle, angle in [0, π]) of a quaternion (broadcasts)."""
    q = np.asarray(q, dtype=float)
    q = np.where(q[..., 3:] < 0, -q, q)
    v = q[..., :3]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, q[..., 3:])
    scale = np.where(s > 1e-12, angle / np.where(s > 1e-12, s, 1.0), 2.0)
    return v * scale


def quat_from_yaw(yaw_rad: float | np.ndarray) -> np.ndarray:
    yaw = np.asarray(yaw_rad, dtype=float)
    return np.stack([np.zeros_like(yaw), np.zeros_like(yaw), np.sin(yaw / 2), np.cos(yaw / 2)], axis=-1)


def yaw_from_quat(q: np.ndarray) -> np.ndarray:
    """Heading of the x axis in the x-y plane, rad (exact for rotations about z)."""
    x, y, z, w = np.moveaxis(np.asarray(q, dtype=float), -1, 0)
    return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def x_axis(q: np.ndarray) -> np.ndarray:
    """World direction of the frame's x axis (the object's tangent at a gripper)."""
    x, y, z, w = np.moveaxis(np.asarray(q, dtype=float), -1, 0)
    return np.stack([1 - 2 * (y * y + z * z), 2 * (x * y + z * w), 2 * (x * z - y * w)], axis=-1)


def y_axis(q: np.ndarray) -> np.ndarray:
    """World direction of the frame's y axis (the object's normal at a gripper)."""
    x, y, z, w = np.moveaxis(np.asarray(q, dtype=float), -1, 0)
    return np.stack([2 * (x * y - z * w), 1 - 2 * (x * x + z * z), 2 * (y * z + x * w)], axis=-1)


def integrate_pose(pos: np.ndarray, quat: np.ndarray, twist: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Pose after moving with a constant world-frame twist [v, ω] for dt_s (exact for constant twists)."""
    twist = np.asarray(twist, dtype=float)
    new_pos = np.asarray(pos, dtype=float) + twist[..., :3] * dt_s
    new_quat = quat_multiply(quat_from_rotvec(twist[..., 3:] * dt_s), quat)
    return new_pos, new_quat / np.linalg.norm(new_quat, axis=-1, keepdims=True)
