"""Feasible goal shapes, made as the paper made its 100 cases: from the straight start, the test object's own
random motion for a while, then hold still and keep the shape it settled in.

    gf = make_goals("2d", resolve_one("test"), count=100, seed=1)
    gf.save("goals.json");  gf = load_goals("goals.json")
    msg = gf.goal_message(3, goal_id="case-3")          # a schemas.messages.GoalShape

The file records the object, the start state and, per goal, the desired feature positions with the end
poses that produced them.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import numpy as np
from pydantic import BaseModel, Field

from schemas.messages import GoalShape
from schemas.paper import CONTROL_PERIOD_S, TIME_BUDGET_S, TOLERANCE_M
from schemas.tasks import DEFAULT_FEATURES, TaskName, task_spec
from services.robot_io.motion import MotionConfig, RandomMotion
from services.robot_io.parallel import WorkerPool, cached_twin, ordered
from services.core.choices import DEFAULT_PHYSICS, PhysicsName
from services.robot_io.twin.catalogue import DLOParams

Row = Annotated[list[float], Field(min_length=2, max_length=4)]
MOTION_S = (5.0, 15.0)
"""Range of the random motion before each goal, s (`dlo goals make --motion-s`)."""
SETTLE_S = 0.5
"""Hold still this long before keeping the shape, s."""


class StartState(BaseModel):
    ends_pos: list[Row] = Field(description="(2, 3) gripper positions, m")
    ends_quat: list[Row] = Field(description="(2, 4) gripper orientations, x y z w")
    positions: list[Row] = Field(description="(m, l) feature positions, m")


class Goal(BaseModel):
    index: int = Field(ge=0)
    positions: list[Row] = Field(description="(m, l) desired positions of all features, m")
    ends_pos: list[Row] = Field(description="(2, 3) gripper positions that produced the shape, m")
    ends_quat: list[Row] = Field(description="(2, 4) gripper orientations that produced it, x y z w")
    targets: list[int] = Field(description="indices of the target features (all by default)")
    motion_s: float = Field(description="length of the random motion that led here, s")


class GoalsFile(BaseModel):
    task: TaskName
    physics: PhysicsName = Field(DEFAULT_PHYSICS, description="the twin's engine that made the goals (and that "
                                                              "`dlo eval` runs them on unless told otherwise)")
    m: int
    object: DLOParams
    seed: int
    motion_s: tuple[float, float] = Field(description="range of the random motion per goal, s")
    settle_s: float = Field(description="hold still this long before keeping the shape, s")
    start: StartState
    goals: list[Goal]

    def goal_message(self, index: int, goal_id: str | None = None, tolerance_m: float = TOLERANCE_M,
                     time_budget_s: float = TIME_BUDGET_S) -> GoalShape:
        """The GoalShape of goal `index`: its target features' desired positions (and the end poses)."""
        goal = self.goals[index]
        return GoalShape(goal_id=goal_id or f"goal-{index}", targets=goal.targets,
                         positions=[goal.positions[t] for t in goal.targets], tolerance_m=tolerance_m,
                         time_budget_s=time_budget_s, ends_pos=goal.ends_pos, ends_quat=goal.ends_quat)

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".part")
        tmp.write_text(self.model_dump_json(indent=1))
        tmp.replace(path)
        return path


def load_goals(path: str | Path) -> GoalsFile:
    return GoalsFile.model_validate(json.loads(Path(path).read_text()))


def run_goal(task: str, dlo: DLOParams, m: int, seed: int, index: int, motion_s: tuple[float, float],
             settle_s: float, dt_s: float = CONTROL_PERIOD_S, motion: MotionConfig | None = None,
             physics: str = DEFAULT_PHYSICS) -> Goal:
    """Goal `index`: reset, random motion for a drawn duration, settle, read the shape (deterministic)."""
    return drive_to_goal(cached_twin(task, dlo, m, physics), task, dlo, seed, index, motion_s, settle_s, dt_s, motion)


def drive_to_goal(robot, task: str, dlo: DLOParams, seed: int, index: int, motion_s: tuple[float, float],
                  settle_s: float, dt_s: float = CONTROL_PERIOD_S, motion: MotionConfig | None = None) -> Goal:
    """`run_goal` on a given twin of `dlo` (it is reset first and left in the goal's shape)."""
    robot.reset()
    rng = np.random.default_rng([seed, index, 0x60A1])
    steps = int(round(rng.uniform(*motion_s) / dt_s))
    policy = RandomMotion(task_spec(task), dlo.length_m, rng, motion)
    for _ in range(steps):
        robot.send_action(policy.next(robot.ends_pos, robot.ends_quat, dt_s), dt_s)
        if robot.last_problem:
            policy.reject()
    robot.hold(settle_s)
    state = robot.get_state()
    return Goal(index=index, positions=state.features.tolist(), ends_pos=state.ends_pos.tolist(),
                ends_quat=state.ends_quat.tolist(), targets=list(range(len(state.features))), motion_s=steps * dt_s)


def _goal_job(job: tuple) -> tuple[int, Goal]:
    task, dlo_json, m, seed, index, motion_s, settle_s, physics = job
    return index, run_goal(task, DLOParams.model_validate_json(dlo_json), m, seed, index, motion_s, settle_s,
                           physics=physics)


def make_goals(task: str, dlo: DLOParams, count: int, seed: int = 0, m: int = DEFAULT_FEATURES,
               motion_s: tuple[float, float] = MOTION_S, settle_s: float = SETTLE_S, pool: WorkerPool | None = None,
               on_goal=lambda goal: None, physics: str = DEFAULT_PHYSICS) -> GoalsFile:
    """`count` goals of `dlo` in `task` on the twin of `physics`, made on `pool` (None: here, one after
    another); the same seed gives the same goals wherever they are made."""
    robot = cached_twin(task, dlo, m, physics)
    start = robot.reset()
    jobs = [(task, dlo.model_dump_json(), m, seed, i, tuple(motion_s), settle_s, physics) for i in range(count)]
    goals = ordered((pool or WorkerPool()).imap(_goal_job, jobs), count, on_goal)
    return GoalsFile(task=task, physics=physics, m=m, object=dlo, seed=seed, motion_s=tuple(motion_s), settle_s=settle_s,
                     start=StartState(ends_pos=start.ends_pos.tolist(), ends_quat=start.ends_quat.tolist(),
                                      positions=start.features.tolist()),
                     goals=goals)
