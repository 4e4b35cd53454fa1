"""Training-throughput benchmark: ``python -m training.bench --device cuda --nworld 4096 --json``.

Measures, after warm-up, env-steps/s (control steps x worlds) of

* the whole PPO loop (simulation substeps + observation + reward + resets + policy inference + the
  PPO update, amortised over the iteration): ``env_steps_per_second``;
* the environment alone (the same steps with random actions, no learning; on CUDA each control step
  is one captured graph): ``env_only_env_steps_per_second``;
* the physics alone *inside* real training steps: the substeps of every control step of one more PPO
  iteration (the policy's own actions, episodes reset as they end), timed apart from the rest of the
  step (CUDA events around the substeps' own graph, the wall clock on CPU), so they run from the
  states training sees and not from piles of fallen characters: ``physics_only_env_steps_per_second``
  and ``contacts_per_world`` (mean active contacts after the last substep); the same split of the
  random-action run: ``env_only_physics_env_steps_per_second``, ``env_only_contacts_per_world`` and
  ``env_split_ms_per_step`` (action / physics / reward + observation + resets);

then the per-phase breakdown of that iteration (``phase_ms_per_iteration``: normaliser, policy
inference, the env step's action, physics and reward/observation/reset parts, bootstrap value +
storage, GAE, update, sampler and statistics; CUDA events, no sync inside the iteration, the env
step uncaptured in three parts; ``phase_host_ms_per_iteration``: the host's time per phase, close
to the device's where launching is the limit), and the launches and torch ops per control step
(``ops_per_env_step``, ``ops_per_rollout_step``). Everything is printed as one JSON object on the
last line. ``--compare-nproc1`` also times the loop as ``python -m training.run --nproc 1`` runs it:
a rank-aware trainer inside a one-rank ``torch.distributed`` process group (NCCL on CUDA, gloo on
CPU), interleaved with the plain loop in the same process (issue 8: within 3 %).
"""

from __future__ import annotations

import collections
import dataclasses
import sys
import time
from collections.abc import Callable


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
    num_minibatches: int = 4
    """Minibatches per PPO epoch (PPOConfig's default; tools/gpu_walk.sh trains with 8)."""
    net: str = "moe"
    """Network kind: moe or mlp."""
    json: bool = False
    """Print only the JSON line."""
    compare_nproc1: bool = False
    """Also time the --nproc 1 path (one-rank process group), interleaved with the plain loop."""
    repeats: int = 3
    """Interleaved rounds of plain / --nproc 1 timing with --compare-nproc1 (medians reported)."""
    profile: bool = True
    """Time one extra iteration phase by phase (--no-profile: skip it)."""
    update_graph: bool = True
    """Replay each PPO minibatch update as a CUDA graph (PPOConfig.update_graph, the trainer's CUDA default) in
    the timed loop (--no-update-graph: the eager update)."""
    compare_update_graph: bool = False
    """Also time the loop with the other update (eager against graphed), interleaved, same weights and worlds."""
    checkpoint: str | None = None
    """Start from this training checkpoint (e.g. policies/walk_hold/checkpoint.pt): its network, config, weights,
    normaliser and sampler, with this benchmark's worlds, rollout length and minibatches, so the states
    timed are those a continued training run sees (None: a fresh policy on a 2-minute corpus)."""


def _sync(device: str) -> None:
    if device.startswith("cuda"):
        import torch

        torch.cuda.synchronize()


