"""Training-throughput benchmark: ``python -m training.bench --device cuda --nworld 4096 --json``.

Measures, after warm-up, env-steps/s (control steps x worlds) of

* the whole PPO loop (simulation substeps + observation + reward + resets + policy inference + the
  PPO update, amortised over the iteration),
* the environment alone (same, with random actions and no learning),
* the physics alone (only the simulator substeps of each control step, CUDA graph on GPU),

and prints them as one JSON object on the last line. ``--compare-nproc1`` also times the loop as
``python -m training.run --nproc 1`` runs it: a rank-aware trainer inside a one-rank
``torch.distributed`` process group (NCCL on CUDA, gloo on CPU), interleaved with the plain loop in
the same process (issue 8: within 3 %).
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time


@dataclasses.dataclass(frozen=True)
class BenchConfig:
    """Benchmark settings."""

    device: str = "cpu"
    """cpu, cuda or cuda:N."""
    nworld: int = 64
    """Simulated worlds."""
    iterations: int = 3
    """Timed PPO iterations (after one warm-up iteration)."""
    env_steps: int = 64
    """Timed control steps of the environment-only and physics-only figures."""
    num_steps: int = 32
    """Rollout length per iteration."""
    net: str = "moe"
    """Network kind: moe or mlp."""
    json: bool = False
    """Print only the JSON line."""
    compare_nproc1: bool = False
    """Also time the --nproc 1 path (one-rank process group), interleaved with the plain loop."""
    repeats: int = 3
    """Interleaved rounds of plain / --nproc 1 timing with --compare-nproc1 (medians reported)."""


def _sync(device: str) -> None:
    if device.startswith("cuda"):
        import torch

        torch.cuda.synchronize()


def _time_loop(tr: object, iterations: int, device: str) -> float:
    """Env-steps/s of `iterations` full PPO iterations of trainer `tr` (already warmed up)."""
    _sync(device)
    t0 = time.perf_counter()
    for _ in range(iterations):
        tr.iterate()
    _sync(device)
    return iterations * tr.cfg.ppo.num_steps * tr.nworld / (time.perf_counter() - t0)


def _compare_nproc1(cfg: object, plain: object, b: BenchConfig, device: str) -> dict:
    """Plain loop vs the --nproc 1 loop (one-rank process group), interleaved; medians and their ratio."""
    import statistics

    import torch.distributed as tdist

    from training.distributed import Dist, free_port
    from training.runner import Trainer

    own = not tdist.is_initialized()
    if own:
        tdist.init_process_group(
            "nccl" if device.startswith("cuda") else "gloo",
            init_method=f"tcp://127.0.0.1:{free_port()}",
            rank=0,
            world_size=1,
        )
    try:
        ranked = Trainer(cfg, device, Dist(0, 1, device))
        ranked.iterate()  # warm-up
        a, p = [], []
        for _ in range(b.repeats):
            a.append(_time_loop(plain, b.iterations, device))
            p.append(_time_loop(ranked, b.iterations, device))
    finally:
        if own:
            tdist.destroy_process_group()
    ma, mp = statistics.median(a), statistics.median(p)
    return {
        "plain_env_steps_per_second": round(ma, 1),
        "nproc1_env_steps_per_second": round(mp, 1),
        "nproc1_ratio": round(mp / ma, 4),
        "nproc1_within_3pct": abs(mp / ma - 1.0) <= 0.03,
        "nproc1_rounds": b.repeats,
    }


def run(b: BenchConfig) -> dict:
    """Run the benchmark and return its figures."""
    import torch

    from training.config import RunConfig
    from training.moe import MoEConfig
    from training.ppo import PPOConfig
    from training.runner import Trainer, resolve_device

    device = resolve_device(b.device)
    if device == "cpu":
        torch.set_num_threads(1)
    else:
        import warp as wp

        torch.cuda.set_device(torch.device(device))
        torch.cuda.set_stream(wp.stream_to_torch(wp.get_stream(device)))
        torch.set_float32_matmul_precision("high")
    cfg = RunConfig(
        device=device,
        nworld=b.nworld,
        corpus_minutes=2.0,
        heldout_every=0,
        usd=False,
        ppo=PPOConfig(num_steps=b.num_steps),
        net=MoEConfig(kind=b.net),
    )
    tr = Trainer(cfg, device)
    tr.iterate()  # warm-up: kernel loads, graph capture, allocator
    loop = _time_loop(tr, b.iterations, device)
    compare = _compare_nproc1(cfg, tr, b, device) if b.compare_nproc1 else {}

    env = tr.env
    g = torch.Generator(device=device).manual_seed(0)
    acts = [torch.rand(b.nworld, env.nact, generator=g, device=device) * 0.2 - 0.1 for _ in range(4)]
    env.step(acts[0])
    _sync(device)
    t0 = time.perf_counter()
    for i in range(b.env_steps):
        env.step(acts[i % 4])
    _sync(device)
    env_only = b.env_steps * b.nworld / (time.perf_counter() - t0)

    env._physics_maybe_graph()
    _sync(device)
    t0 = time.perf_counter()
    for _ in range(b.env_steps):
        env._physics_maybe_graph()
    _sync(device)
    phys = b.env_steps * b.nworld / (time.perf_counter() - t0)
    name = torch.cuda.get_device_name(torch.device(device)) if device.startswith("cuda") else "cpu"
    return {
        "device": name,
        "nworld": b.nworld,
        "net": b.net,
        "num_steps": b.num_steps,
        "substeps": env.substeps,
        "env_steps_per_second": round(loop, 1),
        "env_only_env_steps_per_second": round(env_only, 1),
        "physics_only_env_steps_per_second": round(phys, 1),
        "physics_steps_per_second": round(phys * env.substeps, 1),
        "cuda_graph": env._graph is not None,
        **compare,
    }


def main(argv: list[str] | None = None) -> int:
    """Entry point; the last printed line is the JSON result."""
    from training.config import parse_cli

    b = parse_cli(
        BenchConfig,
        list(sys.argv[1:] if argv is None else argv),
        "python -m training.bench",
        "Training-throughput benchmark (JSON on the last line).",
    )
    try:
        res = run(b)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if not b.json:
        for k, v in res.items():
            print(f"{k:36s} {v}")
    print(json.dumps(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
