"""The arm behind the stand-in: a UR arm moved by speedl at the controller's rate, with the stops a real
controller makes and the status it reports over RTDE. Pure: no sockets, no clock (the caller steps it)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from services.ur_sim.config import UrSimConfig
from services.ur_sim.kinematics import MODELS, flange_pose, frames_jacobian, inverse, joint_frames, solve_twist

# UR's codes, as RTDE reports them (robot_mode, safety_mode) and the bits of robot_status / safety_status
ROBOT_MODE_POWER_OFF, ROBOT_MODE_IDLE, ROBOT_MODE_RUNNING = 3, 5, 7
SAFETY_NORMAL, SAFETY_PROTECTIVE_STOP, SAFETY_ROBOT_EMERGENCY_STOP = 1, 3, 7
STATUS_POWER_ON, STATUS_PROGRAM_RUNNING = 0, 1
SAFETY_BIT_NORMAL, SAFETY_BIT_PROTECTIVE, SAFETY_BIT_ROBOT_ESTOP, SAFETY_BIT_EMERGENCY = 0, 2, 6, 7
SAFETY_BIT_STOPPED_DUE_TO_SAFETY = 10


def ramp(current: np.ndarray, target: np.ndarray, max_step: float) -> np.ndarray:
    """Move `current` towards `target` by at most `max_step` (norm), keeping the direction of the change."""
    delta = target - current
    size = math.sqrt(float(delta @ delta))
    return target.copy() if size <= max_step else current + delta * (max_step / size)


@dataclass
class ArmModel:
    """Joint angles, the TCP twist being driven, and the modes of the robot and its safety system."""

    config: UrSimConfig
    q: np.ndarray = field(default=None)  # rad
    qd: np.ndarray = field(default_factory=lambda: np.zeros(6))  # rad/s
    twist: np.ndarray = field(default_factory=lambda: np.zeros(6))  # TCP [v m/s, ω rad/s], base frame
    target_twist: np.ndarray = field(default_factory=lambda: np.zeros(6))
    acceleration_m_s2: float = 0.5  # towards target_twist (rotations: the same number in rad/s²)
    robot_mode: int = ROBOT_MODE_RUNNING
    safety_mode: int = SAFETY_NORMAL
    stop_reason: str = ""  # why the last protective or emergency stop happened
    stopped_at_s: float | None = None  # controller time of that stop
    time_s: float = 0.0  # controller time

    def __post_init__(self):
        self.dh = MODELS[self.config.model]
        self.q = np.asarray(self.q if self.q is not None else self.config.initial_q_rad, dtype=float)
        self.q_min = np.asarray(self.config.joint_min_rad, dtype=float)
        self.q_max = np.asarray(self.config.joint_max_rad, dtype=float)
        self.qd_max = np.asarray(self.config.max_joint_speed_rad_s, dtype=float)
        self._set_q(self.q)

    def _set_q(self, q: np.ndarray) -> None:
        self.q = q
        self.frames = joint_frames(self.dh, q)  # kept: the next step's Jacobian
        self.tcp_pose = flange_pose(self.frames)

    # ---- what the control script asks ---------------------------------------------------------------

    @property
    def can_move(self) -> bool:
        return self.robot_mode == ROBOT_MODE_RUNNING and self.safety_mode == SAFETY_NORMAL

    def speedl(self, twist: np.ndarray, acceleration_m_s2: float) -> None:
        self.target_twist = np.asarray(twist, dtype=float).copy() if self.can_move else np.zeros(6)
        self.acceleration_m_s2 = float(acceleration_m_s2)

    def stopl(self, deceleration_m_s2: float) -> None:
        self.target_twist = np.zeros(6)
        self.acceleration_m_s2 = float(deceleration_m_s2)

    def place(self, tcp_pose: np.ndarray) -> None:
        """Put the TCP at `tcp_pose` (at rest), or raise ValueError when the arm cannot reach it."""
        q = inverse(self.dh, np.asarray(tcp_pose, dtype=float), self.q)
        if q is None:
            raise ValueError(f"the {self.config.model} cannot reach the TCP pose {np.round(tcp_pose, 4).tolist()}")
        self.qd, self.twist, self.target_twist = np.zeros(6), np.zeros(6), np.zeros(6)
        self._set_q(q)

    def pose_within_safety_limits(self, tcp_pose: np.ndarray) -> bool:
        """What URScript's is_within_safety_limits(pose) answers: reachable within the joint limits, on the
        permitted side of every safety plane."""
        pose = np.asarray(tcp_pose, dtype=float)
        if self.plane_crossed(pose[:3]):
            return False
        q = inverse(self.dh, pose, self.q)
        return q is not None and bool(np.all((q >= self.q_min) & (q <= self.q_max)))

    def plane_crossed(self, position_m: np.ndarray) -> str:
        for plane in self.config.safety_planes:
            if float(np.dot(plane.normal, position_m)) < plane.offset_m:
                return plane.name
        return ""

    # ---- what the pendant, the safety system and the tests do ----------------------------------------

    def protective_stop(self, reason: str) -> None:
        if self.safety_mode == SAFETY_NORMAL:
            self._halt()
            self.safety_mode, self.stop_reason, self.stopped_at_s = SAFETY_PROTECTIVE_STOP, reason, self.time_s

    def emergency_stop(self, reason: str = "emergency stop pressed") -> None:
        self._halt()
        self.safety_mode, self.stop_reason, self.stopped_at_s = SAFETY_ROBOT_EMERGENCY_STOP, reason, self.time_s
        self.robot_mode = ROBOT_MODE_POWER_OFF

    def release_emergency_stop(self) -> None:
        """The button pulled out: the arm stays powered off until `power on` and `brake release`."""
        if self.safety_mode == SAFETY_ROBOT_EMERGENCY_STOP:
            self.safety_mode, self.stop_reason = SAFETY_NORMAL, ""

    def unlock_protective_stop(self) -> str:
        """'' when unlocked, else UR's reason for refusing."""
        if self.safety_mode != SAFETY_PROTECTIVE_STOP:
            return ""
        if self.stopped_at_s is not None and self.time_s - self.stopped_at_s < self.config.unlock_after_s:
            return (f"Cannot unlock protective stop until {self.config.unlock_after_s:g}s after occurrence. "
                    f"Always inspect cause of protective stop before unlocking")
        self.safety_mode, self.stop_reason = SAFETY_NORMAL, ""
        return ""

    def _halt(self) -> None:
        self.twist, self.target_twist, self.qd = np.zeros(6), np.zeros(6), np.zeros(6)

    # ---- one controller step -------------------------------------------------------------------------

    def step(self, dt_s: float) -> None:
        """Advance by dt_s: the twist ramps towards its target, the joints follow; crossing a joint limit, a joint
        or tool speed limit or a safety plane is a protective stop (the arm stops where it is)."""
        self.time_s += dt_s
        if not self.can_move:
            self._halt()
            return
        a = self.acceleration_m_s2 * dt_s
        twist = np.concatenate([ramp(self.twist[:3], self.target_twist[:3], a),
                                ramp(self.twist[3:], self.target_twist[3:], a)])
        if not np.any(twist):
            self.twist, self.qd = twist, np.zeros(6)
            return
        qd = solve_twist(frames_jacobian(self.frames), twist)
        q = self.q + qd * dt_s
        frames = joint_frames(self.dh, q)
        reason = self._violation(q, qd, twist, frames[-1, :3, 3])
        if reason:
            self.protective_stop(reason)
            return
        self.q, self.qd, self.twist, self.frames = q, qd, twist, frames
        self.tcp_pose = flange_pose(frames)

    def _violation(self, q: np.ndarray, qd: np.ndarray, twist: np.ndarray, position_m: np.ndarray) -> str:
        outside = np.flatnonzero((q < self.q_min) | (q > self.q_max))
        if outside.size:
            i = int(outside[0])
            return f"joint {i} position limit ({np.degrees(q[i]):.1f}°)"
        fast = np.flatnonzero(np.abs(qd) > self.qd_max)
        if fast.size:
            i = int(fast[0])
            return f"joint {i} speed limit ({abs(qd[i]):.2f} rad/s > {self.qd_max[i]:.2f})"
        speed = math.sqrt(float(twist[:3] @ twist[:3]))
        if speed > self.config.tool_speed_limit_m_s:
            return f"tool speed limit ({speed:.2f} m/s > {self.config.tool_speed_limit_m_s:.2f})"
        plane = self.plane_crossed(position_m)
        return f"safety plane '{plane}' crossed" if plane else ""

    # ---- what RTDE reports ---------------------------------------------------------------------------

    @property
    def tcp_speed_m_s(self) -> float:
        return float(np.linalg.norm(self.twist[:3]))

    def robot_status_bits(self, program_running: bool) -> int:
        bits = 1 << STATUS_POWER_ON if self.robot_mode != ROBOT_MODE_POWER_OFF else 0
        return bits | (1 << STATUS_PROGRAM_RUNNING if program_running else 0)

    def safety_status_bits(self) -> int:
        if self.safety_mode == SAFETY_PROTECTIVE_STOP:
            return 1 << SAFETY_BIT_PROTECTIVE | 1 << SAFETY_BIT_STOPPED_DUE_TO_SAFETY
        if self.safety_mode == SAFETY_ROBOT_EMERGENCY_STOP:
            return 1 << SAFETY_BIT_ROBOT_ESTOP | 1 << SAFETY_BIT_EMERGENCY | 1 << SAFETY_BIT_STOPPED_DUE_TO_SAFETY
        return 1 << SAFETY_BIT_NORMAL
