"""The settings of the reported results, per task: the defaults of `dlo controller`, `dlo estimator` and
`dlo eval`, so that the stack `dlo up` starts behaves as results/README.md measured it.

They were chosen on tuning goals never used for the reported runs (results/run_tuning.sh):
- planar tasks (2d, real2d): a start phase that bends the object toward the goal's side, and online
  updates only within 10 cm of the goal (far from it the path is bistable and an update can flip it);
- 3d: no branches to flip, so updates throughout with η2 = 200, and damped least squares (λ = 0.02) so a
  near-singular Ĵ does not ask for large gripper rotations;
- every task: refused steps block their direction for a while, and an update removes at most 10 % of the
  approximation error at a fixed state.
The pydantic models keep the paper's plain values as their own defaults; these are layered on top.
"""

from __future__ import annotations

from schemas.tasks import task_spec


def _planar(task: str) -> bool:
    return task_spec(task).l == 2


def controller_settings(task: str) -> dict:
    """Fields of ControllerConfig (nested as dicts) for `task`."""
    planar = _planar(task)
    return {"start": {"enabled": planar}, "crossing": {"enabled": planar}, "approach": {"enabled": planar},
            "stuck": {"enabled": True},
            "refusals": {"enabled": True},
            "online_below_m": 0.1 if planar else None, "law": {"pinv_damping": 0.0 if planar else 0.02}}


def online_settings(task: str) -> dict:
    """Fields of the estimator's OnlineConfig for `task`."""
    return {"eta2": 50.0 if _planar(task) else 200.0, "max_step_gain": 0.1}


def merged(base: dict, over: dict) -> dict:
    """`base` with `over` laid on top, nested dicts merged key by key."""
    out = dict(base)
    for key, value in over.items():
        out[key] = merged(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out
