"""The settings of the reported results, per task: the defaults of `dlo controller`, `dlo estimator` and
`dlo eval`, so that the stack `dlo up` starts behaves as results/README.md measured it.

They were chosen on tuning goals never used for the reported runs (results/run_tuning.sh):
- planar tasks (2d, real2d): a start phase that bends the object toward the goal's side, and online
  updates only within 10 cm of the goal (far from it the path is bistable and an update can flip it);
- 3d: no branches to flip, so updates throughout with η2 = 200, and damped least squares (λ = 0.02) so a
  near-singular Ĵ does not ask for large gripper rotations;
- every task: refused steps block their direction for a while, and an update removes at most 10 % of the
  approximation error at a fixed state;
- 3d, for goals in sequence on any object: the object's twist and the rig's stretch limit in the law, the
  approach for far or twisted goals, and recoveries only when they can help (SPATIAL_LIMITS).
The pydantic models keep the paper's plain values as their own defaults; these are layered on top.
"""

from __future__ import annotations

from schemas.tasks import task_spec


def _planar(task: str) -> bool:
    return task_spec(task).l == 2


def controller_settings(task: str) -> dict:
    """Fields of ControllerConfig (nested as dicts) for `task`."""
    planar = _planar(task)
    settings = {"start": {"enabled": planar}, "crossing": {"enabled": planar}, "approach": {"enabled": planar},
                "stuck": {"enabled": True},
                "refusals": {"enabled": True},
                "online_below_m": 0.1 if planar else None, "law": {"pinv_damping": 0.0 if planar else 0.02}}
    if not planar:
        return merged(settings, SPATIAL_LIMITS)
    return settings


SPATIAL_LIMITS = {"twist": {"enabled": True}, "stretch": {"enabled": True}, "approach": {"first_above_m": 0.5},
                  "stuck": {"min_time_left_s": 6.0}, "refusals": {"in_law": True}}
"""3D goals in sequence (chosen on the tuning objects random-5005 and random-5024, 60 goals each, in
sequence; results/README.md, "3D goals in sequence on other objects"): eq. 13 neither winds the object past 2.5 rad of twist nor stretches it
past the rig's separation, the approach unwinds it and opens any goal over 50 cm away, and no recovery starts
with under 6 s of the budget left. Refused directions are limits in the law (chosen on ood-5149 and ood-5038,
40 goals each in sequence, results/tuning/3d-sequence-ood-*: 29 -> 37 and 38 -> 40 of 40; short stiff objects
load the twin's end-0 grip to its limit, and eq. 13 solved again without the refused direction keeps making
progress where losing its share stalled)."""


def online_settings(task: str) -> dict:
    """Fields of the estimator's OnlineConfig for `task`."""
    return {"eta2": 50.0 if _planar(task) else 200.0, "max_step_gain": 0.1}


def merged(base: dict, over: dict) -> dict:
    """`base` with `over` laid on top, nested dicts merged key by key."""
    out = dict(base)
    for key, value in over.items():
        out[key] = merged(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out
