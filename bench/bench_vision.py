"""Vision speed at 640×480: detection + back-projection (+ ordering) per frame, and the twin's rendering.

Frames are rendered from the PyBullet twin (held-out object, 2D top camera and 3D RGB-D camera) while it
moves as in data collection; each goes through the bus encoding first, as the service sees it.

  core:    services.vision.pipeline.VisionPipeline.process on a decoded frame (HSV segmentation,
           morphology, contours, moments, back-projection, judging, ordering). Target <= 10 ms per frame.
  decode:  CameraFrame -> images (JPEG colour, 16-bit PNG depth in 3D), the service's other cost
  render:  TwinCamera.render (pybullet TinyRenderer, no shadows) — the camera publisher's cost
  encode:  images -> CameraFrame

The machine is shared: figures are noisy; the medians are the figures to quote.

    .venv/bin/python bench/bench_vision.py [--frames 60]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import numpy as np

from common import percentile, verdict
from services.robot_io.motion import RandomMotion
from services.robot_io.twin import TwinConfig, TwinRobot, resolve_one
from services.core.frames import decode_frame, encode_frame
from services.vision.pipeline import VisionConfig, VisionPipeline
from services.robot_io.twin.camera import TwinCamera

TARGET_CORE_MS = 10.0


def measure(task: str, frames: int) -> dict[str, list[float]]:
    robot = TwinRobot(TwinConfig(task=task, dlo=resolve_one("test")))
    robot.connect()
    try:
        camera = TwinCamera(robot)
        camera.render()  # dress the scene once, outside the timings
        pipe = VisionPipeline(VisionConfig(task=task))
        motion = RandomMotion(robot.task, robot.config.dlo.length_m, np.random.default_rng(0))
        times: dict[str, list[float]] = {"render": [], "encode": [], "decode": [], "core": []}
        valid = 0
        for k in range(frames):
            s = robot.get_state()
            robot.send_action(motion.next(s.ends_pos, s.ends_quat))
            ends = robot.get_state().ends_pos
            t0 = time.perf_counter()
            frame = camera.render()
            t1 = time.perf_counter()
            msg = encode_frame(frame)
            t2 = time.perf_counter()
            decoded = decode_frame(msg)
            t3 = time.perf_counter()
            valid += pipe.process(decoded, ends).valid
            t4 = time.perf_counter()
            for name, dt in zip(times, (t1 - t0, t2 - t1, t3 - t2, t4 - t3)):
                times[name].append(dt * 1e3)
        times["valid"] = [valid]
        return times
    finally:
        robot.disconnect()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=60)
    args = ap.parse_args()
    met_all = True
    for task in ("2d", "3d"):
        t = measure(task, args.frames)
        core = statistics.median(t["core"])
        met = core <= TARGET_CORE_MS
        met_all &= met
        print(f"{task} 640x480, {args.frames} frames ({t['valid'][0]} valid):")
        for name in ("core", "decode", "render", "encode"):
            print(f"  {name:7s} median {statistics.median(t[name]):7.2f} ms   p95 {percentile(t[name], 95):7.2f} ms")
        print(f"  detection + back-projection median {core:.2f} ms, target <= {TARGET_CORE_MS:.0f} ms: "
              f"{verdict(met)} (ratio {core / TARGET_CORE_MS:.2f})")
        print(f"  rendering median {statistics.median(t['render']):.1f} ms: at most "
              f"{1000 / statistics.median(t['render']):.0f} frames/s from one core (10 Hz needs 100 ms per frame)")
    return 0 if met_all else 1


if __name__ == "__main__":
    sys.exit(main())
