"""The WLS baseline: a purely online Jacobian, after Lagneau, Krupa & Marchal (RA-L 2020).

No offline model. At the start of a goal each DoF is moved in turn (+a for k steps, then −a for k steps)
and the Jacobian is fitted to those transitions; from then on it is refitted every step by weighted
least squares over a sliding window of the last transitions, newer ones weighing more:

    Ĵ = argmin_J  Σ_i λ^age(i) ‖ẋ_i − J ṙ_i‖²  +  ‖(J − Ĵ_prev) D^½‖²_F

D = ridge · diag(a²) keeps Ĵ where the window's motions do not reach (a controlled run rarely excites
every DoF). Pure NumPy; `WLSJacobian.handle` answers a JacobianRequest as the estimator service does.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from pydantic import BaseModel, Field

from schemas.messages import JacobianReply, JacobianRequest
from schemas.tasks import TaskSpec, task_spec


class WLSConfig(BaseModel):
    """Parameters of the WLS baseline."""

    window: int = Field(20, ge=1, description="transitions in the sliding window (10 Hz: 2 s)")
    forgetting: float = Field(0.9, gt=0, le=1, description="λ: a transition's weight is λ^age, age in steps")
    ridge: float = Field(0.1, ge=0, description="weight of the pull toward the previous estimate, × a² per DoF")
    probe_linear_m_s: float = Field(0.02, gt=0, description="a on linear DoF during the initial probe, m/s")
    probe_angular_rad_s: float = Field(0.2, gt=0, description="a on angular DoF during the initial probe, rad/s")
    probe_steps: int = Field(2, ge=1, description="k: steps of +a, then of −a, per DoF")
    min_r_dot: float = Field(1e-6, ge=0, description="a transition with ‖ṙ‖ below this carries nothing and is not kept")


def probe_schedule(task: TaskSpec, cfg: WLSConfig) -> list[np.ndarray]:
    """The initial motions: for each DoF in turn, k steps of +a then k steps of −a (2·k·n velocity vectors)."""
    amp = np.where(task.angular_mask, cfg.probe_angular_rad_s, cfg.probe_linear_m_s)
    out = []
    for i in range(task.n):
        for sign in (1.0, -1.0):
            r = np.zeros(task.n)
            r[i] = sign * amp[i]
            out += [r.copy() for _ in range(cfg.probe_steps)]
    return out


def wls_fit(x_dot: np.ndarray, r_dot: np.ndarray, weights: np.ndarray, prior: np.ndarray,
            damping: np.ndarray) -> np.ndarray:
    """argmin_J Σ w_i ‖ẋ_i − J ṙ_i‖² + Σ_j d_j ‖J[:, j] − prior[:, j]‖²; x_dot (N, p), r_dot (N, n) → J (p, n).

    With d = 0 and excited DoF this is plain weighted least squares."""
    X, R, w = np.asarray(x_dot, float), np.asarray(r_dot, float), np.asarray(weights, float)
    D = np.diag(np.asarray(damping, float))
    A = (R * w[:, None]).T @ R + D            # (n, n)
    B = (X * w[:, None]).T @ R + prior @ D    # (p, n)
    return np.linalg.lstsq(A.T, B.T, rcond=None)[0].T


class WLSJacobian:
    """Sliding-window WLS estimate of the full Jacobian (m·l, n); one goal at a time (a new goal id resets)."""

    def __init__(self, task: str, m: int, config: WLSConfig | None = None):
        self.spec = task_spec(task)
        self.m, self.l, self.n = m, self.spec.l, self.spec.n
        self.config = config or WLSConfig()
        amp = np.where(self.spec.angular_mask, self.config.probe_angular_rad_s, self.config.probe_linear_m_s)
        self.damping = self.config.ridge * amp ** 2
        self.schedule = probe_schedule(self.spec, self.config)
        self.goal_id = ""
        self.reset()

    @property
    def version(self) -> str:
        c = self.config
        return f"wls(window={c.window}, λ={c.forgetting:g}, ridge={c.ridge:g})"

    def reset(self) -> None:
        self.J = np.zeros((self.m * self.l, self.n))
        self.window: deque = deque(maxlen=self.config.window)
        self.probe: list = []   # transitions of the initial probe
        self.probe_left = len(self.schedule)
        self.initialised = False
        self.update_count = 0

    def probe_command(self) -> np.ndarray | None:
        """The next initial motion, or None once all DoF have been moved."""
        if self.probe_left == 0:
            return None
        r = self.schedule[len(self.schedule) - self.probe_left]
        self.probe_left -= 1
        return r.copy()

    def learn(self, x_dot: np.ndarray, r_dot: np.ndarray) -> bool:
        """Add one transition (ẋ (m, l) m/s, ṙ (n,)); True when Ĵ changed."""
        x = np.asarray(x_dot, float).reshape(-1)
        r = np.asarray(r_dot, float)
        if float(np.linalg.norm(r)) < self.config.min_r_dot or not (np.isfinite(x).all() and np.isfinite(r).all()):
            return False
        if not self.initialised:
            self.probe.append((x, r))
            if self.probe_left > 0:
                return False
            X, R = map(np.array, zip(*self.probe))
            self.J = wls_fit(X, R, np.ones(len(R)), self.J, np.zeros(self.n) + 1e-12)
            self.initialised = True
            self.window.extend(self.probe[-self.config.window:])
        else:
            self.window.append((x, r))
            X, R = map(np.array, zip(*self.window))
            ages = np.arange(len(R))[::-1]
            self.J = wls_fit(X, R, self.config.forgetting ** ages, self.J, self.damping)
        self.update_count += 1
        return True

    def handle(self, request: JacobianRequest) -> JacobianReply:
        """Learn from the request's transition, then answer Ĵᶜ for its targets (rows target by target)."""
        reset = bool(request.goal_id) and request.goal_id != self.goal_id
        if reset:
            self.reset()
            self.goal_id = request.goal_id
        updated = False
        if request.transition is not None:
            updated = self.learn(np.asarray(request.transition.x_dot), np.asarray(request.transition.r_dot))
        J = self.J.reshape(self.m, self.l, self.n)[list(request.targets)].reshape(-1, self.n)
        return JacobianReply(targets=list(request.targets), jacobian=J.tolist(), model_version=self.version,
                             update_count=self.update_count, updated=updated, reset=reset)
