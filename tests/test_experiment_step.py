"""The per-tick decisions the controller service and the eval harness share (services/controller/step.py)."""

from __future__ import annotations

import numpy as np
import pytest

from schemas.tasks import task_spec
from services.controller.config import ControllerConfig
from services.controller.step import GoalStepper, avoid_blocked, refused
from services.core.sample import Sample, transition
from services.controller.validation import ValidGoal
from services.core.kinematics import quat_from_yaw

SPEC = task_spec("2d")
LIMITS = np.array([0.1, 0.1, 0.5, 0.1, 0.1, 0.5])


def sample(step, positions, r_applied=None, time_s=None, commanded=None):
    return Sample(positions=np.asarray(positions, float), ends_pos=np.array([[-0.275, 0, 0], [0.275, 0, 0.0]]),
                  ends_quat=quat_from_yaw(np.zeros(2)), r_dot_applied=np.zeros(6) if r_applied is None else r_applied,
                  time_s=0.1 * step if time_s is None else time_s, step=step, state_step=step, commanded=commanded)


def test_transition_is_the_finite_difference_of_contiguous_samples_only():
    x0, x1 = np.zeros((8, 2)), np.full((8, 2), 0.003)
    r = np.arange(6.0) / 100
    t = transition(sample(4, x0), sample(5, x1, r), 0.1)
    assert np.allclose(t.x_dot, 0.03) and np.allclose(t.r_dot, r) and t.dt_s == pytest.approx(0.1)
    assert transition(None, sample(5, x1), 0.1) is None
    assert transition(sample(3, x0), sample(5, x1), 0.1) is None                   # a step was missed
    assert transition(sample(4, x0), sample(5, x1, time_s=1.0), 0.1) is None       # not one period apart


def test_refused_means_zero_applied_for_a_nonzero_command():
    assert refused(np.ones(6), np.zeros(6))
    assert not refused(np.ones(6), np.full(6, 1e-3))     # clipped is not refused
    assert not refused(np.zeros(6), np.zeros(6)) and not refused(None, np.zeros(6))


def test_avoid_blocked_removes_the_refused_component_and_backs_off():
    d = np.zeros(6)
    d[0] = 1.0
    r = np.array([0.05, 0.02, 0.0, 0.0, 0.0, 0.1])
    out = avoid_blocked(r, [d], LIMITS, back_off=0.0)
    assert out[0] == pytest.approx(0.0) and np.allclose(out[1:], r[1:])
    out = avoid_blocked(r, [d], LIMITS, back_off=0.2)
    assert out[0] < 0                                     # moves away from the limit it ran into
    away = np.array([-0.05, 0.0, 0.0, 0.0, 0.0, 0.0])
    assert np.allclose(avoid_blocked(away, [d], LIMITS, 0.2), away)   # already leaving: untouched
    assert np.all(np.abs(avoid_blocked(r * 2, [d, np.eye(6)[1]], LIMITS, 1.0)) <= LIMITS + 1e-12)


def goal_arc():
    s = np.arange(1, 9) / 9
    return np.stack([0.5 * (s - 0.5), 0.12 * np.sin(np.pi * s)], axis=1)


def test_the_stepper_runs_the_start_phase_then_eq_13_and_blocks_a_refused_direction():
    cfg = ControllerConfig(task="2d", clock="sim", start={"enabled": True, "max_duration_s": 0.3},
                           refusals={"enabled": True, "block_s": 0.5, "back_off": 0.0})
    goal = ValidGoal("g", list(range(8)), goal_arc(), 0.05, 30.0)
    st = GoalStepper(SPEC, cfg, goal, m=8)
    straight = np.stack([np.linspace(-0.22, 0.22, 8), np.zeros(8)], axis=1)
    J = np.tile(np.eye(2, 6), (8, 1))                     # every feature follows end 0's x, y
    first = st.command(sample(0, straight), J, 0.0)
    assert st.stage == "start" and first[0] > 0 and first[2] > 0  # the ends approach, end 0 turns toward the bulge
    st.accept(sample(0, straight))
    law = st.command(sample(3, straight, first), J, 0.3)  # the start phase is over at its time limit
    assert st.tracking
    assert np.allclose(law, cfg.law.command(SPEC, J, st.task_error(sample(3, straight))))
    blocked = st.command(sample(4, straight, np.zeros(6)), J, 0.4)   # that command came back refused
    assert st.refusals == 1
    u = law / LIMITS
    assert (blocked / LIMITS) @ u == pytest.approx(0.0, abs=1e-12)
    later = st.command(sample(10, straight, law), J, 1.0)             # the block expired
    assert np.allclose(later, law)


