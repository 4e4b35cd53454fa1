"""Cosine DDPM schedule, the x0 training loss and a few-step DDIM sampler.

Forward process (paper eq. 1): q(z_t | x) = N(sqrt(abar_t) x, (1 - abar_t) I) with the cosine abar of
Nichol & Dhariwal (2021). The network predicts x0 directly (paper eq. 2). Sampling is deterministic
DDIM (eta = 0) on a sub-sequence of steps; the caller's `predict_x0` may post-process each x0 estimate
(long-form generation averages overlapping windows there), which keeps the whole state consistent.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch


class CosineSchedule:
    """abar_t of the cosine schedule for t = 0..T-1 (t = 0 is the least noisy step)."""

    def __init__(self, timesteps: int = 1000, s: float = 0.008, max_beta: float = 0.999) -> None:
        """Build the schedule.

        Args:
            timesteps: T.
            s: small offset so that beta_0 is not vanishingly small.
            max_beta: clip on beta_t near t = T, where the cosine reaches 0.
        """
        f = [math.cos(((i / timesteps) + s) / (1 + s) * math.pi / 2) ** 2 for i in range(timesteps + 1)]
        betas = torch.tensor([min(1 - f[i + 1] / f[i], max_beta) for i in range(timesteps)], dtype=torch.float64)
        self.timesteps = timesteps
        self.alpha_bar = torch.cumprod(1 - betas, 0).float()  # (T,)

    def to(self, device: torch.device | str) -> CosineSchedule:
        """Move the table to a device (in place) and return self."""
        self.alpha_bar = self.alpha_bar.to(device)
        return self

    def q_sample(self, x0: torch.Tensor, t: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        """Noisy sample z_t of x0 (B, ...) at steps t (B,) with Gaussian noise of x0's shape."""
        ab = self.alpha_bar[t].view(-1, *([1] * (x0.dim() - 1)))
        return ab.sqrt() * x0 + (1 - ab).sqrt() * noise


def x0_loss(
    model: Callable[..., torch.Tensor],
    sched: CosineSchedule,
    x0: torch.Tensor,
    cond: torch.Tensor,
    cond_drop: float = 0.0,
    vel_weight: float = 0.0,
    n_seg: int = 15,
    feat_weight: torch.Tensor | None = None,
    root_dims: int = 18,
    draws: tuple[torch.Tensor, torch.Tensor, torch.Tensor | None] | None = None,
) -> tuple[torch.Tensor, dict[str, torch.Tensor], torch.Tensor]:
    """The "simple" x0 objective, optionally with a velocity term.

    Args:
        model: denoiser `model(z, t, cond, drop_mask) -> x0_hat`.
        sched: noise schedule.
        x0: (B, 2N, D) clean normalised windows.
        cond: (B, 18) normalised conditions.
        cond_drop: probability of dropping the condition (classifier-free guidance training).
        vel_weight: weight of the frame-difference loss inside each segment (0 = off).
        n_seg: N, so that differences never straddle the anchor change at frame N.
        feat_weight: (D,) per-feature weights of both terms (None = all 1), e.g. to stress the root.
        root_dims: how many leading features are root (egocentric + goal-centric).
        draws: (t (B,), noise (B, 2N, D), drop mask (B,) or None) instead of drawing them from torch's
            global generator (tests compare a data-parallel step with a single-process one this way).

    Returns:
        The scalar loss, its parts (detached 0-d tensors: no device sync here), and the prediction
        (B, 2N, D) for further terms.
    """
    b = x0.shape[0]
    if draws is None:
        t = torch.randint(0, sched.timesteps, (b,), device=x0.device)
        noise = torch.randn_like(x0)
        drop = torch.rand(b, device=x0.device) < cond_drop if cond_drop > 0 else None
    else:
        t, noise, drop = draws
    pred = model(sched.q_sample(x0, t, noise), t, cond, drop)
    w = feat_weight if feat_weight is not None else torch.ones(x0.shape[-1], device=x0.device)
    w = w / w.mean()  # keeps the loss scale comparable across weightings
    simple = (((pred - x0) ** 2) * w).mean()
    parts = {"simple": simple.detach()}
    loss = simple
    if vel_weight > 0:
        pv = pred[:, 1:] - pred[:, :-1]  # (B, 2N-1, D)
        xv = x0[:, 1:] - x0[:, :-1]
        # The root features change anchors between frames N and N+1, so their difference there is no
        # velocity; joint rotations are continuous everywhere and keep that transition.
        keep = torch.ones(x0.shape[1] - 1, x0.shape[2], device=x0.device)
        keep[n_seg - 1 :: n_seg, :root_dims] = 0.0
        vel = (((pv - xv) ** 2) * w * keep).sum() / (keep.sum() * x0.shape[0])
        loss = loss + vel_weight * vel
        parts["vel"] = vel.detach()
    return loss, parts, pred


