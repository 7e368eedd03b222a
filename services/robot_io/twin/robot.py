"""The PyBullet twin as a robot_io backend: two grippers holding a simulated rod, driven by velocity.

    robot = TwinRobot(TwinConfig(task="2d", dlo=resolve_one("test")))
    robot.connect()                      # builds the straight start (3D: lets it sag first)
    applied = robot.send_action(np.array([0.02, 0, 0.1, -0.02, 0, 0]))   # one 0.1 s step
    state = robot.get_state()            # end poses, ground-truth features (m, l), sim_time_s
    robot.disconnect()

Each TwinRobot owns one PyBullet DIRECT client (`robot.client`), so several live in one process and a
camera can render the scene with pybullet.getCameraImage(..., physicsClientId=robot.client).
Every step goes through the safety layer (services/robot_io/safety.py) and then a health check: a step
that tears an end off its gripper or bends a joint past its limit is undone and replaced by holding
still for the same time, and the applied action says so.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pybullet as pb

from schemas.paper import CONTROL_PERIOD_S
from schemas.tasks import TaskSpec
from services.core.kinematics import end_twists, integrate_pose, quat_from_rotvec, quat_multiply
from services.robot_io.robot import AppliedAction, Robot, RobotState
from services.robot_io.safety import apply_safety
from services.robot_io.twin.chain import Chain, add_table
from services.robot_io.twin.config import TwinConfig


@dataclass
class Observation:
    """What the twin knows beyond a robot's state: the full 3D features and the health figures."""

    features: np.ndarray  # (m, 3) m
    grip_error_m: np.ndarray  # (2,) distance of each rod end from its gripper
    max_bend_rad: float  # largest joint bend from rest