class PhaseTimer:
    """Time per named phase, each phase closed by ``mark(name)`` (the time since the previous mark).

    On CUDA the marks are events on the current stream (no host sync until `result`), so a phase's time is
    what the device spent on it, including the gaps where it waited for the host to launch that phase's work;
    on CPU they are wall-clock reads. `host` gives the host's wall time between the same marks: a phase whose
    host time is close to its device time is bound by launching its work (or by a sync inside it), not by the
    device.
    """

    def __init__(self, device: str, hooks: dict[str, Callable[[], None]] | None = None) -> None:
        self.cuda = device.startswith("cuda")
        self.hooks = hooks or {}  # name -> called after that phase's mark (its work counts to the next phase)
        self.marks: list[tuple[str, object, float]] = []
        self.start()

    def _now(self) -> object:
        if not self.cuda:
            return time.perf_counter()
        import torch

        ev = torch.cuda.Event(enable_timing=True)
        ev.record()
        return ev

    def start(self) -> None:
        """Forget earlier marks and start the first phase now."""
        self.marks = [("", self._now(), time.perf_counter())]

    def mark(self, name: str) -> None:
        """Close the phase that ran since the previous mark as `name`."""
        self.marks.append((name, self._now(), time.perf_counter()))
        hook = self.hooks.get(name)
        if hook is not None:
            hook()

    def result(self) -> dict[str, float]:
        """Seconds per phase name (summed over its occurrences); syncs once on CUDA."""
        out: dict[str, float] = collections.defaultdict(float)
        if self.cuda:
            self.marks[-1][1].synchronize()
        for (_, a, _), (name, b, _) in zip(self.marks, self.marks[1:], strict=False):
            out[name] += a.elapsed_time(b) / 1e3 if self.cuda else b - a
        return dict(out)

    def host(self) -> dict[str, float]:
        """Host wall seconds per phase name (the time the host spent issuing it)."""
        out: dict[str, float] = collections.defaultdict(float)
        for (_, _, a), (name, _, b) in zip(self.marks, self.marks[1:], strict=False):
            out[name] += b - a
        return dict(out)


def count_ops(fn: Callable[[], object]) -> dict[str, int]:
    """Warp kernel launches, CUDA-graph launches and torch (aten) ops issued by one call of `fn`."""
    import warp as wp
    from torch.utils._python_dispatch import TorchDispatchMode

    counts = collections.Counter()

    class _Count(TorchDispatchMode):
        def __torch_dispatch__(self, func, types, args=(), kwargs=None):  # noqa: ANN001, ANN204, D105
            counts["torch_ops"] += 1
            return func(*args, **(kwargs or {}))

    launch, capture_launch = wp.launch, wp.capture_launch

    def counted_launch(*args: object, **kwargs: object) -> object:
        counts["warp_launches"] += 1
        return launch(*args, **kwargs)

    def counted_capture_launch(*args: object, **kwargs: object) -> object:
        counts["graph_launches"] += 1
        return capture_launch(*args, **kwargs)

    wp.launch, wp.capture_launch = counted_launch, counted_capture_launch
    try:
        with _Count():
            fn()
    finally:
        wp.launch, wp.capture_launch = launch, capture_launch
    return {k: int(counts[k]) for k in ("warp_launches", "graph_launches", "torch_ops")}


def _time_loop(tr: object, iterations: int, device: str) -> float:
    """Env-steps/s of `iterations` full PPO iterations of trainer `tr` (already warmed up)."""
    _sync(device)
    t0 = time.perf_counter()
    for _ in range(iterations):
        tr.iterate()
    _sync(device)
    return iterations * tr.cfg.ppo.num_steps * tr.nworld / (time.perf_counter() - t0)


def _interleaved_medians(first: object, second: object, b: BenchConfig, device: str) -> tuple[float, float]:
    """Median env-steps/s of two warmed-up trainers over `b.repeats` alternating rounds of `b.iterations`."""
    import statistics

    a, c = [], []
    for _ in range(b.repeats):
        a.append(_time_loop(first, b.iterations, device))
        c.append(_time_loop(second, b.iterations, device))
    return statistics.median(a), statistics.median(c)


