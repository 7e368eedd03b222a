"""Wall clock: each feature sample is paired with the robot state of its capture instant, not the newest."""

from __future__ import annotations

import numpy as np

from schemas.examples import example
from schemas.messages import EndEffectorState, FeaturePositions
from services.core.pairing import (SentCommands, StateHistory, capture_time_ns, commanded_for, measured_time_ns,
                                        nearest_state)
from services.core.sample import Sample, transition

T0_NS = 1_700_000_000_000_000_000
MS = 1_000_000


def state(k: int) -> EndEffectorState:
    """The k-th state of a 10 Hz robot: stamped every 100 ms, moving at 0.01·k m/s along x."""
    base = example(EndEffectorState, k)
    r_dot = [0.01 * k] + [0.0] * (len(base.r_dot_applied) - 1)
    return base.model_copy(update={"stamp_ns": T0_NS + k * 100 * MS, "r_dot_applied": r_dot})


def features(captured_ms: int, published_ms: int, x0: float) -> FeaturePositions:
    return FeaturePositions(source="vision", seq=0, positions=[[x0 + 0.01 * i, 0.0] for i in range(8)],
                            capture_ns=T0_NS + captured_ms * MS, stamp_ns=T0_NS + published_ms * MS)


def test_the_state_of_the_capture_instant_is_chosen_not_the_newest():
    history = StateHistory()
    for k in range(6):
        history.add(state(k))
    f = features(captured_ms=230, published_ms=290, x0=0.0)  # vision took 60 ms; the robot is at state 5 by now
    paired, why = history.pair(f, within_s=0.1)
    assert why == "" and paired.stamp_ns == state(2).stamp_ns
    assert capture_time_ns(f) == T0_NS + 230 * MS
    # ground truth without a capture stamp: its publish time is its instant
    truth = f.model_copy(update={"capture_ns": None})
    assert history.pair(truth, 0.1)[0].stamp_ns == state(3).stamp_ns
    # nothing near enough: no pairing, and why
    late = features(captured_ms=900, published_ms=950, x0=0.0)
    paired, why = history.pair(late, within_s=0.1)
    assert paired is None and "no robot state within 100 ms" in why


def test_old_states_are_forgotten():
    history = StateHistory(span_s=0.25)
    for k in range(10):
        history.add(state(k))
    assert history.at(T0_NS, within_s=0.1) is None  # state 0 is long gone
    assert history.at(T0_NS + 900 * MS, within_s=0.01).stamp_ns == state(9).stamp_ns
    assert nearest_state([], T0_NS, 10**9) is None


def test_paired_samples_give_the_transition_of_their_instants():
    history = StateHistory()
    for k in range(8):
        history.add(state(k))
    samples = []
    for captured, published, x0 in ((130, 210, 0.0), (230, 330, 0.004)):  # publication delays of 80 and 100 ms
        f = features(captured, published, x0)
        s, _ = history.pair(f, 0.1)
        samples.append(Sample(positions=np.array(f.positions), ends_pos=np.array(s.ends_pos),
                              ends_quat=np.array(s.ends_quat), r_dot_applied=np.array(s.r_dot_applied),
                              time_s=capture_time_ns(f) * 1e-9))
    tr = transition(samples[0], samples[1], period_s=0.1)
    assert tr is not None and abs(tr.dt_s - 0.1) < 1e-6  # capture to capture, not publish to publish (0.12 s)
    np.testing.assert_allclose(np.array(tr.x_dot)[:, 0], 0.04, rtol=1e-5)
    assert tr.r_dot[0] == 0.01 * 2  # the velocity of the state at the second capture (state 2), not the newest


def test_a_state_is_paired_by_when_it_was_measured_not_when_it_was_published():
    history = StateHistory()
    for k in range(4):  # each state published 40 ms after robot_io read it
        s = state(k)
        history.add(s.model_copy(update={"measured_ns": s.stamp_ns - 40 * MS}))
    f = features(captured_ms=165, published_ms=200, x0=0.0)
    assert history.pair(f, within_s=0.03)[0].stamp_ns == state(2).stamp_ns  # read at 160 ms, published at 200
    assert measured_time_ns(state(1)) == state(1).stamp_ns                  # no measured_ns: its publish time


def test_the_command_a_state_applied_is_looked_up_by_its_command_seq():
    sent = SentCommands(keep=3)
    for seq in range(1, 6):
        sent.add(seq, np.full(6, float(seq)))
    s = state(1)
    assert np.allclose(sent.applied_by(s.model_copy(update={"command_seq": 4})), 4.0)   # not the last one sent
    assert np.allclose(sent.applied_by(s.model_copy(update={"command_seq": 1})), 0.0)   # forgotten: unknown
    assert np.allclose(sent.applied_by(s.model_copy(update={"command_seq": None})), 0.0)  # the deadman held still
    assert np.allclose(commanded_for(s.model_copy(update={"command_seq": 7}), {7: [1, 2, 3, 4, 5, 6]}.get),
                       [1, 2, 3, 4, 5, 6])


def test_features_of_a_step_are_paired_with_the_state_of_that_step():
    history = StateHistory()
    for k in range(6):
        history.add(state(k).model_copy(update={"step": 10 + k}))
    f = features(captured_ms=480, published_ms=490, x0=0.0).model_copy(update={"step": 12})  # times say state 5
    assert history.pair(f, within_s=0.1)[0].step == 12
    assert history.pair(f.model_copy(update={"step": 99}), within_s=0.1)[0].step == 15  # unknown step: by time
