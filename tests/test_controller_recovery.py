"""Goals from whatever shape the object is in: which side of its chord a shape bulges to, the object's
turning, stuck detection, the end poses a shape implies, the approach to them, and the branch crossing on
the twin."""

from __future__ import annotations

import numpy as np
import pytest

from schemas.tasks import task_spec
from services.controller.approach import is_bent, loop_free_yaw_errors
from services.controller.crossing import Crossing, crossing_targets, side_of_chord, turning_rad
from services.controller.start_phase import ChordPose, StartPhase, start_velocity
from services.controller.step import GoalStepper
from services.core.sample import Sample
from services.controller.stuck import StuckCheck, stalled, stuck_reason
from services.controller.validation import ValidGoal
from services.experiment.config import EvalConfig
from services.experiment.runner import run_case, run_sequence
from services.robot_io.goals import GoalsFile, make_goals
from services.core.kinematics import quat_from_yaw, x_axis
from services.robot_io.parallel import cached_twin
from services.core.pose_servo import PoseServo, end_poses_reached, servo_velocity, shape_end_poses
from services.robot_io.twin.catalogue import resolve_one

SPEC = task_spec("2d")


def arc(sign: float, sag_m: float = 0.1, m: int = 8) -> np.ndarray:
    s = np.arange(1, m + 1) / (m + 1)
    return np.stack([0.5 * (s - 0.5), sign * sag_m * np.sin(np.pi * s)], axis=1)


def test_side_of_chord_is_the_sign_of_the_area_between_shape_and_chord():
    assert side_of_chord(arc(+1), 0.55, 0.01) == 1            # bulging to +y of a chord along +x: left
    assert side_of_chord(arc(-1), 0.55, 0.01) == -1
    assert side_of_chord(arc(+1)[::-1], 0.55, 0.01) == -1     # the same shape walked backwards: right
    # an S (antisymmetric) and a straight line bulge to neither side
    s = np.arange(1, 9) / 9
    assert side_of_chord(np.stack([s, 0.1 * np.sin(2 * np.pi * s)], axis=1), 0.55, 0.01) == 0
    assert side_of_chord(arc(+1, sag_m=0.0), 0.55, 0.01) == 0
    # a shallow arc: area (2/π)·0.1·0.5·(8/9)… ≈ 0.027 m² here; under the threshold it has no side
    assert side_of_chord(arc(+1, sag_m=0.01), 0.55, 0.01) == 0


def test_turning_counts_a_loop_as_a_full_turn():
    ends = np.array([[-0.3, 0.0, 0.0], [0.3, 0.0, 0.0]])
    straight = np.stack([np.linspace(-0.25, 0.25, 8), np.zeros(8)], axis=1)
    assert turning_rad(ends, quat_from_yaw(np.zeros(2)), straight) == pytest.approx(0.0)
    # ends turned +0.5 and -0.5: an arc bulging left turns by -1 rad along the object
    assert turning_rad(ends, quat_from_yaw(np.array([0.5, -0.5])), arc(+1)) == pytest.approx(-1.0)
    # a loop of radius 5 cm between two straight runs: the tangent turns by a full 2π
    t = np.linspace(0, 2 * np.pi, 12, endpoint=False)[1:]
    loop = np.stack([0.05 * np.sin(t), 0.05 * (1 - np.cos(t))], axis=1)
    pts = np.vstack([[-0.1, 0.0], [-0.05, 0.0], loop, [0.05, 0.0], [0.1, 0.0]])
    ends = np.array([[-0.15, 0.0, 0.0], [0.15, 0.0, 0.0]])
    assert turning_rad(ends, quat_from_yaw(np.zeros(2)), pts) == pytest.approx(2 * np.pi)


