"""The estimator's speed: offline training, one predict + online update in process, and a Jacobian query
through the bus against a raw Zenoh query of the same size measured in the same run.

  training:  `train_rbfn` on 30 000 samples (data/train-2d.npz if present, else a synthetic field), the
             paper's settings (q = 256, 50 epochs, batch 512).                     target <= 60 s
  in process: AdaptiveJacobian.update + .jacobian at a new state each step, 3D (m = 8, n = 12, q = 256),
             with control-like speeds so every update is applied.                 target p99 <= 200 us
  bus:       JacobianRequest with a transition to `dlo estimator` (a subprocess), JacobianReply back,
             peer to peer through a router; raw: the same bytes to a bare Zenoh queryable that answers a
             ready-made reply of the estimator's reply size.                      target p99 <= 1 ms
  idle gaps: the service's own request handling (decode, update, Ĵ, reply) in process, back to back and
             after 1 ms and 10 ms of idling before each request: what a query costs on a machine that
             sleeps between the controller's 10 Hz ticks (cold caches, CPU wake-up), which the back-to-back
             figures above do not show.

Timings on a shared 2-core machine are noisy: run it twice before believing a miss.

    .venv/bin/python bench/bench_estimator.py [--skip-training] [--trials 2000]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import zenoh

from common import ROOT, percentile, router, spawn, spawn_dlo, stop, verdict

sys.path.insert(0, str(ROOT))

from schemas import keys  # noqa: E402
from schemas.messages import JacobianReply, JacobianRequest, Transition  # noqa: E402
from services.bus import Bus, BusConfig  # noqa: E402
from services.estimator.model import RBFNModel, load_checkpoint, save_checkpoint, shipped_model_path  # noqa: E402
from services.estimator.synthetic import JacobianField, synthetic_samples, synthetic_trajectory  # noqa: E402

RIG = "bench-estimator"
RAW_KEY = f"dlo/{RIG}/raw/jacobian"


def bench_training() -> tuple[float, str]:
    from services.estimator.training import TrainConfig, train_rbfn

    data = ROOT / "data" / "train-2d.npz"
    if data.exists():
        from services.estimator.samples import load_samples

        samples, what = load_samples(data), f"{data.relative_to(ROOT)}"
    else:
        samples, what = synthetic_samples("2d", 30_000, seed=0), "synthetic 2d field (data/train-2d.npz missing)"
    samples = samples.subset(np.arange(min(30_000, len(samples))))
    _, report = train_rbfn(samples, TrainConfig(), progress=False)
    return report["train_s"], (f"{len(samples)} samples of {what}, k-means {report['kmeans_s']:.1f} s, "
                               f"{report['train_cpu_s']:.1f} s of CPU")


def model_3d() -> tuple[RBFNModel, str]:
    path = shipped_model_path("3d")
    if path.exists():
        return load_checkpoint(path), f"shipped {path.name}"
    from services.estimator import core
    rng = np.random.default_rng(0)
    s = synthetic_samples("3d", 2000, seed=0)
    phi = core.state_representation(s.x, s.ends_pos, s.ends_quat)
    return (RBFNModel(task="3d", representation="relative", centres=phi[rng.choice(len(phi), 256, replace=False)],
                      widths=np.full(256, 10.0), weights=rng.normal(0, 0.01, (8, 36, 256)), meta={"l": 3}),
            "untrained q = 256 model (shipped rbfn-3d.pt missing)")


def stream(n_steps: int):
    """A 3D synthetic run at control-like speeds: (positions, ends_pos, ends_quat, x_dot, r_dot) per step."""
    runs = synthetic_trajectory("3d", n_steps, JacobianField("3d", seed=2), seed=3, speed_scale=0.2)
    return runs


def bench_in_process(model: RBFNModel, trials: int) -> tuple[list[float], int]:
    import torch

    from services.estimator.adaptive import AdaptiveJacobian, OnlineConfig

    torch.set_num_threads(1)
    est = AdaptiveJacobian(model, OnlineConfig(hold_off_s=0.0))
    runs = stream(trials + 200)
    targets = list(range(8))
    err = np.zeros((8, 3))
    times = []
    for i in range(len(runs)):
        t0 = time.perf_counter_ns()
        est.update(runs.x[i], runs.ends_pos[i], runs.ends_quat[i], targets, runs.x_dot[i], runs.r_dot[i], err)
        est.jacobian(runs.x[i], runs.ends_pos[i], runs.ends_quat[i], targets)
        times.append((time.perf_counter_ns() - t0) / 1e3)
    return times[200:], est.update_count


def bench_idle_gaps(model_path: Path, trials: int, gaps_s=(0.0, 0.001, 0.01)) -> dict[float, list[float]]:
    """The service's handling of one request (JacobianServer, decode to reply bytes) after each idle gap."""
    import torch

    from services.bus.typed import decode
    from services.estimator.adaptive import load_adaptive, OnlineConfig
    from services.estimator.jacobian_server import JacobianServer

    torch.set_num_threads(1)
    server = JacobianServer(load_adaptive("3d", model_path, OnlineConfig(hold_off_s=0.0)))
    payloads = requests(trials + 50)
    out = {}
    for gap in gaps_s:
        times = []
        for p in payloads:
            if gap:
                time.sleep(gap)
            t0 = time.perf_counter_ns()
            server.handle(decode(JacobianRequest, p)).to_json_bytes()
            times.append((time.perf_counter_ns() - t0) / 1e3)
        out[gap] = times[50:]
    return out


