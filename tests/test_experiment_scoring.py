"""The experiment's pure parts on hand-made inputs: scoring and summary, the start phase's geometry,
the WLS fit, the replay servo, the case selection and the table."""

from __future__ import annotations

import click
import numpy as np
import pytest

from schemas.messages import JacobianRequest, Transition
from schemas.tasks import task_spec
from services.controller.start_phase import StartPhase, current_chord_pose, goal_chord_pose, start_velocity
from services.experiment.cli import parse_cases
from services.core.pose_servo import PoseServo as ReplayConfig, pose_velocity as replay_velocity
from services.experiment.report import markdown_table, summarize
from services.experiment.runner import bend_sign, last_window
from services.baselines.wls import WLSConfig, WLSJacobian, probe_schedule, wls_fit
from services.core.kinematics import quat_from_yaw, yaw_from_quat


def case(index, errors_cm, period=0.1, **extra):
    e = np.asarray(errors_cm, float) / 100
    t = np.arange(len(e)) * period
    under = np.nonzero(e < 0.05)[0]
    last = last_window(t, e, t[-1])
    return {"index": index, "success": bool(e[-1] < 0.05), "final_error_m": float(e[-1]),
            "task_time_s": float(t[under[0]]) if under.size else None, "last_second_mean_m": float(last.mean()),
            "journal_success": bool(last.max() < 0.05), "errors_m": e.tolist(), **extra}


def test_summary_averages_over_the_successful_cases_only():
    a = case(0, [40, 20, 4, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 2.0])     # success, under 5 cm first at 0.2 s
    b = case(1, [30, 10, 6, 3.0, 3, 3, 3, 3, 3, 3, 3, 3, 3, 4.0])    # success at 0.3 s
    c = case(2, [50, 45, 40, 30, 20, 10, 8, 7, 7, 7, 7, 7, 7, 7.0])  # failure: must not count in the averages
    d = case(3, [50, 4, 4, 4, 4, 9, 9, 9, 9, 9, 9, 9, 9, 4.9])       # final under 5 cm, but not the last second
    s = summarize([a, b, c, d], task="2d", method="ours")
    assert (s["cases"], s["successes"]) == (4, 3)
    assert s["avg_task_error_cm"] == pytest.approx((2.0 + 4.0 + 4.9) / 3)
    assert s["avg_task_time_s"] == pytest.approx((0.2 + 0.3 + 0.1) / 3)
    assert s["failed_indices"] == [2]
    assert s["journal_successes"] == 2   # d leaves the tolerance within its last second
    assert s["journal_avg_task_error_cm"] == pytest.approx(np.mean([np.mean(a["errors_m"][3:]),
                                                                    np.mean(b["errors_m"][3:])]) * 100)
    assert s["median_final_error_cm"] == pytest.approx(np.median([2.0, 4.0, 7.0, 4.9]))


def test_last_window_is_the_last_second_of_the_budget():
    t = np.arange(301) * 0.1
    e = np.arange(301.0)
    assert last_window(t, e, 30.0).tolist() == list(range(290, 301))


def test_the_table_has_the_layout_of_table_ii_with_the_paper_rows():
    s = summarize([case(0, [10, 1.0])], task="2d", method="ours", offline_samples=30000)
    table = markdown_table([s])
    assert table.splitlines()[0].startswith("| Methods | 2D tasks: offline training samples | success rate |")
    assert "| Ours (twin) | 30k | 1/1 | 1.000 | 0.100 |" in table
    assert "| Ours (paper, Obi) | 30k | 97/100 | 0.457 | 8.512 |" in table


def test_bend_sign_tells_the_side_of_the_chord():
    s = np.linspace(0, 1, 8)
    up = np.stack([s, 0.2 * np.sin(np.pi * s)], axis=1)
    assert bend_sign(up) == 1
    assert bend_sign(up * [1, -1]) == -1
    assert bend_sign(up[::-1]) == -1  # walking the other way, the same bulge is on the right