def test_start_velocity_unwinds_a_loop_when_told_the_turning():
    ends = np.array([[-0.2, 0.0, 0.0], [0.2, 0.0, 0.0]])
    straight = ChordPose(0.4, 0.0, 0.0)
    cfg = StartPhase()
    # wrapped, the end angles are already straight: nothing to do without the turning
    assert start_velocity(SPEC, ends, quat_from_yaw(np.zeros(2)), straight, cfg) is None
    r = start_velocity(SPEC, ends, quat_from_yaw(np.zeros(2)), straight, cfg, turning_rad=2 * np.pi)
    assert r is not None and r[5] == pytest.approx(-cfg.max_angular_rad_s) and r[2] == 0.0  # end 1 unwinds


def test_loop_free_yaw_errors_put_on_or_take_off_the_turns_the_nearest_headings_miss():
    both, one = [True, True], [True, False]
    # headings 0.3 rad short at end 1 and the turning short by as much: the nearest turn does it
    assert loop_free_yaw_errors(np.zeros(2), np.array([0.0, 0.3]), 0.0, 0.3, both) == pytest.approx([0.0, 0.3])
    # the headings already match but the object carries a loop (2π more turning than the goal): one end
    # turns it off (a heading must end at its goal's, so a single turn cannot be halved)
    e = loop_free_yaw_errors(np.zeros(2), np.zeros(2), 2 * np.pi, 0.0, both)
    assert e[1] - e[0] == pytest.approx(-2 * np.pi) and np.abs(e).max() == pytest.approx(2 * np.pi)
    # end 1 fixed (real2d): end 0 takes the whole turn
    assert loop_free_yaw_errors(np.zeros(2), np.zeros(2), 2 * np.pi, 0.0, one) == pytest.approx([2 * np.pi, 0.0])
    # end 1 must turn by 4 rad: its nearest turn is 4 - 2π = -2.28 rad, which would wind a loop on
    assert loop_free_yaw_errors(np.zeros(2), np.array([0.0, 4.0]), 0.0, 4.0, both) == pytest.approx([0.0, 4.0])
    # two turns lacking: one each
    assert loop_free_yaw_errors(np.zeros(2), np.zeros(2), 0.0, 4 * np.pi, both) == pytest.approx([-2 * np.pi, 2 * np.pi])


def turn_about_z(yaw_rad) -> np.ndarray:
    turn = np.zeros((2, 3))
    turn[:, 2] = yaw_rad
    return turn


def test_servo_velocity_turns_by_the_given_errors_not_the_nearest_heading():
    no_move = np.zeros((2, 3))
    r = servo_velocity(SPEC, no_move, turn_about_z([0.0, 2 * np.pi]), PoseServo())
    assert r[5] == pytest.approx(PoseServo().max_angular_rad_s) and np.allclose(r[:5], 0.0)
    # a position error and a turn together are scaled as one into the bounds: straight lines, both arrive together
    r = servo_velocity(SPEC, [[0.1, 0.0, 0.0], [0.0, 0.0, 0.0]], turn_about_z([0.0, 1.0]), PoseServo())
    assert r[0] / r[5] == pytest.approx(0.1)


def test_the_planar_approach_turns_off_a_loop_whose_end_headings_already_match_the_goal():
    t = np.linspace(0, 2 * np.pi, 12, endpoint=False)[1:]
    loop = np.stack([0.05 * np.sin(t), 0.05 * (1 - np.cos(t))], axis=1)
    looped = np.vstack([[-0.1, 0.0], [-0.05, 0.0], loop, [0.05, 0.0], [0.1, 0.0]])
    straight = np.stack([np.linspace(-0.1, 0.1, len(looped)), np.zeros(len(looped))], axis=1)
    ends = np.array([[-0.15, 0.0, 0.0], [0.15, 0.0, 0.0]])
    cfg = EvalConfig.build("2d", "ours").controller
    goal = ValidGoal("g", list(range(len(looped))), straight, 0.01, 30.0)
    stepper = GoalStepper(SPEC, cfg, goal, length_m=0.5)
    sample = Sample(positions=looped, ends_pos=ends, ends_quat=quat_from_yaw(np.zeros(2)), r_dot_applied=np.zeros(6),
                    time_s=0.0)
    r = stepper.command(sample, np.zeros((2 * len(looped), 6)), 0.0)
    # the headings match the goal's, the loop does not: one end turns at the servo's bound to take it off
    # (end 1 back or end 0 forward), where the nearest turn would have called the end poses reached
    assert stepper.stage == "approach"
    assert max(r[2], -r[5]) == pytest.approx(cfg.approach.servo.max_angular_rad_s) and min(abs(r[2]), abs(r[5])) < 1e-9


