"""The twin as a Gymnasium environment: shape control of a deformable linear object held by two grippers.

    import gymnasium                                     # its plugin entry point registers the ids
    env = gymnasium.make("dlo/ShapeControl2D-v0")        # random training objects, random goals
    env = gymnasium.make("dlo/ShapeControl3D-v0", goals="results/goals-3d.json")   # a goals file's goals
    env = gymnasium.make("dlo/ShapeControl3D-v0", physics="mujoco")   # the objects in MuJoCo, not PyBullet
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())

Observation (a Dict of float32 arrays): `features` (m, l) feature positions, m; `ends_pos` (2, 3) gripper
positions, m; `ends_quat` (2, 4) gripper orientations, x y z w; `goal` (m, l) desired feature positions, m.
Action: ṙ (n,) in the task's DoF order (schemas/tasks.py), m/s and rad/s, within the rig's bounds
(services/core/rig_limits.py); the twin's safety layer applies it for one 0.1 s control period.
Reward: −‖Δx‖ / tolerance (the task error in units of the 5 cm tolerance). An episode terminates when the
goal is reached and held (the error under the tolerance for 1 s, moving less than 2 mm: `GoalScore`'s
"settled"), and is truncated at the paper's 30 s budget. Every reset starts from the straight start; the
goal is drawn as `dlo goals make` draws them (the object's own random motion from the straight start), or
taken from a goals file (at random, or `options={"index": i}`). The same seed gives the same object, goal
and episode.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from schemas.paper import CONTROL_PERIOD_S, TIME_BUDGET_S, TOLERANCE_M
from schemas.tasks import DEFAULT_FEATURES, task_spec
from services.core.bounds import axis_limits
from services.controller.scoring import GoalScore
from services.core.sample import task_error_norm
from services.core.rig_limits import twin_rig
from services.robot_io.goals import MOTION_S, SETTLE_S, Goal, GoalsFile, drive_to_goal, load_goals
from services.core.choices import DEFAULT_PHYSICS
from services.robot_io.physics import make_twin, twin_class
from services.robot_io.twin.catalogue import DLOParams, resolve_dlo

MAX_LENGTH_M = next(c.le for c in DLOParams.model_fields["length_m"].metadata if hasattr(c, "le"))
"""The longest object the twin simulates, m."""


def velocity_bounds(task: str) -> np.ndarray:
    """(n,) the rig's bound on each DoF of ṙ: m/s on linear axes, rad/s on angular ones."""
    rig = twin_rig(task)
    return axis_limits(task_spec(task), rig.max_linear_m_s, rig.max_angular_rad_s)


def observation(features, ends_pos, ends_quat, goal) -> dict[str, np.ndarray]:
    """The environment's observation from the state and the goal (the SAC controller of `dlo eval` uses it too)."""
    f32 = lambda a: np.asarray(a, dtype=np.float32)  # noqa: E731
    return {"features": f32(features), "ends_pos": f32(ends_pos), "ends_quat": f32(ends_quat), "goal": f32(goal)}


def observation_space(task: str, m: int) -> spaces.Dict:
    """Positions within the rig's workspace (features: within the longest object's length of it)."""
    l, rig = task_spec(task).l, twin_rig(task)
    lo, hi = np.array(rig.workspace_min_m, np.float32), np.array(rig.workspace_max_m, np.float32)
    reach = np.float32(MAX_LENGTH_M)
    feats = lambda: spaces.Box(np.tile(lo[:l] - reach, (m, 1)), np.tile(hi[:l] + reach, (m, 1)), dtype=np.float32)  # noqa: E731
    return spaces.Dict({"features": feats(), "ends_pos": spaces.Box(np.tile(lo, (2, 1)), np.tile(hi, (2, 1)), dtype=np.float32),
                        "ends_quat": spaces.Box(-1.0, 1.0, shape=(2, 4), dtype=np.float32), "goal": feats()})


