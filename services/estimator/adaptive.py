"""The offline RBFN plus the online update law (eq. 14): what the controller asks for Ĵ^c each step.

    est = load_adaptive("2d")                      # the shipped model of the task
    J = est.jacobian(positions, ends_pos, ends_quat, targets)          # (|C|·l, n)
    est.update(positions, ends_pos, ends_quat, targets, x_dot, r_dot, task_error, dt_s=0.1)
    est.reset()                                    # back to the offline weights (start of a goal)

Only the output weights Ŵ adapt; centres and widths stay as trained (paper §III-C). NumPy, except the
rank-one weight update, which runs as torch's BLAS `addr_` on the same memory.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from pydantic import BaseModel, ConfigDict, Field

from schemas.paper import CONTROL_PERIOD_S
from schemas.tasks import task_spec
from services.estimator import core
from services.estimator.model import RBFNModel, load_checkpoint, shipped_model_path


class OnlineConfig(BaseModel):
    """Online learning (eq. 14). Defaults: the paper's simulation values and the planning findings."""

    # inf (max_step_gain: the paper's plain law) survives JSON as Infinity, not as null
    model_config = ConfigDict(ser_json_inf_nan="constants")

    enabled: bool = Field(True, description="false: `update` never changes the weights (offline model only)")
    eta1: float = Field(1e-3, ge=0, description="η1, gain of the task-error term Δx")
    eta2: float = Field(50.0, ge=0, description="η2, gain of the approximation-error term e (the paper's real rig used 200)")
    max_speed_per_length_1_s: float = Field(
        0.6, gt=0, description="skip a transition when ‖ẋ‖ (all features stacked, m/s) ≥ this × object length (m); "
                               "0.6 is the authors' 0.3 m/s for their 0.5 m rod")
    hold_off_s: float = Field(
        2.0, ge=0, description="after a reset, learn nothing until this much motion time has passed, s: early "
                               "updates at the straight start can flip the side a planar object buckles to")
    min_r_dot: float = Field(1e-6, ge=0, description="‖ṙ‖ below this carries nothing to learn")
    max_step_gain: float = Field(
        1.0, gt=0, description="cap on γ = dt·η2·‖θ‖²·‖ṙ‖², the share of the approximation error one step removes "
                               "at a fixed state: larger steps are shortened so an update never over-corrects "
                               "(γ > 2 diverges); use inf for the paper's plain law")


@dataclass(frozen=True)
class PlannedUpdate:
    """What eq. 14 does with one transition, computed and not yet applied (AdaptiveJacobian.apply): the
    estimator's push answers with Ĵ as if applied and applies it only once the controller has used it."""

    state_key: bytes | None
    elapsed_s: float                    # the motion time since the reset once applied, s
    skip_reason: str                    # why the weights do not change ("": they do)
    rates: np.ndarray | None = None     # a of the rank-one step a θᵀ (m·n·l,)
    theta: np.ndarray | None = None     # θ at the state (q,)
    step_s: float = 0.0                 # the integration step, s
    vec: np.ndarray | None = None       # Ŵθ at the state once applied
    revision: int = 0                   # of the weights it was planned on

    @property
    def learns(self) -> bool:
        return not self.skip_reason


