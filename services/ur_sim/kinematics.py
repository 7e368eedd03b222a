"""UR5 / UR5e kinematics from UR's published DH parameters: forward kinematics, the geometric Jacobian and a
damped least-squares inverse. Base frame as the controller reports it; TCP = tool flange (no TCP offset)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from services.robot_io.ur5.frames import matrix_to_rotvec, rotvec_to_matrix


@dataclass(frozen=True)
class DH:
    """Standard DH parameters of a UR arm (m, rad), joint i from base to wrist 3."""

    d: tuple[float, ...]
    a: tuple[float, ...]
    alpha: tuple[float, ...]


HALF_PI = np.pi / 2
MODELS = {
    "UR5": DH(d=(0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823), a=(0.0, -0.425, -0.39225, 0.0, 0.0, 0.0),
              alpha=(HALF_PI, 0.0, 0.0, HALF_PI, -HALF_PI, 0.0)),
    "UR5e": DH(d=(0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996), a=(0.0, -0.425, -0.3922, 0.0, 0.0, 0.0),
               alpha=(HALF_PI, 0.0, 0.0, HALF_PI, -HALF_PI, 0.0)),
}


def joint_frames(dh: DH, q: np.ndarray) -> np.ndarray:
    """T_base_i (7×4×4) for i = 0..6 (the base itself first, the flange last)."""
    ct, st = np.cos(q), np.sin(q)
    ca, sa = np.cos(dh.alpha), np.sin(dh.alpha)
    steps = np.zeros((6, 4, 4))
    steps[:, 0, 0], steps[:, 0, 1], steps[:, 0, 2], steps[:, 0, 3] = ct, -st * ca, st * sa, np.multiply(dh.a, ct)
    steps[:, 1, 0], steps[:, 1, 1], steps[:, 1, 2], steps[:, 1, 3] = st, ct * ca, -ct * sa, np.multiply(dh.a, st)
    steps[:, 2, 1], steps[:, 2, 2], steps[:, 2, 3], steps[:, 3, 3] = sa, ca, dh.d, 1.0
    frames = np.empty((7, 4, 4))
    frames[0] = np.eye(4)
    for i in range(6):
        frames[i + 1] = frames[i] @ steps[i]
    return frames


def flange_pose(frames: np.ndarray) -> np.ndarray:
    """[x, y, z, rx, ry, rz] (m, rotation vector) of the last of `joint_frames`."""
    return np.concatenate([frames[-1, :3, 3], matrix_to_rotvec(frames[-1, :3, :3])])


def forward(dh: DH, q: np.ndarray) -> np.ndarray:
    """The flange pose [x, y, z, rx, ry, rz] (m, rotation vector) in the base frame."""
    return flange_pose(joint_frames(dh, q))


def frames_jacobian(frames: np.ndarray) -> np.ndarray:
    """6×6 geometric Jacobian from `joint_frames`: joint speeds (rad/s) → [v (m/s), ω (rad/s)] of the flange."""
    z, r = frames[:6, :3, 2], frames[-1, :3, 3] - frames[:6, :3, 3]
    jac = np.empty((6, 6))
    jac[0] = z[:, 1] * r[:, 2] - z[:, 2] * r[:, 1]  # z × r, column by column
    jac[1] = z[:, 2] * r[:, 0] - z[:, 0] * r[:, 2]
    jac[2] = z[:, 0] * r[:, 1] - z[:, 1] * r[:, 0]
    jac[3:] = z.T
    return jac


def jacobian(dh: DH, q: np.ndarray) -> np.ndarray:
    return frames_jacobian(joint_frames(dh, q))


def solve_twist(jac: np.ndarray, twist: np.ndarray, damping: float = 1e-4) -> np.ndarray:
    """The joint speeds that give the flange `twist` (damped least squares, so a singularity gives large but
    finite speeds, which the joint speed limit then catches)."""
    return jac.T @ np.linalg.solve(jac @ jac.T + damping * np.eye(6), twist)


def joint_speeds(dh: DH, q: np.ndarray, twist: np.ndarray, damping: float = 1e-4) -> np.ndarray:
    return solve_twist(jacobian(dh, q), twist, damping)


def pose_error(target: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """[Δp, Δθ]: the twist over one second that takes `pose` to `target` (base frame)."""
    rot = rotvec_to_matrix(target[3:]) @ rotvec_to_matrix(pose[3:]).T
    return np.concatenate([target[:3] - pose[:3], matrix_to_rotvec(rot)])


def inverse(dh: DH, target_pose: np.ndarray, q_start: np.ndarray, *, tol_m: float = 1e-6, tol_rad: float = 1e-5,
            max_iterations: int = 200) -> np.ndarray | None:
    """Joint angles near `q_start` that put the flange at `target_pose`, or None when none is found (out of reach)."""
    q = np.asarray(q_start, dtype=float).copy()
    target = np.asarray(target_pose, dtype=float)
    for _ in range(max_iterations):
        err = pose_error(target, forward(dh, q))
        if np.linalg.norm(err[:3]) < tol_m and np.linalg.norm(err[3:]) < tol_rad:
            return q
        step = joint_speeds(dh, q, err, damping=1e-3)
        biggest = np.max(np.abs(step))
        q += step * min(1.0, 0.5 / biggest) if biggest > 0 else step
    return None
