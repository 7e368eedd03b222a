"""The rod as a MuJoCo model (MJCF text), built from the catalogue's parameters: pure functions, no simulation.

Layout along the arc length s (h = L / N for N joints), the PyBullet twin's: a half segment [0, h/2], N - 1
full segments, a half segment [L - h/2, L]; joint j sits at s = (j + 1/2)·h. Body 0 holds the first half
segment and the root joint (free in 3D, planar in 2D), its frame at s = -h/2 so that every joint is h from
the one before (the cable plugin takes each body's spring length from that distance); body k (1..N) starts at
joint k - 1; a jointless body `tip0` / `tip1` sits at each end of the rod, welded to the gripper's mocap body.
Rest curvature is in the bodies' reference orientations (body k turned about z by κ₀·h): qpos = identity is the
rest shape, and the straight start is set through qpos (`straight_qpos`). PHYSICS.md beside this file maps every
parameter, with units, and lists what the two engines model differently.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from services.robot_io.twin.catalogue import DLOParams
from services.robot_io.twin_mujoco.config import MujocoPhysicsConfig


@dataclass(frozen=True)
class CableLayout:
    """Where the bodies and joints are along the rod, and what each joint's spring is."""

    length_m: float
    joints: int
    joint_s_m: np.ndarray  # (N,) arc length of each joint, m
    k_bend_nm_rad: np.ndarray  # (N,) bending spring of each joint, EI(s_j)/h, N·m/rad
    rest_angle_rad: np.ndarray  # (N,) rest bend of each joint about material z, κ₀(s_j)·h, rad

    @property
    def h_m(self) -> float:
        return self.length_m / self.joints

    @property
    def frame_s_m(self) -> np.ndarray:
        """Arc length (N+1,) of each rod body's frame origin, m (body 0's lies h/2 before the rod's start)."""
        return (np.arange(self.joints + 1) - 0.5) * self.h_m

    def body_of(self, s_m: np.ndarray) -> np.ndarray:
        """The rod body that holds arc length s (its segment runs from its frame to the next joint)."""
        return np.clip(np.floor(np.asarray(s_m) / self.h_m + 0.5).astype(int), 0, self.joints)


def cable_layout(dlo: DLOParams, joints: int) -> CableLayout:
    h = dlo.length_m / joints
    s = (np.arange(joints) + 0.5) * h
    return CableLayout(dlo.length_m, joints, s, dlo.bending_stiffness_at(s) / h, dlo.rest_curvature_at(s) * h)


def cable_moduli(dlo: DLOParams) -> tuple[float, float]:
    """Young's and shear moduli (E, G), Pa, of the cable plugin for the rod's EI(0) and GJ/EI at its radius:
    the plugin computes EI = E·πr⁴/4 and GJ = G·πr⁴/2 from each body's capsule radius r."""
    r = dlo.diameter_m / 2
    e = dlo.bending_stiffness_nm2 / (np.pi * r ** 4 / 4)
    return float(e), float(dlo.twist_ratio * e / 2)


def section_radii(dlo: DLOParams, layout: CableLayout) -> np.ndarray:
    """Capsule radius (N+1,) of each rod body, m: body k ≥ 1 carries the spring of joint k-1, and with one E
    for the whole cable a stiffness that varies along s needs r⁴ ∝ EI(s) (body 0's spring is never used)."""
    r = dlo.diameter_m / 2
    ratio = layout.k_bend_nm_rad * layout.h_m / dlo.bending_stiffness_nm2
    return np.concatenate([[r], r * ratio ** 0.25])


def armature(layout: CableLayout, twist_ratio: float, spatial: bool, step_s: float, max_omega_dt: float) -> np.ndarray:
    """Rotor inertia (N,) added to each joint, kg·m², so that the stiffest zig-zag mode ω = √(4k/I) keeps
    ω·step ≤ max_omega_dt with the explicit springs (the PyBullet twin inflates its link inertia alike)."""
    k = layout.k_bend_nm_rad * (max(1.0, twist_ratio) if spatial else 1.0)
    k_max = np.maximum(k, np.concatenate([k[1:], [0.0]]))
    return 4 * k_max * step_s ** 2 / max_omega_dt ** 2


def segment_inertials(dlo: DLOParams, layout: CableLayout) -> list[tuple[float, float, np.ndarray]]:
    """(mass kg, centre along the body's x from its frame m, diagonal inertia kg·m²) of each rod body."""
    h, r = layout.h_m, dlo.diameter_m / 2
    out = []
    for k in range(layout.joints + 1):
        length = h / 2 if k in (0, layout.joints) else h
        start = h / 2 if k == 0 else 0.0  # body 0's frame lies h/2 before the rod's start
        m = dlo.mass_per_length_kg_m * length
        axial, transverse = m * r * r / 2, m * (length ** 2 / 12 + r * r / 4)
        out.append((m, start + length / 2, np.array([axial, transverse, transverse])))
    return out