class AdaptiveJacobian:
    """Ĵ(φ) = Ŵ θ(φ) with Ŵ adapted online. Not thread-safe: one caller at a time."""

    def __init__(self, model: RBFNModel, config: OnlineConfig | None = None):
        if model.representation != "relative":
            raise ValueError("online estimation needs a model trained on the relative state φ")
        self.model = model
        self.config = config or OnlineConfig()
        self._m, self._l, self._n = model.m, model.l, model.n
        self._angular = np.array(task_spec(model.task).angular_mask) if model.angular_scale == "length" else None
        self._version = model.version          # a hash of the offline weights: compute it once
        self._offline = np.ascontiguousarray(model.weights, dtype=np.float64)
        self._weights = self._offline.copy()
        self._w2 = self._weights.reshape(-1, self._weights.shape[2])          # view (m·n·l, q)
        # rank-one add through BLAS ger on the same memory: 4x faster than a NumPy broadcast at q = 256
        self._w2_t = torch.from_numpy(self._w2)
        self._centres = np.ascontiguousarray(model.centres, dtype=np.float64)
        self._widths = np.ascontiguousarray(model.widths, dtype=np.float64)
        self._centres_sq = (self._centres * self._centres).sum(1)
        self._state_key: bytes | None = None    # the state θ and vec belong to
        self._theta = np.zeros(model.q)
        self._vec = np.zeros(self._w2.shape[0])  # Ŵ θ for the current weights
        self._length_m = 0.0                     # object length estimate at the state
        self._scales = np.ones(self._n)          # s of J = J' diag(s) at the state (ones: plain J)
        self.last_skip_reason = ""
        self._revision = 0  # counts every change of the weights (PlannedUpdate.revision)
        self.reset()

    @property
    def weights(self) -> np.ndarray:
        """Ŵ (m, n·l, q) as adapted so far (change it only through `update`, `reset` or `restore`)."""
        return self._weights

    @property
    def task(self) -> str:
        return self.model.task

    @property
    def m(self) -> int:
        return self._m

    @property
    def l(self) -> int:
        return self._l

    @property
    def n(self) -> int:
        return self._n

    @property
    def update_count(self) -> int:
        """Online updates applied since the last reset."""
        return self._update_count

    @property
    def elapsed_s(self) -> float:
        """Motion time (sum of dt of the transitions with moving ends) since the last reset, s."""
        return self._elapsed_s

    @property
    def version(self) -> str:
        """Identity of the offline weights this estimator started from."""
        return self._version

    def reset(self) -> None:
        """Back to the offline weights; the hold-off starts again."""
        self._weights[...] = self._offline
        self._state_key = None
        self._revision += 1
        self._update_count = 0
        self._elapsed_s = 0.0
        self.last_skip_reason = ""

    def restore(self, weights: np.ndarray, update_count: int, elapsed_s: float) -> None:
        """Resume adapted weights saved earlier (same model shape)."""
        if weights.shape != self._weights.shape:
            raise ValueError(f"weights of shape {weights.shape}; this model has {self._weights.shape}")
        self._weights[...] = weights
        self._state_key = None
        self._revision += 1
        self._update_count = int(update_count)
        self._elapsed_s = float(elapsed_s)

    def _at(self, positions, ends_pos, ends_quat) -> None:
        """Make θ and Ŵθ those of this state (cached: update then jacobian at one state costs one φ)."""
        x = np.asarray(positions, dtype=float)
        p = np.asarray(ends_pos, dtype=float)
        q = np.asarray(ends_quat, dtype=float)
        if x.shape != (self._m, self._l):
            raise ValueError(f"positions of shape {x.shape}; model {self.version} needs ({self._m}, {self._l})")
        if p.shape != (2, 3) or q.shape != (2, 4):
            raise ValueError(f"ends_pos {p.shape} / ends_quat {q.shape}; need (2, 3) and (2, 4)")
        key = x.tobytes() + p.tobytes() + q.tobytes()
        if key == self._state_key:
            return
        self._theta, self._vec, self._length_m, self._scales = self._evaluate(x, p, q)
        self._state_key = key

    def _evaluate(self, x: np.ndarray, p: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
        """θ, Ŵθ, the length estimate and the DoF scales at a state; nothing kept."""
        phi = core.state_representation(x, p, q)
        if not np.isfinite(phi).all():
            raise ValueError("the state is not finite")
        bad = core.degenerate_state(x, p)
        if bad:
            raise ValueError(f"degenerate state: {bad}")
        theta = core.rbf_features(phi, self._centres, self._widths, self._centres_sq)
        length_m = float(core.object_length_estimate(x, p))
        scales = core.dof_scales(length_m, self._angular) if self._angular is not None else self._scales
        return theta, self._w2 @ theta, length_m, scales

    def dry_run(self, positions, ends_pos, ends_quat, targets) -> np.ndarray:
        """Ĵ^c at a state computed in full (none of the cached state used, none kept, nothing learnt): it
        warms what the next request runs (services/realtime.py Rehearsal)."""
        x, p, q = (np.asarray(v, dtype=float) for v in (positions, ends_pos, ends_quat))
        _, vec, _, scales = self._evaluate(x, p, q)
        return core.target_jacobian(core.unvec_jacobians(vec, self._m, self._l), self._targets(targets)) * scales

    def _targets(self, targets) -> list[int]:
        t = [int(k) for k in targets]
        if not t or min(t) < 0 or max(t) >= self._m or len(set(t)) != len(t):
            raise ValueError(f"targets {t} must be distinct indices in [0, {self._m})")
        return t

    def jacobian(self, positions, ends_pos, ends_quat, targets) -> np.ndarray:
        """Ĵ^c (|C|·l, n) at the given state: l rows per target feature, in the order of `targets`."""
        targets = self._targets(targets)
        self._at(positions, ends_pos, ends_quat)
        return core.target_jacobian(core.unvec_jacobians(self._vec, self._m, self._l), targets) * self._scales

    def jacobian_after(self, planned: PlannedUpdate | None, positions, ends_pos, ends_quat, targets) -> np.ndarray:
        """Ĵ^c at the state as `planned` would leave it once applied (None: the weights as they are): the same
        numbers as `apply` then `jacobian`, the weights untouched."""
        if planned is None or planned.vec is None:
            return self.jacobian(positions, ends_pos, ends_quat, targets)
        targets = self._targets(targets)
        self._at(positions, ends_pos, ends_quat)
        return core.target_jacobian(core.unvec_jacobians(planned.vec, self._m, self._l), targets) * self._scales

    def update(self, positions, ends_pos, ends_quat, targets, x_dot, r_dot, task_error,
               dt_s: float = CONTROL_PERIOD_S) -> bool:
        """Apply eq. 14 for one transition; True when the weights changed (else `last_skip_reason` says why).

        positions/ends: the state the transition belongs to (the current one is a fine stand-in: φ moves
        little in one step); x_dot (m, l) m/s of all features; r_dot (n,); task_error (|C|, l) m = current
        minus desired positions of the targets (zeros when unknown); dt_s the step, s.
        """
        planned = self.plan_update(positions, ends_pos, ends_quat, targets, x_dot, r_dot, task_error, dt_s)
        self.apply(planned)
        return planned.learns

    def plan_update(self, positions, ends_pos, ends_quat, targets, x_dot, r_dot, task_error,
                    dt_s: float = CONTROL_PERIOD_S) -> PlannedUpdate:
        """What `update` would do with this transition (arguments as there), computed and not applied."""
        targets = self._targets(targets)
        x_dot = np.asarray(x_dot, dtype=float)
        r_dot = np.asarray(r_dot, dtype=float)
        task_error = np.asarray(task_error, dtype=float)
        if x_dot.shape != (self._m, self._l) or r_dot.shape != (self._n,) or task_error.shape != (len(targets), self._l):
            raise ValueError(f"x_dot {x_dot.shape}, r_dot {r_dot.shape}, task_error {task_error.shape}; need "
                             f"({self._m}, {self._l}), ({self._n},), ({len(targets)}, {self._l})")
        if not dt_s > 0:
            raise ValueError(f"dt_s must be positive, got {dt_s}")
        self._at(positions, ends_pos, ends_quat)
        cfg = self.config
        moving = float(np.sqrt(r_dot @ r_dot)) >= cfg.min_r_dot
        elapsed_s = self._elapsed_s + dt_s if moving else self._elapsed_s
        if not cfg.enabled:
            reason = "online learning disabled"
        elif not moving:
            reason = "no end motion"
        elif elapsed_s <= cfg.hold_off_s + 1e-9:
            reason = f"hold-off: {elapsed_s:.1f} s of {cfg.hold_off_s:.1f} s since reset"
        elif not np.isfinite(task_error).all():
            reason = "non-finite task error"
        else:
            reason = core.transition_guard(x_dot, r_dot, self._length_m, cfg.max_speed_per_length_1_s, cfg.min_r_dot)
        if reason:
            return PlannedUpdate(self._state_key, elapsed_s, reason, revision=self._revision)
        # eq. 14 acts on what the weights predict, J' (= J when unscaled), driven by ṙ' = diag(s) ṙ
        r_scaled = r_dot * self._scales
        J = core.unvec_jacobians(self._vec, self._m, self._l)
        a = core.online_update_rates(J, r_scaled, x_dot, task_error, targets, cfg.eta1, cfg.eta2).reshape(-1)
        step = core.online_step_s(self._theta, r_scaled, cfg.eta2, dt_s, cfg.max_step_gain)
        vec = self._vec + (step * float(self._theta @ self._theta)) * a        # = Ŵ_new θ, exactly
        return PlannedUpdate(self._state_key, elapsed_s, "", a, self._theta, step, vec, self._revision)

    def apply(self, planned: PlannedUpdate) -> None:
        """Make `planned` (of `plan_update`, on these weights: nothing applied since) happen."""
        if planned.revision != self._revision:
            raise ValueError("this update was planned on weights that have changed since")
        self._elapsed_s = planned.elapsed_s
        self.last_skip_reason = planned.skip_reason
        if not planned.learns:
            return
        self._w2_t.addr_(torch.from_numpy(planned.rates), torch.from_numpy(planned.theta), alpha=planned.step_s)
        if self._state_key == planned.state_key:
            self._vec = planned.vec
        else:
            self._state_key = None
        self._update_count += 1
        self._revision += 1


def load_adaptive(task: str, model_path: Path | str | None = None, config: OnlineConfig | None = None) -> AdaptiveJacobian:
    """An AdaptiveJacobian from a checkpoint (None: the shipped model of `task`); checks the task matches."""
    path = Path(model_path) if model_path is not None else shipped_model_path(task)
    if not path.exists():
        raise FileNotFoundError(f"no model at {path}; train one with `dlo train` or rebuild with `dlo models build`")
    model = load_checkpoint(path)
    if model.task != task:
        raise ValueError(f"{path} is a model of task {model.task!r}, not {task!r}")
    return AdaptiveJacobian(model, config)
