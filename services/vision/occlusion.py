"""Every feature through occlusion: the markers seen are matched to the predicted features, and the
features without a whole marker are filled in from the prediction, the motion of their neighbours, the
object's length and what little the image shows of them. Pure functions of numpy arrays.

How the DLO-tracking literature does it, and what is taken from it here:
- CDCPD (Chi et al. 2019, 2022) registers a point cloud to the object's nodes by coherent point drift
  and keeps the links no longer than they can be (a convex projection). Here the observations are a few
  discrete markers whose identity is to be recovered, so the registration is an assignment problem:
  scipy's `linear_sum_assignment` pairs blobs with predicted features, gated by a largest plausible step.
  The stretch limit stays (`limit_links`).
- TrackDLO (Xiang et al. 2023) lets the visible nodes move with the measurements and imputes the motion of
  occluded ones from them along the object (motion coherence over geodesic distance). Here: a hidden
  feature takes its prediction plus the measured-minus-predicted correction of its nearest seen
  neighbours along the object, interpolated by index (the features are evenly spread along it:
  `fill_hidden`).
- The prediction itself is the local model's: x̂ₜ₊₁ = xₜ + Ĵ ṙ Δt when the caller knows Ĵ and ṙ (the
  controller loop), else each feature's last velocity.
- A cut marker (partly hidden or at the image border) still says its centre is near: within r·(1 − a) of
  the visible part's centroid (a = visible fraction of its area; a disc cut by a line has its centroid
  0.42 r off at a = ½). Merged markers put their centres within (k − 1)·r of the blob's centroid in 2D
  (`clamp_to_ball`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

WHOLE, PARTIAL, MERGED = 0, 1, 2


@dataclass
class Observations:
    """What a frame shows, blob by blob, in world coordinates."""

    positions: np.ndarray  # (k, l) m: a whole marker's centre; a cut one's estimate; a merged blob's centroid
    kind: np.ndarray  # (k,) WHOLE, PARTIAL or MERGED
    count: np.ndarray  # (k,) how many markers the blob stands for (merged: 2 or more)
    slack_m: np.ndarray  # (k,) how far a marker's centre may be from `positions`, m (0 whole; inf: no bound)
    confidence: np.ndarray  # (k,) in [0, 1]

    def __len__(self) -> int:
        return len(self.kind)


def assign_blobs(predicted: np.ndarray, positions: np.ndarray, count: np.ndarray, gate_m: float) -> np.ndarray:
    """Which blob each feature is (−1: none): the pairing of least total distance, a blob standing for
    `count` markers taking up to that many features, no pair farther apart than `gate_m`."""
    pred, pts = np.asarray(predicted, float), np.asarray(positions, float)
    m = len(pred)
    owner = np.full(m, -1)
    if len(pts) == 0 or m == 0:
        return owner
    slots = np.repeat(np.arange(len(pts)), np.maximum(np.asarray(count, int), 1))
    d = np.linalg.norm(pred[:, None, :] - pts[slots][None, :, :], axis=-1)
    far = 1e3 * (1.0 + gate_m)
    rows, cols = linear_sum_assignment(np.where(d <= gate_m, d, far))
    ok = d[rows, cols] <= gate_m
    owner[rows[ok]] = slots[cols[ok]]
    return owner


def fill_hidden(predicted: np.ndarray, measured: np.ndarray, seen: np.ndarray) -> np.ndarray:
    """Positions of all features: the measured ones where `seen`, elsewhere the prediction moved by the
    correction (measured − predicted) of the seen features either side, interpolated by index (beyond
    the last seen feature: its correction). With nothing seen, the prediction."""
    pred = np.asarray(predicted, float)
    seen = np.asarray(seen, bool)
    out = pred.copy()
    if not seen.any():
        return out
    idx = np.flatnonzero(seen)
    correction = np.asarray(measured, float)[idx] - pred[idx]
    hidden = np.flatnonzero(~seen)
    for c in range(pred.shape[1]):
        out[hidden, c] += np.interp(hidden, idx, correction[:, c])
    out[idx] = np.asarray(measured, float)[idx]
    return out


def limit_links(positions: np.ndarray, longest_m: np.ndarray, movable: np.ndarray, iterations: int = 8) -> np.ndarray:
    """The positions with every link (feature i to i+1) no longer than `longest_m[i]`, moving only the
    `movable` features: a stretched link is shortened along itself, by its movable ends (half each when
    both are), a few sweeps over the chain."""
    x = np.asarray(positions, float).copy()
    movable = np.asarray(movable, bool)
    for _ in range(iterations):
        changed = False
        for i in range(len(x) - 1):
            a, b = movable[i], movable[i + 1]
            if not (a or b):
                continue
            link = x[i + 1] - x[i]
            length = float(np.linalg.norm(link))
            excess = length - longest_m[i]
            if excess <= 1e-9:
                continue
            step = link / length * excess
            if a and b:
                x[i] += step / 2
                x[i + 1] -= step / 2
            elif a:
                x[i] += step
            else:
                x[i + 1] -= step
            changed = True
        if not changed:
            break
    return x


def clamp_to_ball(points: np.ndarray, centres: np.ndarray, radius_m: np.ndarray) -> np.ndarray:
    """Each point moved (straight toward its centre) to within its radius of it; inf: left alone."""
    p, c = np.asarray(points, float), np.asarray(centres, float)
    r = np.asarray(radius_m, float)
    off = p - c
    dist = np.linalg.norm(off, axis=1)
    scale = np.where(dist > r, r / np.maximum(dist, 1e-12), 1.0)
    return c + off * scale[:, None]


@dataclass
class Tracked:
    """All m features of one frame and how each was found."""

    positions: np.ndarray  # (m, l) m
    predicted: np.ndarray  # (m,) bool: not from a whole marker of this frame
    confidence: np.ndarray  # (m,) in [0, 1]
    blob: np.ndarray  # (m,) the blob each feature was matched to, −1: none


def track_through_occlusion(predicted: np.ndarray, obs: Observations, gate_m: float, longest_link_m: np.ndarray,
                            predicted_age: np.ndarray, predicted_confidence: float = 0.5,
                            age_decay: float = 0.8) -> Tracked:
    """One frame: pair blobs with the predicted features, take the whole markers as measured, fill in the
    rest (`fill_hidden`), keep the links within the object's length (`limit_links`) and each cut or merged
    marker's feature near what the image shows of it (`clamp_to_ball`).

    `predicted_age` (m,): frames each feature has been predicted in a row before this one. A predicted
    feature's confidence: `predicted_confidence` × the blob's (1 without one) × `age_decay` ** age."""
    pred = np.asarray(predicted, float)
    owner = assign_blobs(pred, obs.positions, obs.count, gate_m)
    has = owner >= 0
    kind = np.where(has, obs.kind[np.maximum(owner, 0)], -1)
    whole = kind == WHOLE
    measured = np.where(whole[:, None], obs.positions[np.maximum(owner, 0)], pred)
    x = fill_hidden(pred, measured, whole)
    x = limit_links(x, longest_link_m, ~whole)
    hinted = has & ~whole
    if hinted.any():
        x[hinted] = clamp_to_ball(x[hinted], obs.positions[owner[hinted]], obs.slack_m[owner[hinted]])
    blob_conf = np.where(has, obs.confidence[np.maximum(owner, 0)], 1.0)
    confidence = np.where(whole, blob_conf,
                          predicted_confidence * blob_conf * age_decay ** np.asarray(predicted_age, float))
    return Tracked(x, ~whole, np.clip(confidence, 0.0, 1.0), owner)