def ddim_timesteps(timesteps: int, steps: int) -> list[int]:
    """Decreasing sub-sequence of `steps` training steps, from T-1 (pure noise) down to 0; one step is [T-1]."""
    if not 1 <= steps <= timesteps:
        raise ValueError(f"sampler steps must be in 1..{timesteps}, got {steps}")
    if steps == 1:
        return [timesteps - 1]
    return sorted({round(i * (timesteps - 1) / (steps - 1)) for i in range(steps)}, reverse=True)


@torch.no_grad()
def ddim_sample(
    predict_x0: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
    sched: CosineSchedule,
    shape: tuple[int, ...],
    steps: int,
    generator: torch.Generator | None = None,
    device: torch.device | str = "cpu",
    noise: torch.Tensor | None = None,
) -> torch.Tensor:
    """Deterministic DDIM from pure noise.

    Args:
        predict_x0: `(z_t, t) -> x0_hat` on the sampler's state, with t an int tensor (scalar).
        sched: the training schedule.
        shape: state shape.
        steps: number of network evaluations.
        generator: random source of the initial noise.
        device: where the state lives.
        noise: optional initial noise of `shape` (overrides generator).

    Returns:
        The final x0 estimate, of `shape`.
    """
    z = noise if noise is not None else torch.randn(shape, generator=generator, device=device)
    ts = ddim_timesteps(sched.timesteps, steps)
    x0 = z
    for i, t in enumerate(ts):
        ab = sched.alpha_bar[t]
        # a fill kernel, not a host-to-device copy: the loop can be captured as a CUDA graph
        x0 = predict_x0(z, torch.full((), t, dtype=torch.long, device=z.device))
        if i + 1 == len(ts):
            break
        ab_prev = sched.alpha_bar[ts[i + 1]]
        eps = (z - ab.sqrt() * x0) / (1 - ab).sqrt()
        z = ab_prev.sqrt() * x0 + (1 - ab_prev).sqrt() * eps
    return x0


def guided(
    model: Callable[..., torch.Tensor], z: torch.Tensor, t: torch.Tensor, cond: torch.Tensor, scale: float
) -> torch.Tensor:
    """x0 estimate with classifier-free guidance: x_u + scale * (x_c - x_u); scale 1 is plain conditioning.

    Args:
        model: denoiser `model(z, t, cond, drop_mask)`.
        z: (B, L, D) noisy state.
        t: scalar or (B,) steps.
        cond: (B, 18) normalised condition.
        scale: guidance weight w.
    """
    b = z.shape[0]
    tt = t.expand(b) if t.dim() == 0 else t
    if scale == 1.0:
        return model(z, tt, cond)
    drop = torch.arange(2 * b, device=z.device) >= b  # second half: waypoints replaced by the null token
    both = model(torch.cat([z, z]), torch.cat([tt, tt]), torch.cat([cond, cond]), drop)
    xc, xu = both[:b], both[b:]
    return xu + scale * (xc - xu)
