"""Data-parallel diffusion training on torch.distributed (issue 8, item 2): `--nproc N`.

One process per rank (gloo on CPU, NCCL on GPUs, one GPU per rank). Every rank holds the whole corpus
but draws its windows from its own shard of the window starts (`WindowSampler.sample_starts(shard=)`),
`batch_size / N` of them per step; gradients are averaged by one all-reduce of the flattened gradient
vector, which also carries the logged loss and rank 0's stop decision, so every rank takes the same
optimiser step and stops at the same step. Only rank 0 writes checkpoints and logs. The training state
(weights, EMA, optimiser, step) is the same on every rank, so a checkpoint resumes on any number of
ranks.

This mirrors the PPO path's launcher (`training.runner.launch_distributed`: `mp.spawn`, TCP rendezvous
on a free local port, a dead rank stops the job with an error) but does not import it: `training.runner`
imports the Warp environments at module level, and the GPU training box has torch and no warp.
"""

from __future__ import annotations

import dataclasses
import datetime
import os
import socket
from typing import Any

import torch


class RankFailure(RuntimeError):
    """A rank of a data-parallel diffusion run died or raised; the whole job was stopped."""


@dataclasses.dataclass
class Reducer:
    """Collectives of one rank; the identity for a single process."""

    rank: int = 0
    world_size: int = 1

    def sum(self, x: torch.Tensor) -> torch.Tensor:
        """Sum of `x` over ranks (a new tensor)."""
        y = x.clone()
        if self.world_size > 1:
            import torch.distributed as dist

            dist.all_reduce(y)
        return y

    def broadcast(self, module: torch.nn.Module) -> None:
        """Copy rank 0's parameters and buffers to every rank."""
        if self.world_size == 1:
            return
        import torch.distributed as dist

        for t in list(module.parameters()) + list(module.buffers()):
            dist.broadcast(t.data, src=0)

    def average_grads(self, params: list[torch.Tensor], extra: torch.Tensor) -> torch.Tensor:
        """Average each gradient over ranks and sum `extra` (K,) over ranks, in one all-reduce.

        Returns:
            (K,) the summed extra values (a copy of `extra` for one rank).
        """
        if self.world_size == 1:
            return extra.clone()
        import torch.distributed as dist

        grads = [p.grad for p in params if p.grad is not None]
        flat = torch.cat([g.reshape(-1).float() for g in grads] + [extra.float().to(grads[0].device)])
        dist.all_reduce(flat)
        off = 0
        for g in grads:
            g.copy_(flat[off : off + g.numel()].view_as(g) / self.world_size)
            off += g.numel()
        return flat[off:]


_PARENT_PID: int | None = None  # the launcher of this rank (None: not a spawned rank)


def maybe_die(rank: int, step: int) -> None:
    """Stop an orphaned rank; test hook WARP_BOXLOCO_DIE_AT="RANK:STEP" (as the PPO path) makes that rank exit."""
    if _PARENT_PID is not None and os.getppid() != _PARENT_PID:
        os._exit(18)  # the launcher was killed: do not train on alone
    spec = os.environ.get("WARP_BOXLOCO_DIE_AT")
    if spec and spec == f"{rank}:{step}":
        os._exit(17)


def free_port() -> int:
    """A free TCP port on the loopback interface, for the rendezvous."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def init_rank(rank: int, world_size: int, port: int, cuda: bool) -> None:
    """Join the process group (NCCL for CUDA ranks, gloo otherwise); NVLink multicast stays off."""
    import torch.distributed as dist

    os.environ.setdefault("NCCL_NVLS_ENABLE", "0")  # never NVLink multicast (device README)
    if cuda:
        torch.cuda.set_device(rank)
    dist.init_process_group("nccl" if cuda else "gloo", init_method=f"tcp://127.0.0.1:{port}", rank=rank,
                            world_size=world_size, timeout=datetime.timedelta(minutes=5))


def _worker(rank: int, cfg: Any, clips: list, command: str, port: int, results: Any, parent: int) -> None:
    from .train import train

    global _PARENT_PID
    _PARENT_PID = parent
    cuda = cfg.device.startswith("cuda")
    init_rank(rank, cfg.nproc, port, cuda)
    import torch.distributed as dist

    try:
        if cuda:
            cfg = dataclasses.replace(cfg, device=f"cuda:{rank}")
        summary = train(cfg, clips, command, Reducer(rank, cfg.nproc))
        if rank == 0:
            results.put(summary)
    finally:
        dist.destroy_process_group()


def launch(cfg: Any, clips: list, command: str) -> dict[str, Any]:
    """Run `training.diffusion.train.train` on cfg.nproc processes and return rank 0's summary.

    Raises:
        ValueError: the batch does not split evenly, or more CUDA ranks than GPUs.
        RankFailure: a rank exited abnormally (the others are terminated, the last checkpoint is intact).
    """
    import torch.multiprocessing as mp

    if cfg.batch_size % cfg.nproc:
        raise ValueError(f"--batch-size {cfg.batch_size} is not divisible by --nproc {cfg.nproc}")
    if cfg.device.startswith("cuda") and torch.cuda.device_count() < cfg.nproc:
        raise ValueError(f"--nproc {cfg.nproc} needs as many GPUs, this machine has {torch.cuda.device_count()}")
    results = mp.get_context("spawn").SimpleQueue()
    try:
        mp.spawn(_worker, args=(cfg, clips, command, free_port(), results, os.getpid()), nprocs=cfg.nproc, join=True)
    except mp.ProcessExitedException as exc:
        raise RankFailure(f"rank {exc.error_index} of {cfg.nproc} died (exit code {exc.exit_code}); the job was "
                          f"stopped, the last checkpoint in {cfg.out} is intact") from None
    except mp.ProcessRaisedException as exc:
        raise RankFailure(f"rank {exc.error_index} of {cfg.nproc} failed:\n"
                          f"{str(exc).strip().splitlines()[-1]}") from None
    return results.get()
