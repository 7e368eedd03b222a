"""Recorder throughput with zero loss: N messages of about 1 KB of JSON, published as fast as blocking
congestion control allows from another process, every one of them in the MCAP file.

The recorder runs in this process (the same code as `dlo record`: Zenoh callback -> queue -> writer
thread, validation, ZSTD chunks, fsync every second) so its progress can be watched to the millisecond;
the publisher is a separate process. Throughput = N / (first publish -> last message written).

Target: >= 5000 messages/s.

    .venv/bin/python bench/bench_recorder.py [--count 20000]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import zenoh

from common import router, spawn, stop, verdict
from schemas.keys import FEATURES_VISION
from schemas.messages import FeaturePositions
from services.bus import Bus, BusConfig
from services.recorder.config import RecorderConfig
from services.recorder.reader import read_messages
from services.recorder.recorder import Recorder
from services.recorder.service import record_until_stopped

RIG = "bench"
TARGET_MSG_S = 5000.0
KEY = FEATURES_VISION.on(RIG)


def kilobyte_message(i: int) -> FeaturePositions:
    """Detected features of a cable, about 1 KB of JSON (21 features, x y z and confidence)."""
    return FeaturePositions(
        source="vision", seq=i, positions=[[0.0312 * k + 1e-7 * i, 0.0123456 * k, 0.7510311] for k in range(21)],
        confidence=[0.9 - 0.01 * k for k in range(21)], reason="")


def publish(endpoint: str, count: int) -> None:
    """The publisher process: wait for the recorder, put `count` messages, print when it started and ended."""
    payloads = [kilobyte_message(i).to_json_bytes() for i in range(count)]
    with zenoh.open(BusConfig(connect=[endpoint], rig=RIG).zenoh_config()) as session:
        bus = Bus(session, RIG)
        if not bus.wait_alive("recorder", 15.0):
            raise SystemExit("the recorder did not come up")
        pub = session.declare_publisher(KEY, congestion_control=zenoh.CongestionControl.BLOCK,
                                        encoding=zenoh.Encoding.APPLICATION_JSON)
        deadline = time.monotonic() + 10
        while not pub.matching_status.matching:
            if time.monotonic() > deadline:
                raise SystemExit("no subscriber")
            time.sleep(0.01)
        t0 = time.time_ns()
        for payload in payloads:
            pub.put(payload)
        t1 = time.time_ns()
        pub.undeclare()
    print(json.dumps({"t0_ns": t0, "t1_ns": t1, "bytes": sum(map(len, payloads))}))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--count", type=int, default=20000, help="messages to publish")
    parser.add_argument("--publish", metavar="ENDPOINT", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.publish:
        publish(args.publish, args.count)
        return 0

    with router() as endpoint, tempfile.TemporaryDirectory() as tmp:
        recorder = Recorder(RecorderConfig(out_dir=Path(tmp), keys=f"dlo/{RIG}/**"))
        stop_recording = threading.Event()
        thread = threading.Thread(target=record_until_stopped,
                                  args=(recorder, BusConfig(connect=[endpoint], rig=RIG), stop_recording))
        thread.start()
        publisher = spawn(__file__, "--publish", endpoint, "--count", str(args.count), stdout=subprocess.PIPE, text=True)
        try:
            max_backlog, last_progress, last_count = 0, time.monotonic(), -1
            while (written := recorder.counts[KEY]) < args.count:
                max_backlog = max(max_backlog, recorder.backlog)
                if written != last_count:
                    last_count, last_progress = written, time.monotonic()
                elif time.monotonic() - last_progress > 10 and publisher.poll() is not None:
                    break  # nothing more is coming: messages were lost
                time.sleep(0.002)
            done_ns = time.time_ns()
            out, _ = publisher.communicate(timeout=60)
        finally:
            stop(publisher)
            stop_recording.set()
            thread.join()
        if publisher.returncode != 0:
            print(f"the publisher failed: {out}")
            return 1
        sent = json.loads(out)
        seqs = [r.message["seq"] for r in read_messages(Path(tmp), topics={KEY})]
        files = len(recorder.files)
        mb = sum(f.stat().st_size for f in recorder.files) / 1e6

    lost = args.count - len(seqs)
    in_order = seqs == list(range(args.count))
    publish_s = (sent["t1_ns"] - sent["t0_ns"]) / 1e9
    total_s = (done_ns - sent["t0_ns"]) / 1e9
    rate = args.count / total_s
    met = rate >= TARGET_MSG_S and lost == 0
    print(f"recorder: {args.count} messages of {sent['bytes'] / args.count:.0f} bytes of JSON from another process "
          f"(2 shared cores: noisy)")
    print(f"published in {publish_s:.2f} s ({args.count / publish_s:.0f} msg/s offered, blocking congestion control)")
    print(f"all written {total_s:.2f} s after the first publish: {rate:.0f} msg/s, "
          f"{rate * sent['bytes'] / args.count / 1e6:.1f} MB/s of JSON; largest backlog {max_backlog} messages")
    print(f"in the file: {len(seqs)} ({'every one, in order' if in_order else f'LOST {lost}'}), "
          f"{files} file(s), {mb:.1f} MB with ZSTD")
    print(f"target >= {TARGET_MSG_S:.0f} msg/s with zero loss: {verdict(met)} (ratio to target {rate / TARGET_MSG_S:.2f})")
    if lost or not in_order:
        return 1
    return 0 if met else 1


if __name__ == "__main__":
    sys.exit(main())
