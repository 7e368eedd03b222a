"""What one control tick acts on and what it asks the estimator, as pure functions that the controller, the
replay's re-run and the estimator (which builds the same request itself to push Ĵ: services/estimator/pusher.py)
all call: the tick's Sample, the transition that led to it, the target error and the Jacobian request.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from schemas.messages import EndEffectorState, FeaturePositions, JacobianRequest, Transition
from services.core.choices import ClockName
from services.core.pairing import capture_time_ns


def target_error(positions: np.ndarray, desired: np.ndarray, targets: list[int]) -> np.ndarray:
    """Δxᶜ = xᶜ − xᶜ_desired, (|C|, l), m: current minus desired, for the target features in order."""
    x = np.asarray(positions, dtype=float)
    return x[list(targets)] - np.asarray(desired, dtype=float)


def task_error_norm(delta: np.ndarray) -> float:
    """Euclidean norm of the stacked target error, m."""
    return float(np.linalg.norm(np.asarray(delta, dtype=float).reshape(-1)))


@dataclass(frozen=True)
class Sample:
    """What the controller knows at one tick."""

    positions: np.ndarray      # (m, l) all features, m
    ends_pos: np.ndarray       # (2, 3) m
    ends_quat: np.ndarray      # (2, 4) x y z w
    r_dot_applied: np.ndarray  # (n,) the velocity applied during the step that led here
    time_s: float              # when the features were taken (sim time on the twin), s
    step: int | None = None    # twin step of the features (lockstep), if known
    state_step: int | None = None  # twin step of the robot state, if known
    commanded: np.ndarray | None = None  # (n,) what had been commanded for the step that led here (None: the
    #                                      stepper's last command, as in process without actuation delay)


def sample_of(state: EndEffectorState, features: FeaturePositions, positions: np.ndarray, clock: ClockName,
              period_s: float, commanded: np.ndarray | None = None) -> Sample:
    """The tick's Sample from the messages it acts on, as a controller on `clock` with the control period
    `period_s` (s) sees it (the service, `dlo replay rerun` and the estimator's push alike): on wall clock the features' time is their capture time (the state given is the
    one of that instant: services/core/pairing.py); in lockstep their sim time on the twin (or their
    step × the period), else their stamp. `commanded`: the command of the state's command_seq
    (pairing.SentCommands)."""
    if clock == "wall":
        time_s = capture_time_ns(features) * 1e-9
    elif features.sim_time_s is not None:
        time_s = float(features.sim_time_s)
    elif features.step is not None:
        time_s = features.step * period_s
    else:
        time_s = features.stamp_ns * 1e-9
    return Sample(positions=positions, ends_pos=np.asarray(state.ends_pos, dtype=float),
                  ends_quat=np.asarray(state.ends_quat, dtype=float),
                  r_dot_applied=np.asarray(state.r_dot_applied, dtype=float), time_s=time_s, step=features.step,
                  state_step=state.step, commanded=commanded)


def transition(prev: Sample | None, cur: Sample, period_s: float) -> Transition | None:
    """What happened over the last step: ẋ by finite difference of the features, ṙ as applied.

    None when there is no contiguous previous sample: a step was missed, the state is not of the
    features' step, or the time between them is not about one period."""
    if prev is None:
        return None
    if prev.step is not None and cur.step is not None and (cur.step != prev.step + 1 or cur.state_step != cur.step):
        return None
    dt = cur.time_s - prev.time_s
    if not 0.5 * period_s <= dt <= 1.5 * period_s or prev.positions.shape != cur.positions.shape:
        return None
    x_dot = (cur.positions - prev.positions) / dt
    return Transition(x_dot=x_dot.tolist(), r_dot=cur.r_dot_applied.tolist(), dt_s=dt)


def jacobian_request(task: str, goal_id: str, targets: list[int], desired: np.ndarray, prev: Sample | None,
                     sample: Sample, period_s: float, online: bool, online_below_m: float | None,
                     tick: int | None = None) -> JacobianRequest:
    """The estimator query of a tick at `sample` of a goal (`targets`, their `desired` positions (|C|, l), m):
    the state, the task error and the transition from `prev`; the online update asked for when `online` and
    the task error is under `online_below_m` (m; None: at any error)."""
    delta = target_error(sample.positions, desired, targets)
    near = online_below_m is None or float(np.linalg.norm(delta)) < online_below_m
    return JacobianRequest(task=task, goal_id=goal_id, positions=sample.positions.tolist(),
                           ends_pos=sample.ends_pos.tolist(), ends_quat=sample.ends_quat.tolist(),
                           targets=targets, task_error=delta.tolist(), transition=transition(prev, sample, period_s),
                           online=online and near, tick=tick)
