"""Rollout storage: fixed-size (T, N, ...) tensors on the training device, filled step by step."""

from __future__ import annotations

from collections.abc import Iterator

import torch


class RolloutStorage:
    """One PPO rollout of `num_steps` control steps for `nworld` environments.

    Observations are stored already normalised (the normaliser is frozen during the update), so
    the update sees exactly what the policy saw when acting.
    """

    def __init__(self, num_steps: int, nworld: int, nobs: int, nact: int, device: torch.device | str) -> None:
        self.num_steps, self.nworld = num_steps, nworld
        t, n = num_steps, nworld
        self.obs = torch.zeros(t, n, nobs, device=device)  # (T, N, nobs) normalised
        self.means = torch.zeros(t, n, nact, device=device)  # (T, N, nact) policy means when acting
        self.actions = torch.zeros(t, n, nact, device=device)  # (T, N, nact) sampled, clipped to [-1, 1]
        self.log_probs = torch.zeros(t, n, device=device)  # (T, N) log pi_old(a|s)
        self.values = torch.zeros(t, n, device=device)  # (T, N) V_old(s)
        self.rewards = torch.zeros(t, n, device=device)  # (T, N) incl. time-limit bootstrap
        self.dones = torch.zeros(t, n, device=device)  # (T, N) 1 where the episode ended after step t
        self.advantages = torch.zeros(t, n, device=device)  # (T, N)
        self.returns = torch.zeros(t, n, device=device)  # (T, N)
        self.step = 0

    def add(
        self,
        obs: torch.Tensor,
        means: torch.Tensor,
        actions: torch.Tensor,
        log_probs: torch.Tensor,
        values: torch.Tensor,
        rewards: torch.Tensor,
        dones: torch.Tensor,
    ) -> None:
        """Store one control step: obs (N, nobs), means and actions (N, nact), the rest (N,)."""
        if self.step >= self.num_steps:
            raise RuntimeError("RolloutStorage is full; call clear() after the update")
        t = self.step
        self.obs[t].copy_(obs)
        self.means[t].copy_(means)
        self.actions[t].copy_(actions)
        self.log_probs[t].copy_(log_probs)
        self.values[t].copy_(values)
        self.rewards[t].copy_(rewards)
        self.dones[t].copy_(dones)
        self.step += 1

    def clear(self) -> None:
        """Start a new rollout (tensors are overwritten, not reallocated)."""
        self.step = 0

    def minibatches(
        self, num_minibatches: int, num_epochs: int, generator: torch.Generator
    ) -> Iterator[dict[str, torch.Tensor]]:
        """Shuffled minibatches over all T*N samples, `num_epochs` passes.

        Args:
            num_minibatches: minibatches per epoch (the last may be larger by the remainder).
            num_epochs: passes over the rollout.
            generator: torch generator (on the storage device) for the permutations, so a resumed
                run draws the same minibatches.

        Yields:
            Dicts of flattened tensors: obs (B, nobs), means and actions (B, nact), log_probs, values,
            advantages, returns (B,).
        """
        flat = self.flat()
        for idx in self.minibatch_indices(num_minibatches, num_epochs, generator):
            yield {k: v[idx] for k, v in flat.items()}

    def minibatch_indices(
        self, num_minibatches: int, num_epochs: int, generator: torch.Generator
    ) -> Iterator[torch.Tensor]:
        """The flat sample indices (B,) of `minibatches`, in the same order from the same generator state."""
        total = self.num_steps * self.nworld
        size = total // num_minibatches
        if size < 1:
            raise ValueError(f"{num_minibatches} minibatches for only {total} samples")
        for _ in range(num_epochs):
            perm = torch.randperm(total, generator=generator, device=generator.device)
            for i in range(num_minibatches):
                yield perm[i * size : total if i == num_minibatches - 1 else (i + 1) * size]

    def flat(self) -> dict[str, torch.Tensor]:
        """Views of the rollout with the (T, N) axes flattened to T * N samples (the keys of `minibatches`)."""
        total = self.num_steps * self.nworld
        return {
            "obs": self.obs.view(total, -1),
            "means": self.means.view(total, -1),
            "actions": self.actions.view(total, -1),
            "log_probs": self.log_probs.view(total),
            "values": self.values.view(total),
            "advantages": self.advantages.view(total),
            "returns": self.returns.view(total),
        }