def arc(theta0: float, m: int = 8, length: float = 0.55, centre=(0.1, -0.2), rotation: float = 0.3):
    """Features and ends of a circular arc whose end tangents make ±theta0 with the chord."""
    s = np.arange(0, m + 2) / (m + 1)              # ends included
    kappa = 2 * theta0 / length                    # total turn 2·θ0 over the length
    ang = theta0 - kappa * s * length              # tangent angle along the arc, relative to the chord
    pts = np.zeros((m + 2, 2))
    ds = length / (m + 1)
    for i in range(1, m + 2):
        mid = 0.5 * (ang[i - 1] + ang[i])
        pts[i] = pts[i - 1] + ds * np.array([np.cos(mid), np.sin(mid)])
    c, sn = np.cos(rotation), np.sin(rotation)
    pts = pts @ np.array([[c, sn], [-sn, c]]) + centre
    return pts[1:-1], pts[[0, -1]]


@pytest.mark.parametrize("theta0", [0.5, -0.8])
def test_goal_chord_pose_recovers_an_arcs_end_angles_and_chord(theta0):
    feats, ends = arc(theta0)
    pose = goal_chord_pose(feats, list(range(8)), 8)
    assert pose.angle0_rad == pytest.approx(theta0, abs=0.05)
    assert pose.angle1_rad == pytest.approx(-theta0, abs=0.05)
    assert pose.length_m == pytest.approx(np.linalg.norm(ends[1] - ends[0]), rel=0.03)


def test_goal_chord_pose_needs_the_features_near_both_ends():
    feats, _ = arc(0.5)
    assert goal_chord_pose(feats[:6], list(range(6)), 8) is None
    assert goal_chord_pose(np.c_[feats, np.zeros(8)], list(range(8)), 8) is None  # spatial: no start phase


def test_start_velocity_bends_a_straight_object_toward_the_goal_side_and_stops_when_there():
    spec = task_spec("2d")
    ends = np.array([[-0.275, 0, 0], [0.275, 0, 0]])
    quats = quat_from_yaw(np.zeros(2))
    target = goal_chord_pose(*arc(0.6)[:1], list(range(8)), 8)
    cfg = StartPhase(enabled=True)
    r = start_velocity(spec, ends, quats, target, cfg)
    assert r[0] > 0 and r[3] < 0             # the ends approach each other along x
    assert r[2] > 0 and r[5] < 0             # end 0 turns left, end 1 right: a bulge to +y, like the goal
    pos, quat = ends.copy(), quats.copy()
    for _ in range(60):                       # integrate: it must arrive and then say so
        r = start_velocity(spec, pos, quat, target, cfg)
        if r is None:
            break
        pos[0, :2] += 0.1 * r[:2]
        pos[1, :2] += 0.1 * r[3:5]
        quat = quat_from_yaw(yaw_from_quat(quat) + 0.1 * np.array([r[2], r[5]]))
    assert r is None
    now = current_chord_pose(pos, quat)
    assert abs(now.length_m - target.length_m) < cfg.done_length_m


def test_start_velocity_moves_only_the_arm_in_real2d():
    spec = task_spec("real2d")
    ends = np.array([[-0.275, 0, 0], [0.275, 0, 0]])
    target = goal_chord_pose(*arc(0.6)[:1], list(range(8)), 8)
    r = start_velocity(spec, ends, quat_from_yaw(np.zeros(2)), target, StartPhase(enabled=True))
    assert r.shape == (3,) and r[0] > 0 and r[2] > 0


def test_wls_fit_recovers_a_linear_map_and_keeps_the_prior_where_nothing_moved():
    rng = np.random.default_rng(0)
    J = rng.normal(size=(16, 6))
    R = rng.normal(size=(40, 6))
    R[:, 5] = 0                                                     # DoF 5 never excited
    prior = np.ones((16, 6))
    fit = wls_fit(R @ J.T, R, np.ones(40), prior, np.full(6, 1e-9))
    assert np.allclose(fit[:, :5], J[:, :5], atol=1e-6)
    assert np.allclose(fit[:, 5], 1.0)