def test_the_online_update_is_asked_for_only_near_the_goal_when_so_configured():
    goal = ValidGoal("g", list(range(8)), goal_arc(), 0.05, 30.0)
    far = np.stack([np.linspace(-0.22, 0.22, 8), np.zeros(8)], axis=1)
    near = goal_arc() + 0.01
    gated = GoalStepper(SPEC, ControllerConfig(task="2d", online_below_m=0.1), goal, m=8)
    assert not gated.request(sample(0, far), "g").online
    assert gated.request(sample(0, near), "g").online
    always = GoalStepper(SPEC, ControllerConfig(task="2d"), goal, m=8)
    assert always.request(sample(0, far), "g").online
    never = GoalStepper(SPEC, ControllerConfig(task="2d", online=False, online_below_m=0.1), goal, m=8)
    assert not never.request(sample(0, near), "g").online


def test_a_refusal_is_judged_against_the_command_the_step_applied_not_the_last_one_sent():
    cfg = ControllerConfig(task="2d", clock="sim", refusals={"enabled": True, "block_s": 0.5, "back_off": 0.0})
    st = GoalStepper(SPEC, cfg, ValidGoal("g", list(range(8)), goal_arc(), 0.05, 30.0), m=8)
    straight = np.stack([np.linspace(-0.22, 0.22, 8), np.zeros(8)], axis=1)
    J = np.tile(np.eye(2, 6), (8, 1))
    first = st.command(sample(0, straight), J, 0.0)
    assert np.any(first != 0)
    # a step late (a real arm, an actuation delay): the step applied the zero command before, and came back zero
    st.command(sample(1, straight, np.zeros(6), commanded=np.zeros(6)), J, 0.1)
    assert st.refusals == 0
    # the next step applied `first` and came back zero: that one was refused
    st.command(sample(2, straight, np.zeros(6), commanded=first), J, 0.2)
    assert st.refusals == 1


def test_in_law_eq_13_is_solved_again_without_a_blocked_direction_instead_of_losing_its_share():
    goal = ValidGoal("g", list(range(8)), goal_arc(), 0.05, 30.0)
    here = sample(0, goal_arc() - 0.01)
    J = np.tile(np.array([[1.0, 0, 0, 1.0, 0, 0], [0, 1.0, 0, 0, 0, 0]]), (8, 1))  # x from both ends, y from end 0
    free = GoalStepper(SPEC, ControllerConfig(task="2d"), goal, m=8).command(here, J, 0.0)
    moved = {}
    for in_law in (False, True):
        cfg = ControllerConfig(task="2d", refusals={"enabled": True, "back_off": 0.0, "in_law": in_law})
        st = GoalStepper(SPEC, cfg, goal, m=8)
        st.blocked = [(np.eye(6)[0], 10.0)]          # end 0's x was refused
        r = st.command(here, J, 0.0)
        assert r[0] == pytest.approx(0.0, abs=1e-12)
        moved[in_law] = J @ r
    assert np.allclose(moved[False][0::2], 0.5 * (J @ free)[0::2])   # only end 1's half of the x motion is left
    assert np.allclose(moved[True], J @ free)                         # end 1 takes the whole of it