def raw_server(endpoint: str, reply_size: int) -> None:
    """A bare queryable answering `reply_size` ready-made bytes (the raw reference)."""
    payload = b"x" * reply_size
    with zenoh.open(BusConfig(connect=[endpoint], rig=RIG).zenoh_config()) as session:
        def on_query(query):
            with query:
                query.reply(RAW_KEY, payload)

        q = session.declare_queryable(RAW_KEY, on_query)
        token = session.liveliness().declare_token(f"dlo/{RIG}/alive/raw-server")
        try:
            sys.stdin.read()   # until the parent closes our stdin
        finally:
            token.undeclare()
            q.undeclare()


def requests(n: int) -> list[bytes]:
    runs = stream(n)
    out = []
    for i in range(n):
        out.append(JacobianRequest(
            task="3d", goal_id="bench", positions=runs.x[i].tolist(), ends_pos=runs.ends_pos[i].tolist(),
            ends_quat=runs.ends_quat[i].tolist(), targets=list(range(8)), task_error=[[0.01, 0.0, 0.0]] * 8,
            transition=Transition(x_dot=runs.x_dot[i].tolist(), r_dot=runs.r_dot[i].tolist())).to_json_bytes())
    return out


def bench_bus(model_path: Path, trials: int, state_dir: Path) -> dict:
    with router() as endpoint:
        est = spawn_dlo("estimator", "--task", "3d", "--model", str(model_path), "--rig", RIG, "--connect", endpoint,
                        "--hold-off-s", "0", "--state-file", str(state_dir / "state.npz"), "--no-resume",
                        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        raw = None
        try:
            with zenoh.open(BusConfig(connect=[endpoint], rig=RIG).zenoh_config()) as session:
                bus = Bus(session, RIG)
                if not bus.wait_alive("estimator", 60.0):
                    raise RuntimeError("the estimator did not come up")
                payloads = requests(trials + 200)
                first = bus.query(keys.JACOBIAN, JacobianRequest.model_validate_json(payloads[0]), timeout_s=5.0)
                if not isinstance(first, JacobianReply) or not first.ok:
                    raise RuntimeError(f"bad first reply: {first}")
                reply_size = len(first.to_json_bytes())
                raw = spawn(__file__, "--raw-server", endpoint, str(reply_size), stdin=subprocess.PIPE)
                if not bus.wait_alive("raw-server", 30.0):
                    raise RuntimeError("the raw server did not come up")
                key = bus.key(keys.JACOBIAN)

                def estimator_query(p: bytes) -> float:
                    t0 = time.perf_counter_ns()
                    reply = JacobianReply.model_validate_json(next(iter(session.get(key, payload=p, timeout=2.0))).ok.payload.to_bytes())
                    dt = (time.perf_counter_ns() - t0) / 1e3
                    if not reply.ok:
                        raise RuntimeError(reply.error)
                    return dt

                def raw_query(p: bytes) -> float:
                    t0 = time.perf_counter_ns()
                    next(iter(session.get(RAW_KEY, payload=p, timeout=2.0))).ok.payload.to_bytes()
                    return (time.perf_counter_ns() - t0) / 1e3

                result = {"estimator": [], "raw": []}
                for i, p in enumerate(payloads):   # interleaved so both see the same load
                    e, r = estimator_query(p), raw_query(p)
                    if i >= 200:
                        result["estimator"].append(e)
                        result["raw"].append(r)
                last = bus.query(keys.JACOBIAN, JacobianRequest.model_validate_json(payloads[-1]), timeout_s=2.0)
                result["updates"] = last.update_count
                result["reply_bytes"] = reply_size
                result["request_bytes"] = len(payloads[0])
                bus.undeclare_all()
                return result
        finally:
            if raw is not None:
                raw.stdin.close()
                stop(raw)
            stop(est)


def line(name: str, values: list[float], target_us: float | None = None) -> str:
    p50, p99 = percentile(values, 50), percentile(values, 99)
    s = f"  {name:<28s} p50 {p50:8.1f} us   p99 {p99:8.1f} us"
    if target_us:
        s += f"   p99/target {p99 / target_us:.2f} ({verdict(p99 <= target_us)})"
    return s


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--trials", type=int, default=2000)
    parser.add_argument("--skip-training", action="store_true")
    parser.add_argument("--raw-server", nargs=2, metavar=("ENDPOINT", "BYTES"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.raw_server:
        raw_server(args.raw_server[0], int(args.raw_server[1]))
        return 0

    met = []
    if not args.skip_training:
        seconds, what = bench_training()
        met.append(seconds <= 60)
        print(f"training: {seconds:.1f} s for {what}; ratio to the 60 s target {seconds / 60:.2f} ({verdict(seconds <= 60)})")

    model, what = model_3d()
    times, updates = bench_in_process(model, args.trials)
    met.append(percentile(times, 99) <= 200)
    print(f"in process, predict + update (3D, m=8, n=12, q={model.q}, {what}; {updates} updates applied):")
    print(line("update + jacobian", times, 200))

    with tempfile.TemporaryDirectory() as tmp:
        path = save_checkpoint(model, Path(tmp) / "rbfn-3d.pt")
        bus = bench_bus(path, args.trials, Path(tmp))
        gaps = bench_idle_gaps(path, min(args.trials, 500))
    met.append(percentile(bus["estimator"], 99) <= 1000)
    print(f"through the bus ({bus['request_bytes']} B request, {bus['reply_bytes']} B reply, "
          f"{bus['updates']} online updates in the service):")
    print(line("estimator query round trip", bus["estimator"], 1000))
    print(line("raw zenoh query, same sizes", bus["raw"]))
    print(f"  estimator / raw: p50 {percentile(bus['estimator'], 50) / percentile(bus['raw'], 50):.2f}x, "
          f"p99 {percentile(bus['estimator'], 99) / percentile(bus['raw'], 99):.2f}x")
    print("the service's request handling in process (decode, update, Ĵ, encode), after idling before each:")
    for gap, times in gaps.items():
        print(line(f"after {gap * 1e3:g} ms idle", times))
    return 0 if all(met) else 1


if __name__ == "__main__":
    sys.exit(main())