def _compare_nproc1(cfg: object, plain: object, b: BenchConfig, device: str) -> dict:
    """Plain loop vs the --nproc 1 loop (one-rank process group), interleaved; medians and their ratio."""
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
        ma, mp = _interleaved_medians(plain, ranked, b, device)
    finally:
        if own:
            tdist.destroy_process_group()
    return {
        "plain_env_steps_per_second": round(ma, 1),
        "nproc1_env_steps_per_second": round(mp, 1),
        "nproc1_ratio": round(mp / ma, 4),
        "nproc1_within_3pct": abs(mp / ma - 1.0) <= 0.03,
        "nproc1_rounds": b.repeats,
    }


def _compare_update_graph(cfg: object, plain: object, state: dict | None, b: BenchConfig, device: str) -> dict:
    """The loop with the eager minibatch update against the graphed one (PPOConfig.update_graph), interleaved."""
    from training.runner import Trainer

    other_cfg = dataclasses.replace(cfg, ppo=dataclasses.replace(cfg.ppo, update_graph=not cfg.ppo.update_graph))
    other = Trainer(other_cfg, device)
    if state is not None:
        other.load_state_dict(state, b.checkpoint)
    other.iterate()  # warm-up (and, graphed, the capture)
    mine, theirs = _interleaved_medians(plain, other, b, device)
    mg, me = (mine, theirs) if cfg.ppo.update_graph else (theirs, mine)
    return {
        "update_graph_env_steps_per_second": round(mg, 1),
        "update_eager_env_steps_per_second": round(me, 1),
        "update_graph_ratio": round(mg / me, 4),
        "update_graph_rounds": b.repeats,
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
    state = None
    if b.checkpoint is None:
        cfg = RunConfig(
            device=device,
            nworld=b.nworld,
            corpus_minutes=2.0,
            heldout_every=0,
            usd=False,
            ppo=PPOConfig(num_steps=b.num_steps, num_minibatches=b.num_minibatches, update_graph=b.update_graph),
            net=MoEConfig(kind=b.net),
        )
    else:
        from training import checkpoint as ckpt
        from training.runner import config_from_dict

        state = ckpt.load(b.checkpoint, task="walk")
        base = config_from_dict(state["config"])
        ppo = dataclasses.replace(base.ppo, num_steps=b.num_steps, num_minibatches=b.num_minibatches,
                                  update_graph=b.update_graph)
        # timing needs the weights and sampler, not the exact corpus: never refuse a checkpoint over it
        cfg = dataclasses.replace(base, device=device, nworld=b.nworld, usd=False, resume=None, nproc=1, ppo=ppo,
                                  strict_corpus=False)
    tr = Trainer(cfg, device)
    if state is not None:
        tr.load_state_dict(state, b.checkpoint)  # other world count: same weights and sampler, fresh episodes
    tr.iterate()  # warm-up: kernel loads, graph capture, allocator
    loop = _time_loop(tr, b.iterations, device)
    compare = _compare_nproc1(cfg, tr, b, device) if b.compare_nproc1 else {}
    if b.compare_update_graph:
        try:
            compare |= _compare_update_graph(cfg, tr, state, b, device)
        except Exception as exc:  # noqa: BLE001 - device time is scarce: keep the rest of the figures
            compare["update_graph_error"] = f"{type(exc).__name__}: {exc}"
    import warp as wp

    env = tr.env
    ncon = wp.to_torch(env.state.ncon)  # (N,) contacts after the last substep
    ncon_sum = torch.zeros((), dtype=torch.float64, device=device)

    def count_contacts() -> None:
        ncon_sum.add_(ncon.sum())  # on the device: no sync

    out: dict = {}
    if b.profile:
        # one more training iteration, phase by phase: the physics of policy-driven states as training sees them
        env._physics_graph()  # capture the substeps' own graph now, not inside the timed physics phase
        timer = PhaseTimer(device, {"physics": count_contacts})
        _sync(device)
        t0 = time.perf_counter()
        tr.iterate(timer=timer)
        _sync(device)
        wall = time.perf_counter() - t0
        phases, host = timer.result(), timer.host()
        order = sorted(phases, key=lambda k: -phases[k])
        steps = b.num_steps * b.nworld
        out["physics_only_env_steps_per_second"] = round(steps / phases["physics"], 1)
        out["physics_steps_per_second"] = round(steps * env.substeps / phases["physics"], 1)
        out["contacts_per_world"] = round(float(ncon_sum) / steps, 3)
        out["phase_ms_per_iteration"] = {k: round(1e3 * phases[k], 3) for k in order}
        out["phase_host_ms_per_iteration"] = {k: round(1e3 * host[k], 3) for k in order}
        out["profiled_iteration_ms"] = round(1e3 * wall, 2)
        out["iteration_ms"] = round(1e3 * steps / loop, 2)

    g = torch.Generator(device=device).manual_seed(0)
    acts = [torch.rand(b.nworld, env.nact, generator=g, device=device) * 0.2 - 0.1 for _ in range(4)]
    env.step(acts[0])
    _sync(device)
    t0 = time.perf_counter()
    for i in range(b.env_steps):
        env.step(acts[i % 4])
    _sync(device)
    env_only = b.env_steps * b.nworld / (time.perf_counter() - t0)

    # the same kind of steps again, split: the physics substeps timed apart from the rest of each step
    ncon_sum.zero_()
    timer = PhaseTimer(device, {"physics": count_contacts})
    for i in range(b.env_steps):
        env.step(acts[i % 4], timer=timer)
    split, split_host = timer.result(), timer.host()
    env_phys = b.env_steps * b.nworld / split["physics"]
    split_ms = {k: round(1e3 * v / b.env_steps, 4) for k, v in split.items()}
    split_host_ms = {k: round(1e3 * v / b.env_steps, 4) for k, v in split_host.items()}
    env_contacts = float(ncon_sum) / (b.env_steps * b.nworld)

    # launches and torch ops of one control step (env alone) and of one rollout step (act, step, store)
    def rollout_step() -> None:
        nobs = tr.normalizer(env.obs)
        actions = tr.ppo.act(nobs)
        _, reward, done, extras = env.step(actions)
        tr.ppo.process_env_step(reward, done, extras["truncated"], tr.normalizer(extras["final_obs"]))
        tr.ppo.storage.clear()

    ops_env = count_ops(lambda: env.step(acts[0]))
    ops_rollout = count_ops(rollout_step)
    name = torch.cuda.get_device_name(torch.device(device)) if device.startswith("cuda") else "cpu"
    return {
        "device": name,
        "nworld": b.nworld,
        "net": cfg.net.kind,
        "checkpoint": b.checkpoint,
        "num_steps": b.num_steps,
        "num_minibatches": b.num_minibatches,
        "update_graph": bool(tr.ppo.graphed),
        "substeps": env.substeps,
        "env_steps_per_second": round(loop, 1),
        "env_only_env_steps_per_second": round(env_only, 1),
        # without --profile the physics figures come from the random-action run
        "physics_only_env_steps_per_second": round(env_phys, 1),
        "physics_steps_per_second": round(env_phys * env.substeps, 1),
        "contacts_per_world": round(env_contacts, 3),
        "env_only_physics_env_steps_per_second": round(env_phys, 1),
        "env_only_contacts_per_world": round(env_contacts, 3),
        "env_split_ms_per_step": split_ms,
        "env_split_host_ms_per_step": split_host_ms,
        "cuda_graph": any(k != "physics" for k in env._graphs),
        "ops_per_env_step": ops_env,
        "ops_per_rollout_step": ops_rollout,
        **out,
        **compare,
    }


def main(argv: list[str] | None = None) -> int:
    """Entry point; the last printed line is the JSON result."""
    from training.config import parse_cli, report_cli

    b = parse_cli(
        BenchConfig,
        list(sys.argv[1:] if argv is None else argv),
        "python -m training.bench",
        "Training-throughput benchmark (JSON on the last line).",
    )
    return report_cli(lambda: run(b), b.json, line="{k:36s} {v}")


if __name__ == "__main__":
    sys.exit(main())
