"""The PPO minibatch update replayed as one CUDA graph (`PPOConfig.update_graph`).

Eagerly, a minibatch of the MoE actor-critic issues a few hundred torch ops from Python (forward, backward, two
gradient clips, two AdamW steps) and reads the KL back for the adaptive rate; at 16384 worlds on an H200 the
update took 490 of an iteration's 867 ms, with the host's time above the device's (docs/walk_gpu.md, session 11),
so the host, not the GPU, set its pace. Captured once, a minibatch becomes one graph launch plus the copy of its
indices.

What makes the minibatch capturable: the gather reads the rollout storage's own tensors (`RolloutStorage.flat`,
fixed addresses: `PPO.compute_returns` writes into them), the indices go into a fixed buffer, AdamW runs with
`capturable=True` and device-tensor rates, and the KL-adaptive rate is computed on the device
(`PPO._adapt_lr_on_device`). The first `warmup` minibatches of a process run eagerly on a side stream (lazy
cuBLAS and autograd initialisation, the optimiser's state), the next is captured and every later one replays
the capture; warm-up and replay run the same ops on the same buffers, so the training is the same either way.
"""

from __future__ import annotations

import warnings
from typing import TYPE_CHECKING

import torch

if TYPE_CHECKING:
    from training.ppo import PPO


class GraphedUpdate:
    """One captured minibatch update of `ppo`; call it with a minibatch's sample indices (B,)."""

    warmup = 3
    """Eager minibatches before the capture."""

    def __init__(self, ppo: PPO) -> None:
        self.ppo = ppo
        self.flat = ppo.storage.flat()  # (T * N, ...) views of the rollout
        total = ppo.storage.num_steps * ppo.storage.nworld
        self.idx = torch.zeros(total // ppo.cfg.num_minibatches, dtype=torch.long, device=ppo.device)  # (B,)
        self.stats = torch.zeros(4, device=ppo.device)  # surrogate, value loss, mean penalty, approx KL
        self.graph: torch.cuda.CUDAGraph | None = None
        self.eager_steps = 0
        self.failed = False  # the capture raised: every minibatch runs eagerly (same ops, launched one by one)

    def _body(self) -> None:
        mb = {k: v[self.idx] for k, v in self.flat.items()}
        self.stats.copy_(self.ppo.minibatch_step(mb))

    def __call__(self, idx: torch.Tensor) -> torch.Tensor:
        """Update on the samples `idx` (B,) of the stored rollout; returns this minibatch's (4,) statistics."""
        if idx.shape != self.idx.shape:
            raise ValueError(f"GraphedUpdate: a minibatch of {idx.shape[0]} samples, captured for {self.idx.shape[0]}")
        self.idx.copy_(idx)
        if not self.idx.is_cuda or self.failed:  # the CPU has no graphs: the same body on the same buffers
            self._body()
        elif self.graph is not None:
            self.graph.replay()
        elif self.eager_steps < self.warmup:
            side = torch.cuda.Stream(device=self.idx.device)
            side.wait_stream(torch.cuda.current_stream(self.idx.device))
            with torch.cuda.stream(side):
                self._body()
            torch.cuda.current_stream(self.idx.device).wait_stream(side)
            self.eager_steps += 1
        else:
            graph = torch.cuda.CUDAGraph()
            try:
                with torch.cuda.graph(graph):  # records only: the replay below runs this minibatch
                    self._body()
            except RuntimeError as exc:  # nothing ran while recording, so the minibatch runs eagerly instead
                warnings.warn(f"PPOConfig.update_graph: the capture failed, updates run eagerly ({exc})", stacklevel=2)
                self.failed = True
                torch.cuda.synchronize(self.idx.device)
                self._body()
            else:
                self.graph = graph
                graph.replay()
        return self.stats.clone()
