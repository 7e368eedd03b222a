"""The rod in PyBullet: a Featherstone chain of capsules with bending and twist springs applied as torques.

Layout along the arc length s (h = L / N for N joints): a half link [0, h/2], N - 1 full links, a half link
[L - h/2, L]; joint j sits at s = (j + 1/2)·h and stands for the curvature of the length h around it
(midpoint rule, so a clamped end is not artificially stiff). Each gripper holds an end through a fixed
constraint at the rod's tip. Planar objects use revolute-z joints and no gravity; hanging ones use
spherical joints (bending about the material y and z axes, twist about x) and gravity.
See ../shared/notes/twin-physics.md for why every setting is what it is.
"""

from __future__ import annotations

import numpy as np
import pybullet as pb

from services.robot_io.twin.catalogue import DLOParams
from services.robot_io.twin.config import PhysicsConfig

ROD_RGBA = (0.15, 0.25, 0.75, 1.0)
MARKER_RGBA = (0.9, 0.05, 0.05, 1.0)
TABLE_RGBA = (0.85, 0.85, 0.8, 1.0)
_X_TO_Z = pb.getQuaternionFromEuler((0.0, np.pi / 2, 0.0))  # capsules are built along z; the rod runs along x


class Chain:
    """One rod in one PyBullet client, built straight between two gripper poses."""

    def __init__(self, client: int, dlo: DLOParams, spatial: bool, joints: int, physics: PhysicsConfig,
                 ends_pos: np.ndarray, ends_quat: np.ndarray, marker_s_m: np.ndarray | None = None):
        self.client, self.dlo, self.spatial, self.physics = client, dlo, spatial, physics
        self.n_joints = joints
        L = dlo.length_m
        self.h = L / joints
        self.joint_s = (np.arange(joints) + 0.5) * self.h
        self.link_len = np.array([self.h / 2] + [self.h] * (joints - 1) + [self.h / 2])
        self.link_start = np.concatenate([[0.0], self.joint_s])
        self.link_center = self.link_start + self.link_len / 2
        self.k_bend = dlo.bending_stiffness_at(self.joint_s) / self.h  # N·m/rad
        self.k_twist = dlo.twist_ratio * self.k_bend
        self.rest_angle = dlo.rest_curvature_at(self.joint_s) * self.h  # rad, about material z
        self._joints = list(range(joints))
        self._rest_cos, self._rest_sin = np.cos(self.rest_angle / 2), np.sin(self.rest_angle / 2)
        self._k3 = np.stack([self.k_twist, self.k_bend, self.k_bend], axis=1)
        self._neg_k_bend, self._rest_list = (-self.k_bend).tolist(), self.rest_angle.tolist()
        self._build(np.asarray(ends_pos, float), np.asarray(ends_quat, float), marker_s_m)

    # ---- building -------------------------------------------------------------------------------------
    def _build(self, ends_pos: np.ndarray, ends_quat: np.ndarray, marker_s_m: np.ndarray | None) -> None:
        c, ph, dlo = self.client, self.physics, self.dlo
        r = dlo.diameter_m / 2
        scale = ph.mass_scale_3d if self.spatial else 1.0
        masses = dlo.mass_per_length_kg_m * self.link_len * scale
        marker_links = set() if marker_s_m is None else {self.link_of(s) for s in marker_s_m}
        visuals = []
        for i, length in enumerate(self.link_len):
            offset = (0.0, 0.0, 0.0) if i == 0 else (length / 2, 0.0, 0.0)
            visuals.append(pb.createVisualShape(
                pb.GEOM_CAPSULE, radius=r, length=length,
                rgbaColor=MARKER_RGBA if i in marker_links else ROD_RGBA,
                visualFramePosition=offset, visualFrameOrientation=_X_TO_Z, physicsClientId=c))
        joint_type = pb.JOINT_SPHERICAL if self.spatial else pb.JOINT_REVOLUTE
        # base frame = its centre of mass; each child frame sits on its joint, its centre of mass length/2 ahead
        link_pos = [(self.link_len[0] / 2, 0.0, 0.0)] + [(self.h, 0.0, 0.0)] * (self.n_joints - 1)
        p0, q0 = self._tip_to_com(ends_pos[0], ends_quat[0], self.link_len[0] / 2)
        self.body = pb.createMultiBody(
            baseMass=masses[0], baseCollisionShapeIndex=-1, baseVisualShapeIndex=visuals[0],
            basePosition=p0.tolist(), baseOrientation=q0.tolist(),
            linkMasses=masses[1:].tolist(), linkCollisionShapeIndices=[-1] * self.n_joints,
            linkVisualShapeIndices=visuals[1:], linkPositions=link_pos,
            linkOrientations=[(0, 0, 0, 1)] * self.n_joints,
            linkInertialFramePositions=[(length / 2, 0.0, 0.0) for length in self.link_len[1:]],
            linkInertialFrameOrientations=[(0, 0, 0, 1)] * self.n_joints,
            linkParentIndices=list(range(self.n_joints)), linkJointTypes=[joint_type] * self.n_joints,
            linkJointAxis=[(0, 0, 1)] * self.n_joints, physicsClientId=c)
        # Inflated rotational inertia (own call: changeDynamics ignores it beside damping arguments).
        k_max = np.maximum(np.concatenate([self.k_bend, [0]]), np.concatenate([[0], self.k_bend]))
        i_min = 4 * k_max * ph.step_s ** 2 / ph.max_omega_dt ** 2
        for i in range(self.n_joints + 1):
            m, length = masses[i], self.link_len[i]
            axial = max(m * r * r / 2, i_min[i] * (self.dlo.twist_ratio if self.spatial else 1.0))
            transverse = max(m * (length ** 2 / 12 + r * r / 4), i_min[i])
            pb.changeDynamics(self.body, i - 1, localInertiaDiagonal=[axial, transverse, transverse], physicsClientId=c)
            pb.changeDynamics(self.body, i - 1, linearDamping=ph.linear_damping_1_s,
                              angularDamping=ph.angular_damping_1_s, physicsClientId=c)
        if self.spatial:
            pb.setJointMotorControlMultiDofArray(
                self.body, self._joints, pb.POSITION_CONTROL, targetPositions=[[0, 0, 0, 1]] * self.n_joints,
                positionGains=[0.0] * self.n_joints, velocityGains=[0.0] * self.n_joints,
                forces=[[0.0, 0.0, 0.0]] * self.n_joints, physicsClientId=c)
        else:
            pb.setJointMotorControlArray(self.body, self._joints, pb.VELOCITY_CONTROL,
                                         forces=[0.0] * self.n_joints, physicsClientId=c)
        self.grips = [
            pb.createConstraint(self.body, -1, -1, -1, pb.JOINT_FIXED, (0, 0, 0),
                                parentFramePosition=(-self.link_len[0] / 2, 0, 0), childFramePosition=ends_pos[0].tolist(),
                                childFrameOrientation=ends_quat[0].tolist(), physicsClientId=c),
            pb.createConstraint(self.body, self.n_joints - 1, -1, -1, pb.JOINT_FIXED, (0, 0, 0),
                                parentFramePosition=(self.link_len[-1] / 2, 0, 0), childFramePosition=ends_pos[1].tolist(),
                                childFrameOrientation=ends_quat[1].tolist(), physicsClientId=c),
        ]
        self.set_grippers(ends_pos, ends_quat)

    @staticmethod
    def _tip_to_com(tip: np.ndarray, quat: np.ndarray, ahead_m: float) -> tuple[np.ndarray, np.ndarray]:
        axis = np.array(pb.getMatrixFromQuaternion(quat.tolist())).reshape(3, 3)[:, 0]
        return tip + ahead_m * axis, quat

    def link_of(self, s_m: float) -> int:
        """Index (0 = the end-0 half link) of the link that holds arc length s."""
        return int(min(max(np.searchsorted(self.link_start, s_m, side="right") - 1, 0), self.n_joints))

    # ---- driving ----------------------------------------------------------------------------------------
    def set_grippers(self, ends_pos: np.ndarray, ends_quat: np.ndarray) -> None:
        for cid, p, q in zip(self.grips, ends_pos, ends_quat):
            pb.changeConstraint(cid, jointChildPivot=p.tolist(), jointChildFrameOrientation=q.tolist(),
                                maxForce=self.physics.grip_max_force_n, physicsClientId=self.client)

    def apply_springs(self) -> None:
        """Spring and damper torques at every joint for the coming physics step."""
        c, beta = self.client, self.physics.stiffness_damping_s
        if not self.spatial:
            # plain floats, not numpy: half the cost for ~20 joints, and the same arithmetic bit for bit
            states = pb.getJointStates(self.body, self._joints, physicsClientId=c)
            tau = [nk * ((s[0] - rest) + beta * s[1]) for nk, rest, s in zip(self._neg_k_bend, self._rest_list, states)]
            pb.setJointMotorControlArray(self.body, self._joints, pb.TORQUE_CONTROL, forces=tau, physicsClientId=c)
            return
        states = pb.getJointStatesMultiDof(self.body, self._joints, physicsClientId=c)
        qw = np.array([s[0] + s[1] for s in states])  # (J, 7): joint quaternion, then angular velocity
        tau = -self._k3 * (self._bend_vectors(qw[:, :4]) + beta * qw[:, 4:])
        pb.setJointMotorControlMultiDofArray(self.body, self._joints, pb.TORQUE_CONTROL, forces=tau.tolist(),
                                             physicsClientId=c)

    def _bend_vectors(self, joint_quat: np.ndarray) -> np.ndarray:
        """Rotation vector (J, 3) of each joint away from its rest rotation about material z
        (x: twist, y and z: bending). Written out for speed: it runs every physics step."""
        x, y, z, w = joint_quat.T
        c, s = self._rest_cos, self._rest_sin  # rest⁻¹ ⊗ q with rest = rotation about z
        v = np.empty((len(x), 3))
        v[:, 0] = c * x + s * y
        v[:, 1] = c * y - s * x
        v[:, 2] = c * z - s * w
        w_rel = c * w + s * z
        norm = np.sqrt(np.einsum("ij,ij->i", v, v))
        # angle / sin(angle / 2) · sign, which tends to 2 as the rotation vanishes
        scale = np.copysign(2.0 * np.arctan2(norm, np.abs(w_rel)) / np.maximum(norm, 1e-12), w_rel)
        return v * scale[:, None]

    def step(self) -> None:
        self.apply_springs()
        pb.stepSimulation(physicsClientId=self.client)

    def snapshot(self) -> tuple:
        """The rod's full kinematic state (cheaper than pybullet.saveState, which costs ~1 ms)."""
        c = self.client
        base = pb.getBasePositionAndOrientation(self.body, physicsClientId=c)
        base_vel = pb.getBaseVelocity(self.body, physicsClientId=c)
        states = pb.getJointStatesMultiDof(self.body, self._joints, physicsClientId=c)
        return base, base_vel, [s[0] for s in states], [s[1] for s in states]

    def restore(self, snap: tuple) -> None:
        c = self.client
        (p, q), (v, w), positions, velocities = snap
        pb.resetBasePositionAndOrientation(self.body, p, q, physicsClientId=c)
        pb.resetBaseVelocity(self.body, v, w, physicsClientId=c)
        pb.resetJointStatesMultiDof(self.body, self._joints, targetValues=positions, targetVelocities=velocities,
                                    physicsClientId=c)

    # ---- reading ----------------------------------------------------------------------------------------
    def link_frames(self) -> tuple[np.ndarray, np.ndarray]:
        """Centre-of-mass position (N+1, 3) and orientation (N+1, 4) of every link, end 0 first."""
        c = self.client
        base_p, base_q = pb.getBasePositionAndOrientation(self.body, physicsClientId=c)
        states = pb.getLinkStates(self.body, self._joints, physicsClientId=c)
        pos = np.array([base_p] + [s[0] for s in states])
        quat = np.array([base_q] + [s[1] for s in states])
        return pos, quat

    def points_at(self, s_m: np.ndarray, frames: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        """World positions (k, 3) of the centre line at arc lengths s (exact on the rigid links)."""
        pos, quat = frames or self.link_frames()
        s_m = np.atleast_1d(np.asarray(s_m, float))
        idx = np.array([self.link_of(s) for s in s_m])
        ahead = s_m - self.link_center[idx]
        x, y, z, w = quat[idx].T
        tangent = np.stack([1 - 2 * (y * y + z * z), 2 * (x * y + z * w), 2 * (x * z - y * w)], axis=1)
        return pos[idx] + ahead[:, None] * tangent

    def tips(self, frames: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Positions (2, 3) and orientations (2, 4) of the rod's two ends as the physics has them."""
        frames = frames or self.link_frames()
        pos = self.points_at(np.array([0.0, self.dlo.length_m]), frames)
        return pos, frames[1][[0, -1]]

    def joint_bend(self) -> np.ndarray:
        """How far each joint is bent from rest (bending only, not twist), rad."""
        c = self.client
        if not self.spatial:
            states = pb.getJointStates(self.body, self._joints, physicsClientId=c)
            return np.abs(np.fromiter((s[0] for s in states), float, self.n_joints) - self.rest_angle)
        states = pb.getJointStatesMultiDof(self.body, self._joints, physicsClientId=c)
        phi = self._bend_vectors(np.array([s[0] for s in states]))
        return np.linalg.norm(phi[:, 1:], axis=1)

    def grip_errors(self, ends_pos: np.ndarray, frames: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        """Distance of each rod end from its gripper, m."""
        return np.linalg.norm(self.tips(frames)[0] - ends_pos, axis=1)


def add_table(client: int, size_m: float = 2.4) -> int:
    """A flat visual plane at z = 0 under a planar object (no collision: nothing touches it)."""
    shape = pb.createVisualShape(pb.GEOM_BOX, halfExtents=[size_m / 2, size_m / 2, 0.001], rgbaColor=TABLE_RGBA,
                                 physicsClientId=client)
    return pb.createMultiBody(baseMass=0, baseVisualShapeIndex=shape, basePosition=[0, 0, -0.001],
                              physicsClientId=client)