def test_crossing_targets_stretch_straight_then_turn_both_ends_toward_the_goal_side():
    cfg = Crossing(stretch_ratio=0.8, flip_angle_rad=1.0)
    stretch, flip = crossing_targets(-1, 0.5, cfg)
    assert stretch == ChordPose(0.4, 0.0, 0.0) and flip == ChordPose(0.4, -1.0, 1.0)


def test_stalled_compares_the_best_error_of_the_last_window_with_the_best_before():
    t = np.arange(0, 6.01, 0.1)
    falling = 0.3 * np.exp(-0.3 * t)                                # eq. 13 converging: never stalled
    assert not stalled(t, falling, 4.0, 0.1)
    flat = np.where(t < 1.0, 0.3 - 0.1 * t, 0.2)                  # falls for 1 s, then stays at 20 cm
    assert stalled(t, flat, 4.0, 0.1)
    assert not stalled(t[t <= 4.0], flat[t <= 4.0], 4.0, 0.1)     # not one whole window yet
    chatter = 0.2 + 0.01 * np.sign(np.sin(7 * t))                  # square waves against a limit
    assert stalled(t, chatter, 4.0, 0.1)
    slow = 0.3 * np.exp(-0.02 * t)                                 # 8 % in 4 s: too slow
    assert stalled(t, slow, 4.0, 0.1)


def test_stuck_reason_only_far_from_the_goal_and_when_enabled():
    t = np.arange(0, 6.01, 0.1)
    flat = np.full_like(t, 0.2)
    cfg = StuckCheck(enabled=True)
    why = stuck_reason(t, flat, 0.05, cfg)
    assert "20.0 cm" in why and "4 s" in why
    assert stuck_reason(t, np.full_like(t, 0.04), 0.05, cfg) == ""   # under the tolerance: converging, not stuck
    assert stuck_reason(t, flat, 0.05, StuckCheck(enabled=False)) == ""


def test_shape_end_poses_extend_the_shape_by_one_gap_along_its_tangents():
    x = np.stack([np.linspace(-0.2, 0.2, 8), np.zeros(8), np.full(8, 0.9)], axis=1)
    tilted = np.array([[0.0, 0.0, np.sin(0.3), np.cos(0.3)]] * 2)   # yawed 0.6 rad: must turn back onto +x
    pos, quat = shape_end_poses(x, tilted)
    gap = 0.4 / 7
    np.testing.assert_allclose(pos, [[-0.2 - gap, 0, 0.9], [0.2 + gap, 0, 0.9]], atol=1e-12)
    np.testing.assert_allclose(x_axis(quat), [[1, 0, 0], [1, 0, 0]], atol=1e-9)


@pytest.fixture(scope="module")
def planar_goals() -> GoalsFile:
    return make_goals("2d", resolve_one("test"), count=2, seed=5)


def bend_twin(gf: GoalsFile, side: int):
    """The twin bent to `side` of its chord at 0.7 L (from the straight start it buckles to one side
    whatever the ends do, so it is snapped to `side` first, as the crossing does)."""
    robot = cached_twin("2d", gf.object, gf.m)
    robot.reset()
    L = gf.object.length_m
    cfg = StartPhase(max_linear_m_s=0.1)
    for target in (ChordPose(0.85 * L, 0.0, 0.0), ChordPose(0.85 * L, side, -side), ChordPose(0.7 * L, 0.6 * side, -0.6 * side)):
        for _ in range(60):
            st = robot.get_state()
            r = start_velocity(SPEC, st.ends_pos, st.ends_quat, target, cfg)
            if r is None:
                break
            robot.send_action(r, 0.1)
    robot.hold(0.5)
    return robot


