"""Latency of the bus layer (services.bus: typed messages, JSON encode + validate) against raw Zenoh.

Three processes: a router, a server (queryables and echo subscribers, raw and typed), and this client.
Both peers connect to the router and then talk directly, as the services do. Raw and typed trials are
interleaved in rounds so both see the same machine load.

  query:   get() with a JacobianRequest, a 288-byte JacobianReply back (round trip)
  pub/sub: put an EndEffectorState, the server republishes it, we receive it (round trip; one way ~ half)

Each three ways: raw (ready-made bytes, nothing decoded), codec (raw Zenoh calls plus the pydantic
encode/validate the layer does, by hand) and layer (services.bus). layer/codec is the layer's own cost;
codec - raw is what validating every message costs.

Target: the layer adds at most 20 % (median ratio typed / raw <= 1.20).

    .venv/bin/python bench/bench_bus.py [--trials 2000]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import threading
import time

import zenoh

from common import percentile, router, spawn, stop, verdict
from schemas.examples import example
from schemas.keys import Key
from schemas.messages import EndEffectorState, JacobianReply, JacobianRequest
from services.bus import Bus, BusConfig, run_service

RIG = "bench"
TARGET_RATIO = 1.20
REPLY_BYTES = 288
WAYS = ("raw", "codec", "layer")
QUERY = Key("layer/query", JacobianRequest, "benchmark query", reply=JacobianReply)
PING = Key("layer/ping", EndEffectorState, "benchmark ping")
PONG = Key("layer/pong", EndEffectorState, "benchmark pong")
BLOCK = zenoh.CongestionControl.BLOCK


def raw_key(way: str, name: str) -> str:
    return f"dlo/{RIG}/{way}/{name}"


def reply_of_size(size: int) -> JacobianReply:
    """A JacobianReply whose JSON is exactly `size` bytes (2d task, one target)."""
    base = JacobianReply(targets=[4], jacobian=[[0.125, -0.25, 0.5, 0.0, 1.0, -1.0]] * 2, model_version="")
    pad = size - len(base.to_json_bytes())
    if pad < 0:
        raise ValueError(f"a reply is at least {size - pad} bytes")
    return base.model_copy(update={"model_version": "v" * pad})


def serve(endpoint: str) -> None:
    """The server process: answer and echo, three ways, until SIGTERM."""
    reply = reply_of_size(REPLY_BYTES)
    reply_bytes = reply.to_json_bytes()
    with run_service("bench-server", BusConfig(connect=[endpoint], rig=RIG), announce=False) as svc:
        bus, session = svc.bus, svc.bus.session

        def raw_query(query: zenoh.Query) -> None:
            with query:
                query.reply(raw_key("raw", "query"), reply_bytes)

        def codec_query(query: zenoh.Query) -> None:
            with query:
                JacobianRequest.model_validate_json(query.payload.to_bytes())
                query.reply(raw_key("codec", "query"), reply.to_json_bytes())

        raw_pong = session.declare_publisher(raw_key("raw", "pong"), congestion_control=BLOCK)
        codec_pong = session.declare_publisher(raw_key("codec", "pong"), congestion_control=BLOCK)
        declared = [
            raw_pong, codec_pong,
            session.declare_queryable(raw_key("raw", "query"), raw_query),
            session.declare_queryable(raw_key("codec", "query"), codec_query),
            session.declare_subscriber(raw_key("raw", "ping"), lambda s: raw_pong.put(s.payload.to_bytes())),
            session.declare_subscriber(raw_key("codec", "ping"), lambda s: codec_pong.put(
                EndEffectorState.model_validate_json(s.payload.to_bytes()).to_json_bytes())),
        ]
        bus.queryable(QUERY, lambda request: reply)
        pong = bus.publisher(PONG)
        bus.subscribe(PING, pong.put)
        svc.announce()
        svc.wait()
        for d in declared:
            d.undeclare()


class Echo:
    """Waits for one reply of a ping-pong at a time."""

    def __init__(self, decode_model=None):
        self.event = threading.Event()
        self.decode_model = decode_model

    def __call__(self, sample_or_message) -> None:
        if self.decode_model is not None:
            self.decode_model.model_validate_json(sample_or_message.payload.to_bytes())
        self.event.set()

    def round_trip_us(self, send) -> float:
        self.event.clear()
        t0 = time.perf_counter_ns()
        send()
        if not self.event.wait(2.0):
            raise TimeoutError("no echo within 2 s")
        return (time.perf_counter_ns() - t0) / 1e3


def _timed(call) -> float:
    t0 = time.perf_counter_ns()
    call()
    return (time.perf_counter_ns() - t0) / 1e3


def _wait_matched(publisher, timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not publisher.matching_status.matching:
        if time.monotonic() > deadline:
            raise RuntimeError("no echo subscriber")
        time.sleep(0.01)


def measure(endpoint: str, trials: int, rounds: int) -> dict[str, dict[str, list[float]]]:
    with zenoh.open(BusConfig(connect=[endpoint], rig=RIG).zenoh_config()) as session:
        bus = Bus(session, RIG)
        try:
            if not bus.wait_alive("bench-server", 15.0):
                raise RuntimeError("the server did not come up")
            request = example(JacobianRequest)
            request_bytes = request.to_json_bytes()
            state = example(EndEffectorState)
            state_bytes = state.to_json_bytes()

            def raw_query() -> None:
                for r in session.get(raw_key("raw", "query"), payload=request_bytes, timeout=2.0):
                    if len(r.ok.payload.to_bytes()) != REPLY_BYTES:
                        raise RuntimeError("wrong reply size")
                    break

            def codec_query() -> None:
                for r in session.get(raw_key("codec", "query"), payload=request.to_json_bytes(), timeout=2.0):
                    JacobianReply.model_validate_json(r.ok.payload.to_bytes())
                    break

            def layer_query() -> None:
                if not isinstance(bus.query(QUERY, request, timeout_s=2.0), JacobianReply):
                    raise RuntimeError("no typed reply")

            echoes = {"raw": Echo(), "codec": Echo(EndEffectorState), "layer": Echo()}
            pings = {way: session.declare_publisher(raw_key(way, "ping"), congestion_control=BLOCK) for way in ("raw", "codec")}
            for way in ("raw", "codec"):
                session.declare_subscriber(raw_key(way, "pong"), echoes[way])
            ping = bus.publisher(PING)
            bus.subscribe(PONG, echoes["layer"])
            for pub in pings.values():
                _wait_matched(pub)
            if not ping.wait_matched(10.0):
                raise RuntimeError("no typed echo subscriber")

            cases = {
                "query": {"raw": lambda: _timed(raw_query), "codec": lambda: _timed(codec_query),
                          "layer": lambda: _timed(layer_query)},
                "pub/sub": {"raw": lambda: echoes["raw"].round_trip_us(lambda: pings["raw"].put(state_bytes)),
                            "codec": lambda: echoes["codec"].round_trip_us(lambda: pings["codec"].put(state.to_json_bytes())),
                            "layer": lambda: echoes["layer"].round_trip_us(lambda: ping.put(state))},
            }
            results = {case: {way: [] for way in ways} for case, ways in cases.items()}
            for ways in cases.values():  # warm up every path
                for run in ways.values():
                    for _ in range(100):
                        run()
            per_round = max(1, trials // rounds)
            for _ in range(rounds):
                for case, ways in cases.items():
                    for way, run in ways.items():
                        results[case][way].extend(run() for _ in range(per_round))
            return results
        finally:
            bus.undeclare_all()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--trials", type=int, default=2000, help="round trips per case and way")
    parser.add_argument("--rounds", type=int, default=10, help="interleaved rounds")
    parser.add_argument("--serve", metavar="ENDPOINT", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.serve:
        serve(args.serve)
        return 0

    with router() as endpoint:
        server = spawn(__file__, "--serve", endpoint, stdout=subprocess.DEVNULL)
        try:
            results = measure(endpoint, args.trials, args.rounds)
        finally:
            stop(server)

    print(f"bus layer vs raw Zenoh, separate processes, peers via a router on loopback; "
          f"{args.trials} round trips each, interleaved (2 shared cores: noisy)")
    print("raw: Zenoh with the JSON bytes ready-made; codec: raw Zenoh plus the same pydantic encode/validate "
          "by hand; layer: services.bus")
    print(f"{'case':<8} {'way':<6} {'median us':>10} {'p99 us':>9}")
    all_met = True
    for case, ways in results.items():
        med = {way: percentile(v, 50) for way, v in ways.items()}
        p99 = {way: percentile(v, 99) for way, v in ways.items()}
        for way in ways:
            print(f"{case:<8} {way:<6} {med[way]:>10.1f} {p99[way]:>9.1f}")
        ratio, ratio99 = med["layer"] / med["raw"], p99["layer"] / p99["raw"]
        met = ratio <= TARGET_RATIO
        all_met &= met
        print(f"{case:<8} layer/raw   median {ratio:.2f}  p99 {ratio99:.2f}: the layer adds {100 * (ratio - 1):+.0f} %; "
              f"target <= +{100 * (TARGET_RATIO - 1):.0f} %: {verdict(met)} (ratio to target {ratio / TARGET_RATIO:.2f})")
        print(f"{case:<8} layer/codec median {med['layer'] / med['codec']:.2f}  p99 {p99['layer'] / p99['codec']:.2f}: "
              f"the layer's own plumbing; validation costs {med['codec'] - med['raw']:.0f} us of the round trip")
    print(f"query: JacobianRequest {len(example(JacobianRequest).to_json_bytes())} bytes, reply {REPLY_BYTES} bytes; "
          f"ping: EndEffectorState {len(example(EndEffectorState).to_json_bytes())} bytes")
    return 0 if all_met else 1


if __name__ == "__main__":
    sys.exit(main())
