"""Goal validation: is a goal shape something this object, in this workspace, can take?

Each check fails with a reason a person can act on. Pure: the controller service and the eval
harness call it with what they know of the object.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
from pydantic import BaseModel, Field, ValidationError

from schemas.messages import GoalShape
from services.core.rig_limits import RigLimits


class GoalRejected(ValueError):
    """A goal that cannot be run; str(e) is the reason, written for the operator."""


class ObjectLimits(BaseModel):
    """What a goal is checked against: the object's features and length, and the workspace box."""

    m: int = Field(8, ge=1, description="number of features on the object")
    l: int = Field(2, ge=2, le=3, description="coordinates per feature position (2: x, y; 3: x, y, z)")
    length_m: float | None = Field(None, gt=0, description="object length, m (None: the length check is skipped)")
    workspace_min_m: tuple[float, float, float] = Field(default_factory=lambda: RigLimits().workspace_min_m,
                                                        description="low corner of the box, m")
    workspace_max_m: tuple[float, float, float] = Field(default_factory=lambda: RigLimits().workspace_max_m,
                                                        description="high corner of the box, m")
    stretch_slack: float = Field(0.02, ge=0, description="relative slack on the arc-length check (model error, noise)")
    stretch_slack_m: float = Field(0.005, ge=0, description="absolute slack on the arc-length check, m")


@dataclass(frozen=True)
class ValidGoal:
    goal_id: str
    targets: list[int]
    desired: np.ndarray  # (|C|, l), m
    tolerance_m: float
    time_budget_s: float


def feature_arc_m(index: int, m: int, length_m: float) -> float:
    """Arc length from end 0 to feature `index` when m features are spread evenly, the ends excluded."""
    return (index + 1) * length_m / (m + 1)


def goal_id_of(payload: bytes) -> str:
    """The goal_id of a payload that failed to validate, if one can be read from it ('' otherwise)."""
    try:
        data = json.loads(payload)
    except (ValueError, UnicodeDecodeError):
        return ""
    gid = data.get("goal_id") if isinstance(data, dict) else None
    return gid[:100] if isinstance(gid, str) else ""


def parse_goal(payload: bytes) -> GoalShape:
    """Decode a goal from the wire; malformed JSON or a schema error raises GoalRejected with the why."""
    try:
        return GoalShape.model_validate_json(payload)
    except ValidationError as e:
        first = e.errors()[0]
        where = ".".join(str(p) for p in first.get("loc", ()))
        detail = f"{where + ': ' if where else ''}{first.get('msg', '')}"
    except Exception as e:  # noqa: BLE001 - bytes from the network may break the decoder in any way
        detail = f"{type(e).__name__}: {e}"
    raise GoalRejected(f"the goal is not a valid dlo.GoalShape/v1 message ({detail}); "
                       "see `dlo schemas export` for its JSON Schema")


def validate_goal(goal: GoalShape, limits: ObjectLimits) -> ValidGoal:
    """The goal as arrays, or GoalRejected: sizes, finiteness, target indices, workspace, object length."""
    m, l = limits.m, limits.l
    targets = list(range(m)) if goal.targets is None else list(goal.targets)
    if goal.targets is None and len(goal.positions) != m:
        raise GoalRejected(f"{len(goal.positions)} desired positions for {m} features: give one per feature, "
                           f"or list the features they are for in `targets`")
    unknown = [t for t in targets if not 0 <= t < m]
    if unknown:
        raise GoalRejected(f"target indices {unknown} do not exist: the object has {m} features, 0 to {m - 1}")
    if len(targets) != len(goal.positions):
        raise GoalRejected(f"{len(targets)} target indices but {len(goal.positions)} desired positions")
    desired = np.asarray(goal.positions, dtype=float)
    if desired.ndim != 2 or desired.shape[1] != l:
        width = desired.shape[1] if desired.ndim == 2 else "?"
        raise GoalRejected(f"desired positions have {width} coordinates; this task needs {l} (x, y{', z' if l == 3 else ''})")
    if not np.all(np.isfinite(desired)):
        raise GoalRejected("desired positions contain NaN or infinity")
    _check_workspace(desired, limits)
    if limits.length_m is not None:
        _check_length(targets, desired, goal, limits)
    return ValidGoal(goal.goal_id, targets, desired, goal.tolerance_m, goal.time_budget_s)


def _check_workspace(desired: np.ndarray, limits: ObjectLimits) -> None:
    lo = np.asarray(limits.workspace_min_m[: limits.l])
    hi = np.asarray(limits.workspace_max_m[: limits.l])
    outside = np.nonzero(np.any((desired < lo) | (desired > hi), axis=1))[0]
    if outside.size:
        k = int(outside[0])
        box = " × ".join(f"[{a:g}, {b:g}]" for a, b in zip(lo, hi))
        raise GoalRejected(f"desired position {k} {np.round(desired[k], 3).tolist()} m is outside the workspace "
                           f"{box} m ({outside.size} of {len(desired)} positions are outside)")


def _check_length(targets: list[int], desired: np.ndarray, goal: GoalShape, limits: ObjectLimits) -> None:
    """No two points may be further apart than the length of object between them (it cannot stretch)."""
    L, m = limits.length_m, limits.m
    arcs = [feature_arc_m(t, m, L) for t in targets]
    points = list(desired)
    names = [f"feature {t}" for t in targets]
    if goal.ends_pos is not None:
        ends = np.asarray(goal.ends_pos, dtype=float)[:, : limits.l]
        arcs, points, names = [0.0, *arcs, L], [ends[0], *points, ends[1]], ["end 0", *names, "end 1"]
    worst, pair = 0.0, None
    for i in range(len(points)):
        for j in range(i + 1, len(points)):
            arc = abs(arcs[j] - arcs[i])
            chord = float(np.linalg.norm(points[j] - points[i]))
            excess = chord - (arc * (1 + limits.stretch_slack) + limits.stretch_slack_m)
            if excess > worst:
                worst, pair = excess, (i, j, chord, arc)
    if pair is not None:
        i, j, chord, arc = pair
        raise GoalRejected(f"the goal over-stretches the object: {names[i]} and {names[j]} are {chord * 100:.1f} cm "
                           f"apart but only {arc * 100:.1f} cm of object (length {L:g} m) lies between them")


def observed_length_m(ends_pos: np.ndarray, positions: np.ndarray) -> float:
    """Length of the polyline end 0 → features → end 1, m: a lower bound of the object's length."""
    positions = np.asarray(positions, dtype=float)
    ends = np.asarray(ends_pos, dtype=float)[:, : positions.shape[1]]
    path = np.vstack([ends[0], positions, ends[1]])
    return float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
