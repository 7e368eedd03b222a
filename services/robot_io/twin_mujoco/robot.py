"""The MuJoCo twin as a robot_io backend: the PyBullet twin's object, grippers, features, safety layer and health
check (it is a TwinRobot), simulated by a second, independent engine.

    robot = MujocoTwinRobot(MujocoTwinConfig(task="3d", dlo=resolve_one("test")))
    robot.connect()                      # builds the straight start (3D: lets it sag first)
    applied = robot.send_action(np.zeros(12))
    robot.disconnect()

3D uses MuJoCo's cable plugin (mujoco.elasticity.cable: bending and twist); 2D a planar chain of hinges with
joint springs of the same stiffness (the plugin needs ball joints). After every control step the engine's
warnings are read: a diverged simulation (MuJoCo resets such a run silently) puts the object back where the
step began and latches a fault, which `reset()` clears. There is no camera (the twin's camera renders PyBullet).
"""

from __future__ import annotations

import logging
from typing import Callable

import mujoco
import numpy as np

from schemas.paper import CONTROL_PERIOD_S
from schemas.tasks import TaskSpec
from services.core.kinematics import integrate_pose, quat_from_rotvec, quat_multiply
from services.robot_io.robot import AppliedAction
from services.robot_io.twin.robot import Observation, TwinRobot
from services.robot_io.twin_mujoco.config import MujocoTwinConfig
from services.robot_io.twin_mujoco.model import cable_layout, cable_xml

log = logging.getLogger("dlo.twin_mujoco")
# MuJoCo's warnings into the log (its default handler appends them to MUJOCO_LOG.TXT in the working directory)
mujoco.set_mju_user_warning(lambda message: log.warning("MuJoCo: %s", message))

_DIVERGENCE = (mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL)
_STATE = mujoco.mjtState.mjSTATE_INTEGRATION


def wxyz(q: np.ndarray) -> np.ndarray:
    return np.asarray(q)[..., [3, 0, 1, 2]]


def xyzw(q: np.ndarray) -> np.ndarray:
    return np.asarray(q)[..., [1, 2, 3, 0]]


def divergence(data: mujoco.MjData, counts_before: list[int]) -> str:
    """Which of MuJoCo's divergence warnings fired since `counts_before` ("" when none did)."""
    fired = [w.name for w, n in zip(_DIVERGENCE, counts_before) if data.warning[w].number > n]
    return ", ".join(fired)