class ShapeControlEnv(gym.Env):
    """One task on the PyBullet twin (see the module docstring)."""

    metadata = {"render_modes": []}

    def __init__(self, task: str = "2d", dlo: str = "train", goals: str | Path | None = None,
                 m: int = DEFAULT_FEATURES, tolerance_m: float = TOLERANCE_M, time_budget_s: float = TIME_BUDGET_S,
                 period_s: float = CONTROL_PERIOD_S, goal_motion_s: tuple[float, float] = MOTION_S,
                 physics: str | None = None):
        """dlo: the objects (a `--dlo` name: train, test, train-3, …), one drawn per reset; goals: a goals
        file (`dlo goals make`) whose object and goals are used instead; goal_motion_s: the range of the
        random motion that makes a random goal, s (shorter: goals nearer the straight start); physics: the twin's
        engine, pybullet or mujoco (None: the goals file's, else pybullet)."""
        self.task = task
        self.goals_file: GoalsFile | None = load_goals(goals) if goals is not None else None
        if self.goals_file is not None:
            if self.goals_file.task != task:
                raise ValueError(f"{goals} holds {self.goals_file.task} goals, not {task}")
            self.objects, self.m = [self.goals_file.object], self.goals_file.m
        else:
            self.objects, self.m = resolve_dlo(dlo), m
        self.physics = physics or (self.goals_file.physics if self.goals_file is not None else DEFAULT_PHYSICS)
        twin_class(self.physics)  # an unknown engine fails here, not at the first reset
        self.tolerance_m, self.time_budget_s, self.period_s = tolerance_m, time_budget_s, period_s
        self.goal_motion_s = tuple(goal_motion_s)
        bounds = velocity_bounds(task).astype(np.float32)
        self.action_space = spaces.Box(-bounds, bounds, dtype=np.float32)
        self.observation_space = observation_space(task, self.m)
        self._twins: dict[str, object] = {}   # object name → its TwinRobot, built on first use
        self.robot = None
        self.goal: Goal | None = None
        self.dlo: DLOParams | None = None
        self.score: GoalScore | None = None

    def _twin(self, dlo: DLOParams):
        key = dlo.model_dump_json()
        if key not in self._twins:
            robot = make_twin(self.physics, self.task, dlo=dlo, features=self.m, render_table=False)
            robot.connect()
            self._twins[key] = robot
        return self._twins[key]

    def _obs(self, state) -> dict[str, np.ndarray]:
        return observation(state.features, state.ends_pos, state.ends_quat, self.goal.positions)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = options or {}
        rng = self.np_random
        self.dlo = self.objects[int(rng.integers(len(self.objects)))]
        self.robot = self._twin(self.dlo)
        if self.goals_file is not None:
            index = int(options["index"]) if "index" in options else int(rng.integers(len(self.goals_file.goals)))
            self.goal = self.goals_file.goals[index]
        else:
            self.goal = drive_to_goal(self.robot, self.task, self.dlo, int(rng.integers(2**31)), 0, self.goal_motion_s, SETTLE_S,
                                      self.period_s)
        state = self.robot.reset()
        self.score = GoalScore(tolerance_m=self.tolerance_m, time_budget_s=self.time_budget_s, stop_when="settled")
        self.t0 = state.sim_time_s
        err = self._error(state)
        self.score.observe(0.0, err)
        return self._obs(state), {"task_error_m": err, "object": self.dlo.name, "goal_index": self.goal.index}

    def _error(self, state) -> float:
        return task_error_norm(np.asarray(state.features) - np.asarray(self.goal.positions))

    def step(self, action):
        if self.score is None:
            raise RuntimeError("call reset() before step()")
        applied = self.robot.send_action(np.asarray(action, dtype=float), self.period_s)
        state = self.robot.get_state()
        err = self._error(state)
        self.score.observe(round(state.sim_time_s - self.t0, 9), err)
        terminated = self.score.settled
        truncated = self.score.out_of_time and not terminated
        info = {"task_error_m": err, "success": err < self.tolerance_m, "applied": applied.r_dot,
                "clipped": applied.clipped}
        return self._obs(state), -err / self.tolerance_m, terminated, truncated, info

    def close(self):
        for robot in self._twins.values():
            robot.disconnect()
        self._twins.clear()
        self.robot = None
