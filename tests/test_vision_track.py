"""Order along the object: a chain from grasped end 0 at the start, kept by tracking as the object curls back."""

from __future__ import annotations

import numpy as np

from services.vision.track import FeatureTracker, TrackerConfig, match_to_prediction, order_from_end

LENGTH_M = 0.6
M = 8


def curled(turn_rad: float, shift_m=(0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """Features (m, 2) and ends (2, 2) of an object that turns by `turn_rad` over a short stretch near end 0:
    at about pi its long part lies back alongside the short one, 38 mm away (less than the feature spacing)."""
    s = np.linspace(0, LENGTH_M, 601)
    x = np.clip((s - 0.15) / 0.06, 0, 1)
    theta = turn_rad * x * x * (3 - 2 * x)
    ds = np.diff(s, prepend=0.0)
    xy = np.c_[np.cumsum(np.cos(theta) * ds), np.cumsum(np.sin(theta) * ds)] + np.asarray(shift_m)
    idx = np.rint(np.arange(1, M + 1) / (M + 1) * 600).astype(int)
    return xy[idx], xy[[0, -1]]


def test_order_survives_the_object_curling_back_on_itself():
    rng = np.random.default_rng(0)
    tracker = FeatureTracker(M, TrackerConfig())
    frames = 80
    for k in range(frames + 1):
        truth, ends = curled(1.1 * np.pi * k / frames, shift_m=(0.001 * k, 0.0))
        perm = rng.permutation(M)
        result = tracker.update(truth[perm], ends)
        assert result.index is not None, f"frame {k}: {result.reason}"
        np.testing.assert_allclose(result.positions_of(truth[perm]), truth, err_msg=f"frame {k}")
    # the final shape defeats a chain from the end: it would jump across to the other part, so it refuses
    gap = np.linalg.norm(truth[:, None] - truth[None], axis=2) + np.eye(M)
    assert gap.min() < np.linalg.norm(truth[1] - truth[0]) * 0.8  # the parts are closer than the spacing
    assert order_from_end(truth, ends[0], end1=ends[1], max_link_ratio=np.inf).index.tolist() != list(range(M))
    refused = order_from_end(truth, ends[0], end1=ends[1])
    assert refused.index is None and "ambiguous order" in refused.reason


def test_first_order_is_a_chain_from_end_0():
    truth, ends = curled(0.8)
    perm = np.random.default_rng(1).permutation(M)
    result = order_from_end(truth[perm], ends[0], end1=ends[1])
    np.testing.assert_allclose(result.positions_of(truth[perm]), truth)
    reversed_ends = ends[::-1]  # the order starts at whichever end is end 0
    back = order_from_end(truth[perm], reversed_ends[0], end1=reversed_ends[1])
    np.testing.assert_allclose(back.positions_of(truth[perm]), truth[::-1])


def test_an_unclear_chain_is_refused():
    # two markers equally far from end 0: which one comes first is a guess
    pts = np.array([[0.05, 0.03], [0.05, -0.03], [0.12, 0.0]])
    result = order_from_end(pts, np.array([0.0, 0.0]))
    assert result.index is None and "ambiguous order from end 0" in result.reason
    # a chain that does not finish next to end 1 is refused
    line = np.c_[np.linspace(0.1, 0.5, 5), np.zeros(5)]
    bad = order_from_end(line, np.array([0.0, 0.0]), end1=np.array([0.3, 0.5]))
    assert bad.index is None and "end 1" in bad.reason


def test_a_jump_is_lost_track_not_a_guess():
    truth, ends = curled(0.0)
    tracker = FeatureTracker(M)
    assert tracker.update(truth, ends).index is not None
    jumped = truth + np.array([0.0, 0.06])
    result = tracker.update(jumped, None)  # no ends to restart from
    assert result.index is None and "lost track" in result.reason
    # given the ends, the chain restarts the order (every check passes on this straight shape)
    again = tracker.update(jumped, ends + np.array([0.0, 0.06]))
    np.testing.assert_allclose(again.positions_of(jumped), jumped)


def test_two_features_claiming_one_marker_is_ambiguous():
    pred = np.array([[0.0, 0.0], [0.03, 0.0]])
    pts = np.array([[0.014, 0.0], [0.2, 0.0]])
    result = match_to_prediction(pred, pts, max_step_m=0.5, min_margin_m=0.006)
    assert result.index is None and "ambiguous" in result.reason
    close = match_to_prediction(pred, np.array([[0.001, 0.0], [0.029, 0.0]]), 0.04, 0.006)
    assert close.index.tolist() == [0, 1] and close.margin_m.min() > 0.006
