"""The real-arm path on `dlo ur-sim` stand-ins (`dlo up --task 3d --robot ur-sim --realtime`: two stand-ins, the
UR5 backend through the installed ur-rtde, the twin playing the object):

  rate:     the stand-ins' controller loop, each cycle one RTDE data package to every client, while the stack
            reaches a goal; target 500 Hz (e-Series), verdict on the slower stand-in
  latency:  a VelocityCommand put on the bus -> the stand-in's arm starts moving (speedL through ur-rtde,
            integrated by the stand-in), both on this machine's monotonic clock; p50 and p99, target p99 <=
            120 ms (robot_io applies the newest command at its next 10 Hz step: up to 100 ms, then RTDE)
  faults:   a goal under way, then a protective stop, remote control lost, the RTDE connection cut, kill -9
            of the controller: the time from the fault to the stand-in's arm still, target <= 300 ms each;
            after each the clear (or the safety role's unlock, or the controller's restart) and home. (kill -9
            of robot_io ends the stack: tests/test_ur_sim_faults.py times that one.)

    .venv/bin/python bench/bench_ur_sim.py [--trials 40]
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import zenoh

from common import DLO_COMMAND, ROOT, free_port, percentile, verdict

sys.path.insert(0, str(ROOT / "tests"))
from conftest import wait_until  # noqa: E402
from ur_sim_stand_in import random_loopback  # noqa: E402

from schemas.keys import ROBOT_COMMAND  # noqa: E402
from schemas.messages import VelocityCommand  # noqa: E402
from services.bus import Bus, BusConfig  # noqa: E402
from services.launcher.supervisor import read_state  # noqa: E402
from services.ur_sim.server import send_fault  # noqa: E402

RATE_HZ, LATENCY_P99_MS = 500.0, 120.0


def dlo(*args: str, env: dict, timeout: float = 180) -> subprocess.CompletedProcess:
    return subprocess.run([*DLO_COMMAND, *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout, env={**os.environ, **env, "PYTHONUNBUFFERED": "1"})


def rates_during_goal(hosts: list[str], goals: Path, env: dict) -> list[tuple[float, int]]:
    """(ticks per second, late ticks) of each stand-in over a goal of the stack."""
    before = [(time.monotonic(), send_fault(h, "status")) for h in hosts]
    sent = dlo("goal", "send", str(goals), "--index", "0", "--goal-id", "bench-rate", env=env)
    if sent.returncode != 0:
        raise RuntimeError(sent.stdout + sent.stderr)
    waited = dlo("goal", "wait", "--goal-id", "bench-rate", "--quiet", "--timeout-s", "90", env=env)
    print(f"  goal: {waited.stdout.strip() or waited.stderr.strip()}")
    out = []
    for host, (t0, s0) in zip(hosts, before):
        s1, t1 = send_fault(host, "status"), time.monotonic()
        out.append(((s1["ticks"] - s0["ticks"]) / (t1 - t0), s1["late_ticks"] - s0["late_ticks"]))
    return out


def command_latencies_ms(host: str, env: dict, trials: int) -> list[float]:
    """Put a command, time until the arm moves; let the deadman stop it; again."""
    out = []
    with zenoh.open(BusConfig(connect=[env["DLO_CONNECT"]]).zenoh_config()) as session:
        bus = Bus(session, "sim")
        pub = bus.publisher(ROBOT_COMMAND)
        pub.wait_matched(5.0)
        for k in range(trials):
            assert wait_until(lambda: send_fault(host, "status")["tcp_speed_m_s"] == 0.0, 5.0)
            time.sleep(0.05 + 0.1 * (k % 7) / 7)  # spread the puts over robot_io's 10 Hz phase
            sign = 1.0 if k % 2 == 0 else -1.0
            t_put = time.monotonic()
            pub.put(VelocityCommand(task="3d", seq=k, goal_id="bench-latency", r_dot=[sign * 0.01] + [0.0] * 11))
            if not wait_until(lambda: (send_fault(host, "status")["started_moving_mono_s"] or 0) > t_put, 2.0):
                raise RuntimeError(f"trial {k}: the arm did not move within 2 s")
            out.append(1000 * (send_fault(host, "status")["started_moving_mono_s"] - t_put))
        bus.undeclare_all()
    return out


FAULTS = (("protective-stop", ("protective-stop", "bench"), ("robot", "unlock", "--operator", "bench")),
          ("remote control lost", ("remote-control", "off"), ("robot", "clear")),
          ("RTDE connection cut", ("drop-connections", "rtde"), ("robot", "clear")),
          ("kill -9 of the controller", None, None))
STOP_WITHIN_S = 0.3


def controller(run_dir: Path) -> dict:
    return read_state(run_dir)["services"]["controller"]


def fault_stop_times_s(host: str, goals: Path, env: dict, run_dir: Path) -> list[tuple[str, float]]:
    """(fault, seconds from it to the arm still) for each of FAULTS, a goal under way each time (a fault of
    None: kill -9 of the controller, which the supervisor starts again)."""
    out = []
    for k, (name, fault, recover) in enumerate(FAULTS):
        dlo("robot", "home", env=env)
        sent = dlo("goal", "send", str(goals), "--index", "0", "--goal-id", f"bench-fault-{k}", env=env)
        if sent.returncode != 0 or not wait_until(lambda: send_fault(host, "status")["tcp_speed_m_s"] > 0.005, 20.0):
            raise RuntimeError(f"{name}: the arm never moved: {sent.stdout + sent.stderr}")
        t_fault = time.monotonic()
        if fault is None:
            os.kill(controller(run_dir)["pid"], signal.SIGKILL)
        else:
            send_fault(host, *fault)
        if not wait_until(lambda: not send_fault(host, "status")["moving"], 2.0):
            raise RuntimeError(f"{name}: the arm still moves 2 s after the fault")
        out.append((name, send_fault(host, "status")["stopped_moving_mono_s"] - t_fault))
        if fault is None:
            if not wait_until(lambda: controller(run_dir)["state"] == "running", 30.0, poll_s=0.5):
                raise RuntimeError(f"{name}: the controller was not running again within 30 s")
            continue
        if fault[0] == "remote-control":
            send_fault(host, "remote-control", "on")
        if not wait_until(lambda: dlo(*recover, env=env).returncode == 0, 30.0, poll_s=1.0):
            raise RuntimeError(f"{name}: `dlo {' '.join(recover)}` did not succeed within 30 s")
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=40)
    args = ap.parse_args()
    hosts = [random_loopback() for _ in range(2)]
    env = {"DLO_CONNECT": f"tcp/127.0.0.1:{free_port()}", "DLO_UR_SIM_HOST_0": hosts[0], "DLO_UR_SIM_HOST_1": hosts[1]}
    with tempfile.TemporaryDirectory() as tmp:
        goals, run_dir = Path(tmp) / "goals.json", Path(tmp) / "run"
        made = dlo("goals", "make", "--task", "3d", "--dlo", "test", "--count", "1", "--seed", "2", "--out", str(goals),
                   env=env)
        if made.returncode != 0:
            print(made.stdout + made.stderr)
            return 1
        up = dlo("up", "--task", "3d", "--robot", "ur-sim", "--realtime", "--run-dir", str(run_dir),
                 "--record-dir", str(Path(tmp) / "rec"), env=env)
        if up.returncode != 0:
            print(up.stdout + up.stderr)
            return 1
        try:
            rates = rates_during_goal(hosts, goals, env)
            home = dlo("robot", "home", env=env)
            print(f"  home (exit {home.returncode}): {(home.stdout + home.stderr).strip()}")
            latencies = command_latencies_ms(hosts[0], env, args.trials)
            stops = fault_stop_times_s(hosts[0], goals, env, run_dir)
        finally:
            dlo("down", "--run-dir", str(run_dir), env=env)
    slowest = min(r for r, _ in rates)
    for host, (rate, late) in zip(hosts, rates):
        print(f"stand-in {host}: {rate:.1f} Hz over the goal ({late} cycles late by more than a period)")
    print(f"rate: slowest stand-in {slowest:.1f} Hz, target {RATE_HZ:g} Hz: ratio {slowest / RATE_HZ:.3f}, "
          f"{verdict(slowest >= 0.99 * RATE_HZ)}")
    p50, p99 = percentile(latencies, 50), percentile(latencies, 99)
    print(f"command put -> arm moving ({len(latencies)} trials): p50 {p50:.1f} ms, p99 {p99:.1f} ms, max "
          f"{max(latencies):.1f} ms; target p99 <= {LATENCY_P99_MS:g} ms: ratio {p99 / LATENCY_P99_MS:.2f}, "
          f"{verdict(p99 <= LATENCY_P99_MS)}")
    print(f"  the slowest five: {', '.join(f'{v:.1f}' for v in sorted(latencies)[-5:])} ms")
    for name, stop_s in stops:
        print(f"{name}: the arm still {1000 * stop_s:.0f} ms after the fault, target {1000 * STOP_WITHIN_S:.0f} ms: "
              f"ratio {stop_s / STOP_WITHIN_S:.2f}, {verdict(stop_s <= STOP_WITHIN_S)}")
    stops_met = all(stop_s <= STOP_WITHIN_S for _, stop_s in stops)
    return 0 if slowest >= 0.99 * RATE_HZ and p99 <= LATENCY_P99_MS and stops_met else 1


if __name__ == "__main__":
    sys.exit(main())
