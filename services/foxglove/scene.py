"""The 3D view of a tick: the object's shape against the goal's, as a Foxglove SceneUpdate (no I/O).

Entity "shape": the feature positions joined end to end (blue), a sphere on each; entity "goal": the desired
positions of the target features (green spheres, joined when the goal covers every feature); entity
"ends": the grippers (orange). Planar tasks are drawn at z = 0. Units: m, in the world frame "world".
"""

from __future__ import annotations

import numpy as np
from foxglove.messages import (Color, LinePrimitive, LinePrimitiveLineType, Point3, Pose, Quaternion, SceneEntity,
                               SceneUpdate, SpherePrimitive, Timestamp, Vector3)

FRAME = "world"
SHAPE_RGBA = (0.2, 0.45, 1.0, 1.0)
GOAL_RGBA = (0.1, 0.8, 0.3, 0.9)
ENDS_RGBA = (1.0, 0.55, 0.1, 1.0)
FEATURE_DIAMETER_M = 0.015
END_DIAMETER_M = 0.03


def _xyz(rows) -> np.ndarray:
    """(k, 3) of rows of x, y[, z] (z = 0 when planar)."""
    a = np.asarray(rows, dtype=float).reshape(len(rows), -1)
    return np.pad(a, ((0, 0), (0, 3 - a.shape[1]))) if a.shape[1] < 3 else a[:, :3]


def _points(rows) -> list[Point3]:
    return [Point3(x=float(x), y=float(y), z=float(z)) for x, y, z in _xyz(rows)]


def _spheres(rows, diameter_m: float, rgba) -> list[SpherePrimitive]:
    return [SpherePrimitive(pose=Pose(position=Vector3(x=float(x), y=float(y), z=float(z)),
                                      orientation=Quaternion(x=0, y=0, z=0, w=1)),
                            size=Vector3(x=diameter_m, y=diameter_m, z=diameter_m), color=Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3]))
            for x, y, z in _xyz(rows)]


def _line(points: list[Point3], rgba, thickness_m: float = 0.006) -> LinePrimitive:
    return LinePrimitive(type=LinePrimitiveLineType.LineStrip, thickness=thickness_m, scale_invariant=False,
                         points=points, color=Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3]))


def _entity(entity_id: str, stamp_ns: int, lines=(), spheres=()) -> SceneEntity:
    ts = Timestamp(sec=stamp_ns // 10**9, nsec=stamp_ns % 10**9)
    return SceneEntity(timestamp=ts, frame_id=FRAME, id=entity_id, lines=list(lines), spheres=list(spheres))


def shape_scene(stamp_ns: int, positions, ends_pos=None, goal_positions=None, goal_targets=None) -> SceneUpdate:
    """The SceneUpdate of the object's `positions` (m, l), its ends (2, 3) and the goal's desired positions."""
    entities = [_entity("shape", stamp_ns, [_line(_points(positions), SHAPE_RGBA)],
                        _spheres(positions, FEATURE_DIAMETER_M, SHAPE_RGBA))]
    if ends_pos is not None:
        entities.append(_entity("ends", stamp_ns, spheres=_spheres(ends_pos, END_DIAMETER_M, ENDS_RGBA)))
    if goal_positions is not None and len(goal_positions):
        whole = goal_targets is None or list(goal_targets) == list(range(len(positions)))
        entities.append(_entity("goal", stamp_ns, [_line(_points(goal_positions), GOAL_RGBA)] if whole else [],
                                _spheres(goal_positions, FEATURE_DIAMETER_M, GOAL_RGBA)))
    return SceneUpdate(entities=entities)