def test_wls_jacobian_is_initialised_by_the_probe_then_tracks_a_change():
    spec = task_spec("2d")
    rng = np.random.default_rng(1)
    J = rng.normal(size=(16, 6))
    est = WLSJacobian("2d", 8, WLSConfig(window=30, forgetting=0.9, ridge=1e-6))
    assert len(probe_schedule(spec, est.config)) == 2 * est.config.probe_steps * 6

    def request(r_dot, J):
        x_dot = (J @ r_dot).reshape(8, 2)
        return JacobianRequest(task="2d", goal_id="g", positions=np.zeros((8, 2)).tolist(), ends_pos=[[0, 0, 0]] * 2,
                               ends_quat=[[0, 0, 0, 1]] * 2, targets=[0, 3],
                               transition=Transition(x_dot=x_dot.tolist(), r_dot=r_dot.tolist()))

    reply = None
    while (r := est.probe_command()) is not None:   # each DoF in turn, + then −
        assert not est.initialised and (reply is None or np.allclose(reply.jacobian, 0))
        reply = est.handle(request(r, J))
    assert est.initialised
    assert np.allclose(reply.jacobian, J.reshape(8, 2, 6)[[0, 3]].reshape(4, 6), atol=1e-9)
    assert not est.handle(request(np.zeros(6), J)).updated   # no motion: nothing to learn
    J2 = J + 0.5 * rng.normal(size=J.shape)            # the object changed: the window forgets the old map
    for _ in range(30):
        reply = est.handle(request(rng.normal(size=6) * 0.02, J2))
    assert np.allclose(reply.jacobian, J2.reshape(8, 2, 6)[[0, 3]].reshape(4, 6), atol=1e-3)
    est.handle(JacobianRequest(task="2d", goal_id="h", positions=np.zeros((8, 2)).tolist(),
                               ends_pos=[[0, 0, 0]] * 2, ends_quat=[[0, 0, 0, 1]] * 2, targets=[0]))
    assert not est.initialised                         # a new goal starts from scratch


def test_replay_velocity_points_at_the_goal_pose_within_bounds():
    spec = task_spec("2d")
    cfg = ReplayConfig(gain_1_s=1.0, max_linear_m_s=0.05, max_angular_rad_s=0.5)
    ends = np.array([[-0.2, 0, 0], [0.2, 0, 0]])
    goal = np.array([[-0.1, 0.3, 0], [0.2, 0, 0]])
    r = replay_velocity(spec, ends, quat_from_yaw(np.zeros(2)), goal, quat_from_yaw(np.array([0.0, -0.4])), cfg)
    assert np.all(np.abs(r[[0, 1, 3, 4]]) <= 0.05 + 1e-12) and np.all(np.abs(r[[2, 5]]) <= 0.5 + 1e-12)
    assert r[1] == pytest.approx(0.05) and r[0] == pytest.approx(0.05 / 3)   # straight line, scaled as a whole
    assert r[5] < 0 and r[2] == 0 and r[3] == 0 and r[4] == 0
    at_goal = replay_velocity(spec, goal, quat_from_yaw(np.array([0.0, -0.4])), goal,
                              quat_from_yaw(np.array([0.0, -0.4])), cfg)
    assert np.allclose(at_goal, 0, atol=1e-12)


def test_parse_cases():
    assert parse_cases(None, 5) == [0, 1, 2, 3, 4]
    assert parse_cases("3", 5) == [0, 1, 2]
    assert parse_cases("1-2,4", 5) == [1, 2, 4]
    with pytest.raises(click.BadParameter):
        parse_cases("2,9", 5)
