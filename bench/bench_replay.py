"""Replay analysis at scale: `dlo replay rerun` against real time, `dlo record report` over 1 GB of recordings.

1. rerun: a 2D goal is recorded in wall clock (real time) through `dlo up`; the recording is re-run through
   today's cores (in process, after one warm-up run that loads the model); speed = the recorded goal time /
   the re-run's CPU time (one thread, median of 3; its wall time is printed too, with the load average: on a
   shared machine the wall time measures the neighbours). The re-run must also be identical to the recording.
   Target: >= 50x real time.
2. report: about 1 GB of synthetic recordings (ten files of a rig's run: camera frames of ~150 KB at 10 Hz,
   the controller's status, robot states and commands at 10 Hz, a goal every 30 s) written by the recorder's
   own writer; `dlo record report` runs over them as a separate process, timed, its peak memory (max RSS)
   measured, and once more over a tenth of them: the memory must not grow with the data (it streams).
   Targets: >= 50 MB/s, peak RSS <= 200 MB, and <= 30 MB more than over a tenth of the data.

    .venv/bin/python bench/bench_replay.py [--gb 1.0] [--keep DIR] [--only rerun|report]
"""

from __future__ import annotations

import argparse
import base64
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from common import DLO_COMMAND, ROOT, free_port, verdict

TARGET_RERUN_X = 50.0
TARGET_REPORT_MB_S = 50.0
TARGET_REPORT_RSS_MB = 200.0
TARGET_RSS_GROWTH_MB = 30.0
FRAME_BYTES = 150_000
GOAL_EVERY_S = 30.0


