"""Data-parallel diffusion training on torch.distributed (issue 8, item 2): `--nproc N`.

One process per rank (gloo on CPU, NCCL on GPUs, one GPU per rank). Every rank holds the whole corpus
but draws its windows from its own shard of the window starts (`WindowSampler.sample_starts(shard=)`),
`batch_size / N` of them per step; gradients are averaged by one all-reduce of the flattened gradient
vector, which also carries the logged loss and rank 0's stop decision, so every rank takes the same
optimiser step and stops at the same step. Only rank 0 writes checkpoints and logs. The training state
(weights, EMA, optimiser, step) is the same on every rank, so a checkpoint resumes on any number of
ranks. The launcher and collectives are the PPO path's (`training.distributed`, which imports no Warp).
"""

from __future__ import annotations

import dataclasses
from typing import Any

from training.distributed import Dist, spawn


def _worker(rank: int, cfg: Any, clips: list, command: str) -> dict[str, Any]:
    from .train import train

    if cfg.device.startswith("cuda"):
        cfg = dataclasses.replace(cfg, device=f"cuda:{rank}")
    return train(cfg, clips, command, Dist(rank, cfg.nproc))


def launch(cfg: Any, clips: list, command: str) -> dict[str, Any]:
    """Run `training.diffusion.train.train` on cfg.nproc processes and return rank 0's summary.

    Raises:
        ValueError: the batch does not split evenly, or more CUDA ranks than GPUs.
        training.distributed.RankError: a rank exited abnormally (the others are terminated, the last
            checkpoint is intact).
    """
    if cfg.batch_size % cfg.nproc:
        raise ValueError(f"--batch-size {cfg.batch_size} is not divisible by --nproc {cfg.nproc}")
    return spawn(_worker, (cfg, clips, command), cfg.nproc, cfg.device.startswith("cuda"), cfg.out)