class TwinRobot(Robot):
    config_class = TwinConfig
    name = "twin"
    physics_name = "pybullet"

    def __init__(self, config: TwinConfig | None = None, task: TaskSpec | None = None):
        config = config or TwinConfig()
        if task is not None and task.name != config.task:
            raise ValueError(f"task {task.name} does not match the config's task {config.task}")
        super().__init__(config, config.spec)
        self.config: TwinConfig = config
        self.limits = config.safety_limits()
        m = config.features
        self.feature_s_m = np.arange(1, m + 1) * config.dlo.length_m / (m + 1)
        self.client: int | None = None
        self.chain: Chain | None = None
        self.sim_time_s = 0.0
        self.last_problem = ""  # why the last step was undone ("" when it was not)
        self._pos = self._quat = None

    # ---- lifecycle --------------------------------------------------------------------------------------
    @property
    def is_connected(self) -> bool:
        return self.client is not None

    def connect(self) -> None:
        if self.client is None:
            self.client = pb.connect(pb.DIRECT)
        self.reset()

    def disconnect(self) -> None:
        if self.client is not None:
            pb.disconnect(physicsClientId=self.client)
        self.client = self.chain = None

    def start_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Gripper positions (2, 3) and orientations (2, 4) of the straight start, along +x."""
        cfg, half = self.config, self.config.dlo.length_m / 2
        z = cfg.placement.height_3d_m if self.task.l == 3 else cfg.dlo.diameter_m / 2
        cx, cy = cfg.placement.center_x_m, cfg.placement.center_y_m
        return np.array([[cx - half, cy, z], [cx + half, cy, z]]), np.array([[0, 0, 0, 1.0], [0, 0, 0, 1.0]])

    def home_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The straight start's pose, with the ends as far apart as the safety layer lets them be driven."""
        pos, quat = self.start_pose()
        mid, half = pos.mean(axis=0), (pos[1] - pos[0]) / 2
        span = float(np.linalg.norm(pos[1] - pos[0]))
        scale = min(1.0, self.limits.max_separation_m / span)
        return np.array([mid - scale * half, mid + scale * half]), quat

    def reset_object(self) -> RobotState:
        return self.reset()

    def reset(self) -> RobotState:
        """Rebuild the world with the object straight between the grippers (fresh and deterministic)."""
        if self.client is None:
            raise RuntimeError("connect() first")
        c, cfg, ph = self.client, self.config, self.config.physics
        pb.resetSimulation(physicsClientId=c)
        pb.setTimeStep(ph.step_s, physicsClientId=c)
        pb.setPhysicsEngineParameter(numSolverIterations=ph.solver_iterations, physicsClientId=c)
        spatial = self.task.l == 3
        pb.setGravity(0, 0, -ph.gravity_m_s2 / ph.mass_scale_3d if spatial else 0.0, physicsClientId=c)
        if not spatial and cfg.render_table:
            add_table(c)
        self._pos, self._quat = self.start_pose()
        self.chain = Chain(c, cfg.dlo, spatial, cfg.joints, ph, self._pos, self._quat, marker_s_m=self.feature_s_m)
        if spatial:
            for _ in range(round(ph.settle_3d_s / ph.step_s)):
                self.chain.step()
        self.sim_time_s = 0.0
        self.last_problem = ""
        return self.get_state()

    @property
    def ends_pos(self) -> np.ndarray:
        """Gripper positions (2, 3), m (a copy)."""
        return self._pos.copy()

    @property
    def ends_quat(self) -> np.ndarray:
        """Gripper orientations (2, 4), x y z w (a copy)."""
        return self._quat.copy()

    # ---- state ------------------------------------------------------------------------------------------
    def observe(self) -> Observation:
        chain = self._require()
        frames = chain.link_frames()
        return Observation(chain.points_at(self.feature_s_m, frames), chain.grip_errors(self._pos, frames),
                           float(chain.joint_bend().max()))

    def get_state(self) -> RobotState:
        obs = self.observe()
        return RobotState(ends_pos=self._pos.copy(), ends_quat=self._quat.copy(),
                          features=obs.features[:, : self.task.l].copy(), sim_time_s=self.sim_time_s)

    def health_problem(self, obs: Observation | None = None) -> str:
        """Why the object is not in a usable state ("" when it is)."""
        obs = obs or self.observe()
        lim = self.config.health
        worst = int(np.argmax(obs.grip_error_m))
        if obs.grip_error_m[worst] > lim.max_grip_error_m:
            return f"end {worst} pulled {obs.grip_error_m[worst] * 1000:.1f} mm off its gripper"
        if obs.max_bend_rad > lim.max_joint_bend_rad:
            return f"a joint bent {obs.max_bend_rad:.2f} rad (limit {lim.max_joint_bend_rad:.2f})"
        return ""

    # ---- motion -----------------------------------------------------------------------------------------
    def send_action(self, r_dot: np.ndarray, duration_s: float = CONTROL_PERIOD_S) -> AppliedAction:
        """Apply ṙ (task DoF order) for `duration_s` after the safety layer; ValueError for NaN or wrong length."""
        self._require()
        if not 0 < duration_s <= 1.0:
            raise ValueError(f"duration_s must be in (0, 1] s, got {duration_s}")
        applied, reasons = apply_safety(self.task, r_dot, self._pos, self.limits, duration_s)
        before = (self._snapshot(), self._pos.copy(), self._quat.copy())
        self._advance(end_twists(self.task, applied), duration_s)
        self.last_problem = self.health_problem()
        if self.last_problem:
            snap, self._pos, self._quat = before
            self._restore(snap)
            self._advance(np.zeros((2, 6)), duration_s)
            reasons = reasons + [f"step undone: {self.last_problem}"]
            applied = np.zeros(self.task.n)
        self.sim_time_s += duration_s
        return AppliedAction(r_dot=applied, clipped=bool(reasons), reasons=reasons)

    def hold(self, duration_s: float) -> None:
        """Keep the grippers still for `duration_s` (the object settles)."""
        self._require()
        self._advance(np.zeros((2, 6)), duration_s)
        self.sim_time_s += duration_s

    def stop(self) -> None:
        """The twin's grippers have no momentum: nothing moves between commands."""

    def _advance(self, twists: np.ndarray, duration_s: float) -> None:
        chain, dt = self.chain, self.config.physics.step_s
        steps = max(1, round(duration_s / dt))
        moving = [bool(np.any(twists[e] != 0)) for e in range(2)]
        if any(moving):
            # exact gripper poses at each physics step of the constant twist, computed up front
            t = dt * np.arange(1, steps + 1)[:, None, None]
            pos = self._pos[None] + twists[None, :, :3] * t
            quat = quat_multiply(quat_from_rotvec(twists[None, :, 3:] * t), self._quat[None])
            pos_l, quat_l = pos.tolist(), quat.tolist()
            grips = chain.grips
            max_force = self.config.physics.grip_max_force_n
            for k in range(steps):
                for e in (0, 1):
                    if moving[e]:
                        pb.changeConstraint(grips[e], jointChildPivot=pos_l[k][e], jointChildFrameOrientation=quat_l[k][e],
                                            maxForce=max_force, physicsClientId=self.client)
                chain.step()
            self._pos, self._quat = integrate_pose(self._pos, self._quat, twists, steps * dt)
        else:
            for _ in range(steps):
                chain.step()

    def _snapshot(self):
        """The object's full state, for `_restore` (the grippers' poses are the robot's own)."""
        return self.chain.snapshot()

    def _restore(self, snap) -> None:
        """Put the object and the grippers back as `_snapshot` found them (with `self._pos`, `self._quat`)."""
        self.chain.restore(snap)
        self.chain.set_grippers(self._pos, self._quat)

    def _require(self) -> Chain:
        if self.chain is None:
            raise RuntimeError("the twin is not connected: call connect() first")
        return self.chain