def test_a_goal_on_the_other_branch_is_reached_from_a_bent_start(planar_goals):
    gf = planar_goals
    L = gf.object.length_m
    goal_side = side_of_chord(np.array(gf.goals[0].positions), L, 0.01)
    assert goal_side != 0
    robot = bend_twin(gf, -goal_side)
    assert side_of_chord(robot.get_state().features, L, 0.01) == -goal_side
    case = run_case(EvalConfig.build("2d", "ours-offline"), gf, 0, from_start=False)
    assert case["crossed"] and case["stages"][0][1] == "crossing"
    assert case["success"] and case["same_side"], case["reason"]
    # across, the object is bent to the goal's side: its ends go to the poses the goal implies, then eq. 13
    assert [name for _, name in case["stages"]][:3] == ["crossing", "approach", "tracking"]


@pytest.mark.slow
def test_an_object_bent_to_the_goals_side_approaches_the_goals_end_poses(planar_goals):
    gf = planar_goals
    L = gf.object.length_m
    goal_side = side_of_chord(np.array(gf.goals[0].positions), L, 0.01)
    for approach, first in ((True, "approach"), (False, "start")):
        bend_twin(gf, goal_side)
        cfg = EvalConfig.build("2d", "ours-offline", controller={"approach": {"enabled": approach}})
        case = run_case(cfg, gf, 0, from_start=False)
        assert [name for _, name in case["stages"]][:2] == [first, "tracking"]
        assert case["success"], case["reason"]
        if approach:  # the goal's end poses were reached before eq. 13 took over (not the 8 s timeout)
            assert case["stages"][1][0] < cfg.controller.approach.max_s


def test_end_poses_count_as_reached_on_the_ends_the_task_moves():
    spec = task_spec("real2d")  # end 1 is fixed: however far it is from its goal pose, only end 0 counts
    ends = np.array([[0.0, 0.0, 0.0], [0.5, 0.0, 0.0]])
    quat = quat_from_yaw(np.zeros(2))
    goal = np.array([[0.005, 0.0, 0.0], [0.3, 0.0, 0.0]])
    assert end_poses_reached(spec, ends, quat, goal, quat, 0.01, 0.1)
    assert not end_poses_reached(SPEC, ends, quat, goal, quat, 0.01, 0.1)
    assert not end_poses_reached(spec, ends, quat_from_yaw(np.array([0.2, 0.0])), goal, quat, 0.01, 0.1)


def test_a_shape_counts_as_bent_when_a_feature_leaves_the_chord_by_the_threshold():
    assert is_bent(arc(+1, sag_m=0.05), 0.55, 0.05)           # 5 cm off a chord, over 0.05 × 0.55 m
    assert not is_bent(arc(+1, sag_m=0.02), 0.55, 0.05)
    assert not is_bent(arc(+1, sag_m=0.0), 0.55, 0.05)


def test_a_sequence_starts_straight_then_goes_on_from_where_each_goal_ended(planar_goals, tmp_path):
    path = tmp_path / "goals.json"
    planar_goals.save(path)
    cases = run_sequence(EvalConfig.build("2d", "ours-offline", time_budget_s=3.0), path, [1, 0])
    assert [c["index"] for c in cases] == [1, 0] and [c["sequence_position"] for c in cases] == [0, 1]
    np.testing.assert_allclose(cases[0]["errors_m"][0], run_case(EvalConfig.build("2d", "ours-offline",
                                                                                  time_budget_s=0.1),
                                                                 planar_goals, 1)["errors_m"][0])
    # the second goal starts where the first ended, not from the straight start
    start = np.array(planar_goals.start.positions)
    ended = np.array(cases[0]["final_positions"])
    first_error_second = cases[1]["errors_m"][0]
    goal0 = np.array(planar_goals.goals[0].positions)
    assert first_error_second == pytest.approx(float(np.linalg.norm(ended - goal0)), abs=1e-4)
    assert first_error_second != pytest.approx(float(np.linalg.norm(start - goal0)), abs=1e-3)
