"""A slow subscriber never stalls a control loop: real-time topics drop under congestion, others block."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import time

from conftest import ROOT, stop_process
from schemas import keys
from schemas.examples import example
from schemas.messages import EndEffectorState

# subscribes to robot/state with a one-sample queue it never reads: its link fills up and pushes back
SLOW_SUBSCRIBER = textwrap.dedent("""\
    import sys, time, zenoh
    from services.bus import Bus, BusConfig
    with zenoh.open(BusConfig(connect=[sys.argv[1]]).zenoh_config()) as s:
        sub = s.declare_subscriber("dlo/sim/robot/state", zenoh.handlers.FifoChannel(1))
        token = Bus(s, "sim").liveliness_token("slow")
        sys.stdin.read()
    """)


def test_the_control_topics_are_real_time_and_the_others_are_not():
    assert {k for k in keys.ALL_KEYS if k.realtime} == {keys.ROBOT_STATE, keys.ROBOT_COMMAND, keys.FEATURES_TWIN,
                                                          keys.FEATURES_VISION, keys.CAMERA_FRAME, keys.JACOBIAN_PUSH}


def test_a_slow_subscriber_does_not_stretch_the_tick_period(router, bus):
    slow = subprocess.Popen([sys.executable, "-c", SLOW_SUBSCRIBER, router], cwd=ROOT, stdin=subprocess.PIPE)
    try:
        assert bus.wait_alive("slow", 30.0)
        pub = bus.publisher(keys.ROBOT_STATE)  # as robot_io declares it
        assert pub.wait_matched(5.0)
        msg = example(EndEffectorState, 0)
        period_s, burst = 0.05, 5000  # a tick: a burst that fills the slow link within a few ticks, then wait
        ticks = []
        next_tick = time.monotonic()
        for _ in range(30):
            start = time.monotonic()
            for _ in range(burst):
                pub.put(msg)
            ticks.append(time.monotonic() - start)
            next_tick += period_s
            time.sleep(max(0.0, next_tick - time.monotonic()))  # pacing of the loop under test
        # a blocking publisher stalls here for its 5 s block timeout once the link is full
        assert max(ticks) < 1.0, f"a tick took {max(ticks):.2f} s"
        bus.undeclare_all()
    finally:
        slow.stdin.close()
        stop_process(slow)
