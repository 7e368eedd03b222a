"""Putting detected markers in order along the object and keeping that order from frame to frame.

The first frame is ordered as a chain that starts at the marker nearest grasped end 0 and steps to the
nearest remaining marker. Every step must be clear (the runner-up clearly farther), no link may be longer
than the object allows, and the chain must finish at the marker nearest end 1. Later frames are matched to
the previous order, predicted forward with each feature's velocity: each feature takes its nearest
detection, the match must be one-to-one, within a plausible step, and clear by a margin. That keeps the
order when the object curls back on itself, where a chain could jump across the loop. When the match
fails (the object snapped through, frames were lost) the chain is tried again, with all its checks.
Anything unclear in a frame where every marker is whole and in view is reported, never guessed; once
tracking, a frame with hidden, cut or merged markers goes through `follow` (services/vision/occlusion.py):
every feature is still given, those not seen as a whole marker flagged as predicted.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydantic import BaseModel, Field

from services.vision.occlusion import Observations, Tracked, track_through_occlusion


class TrackerConfig(BaseModel):
    max_step_m: float = Field(0.04, gt=0, description="largest move of a feature between frames beyond the prediction, m")
    min_margin_m: float = Field(0.006, ge=0, description="the runner-up match must be this much farther than the match, m")
    chain_ratio: float = Field(1.25, ge=1, description="chain: runner-up / nearest distance needed at each step")
    link_slack: float = Field(1.2, ge=1, description="chain: a link may be this times the longest link seen while tracking")
    max_link_ratio: float = Field(2.0, ge=1, description="chain: no link longer than this times the median link (the "
                                                         "markers are evenly spread; a bent link is at least 0.64 of one)")
    max_missed_frames: int = Field(5, ge=0, description="after this many unusable frames in a row, stop predicting")
    min_seen_fraction: float = Field(0.5, ge=0, le=1, description="through occlusion: at least this share of the "
                                                                  "features must be matched to a whole or cut marker")
    link_stretch: float = Field(1.03, ge=1, description="through occlusion: a link may be this times its longest "
                                                        "length seen in frames without occlusion")
    predicted_confidence: float = Field(0.5, ge=0, le=1, description="confidence of a feature predicted for one frame")
    age_decay: float = Field(0.85, gt=0, le=1, description="a predicted feature's confidence shrinks by this each "
                                                           "further frame it stays predicted")


@dataclass
class Ordered:
    """The order along the object (indices into the points given) with a margin per feature, or why not."""

    index: np.ndarray | None  # (m,) which input point is feature i
    margin_m: np.ndarray | None  # (m,) how much farther the runner-up match was, m
    reason: str = ""

    def positions_of(self, points: np.ndarray) -> np.ndarray:
        return np.asarray(points)[self.index]


def _dist(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.linalg.norm(a[:, None, :] - b[None, :, :], axis=-1)


def _refuse(reason: str) -> Ordered:
    return Ordered(None, None, reason)


def order_from_end(points: np.ndarray, end0: np.ndarray, chain_ratio: float = 1.25, end1: np.ndarray | None = None,
                   max_link_m: float | None = None, max_link_ratio: float = 2.0) -> Ordered:
    """Chain the points from the one nearest `end0`, each step to the nearest remaining point.

    Refused when a step is unclear (runner-up within `chain_ratio` × nearest), a link is longer than
    `max_link_m` or than `max_link_ratio` × the median link (a chain that jumped across a loop has to
    jump back), or (given `end1`) the chain does not finish at the point nearest end 1."""
    pts = np.asarray(points, float)
    k, l = pts.shape if pts.ndim == 2 else (0, 0)
    if k == 0:
        return _refuse("no markers to order")
    d_all = _dist(pts, pts)
    current = np.linalg.norm(pts - np.asarray(end0, float)[:l], axis=1)
    order, margins, left = [], [], list(range(k))
    for step in range(k):
        cand = current[left]
        best = int(np.argmin(cand))
        if step > 0 and max_link_m is not None and cand[best] > max_link_m:
            return _refuse(f"ambiguous order: a {cand[best] * 1000:.0f} mm link after feature {step - 1} "
                           f"(at most {max_link_m * 1000:.0f} mm expected)")
        if len(left) > 1:
            runner = np.partition(cand, 1)[1]
            if runner < chain_ratio * cand[best]:
                what = "from end 0" if step == 0 else f"after feature {step - 1}"
                return _refuse(f"ambiguous order {what}: two markers {cand[best] * 1000:.0f} and "
                               f"{runner * 1000:.0f} mm away")
            margins.append(runner - cand[best])
        else:
            margins.append(np.inf)
        i = left.pop(best)
        order.append(i)
        current = d_all[i]
    if k > 2:
        links = np.linalg.norm(np.diff(pts[order], axis=0), axis=1)
        if links.max() > max_link_ratio * np.median(links):
            return _refuse(f"ambiguous order: links from {links.min() * 1000:.0f} to {links.max() * 1000:.0f} mm "
                           f"between markers that are evenly spread")
    if end1 is not None and k > 1:
        to_end1 = np.linalg.norm(pts - np.asarray(end1, float)[:l], axis=1)
        if int(np.argmin(to_end1)) != order[-1]:
            return _refuse("ambiguous order: the chain from end 0 does not finish next to end 1")
    return Ordered(np.asarray(order), np.asarray(margins))


def match_to_prediction(predicted: np.ndarray, points: np.ndarray, max_step_m: float, min_margin_m: float) -> Ordered:
    """Give each predicted feature its nearest point; refuse unless one-to-one, close and clear."""
    pred, pts = np.asarray(predicted, float), np.asarray(points, float)
    if len(pts) != len(pred):
        return _refuse(f"{len(pts)} markers for {len(pred)} tracked features")
    d = _dist(pred, pts)
    nearest = d.argmin(axis=1)
    if len(set(nearest.tolist())) != len(pred) or not np.array_equal(d.argmin(axis=0)[nearest], np.arange(len(pred))):
        return _refuse("ambiguous match: two features claim the same marker")
    step = d[np.arange(len(pred)), nearest]
    if (step > max_step_m).any():
        i = int(np.argmax(step))
        return _refuse(f"lost track: feature {i} would have jumped {step[i] * 1000:.0f} mm")
    if len(pred) > 1:
        runner_pt = np.partition(d, 1, axis=1)[:, 1]  # second-nearest point of each feature
        runner_ft = np.partition(d, 1, axis=0)[1, nearest]  # second-nearest feature of its point
        margin = np.minimum(runner_pt, runner_ft) - step
    else:
        margin = np.full(1, np.inf)
    if (margin < min_margin_m).any():
        i = int(np.argmin(margin))
        return _refuse(f"ambiguous match: feature {i} has two markers within {margin[i] * 1000:.1f} mm")
    return Ordered(nearest, margin)


class FeatureTracker:
    """Order along the object, kept across frames. Call `update` with each usable frame's points and
    `miss` for each unusable one, in order."""

    def __init__(self, m: int, config: TrackerConfig | None = None):
        self.m = m
        self.config = config or TrackerConfig()
        self.longest_link_m: float | None = None  # longest link between consecutive features seen while tracking
        self.link_limit_m: np.ndarray | None = None  # (m-1,) longest length of each link in unoccluded frames, m
        self.reset()

    def reset(self) -> None:
        self.positions: np.ndarray | None = None
        self.velocity: np.ndarray | None = None  # m per frame
        self.missed = 0
        self.predicted_age = np.zeros(self.m, int)  # frames each feature has been predicted in a row

    def prediction(self, motion_m: np.ndarray | None = None) -> np.ndarray:
        """Where the features are expected in this frame: the last positions moved by `motion_m` (m, l) when
        the caller knows the motion since the last frame (Ĵ ṙ Δt), else by the last velocity."""
        if motion_m is not None:
            return self.positions + np.asarray(motion_m, float)[:, : self.positions.shape[1]]
        return self.positions + self.velocity * (self.missed + 1)

    def miss(self) -> None:
        """A frame without a usable detection: the prediction runs on, until it is too old to trust."""
        self.missed += 1
        if self.missed > self.config.max_missed_frames:
            self.reset()

    def _chain(self, pts: np.ndarray, ends: np.ndarray | None) -> Ordered:
        if ends is None:
            return _refuse("waiting for the position of grasped end 0 to start the order")
        max_link = None if self.longest_link_m is None else self.longest_link_m * self.config.link_slack
        return order_from_end(pts, ends[0], self.config.chain_ratio, ends[1] if len(ends) > 1 else None, max_link,
                              self.config.max_link_ratio)

    def update(self, points: np.ndarray, ends: np.ndarray | None = None, motion_m: np.ndarray | None = None,
               miss_on_failure: bool = True) -> Ordered:
        """A frame where every marker is one whole blob. `ends`: world positions of grasped end 0 (and end 1),
        needed to start or restart the order; `motion_m`: see `prediction`. `miss_on_failure=False`: a
        frame that cannot be matched leaves the track as it was (the caller tries `follow` next)."""
        cfg = self.config
        pts = np.asarray(points, float)
        ends = None if ends is None else np.atleast_2d(np.asarray(ends, float))[:, : pts.shape[-1]]
        if len(pts) != self.m:
            self.miss()
            return _refuse(f"{len(pts)} markers for {self.m} features")
        if self.positions is None:
            result = self._chain(pts, ends)
        else:
            frames = self.missed + 1
            result = match_to_prediction(self.prediction(motion_m), pts, cfg.max_step_m * frames, cfg.min_margin_m)
            if result.index is None:
                restart = self._chain(pts, ends)
                if restart.index is not None:
                    self.reset()
                    result = restart
        if result.index is None:
            if miss_on_failure:
                self.miss()
            return result
        ordered = result.positions_of(pts)
        tracked = self.positions is not None
        self._moved_to(ordered, np.zeros(self.m, bool))
        if self.m > 1:
            links = np.linalg.norm(np.diff(ordered, axis=0), axis=1)
            self.link_limit_m = links if self.link_limit_m is None else np.maximum(self.link_limit_m, links)
            if tracked:
                self.longest_link_m = max(self.longest_link_m or 0.0, float(links.max()))
        return result

    def _moved_to(self, positions: np.ndarray, predicted: np.ndarray) -> None:
        tracked = self.positions is not None
        self.velocity = (positions - self.positions) / (self.missed + 1) if tracked else np.zeros_like(positions)
        self.positions = positions
        self.missed = 0
        self.predicted_age = np.where(predicted, self.predicted_age + 1, 0)

    def follow(self, obs: Observations, motion_m: np.ndarray | None = None) -> Tracked | str:
        """A frame with hidden, cut or merged markers, while tracking: every feature, those not seen whole
        flagged as predicted (services/vision/occlusion.py); or why not (a str) when too little is seen."""
        cfg = self.config
        if self.positions is None:
            return "markers hidden, cut or merged before the order along the object is known"
        frames = self.missed + 1
        limits = (self.link_limit_m * cfg.link_stretch if self.link_limit_m is not None
                  else np.full(max(self.m - 1, 0), np.inf))
        out = track_through_occlusion(self.prediction(motion_m), obs, cfg.max_step_m * frames, limits,
                                      self.predicted_age, cfg.predicted_confidence, cfg.age_decay)
        seen = int(np.isin(out.blob, np.flatnonzero(obs.count == 1)).sum())
        if seen < cfg.min_seen_fraction * self.m or not (~out.predicted).any():
            self.miss()
            return f"too little in view to track: {seen} of {self.m} markers seen, {int((~out.predicted).sum())} whole"
        self._moved_to(out.positions, out.predicted)
        return out
