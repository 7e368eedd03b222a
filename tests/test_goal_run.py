"""One goal's pure core, the one the controller service, dlo eval and dlo replay rerun share
(services/controller/goal_run.py): its start, its score and each tick's decision."""

from __future__ import annotations

import numpy as np
import pytest

from schemas.messages import GoalShape, JacobianReply
from services.controller.config import ControllerConfig
from services.controller.goal_run import NoCommand, start_goal
from services.core.sample import Sample
from services.controller.validation import GoalRejected
from services.core.kinematics import quat_from_yaw
from services.core.rig_limits import SafetyLimits

CFG = ControllerConfig(task="2d", clock="sim", stop_when="budget", law={"alpha": 1.0})
ROBOT = SafetyLimits(max_linear_m_s=0.02, max_angular_rad_s=0.2, workspace_min_m=(-0.6, -0.6, 0.0),
                     workspace_max_m=(0.6, 0.6, 0.5), max_separation_m=0.6, min_separation_m=0.05)


def straight(m=8, half_m=0.275):
    return np.stack([np.linspace(-half_m, half_m, m + 2)[1:-1], np.zeros(m)], axis=1)


def goal(positions, budget_s=0.3, targets=None):
    return GoalShape(goal_id="g", positions=np.asarray(positions).tolist(), targets=targets, time_budget_s=budget_s)


def sample(positions, step=0):
    return Sample(positions=np.asarray(positions, float), ends_pos=np.array([[-0.275, 0, 0], [0.275, 0, 0.0]]),
                  ends_quat=quat_from_yaw(np.zeros(2)), r_dot_applied=np.zeros(6), time_s=0.1 * step, step=step,
                  state_step=step)


def test_a_goal_starts_held_within_the_robot_and_is_rejected_outside_its_box():
    desired = straight() + [0.0, 0.01]
    run = start_goal(CFG, goal(desired), 8, 0.55)
    assert run.limits.workspace_max_m == CFG.workspace()[1]   # no robot announced: the config's own
    held = start_goal(CFG, goal(desired), 8, 0.55, ROBOT)
    assert held.cfg.law.max_linear_m_s == 0.02 and held.cfg.law.max_angular_rad_s == 0.2
    assert held.limits.workspace_max_m == (0.6, 0.6, 0.5)
    shifted = goal(desired + [0.0, 0.7])
    start_goal(CFG, shifted, 8, 0.55)                                 # inside the config's 2 m box ...
    with pytest.raises(GoalRejected, match="workspace"):
        start_goal(CFG, shifted, 8, 0.55, ROBOT)                      # ... outside the robot's
    with pytest.raises(GoalRejected):
        start_goal(CFG, goal(desired * 3), 8, 0.55)                   # three times the object's length


def test_the_score_is_the_task_error_over_the_targets_and_ends_with_the_budget():
    desired = straight() + [0.0, 0.01]
    run = start_goal(CFG, goal(desired[[2, 5]], targets=[2, 5]), 8, 0.55)
    x = straight()
    assert not run.observe(0.0, x)
    assert run.error_m == pytest.approx(np.sqrt(2) * 0.01)        # two targets, 1 cm each: ‖Δxᶜ‖
    assert not run.observe(0.2, x) and run.observe(0.3, x) and run.ended


def test_a_tick_commands_eq_13_within_the_goal_bounds_or_says_why_not():
    desired = straight() + [0.0, 0.05]
    run = start_goal(CFG, goal(desired), 8, 0.55, ROBOT)
    s = sample(straight())
    request = run.request(s)
    assert request.goal_id == "g" and request.targets == list(range(8))
    jacobian = np.zeros((16, 6))
    jacobian[1::2, 1] = jacobian[1::2, 4] = 0.5    # every feature's y follows both ends' y, half each
    reply = JacobianReply(targets=list(range(8)), jacobian=jacobian.tolist())
    # Δx = −5 cm in y everywhere: eq. 13 (α = 1) moves both ends up at 0.05 m/s, within the law's 0.1 ...
    free = start_goal(CFG, goal(desired), 8, 0.55).decide(s, reply, 0.0)
    assert free[1] == pytest.approx(0.05) and free[4] == pytest.approx(0.05)
    r_dot = run.decide(s, reply, 0.0)   # ... and at the robot's 0.02 m/s when it announced that
    assert r_dot[1] == pytest.approx(0.02) and r_dot[4] == pytest.approx(0.02)
    assert np.allclose(r_dot[[0, 2, 3, 5]], 0.0)
    with pytest.raises(NoCommand, match="estimator refused the request: no model"):
        run.decide(s, JacobianReply(ok=False, error="no model"), 0.1)
    with pytest.raises(NoCommand, match="control law"):   # Ĵ of one feature for a goal of eight
        run.decide(s, JacobianReply(targets=[0], jacobian=jacobian[:2].tolist()), 0.1)