class MujocoTwinRobot(TwinRobot):
    config_class = MujocoTwinConfig
    physics_name = "mujoco"

    def __init__(self, config: MujocoTwinConfig | None = None, task: TaskSpec | None = None):
        super().__init__(config or MujocoTwinConfig(), task)
        self.config: MujocoTwinConfig
        self.layout = cable_layout(self.config.dlo, self.config.joints)
        self.model: mujoco.MjModel | None = None
        self.data: mujoco.MjData | None = None
        self._fault = ""
        self._listeners: list[Callable[[str], None]] = []
        self._diverged = ""

    # ---- lifecycle --------------------------------------------------------------------------------------
    @property
    def is_connected(self) -> bool:
        return self.model is not None

    def connect(self) -> None:
        if self.model is None:
            spatial = self.task.l == 3
            xml = cable_xml(self.config.dlo, self.config.joints, spatial, self.config.physics, self.start_pose()[0][0])
            self.model = mujoco.MjModel.from_xml_string(xml)
            self.data = mujoco.MjData(self.model)
            m = self.model
            self._rod = np.array([m.body(f"b{k}").id for k in range(self.config.joints + 1)])
            self._tips = np.array([m.body("tip0").id, m.body("tip1").id])
            self._hinge_q = np.array([m.jnt_qposadr[m.joint(f"j{j}").id] for j in range(self.config.joints)])
        self.reset()

    def disconnect(self) -> None:
        self.model = self.data = None

    def reset(self):
        """Rebuild the straight start between the grippers (fresh and deterministic); clears a latched fault."""
        if self.model is None:
            raise RuntimeError("connect() first")
        m, d, cfg = self.model, self.data, self.config
        mujoco.mj_resetData(m, d)
        self._pos, self._quat = self.start_pose()
        rest = self.layout.rest_angle_rad
        if self.task.l == 3:
            for j, adr in enumerate(self._hinge_q):  # undo each body's rest turn about z: straight
                d.qpos[adr:adr + 4] = [np.cos(rest[j] / 2), 0.0, 0.0, -np.sin(rest[j] / 2)]
        else:
            d.qpos[self._hinge_q] = -rest
        d.mocap_pos[:] = self._pos
        d.mocap_quat[:] = wxyz(self._quat)
        mujoco.mj_forward(m, d)
        self._diverged = ""
        if self.task.l == 3:
            for _ in range(round(cfg.physics.settle_3d_s / m.opt.timestep)):
                mujoco.mj_step(m, d)
        self.sim_time_s = 0.0
        self.last_problem = ""
        if self._fault:
            self._set_fault("")
        return self.get_state()

    # ---- faults -----------------------------------------------------------------------------------------
    @property
    def fault(self) -> str:
        return self._fault

    def on_fault(self, listener: Callable[[str], None]) -> None:
        self._listeners.append(listener)

    def _set_fault(self, fault: str) -> None:
        self._fault = fault
        for listener in self._listeners:
            listener(fault)

    # ---- state ------------------------------------------------------------------------------------------
    def points_at(self, s_m: np.ndarray) -> np.ndarray:
        """World positions (k, 3) of the centre line at arc lengths s (exact on the rigid segments)."""
        d, lay = self.data, self.layout
        s_m = np.atleast_1d(np.asarray(s_m, float))
        body = lay.body_of(s_m)
        ids = self._rod[body]
        tangent = d.xmat[ids].reshape(-1, 3, 3)[:, :, 0]
        return d.xpos[ids] + (s_m - lay.frame_s_m[body])[:, None] * tangent

    def joint_bend(self) -> np.ndarray:
        """How far each joint is bent from rest (bending only, not twist), rad."""
        q = self.data.qpos
        if self.task.l != 3:
            return np.abs(q[self._hinge_q])
        quat = np.stack([q[a:a + 4] for a in self._hinge_q])  # w x y z: the turn from the rest orientation
        vec = np.empty((len(quat), 3))
        for i, qi in enumerate(quat):
            mujoco.mju_quat2Vel(vec[i], qi, 1.0)
        return np.linalg.norm(vec[:, 1:], axis=1)

    def observe(self) -> Observation:
        self._require()
        tips = np.array([self.points_at(np.array([0.0]))[0], self.data.xpos[self._tips[1]]])
        return Observation(self.points_at(self.feature_s_m), np.linalg.norm(tips - self._pos, axis=1),
                           float(self.joint_bend().max()))

    def health_problem(self, obs: Observation | None = None) -> str:
        if self._diverged:
            return f"MuJoCo diverged ({self._diverged})"
        return super().health_problem(obs)

    # ---- motion -----------------------------------------------------------------------------------------
    def send_action(self, r_dot: np.ndarray, duration_s: float = CONTROL_PERIOD_S) -> AppliedAction:
        """As the PyBullet twin's; a step during which the simulation diverges is undone and latches a fault,
        and while a fault is latched nothing moves."""
        self._require()
        if self._fault:
            self.sim_time_s += duration_s
            return AppliedAction(r_dot=np.zeros(self.task.n), clipped=True, reasons=[f"fault latched: {self._fault}"])
        applied = super().send_action(r_dot, duration_s)  # a divergence is a health problem: the step is undone
        if self._diverged:
            self._set_fault(f"MuJoCo diverged ({self._diverged}) during a step; the object was put back where the "
                            "step began: reset the object to go on")
        return applied

    def _advance(self, twists: np.ndarray, duration_s: float) -> None:
        if self._diverged:
            return
        m, d = self.model, self.data
        dt = m.opt.timestep
        steps = max(1, round(duration_s / dt))
        counts = [d.warning[w].number for w in _DIVERGENCE]
        if np.any(twists != 0):
            t = dt * np.arange(1, steps + 1)[:, None, None]
            pos = self._pos[None] + twists[None, :, :3] * t
            quat = wxyz(quat_multiply(quat_from_rotvec(twists[None, :, 3:] * t), self._quat[None]))
            for k in range(steps):
                d.mocap_pos[:] = pos[k]
                d.mocap_quat[:] = quat[k]
                mujoco.mj_step(m, d)
            self._pos, self._quat = integrate_pose(self._pos, self._quat, twists, steps * dt)
        else:
            for _ in range(steps):
                mujoco.mj_step(m, d)
        self._diverged = divergence(d, counts) or ("" if np.isfinite(d.qpos).all() else "qpos not finite")

    def _snapshot(self) -> np.ndarray:
        snap = np.empty(mujoco.mj_stateSize(self.model, _STATE))
        mujoco.mj_getState(self.model, self.data, snap, _STATE)
        return snap

    def _restore(self, snap: np.ndarray) -> None:
        mujoco.mj_setState(self.model, self.data, snap, _STATE)
        self.data.mocap_pos[:] = self._pos
        self.data.mocap_quat[:] = wxyz(self._quat)
        mujoco.mj_forward(self.model, self.data)

    def _require(self):
        if self.model is None:
            raise RuntimeError("the twin is not connected: call connect() first")
        return self.data