def dlo(*args: str, endpoint: str | None = None, timeout: float = 300) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONUNBUFFERED": "1", **({"DLO_CONNECT": endpoint} if endpoint else {})}
    return subprocess.run([*DLO_COMMAND, *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout, env=env)


def check(result: subprocess.CompletedProcess, what: str) -> subprocess.CompletedProcess:
    if result.returncode != 0:
        raise SystemExit(f"{what} failed ({result.returncode}): {result.stdout[-2000:]}{result.stderr[-2000:]}")
    return result


def record_wall_goal(tmp: Path) -> Path:
    """A 2D goal of the test object run in real time by `dlo up --clock wall`; its recording directory."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    goals, run_dir, rec = tmp / "goals.json", tmp / "run", tmp / "rec"
    check(dlo("goals", "make", "--task", "2d", "--dlo", "test", "--count", "1", "--seed", "2", "--out", str(goals)),
          "dlo goals make")
    check(dlo("up", "--task", "2d", "--clock", "wall", "--run-dir", str(run_dir), "--record-dir", str(rec),
              endpoint=endpoint), "dlo up")
    try:
        check(dlo("goal", "send", str(goals), "--goal-id", "bench", endpoint=endpoint), "dlo goal send")
        dlo("goal", "wait", "--goal-id", "bench", "--quiet", "--timeout-s", "60", endpoint=endpoint)
    finally:
        check(dlo("down", "--run-dir", str(run_dir), endpoint=endpoint), "dlo down")
    return rec


def bench_rerun(tmp: Path) -> bool:
    from services.replay.rerun import rerun

    rec = record_wall_goal(tmp)
    rerun([rec])  # warm-up: imports, the model
    runs = [rerun([rec]) for _ in range(3)]
    wall_s = statistics.median(r.wall_s for r in runs)
    cpu_s = statistics.median(r.cpu_s for r in runs)
    report = runs[0]
    ratio, wall_ratio = report.goal_time_s / cpu_s, report.goal_time_s / wall_s
    t0 = time.perf_counter()
    cli = dlo("replay", "rerun", str(rec), "--json")
    cli_s = time.perf_counter() - t0
    ok = ratio >= TARGET_RERUN_X and report.identical and cli.returncode == 0
    print(f"rerun: {report.ticks} ticks, {report.goal_time_s:.1f} s of recorded goal time (wall clock) re-run in "
          f"{cpu_s * 1000:.0f} ms of CPU (one thread; median of 3) = {ratio:.0f}x real time; target >= "
          f"{TARGET_RERUN_X:g}x (ratio {ratio / TARGET_RERUN_X:.2f}); wall {wall_s * 1000:.0f} ms = {wall_ratio:.0f}x "
          f"with load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; identical: {report.identical} "
          f"(max |Δṙ| {report.max_command_diff:g}, max |ΔĴ| {report.max_jacobian_diff:g}); the whole "
          f"`dlo replay rerun --json` process: {cli_s:.2f} s (exit {cli.returncode}) -> {verdict(ok)}")
    return ok


def write_recordings(out: Path, total_bytes: int, files: int = 10) -> tuple[list[Path], int]:
    """`files` MCAP files of a synthetic 2D run holding about `total_bytes`; (paths, goals written)."""
    from schemas import keys
    from schemas import messages as m
    from services.recorder.mcap_file import McapFile
    from services.recorder.records import classify

    out.mkdir(parents=True, exist_ok=True)
    per_tick = FRAME_BYTES + 1500  # on disk: a frame (its base64 compresses back to about its bytes) and the rest
    ticks = max(1, total_bytes // per_tick // files)
    t_ns = 1_700_000_000 * 10**9
    goals, seq = 0, 0
    ends = [[-0.25, 0.0, 0.0], [0.25, 0.0, 0.0]]
    shape = [[-0.2 + 0.05 * k, 0.01 * k] for k in range(8)]
    paths = []
    for f in range(files):
        path = out / f"dlo-bench-{f:03d}.mcap"
        mf = McapFile(path, 4 << 20, {"bench": "report"})

        def put(key, msg):
            mf.write(classify(key.on(), msg.to_json_bytes(), t_ns))

        for _ in range(ticks):
            seq += 1
            if seq % int(GOAL_EVERY_S * 10) == 1:
                if goals:
                    put(keys.GOAL_OUTCOME, m.GoalOutcome(goal_id=f"g{goals}", success=goals % 3 != 0,
                                                         final_error_m=0.01 * (goals % 7), result="succeeded"))
                goals += 1
                put(keys.GOAL, m.GoalShape(goal_id=f"g{goals}", positions=shape))
                put(keys.GOAL_RESPONSE, m.GoalResponse(goal_id=f"g{goals}", accepted=True))
            t_ns += 100_000_000
            frame = m.CameraFrame(seq=seq, width=640, height=480, encoding="jpeg",
                                  data_b64=base64.b64encode(os.urandom(FRAME_BYTES)).decode(),
                                  intrinsics=[[600, 0, 320], [0, 600, 240], [0, 0, 1]],
                                  world_from_camera=[[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 1], [0, 0, 0, 1]])
            put(keys.CAMERA_FRAME, frame)
            put(keys.FEATURES_VISION, m.FeaturePositions(source="vision", seq=seq, positions=shape))
            put(keys.ROBOT_STATE, m.EndEffectorState(task="2d", seq=seq, ends_pos=ends, ends_quat=[[0, 0, 0, 1]] * 2,
                                                     r_dot_applied=[0.01, 0, 0, 0, 0, 0], command_seq=seq - 1,
                                                     clipped=seq % 50 == 0))
            put(keys.ROBOT_COMMAND, m.VelocityCommand(task="2d", seq=seq, goal_id=f"g{goals}", r_dot=[0.01, 0, 0, 0, 0, 0]))
            put(keys.CONTROLLER_STATUS, m.ControllerStatus(phase="running", goal_id=f"g{goals}", tick=seq,
                                                           task_error_m=0.1, tick_period_s=0.1 + 0.001 * (seq % 5),
                                                           tick_latency_s=0.002 + 0.0001 * (seq % 10)))
        mf.finish()
        paths.append(path)
    return paths, goals


PEAK_RSS = """
import sys
from services.cli import main
try:
    main(sys.argv[2:], prog_name="dlo")
finally:  # VmHWM: this process's peak since its exec (ru_maxrss would count the forking parent's pages)
    hwm = next(line for line in open("/proc/self/status") if line.startswith("VmHWM:"))
    open(sys.argv[1], "w").write(hwm.split()[1])
"""


def report_run(paths: list[Path]) -> tuple[float, float, list[dict]]:
    """(wall s, peak RSS MB, rows) of `dlo record report --json` over `paths`, as a process of its own."""
    with tempfile.NamedTemporaryFile("r") as peak:
        t0 = time.perf_counter()
        out = subprocess.run([sys.executable, "-c", PEAK_RSS, peak.name, "record", "report", *map(str, paths), "--json"],
                             cwd=ROOT, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        if out.returncode != 0:
            raise SystemExit(f"dlo record report failed: {out.stderr[-2000:]}")
        return wall, int(peak.read()) / 1024, json.loads(out.stdout)  # VmHWM is in kB


def bench_report(tmp: Path, gb: float) -> bool:
    t0 = time.perf_counter()
    paths, goals = write_recordings(tmp / "big", int(gb * 1e9))
    size = sum(p.stat().st_size for p in paths)
    print(f"report: wrote {len(paths)} recordings, {size / 1e9:.2f} GB, {goals} goals in {time.perf_counter() - t0:.0f} s")
    # the small run first: RUSAGE_CHILDREN keeps the largest child's peak, so the big run's shows only if larger
    small_wall, small_rss, small_rows = report_run(paths[:1])
    wall, rss, rows = report_run([tmp / "big"])  # the directory: one recording of rotated files
    mb_s = size / 1e6 / wall
    growth = rss - small_rss
    ok = (len(rows) == goals and mb_s >= TARGET_REPORT_MB_S and rss <= TARGET_REPORT_RSS_MB
          and growth <= TARGET_RSS_GROWTH_MB)
    print(f"report: {len(rows)} rows (of {goals} goals) from {size / 1e9:.2f} GB in {wall:.1f} s = {mb_s:.0f} MB/s "
          f"(target >= {TARGET_REPORT_MB_S:g}, ratio {mb_s / TARGET_REPORT_MB_S:.2f}); peak RSS {rss:.0f} MB (target <= "
          f"{TARGET_REPORT_RSS_MB:g}, ratio {rss / TARGET_REPORT_RSS_MB:.2f}); over one file ({paths[0].stat().st_size / 1e6:.0f} MB, "
          f"{len(small_rows)} rows) {small_rss:.0f} MB in {small_wall:.1f} s: +{growth:.0f} MB for "
          f"{len(paths)}x the data (target <= {TARGET_RSS_GROWTH_MB:g}) -> {verdict(ok)}")
    return ok


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--gb", type=float, default=1.0, help="size of the report's recordings, GB")
    parser.add_argument("--keep", type=Path, default=None, help="keep the recordings in this directory")
    parser.add_argument("--only", choices=["rerun", "report"], default=None, help="run one of the two")
    args = parser.parse_args()
    tmp = args.keep or Path(tempfile.mkdtemp(prefix="bench-replay-"))
    try:
        ok_rerun = args.only == "report" or bench_rerun(tmp)
        ok_report = args.only == "rerun" or bench_report(tmp, args.gb)
    finally:
        if args.keep is None:
            shutil.rmtree(tmp, ignore_errors=True)
    return 0 if ok_rerun and ok_report else 1


if __name__ == "__main__":
    sys.exit(main())