def _quat_z(angle: float) -> str:
    return f"{np.cos(angle / 2):.12g} 0 0 {np.sin(angle / 2):.12g}"  # MuJoCo order: w x y z


def cable_xml(dlo: DLOParams, joints: int, spatial: bool, physics: MujocoPhysicsConfig, start_pos: np.ndarray) -> str:
    """The MJCF of the rod (rest shape from the start point of end 0, along +x), its two grippers and welds."""
    layout = cable_layout(dlo, joints)
    h, step = layout.h_m, physics.step_s
    radii = section_radii(dlo, layout)
    arm = armature(layout, dlo.twist_ratio, spatial, step, physics.max_omega_dt)
    damping = physics.stiffness_damping_s * layout.k_bend_nm_rad
    inertials = segment_inertials(dlo, layout)
    e, g = cable_moduli(dlo)
    gravity = physics.gravity_m_s2 if spatial else 0.0
    plugin_body = '<plugin instance="rod"/>' if spatial else ""

    def body(k: int) -> str:
        mass, centre, diag = inertials[k]
        length = h / 2 if k in (0, joints) else h
        start = h / 2 if k == 0 else 0.0
        geom = (f'<geom type="capsule" fromto="{start:.12g} 0 0 {start + length:.12g} 0 0" size="{radii[k]:.12g}" '
                f'contype="0" conaffinity="0" rgba="0.15 0.25 0.75 1"/>')
        inertial = (f'<inertial pos="{centre:.12g} 0 0" mass="{mass:.12g}" '
                    f'diaginertia="{diag[0]:.12g} {diag[1]:.12g} {diag[2]:.12g}"/>')
        if k == 0:
            x, y, z = np.asarray(start_pos, float) - [h / 2, 0.0, 0.0]
            head = f'<body name="b0" pos="{x:.12g} {y:.12g} {z:.12g}">'
            joint = ('<freejoint name="root"/>' if spatial else
                     '<joint name="root_x" type="slide" axis="1 0 0"/><joint name="root_y" type="slide" axis="0 1 0"/>'
                     '<joint name="root_yaw" type="hinge" axis="0 0 1"/>')
        else:
            j = k - 1
            head = f'<body name="b{k}" pos="{h:.12g} 0 0" quat="{_quat_z(layout.rest_angle_rad[j])}">'
            if spatial:  # the cable plugin's springs; the joint adds damping and armature only
                joint = f'<joint name="j{j}" type="ball" damping="{damping[j]:.12g}" armature="{arm[j]:.12g}"/>'
            else:  # the plugin needs ball joints; a hinge carries the same spring, EI/h about z
                joint = (f'<joint name="j{j}" type="hinge" axis="0 0 1" stiffness="{layout.k_bend_nm_rad[j]:.12g}" '
                         f'damping="{damping[j]:.12g}" armature="{arm[j]:.12g}"/>')
        inner = body(k + 1) if k < joints else f'<body name="tip1" pos="{h / 2:.12g} 0 0"/>'
        tail = f'<body name="tip0" pos="{h / 2:.12g} 0 0"/>' if k == 0 else ""  # after the chain: keeps it contiguous
        return f"{head}{joint}{inertial}{geom}{plugin_body}{inner}{tail}</body>"

    p0, p1 = np.asarray(start_pos, float), np.asarray(start_pos, float) + [dlo.length_m, 0.0, 0.0]
    solref = f"{physics.weld_solref_s:.12g} 1"
    solimp = f"{physics.weld_solimp[0]:.12g} {physics.weld_solimp[1]:.12g} 0.001"
    extension = (f'<extension><plugin plugin="mujoco.elasticity.cable"><instance name="rod">'
                 f'<config key="twist" value="{g:.12g}"/><config key="bend" value="{e:.12g}"/>'
                 f'<config key="flat" value="false"/><config key="vmax" value="0"/></instance></plugin></extension>'
                 if spatial else "")
    return (
        f'<mujoco model="dlo-{dlo.name}">{extension}'
        f'<option timestep="{step:.12g}" integrator="implicitfast" gravity="0 0 {-gravity:.12g}" '
        f'iterations="{physics.solver_iterations}"><flag contact="disable"/></option>'
        f'<worldbody>{body(0)}'
        f'<body name="grip0" mocap="true" pos="{p0[0]:.12g} {p0[1]:.12g} {p0[2]:.12g}"/>'
        f'<body name="grip1" mocap="true" pos="{p1[0]:.12g} {p1[1]:.12g} {p1[2]:.12g}"/>'
        f'</worldbody><equality>'
        f'<weld body1="grip0" body2="tip0" relpose="0 0 0 1 0 0 0" solref="{solref}" solimp="{solimp}"/>'
        f'<weld body1="grip1" body2="tip1" relpose="0 0 0 1 0 0 0" solref="{solref}" solimp="{solimp}"/>'
        f'</equality></mujoco>')
