"""Transformer denoiser with FiLM conditioning on diffusion time and waypoints (paper Fig. 4).

nanoGPT-shaped: one config dataclass, a block of pre-norm attention + MLP, the model. The block's
layer norms carry no affine parameters of their own; FiLM supplies per-window scale and shift computed
from the embedding of (diffusion time, waypoints), zero-initialised so training starts from a plain
transformer. The model predicts the clean sample x0 (the paper's "simple" objective).
"""

from __future__ import annotations

import dataclasses
import math

import torch
import torch.nn.functional as F  # noqa: N812
from torch import nn

from .representation import COND_DIM, N_SEG, Layout


@dataclasses.dataclass(frozen=True)
class DiffusionConfig:
    """Architecture and diffusion settings of one model (stored in every checkpoint)."""

    n_joints: int = 19
    """M: joints with a 6D rotation, in the humanoid's joint order."""
    bidirectional: bool = True
    """Predict the goal-centric root as well (False: the egocentric-only ablation model)."""
    n_seg: int = N_SEG
    """N: frames per segment; windows are 2N frames."""
    d_model: int = 192
    """Transformer width."""
    n_layer: int = 4
    """Transformer blocks."""
    n_head: int = 4
    """Attention heads."""
    ff_mult: int = 4
    """MLP hidden size as a multiple of d_model."""
    dropout: float = 0.0
    """Dropout in attention and MLP."""
    cond_drop: float = 0.1
    """Probability of replacing the waypoints by a learned null token in training (classifier-free guidance)."""
    timesteps: int = 1000
    """Diffusion steps T of the training process (cosine schedule)."""

    @property
    def layout(self) -> Layout:
        """Feature layout implied by the config."""
        return Layout(self.n_joints, self.bidirectional, self.n_seg)

    @property
    def n_frames(self) -> int:
        """Frames per window, 2N."""
        return 2 * self.n_seg


def timestep_embedding(t: torch.Tensor, dim: int) -> torch.Tensor:
    """Sinusoidal features of integer diffusion steps, (B,) -> (B, dim)."""
    half = dim // 2
    freqs = torch.exp(-math.log(10000.0) * torch.arange(half, device=t.device, dtype=torch.float32) / half)
    args = t.float()[:, None] * freqs[None]  # (B, half)
    return torch.cat([torch.cos(args), torch.sin(args)], -1)


class FiLM(nn.Module):
    """Feature-wise linear modulation of a normalised token sequence: (1 + gamma) * x + beta."""

    def __init__(self, d_cond: int, d: int) -> None:
        super().__init__()
        self.proj = nn.Linear(d_cond, 2 * d)
        nn.init.zeros_(self.proj.weight)  # identity modulation at start
        nn.init.zeros_(self.proj.bias)

    def forward(self, x: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        """Modulate x (B, L, d) by the condition embedding c (B, d_cond)."""
        gamma, beta = self.proj(c)[:, None].chunk(2, dim=-1)  # (B, 1, d) each
        return x * (1 + gamma) + beta


class Block(nn.Module):
    """Pre-norm transformer encoder block with FiLM after each layer norm."""

    def __init__(self, cfg: DiffusionConfig) -> None:
        super().__init__()
        d = cfg.d_model
        self.n_head = cfg.n_head
        self.ln1 = nn.LayerNorm(d, elementwise_affine=False)
        self.film1 = FiLM(d, d)
        self.qkv = nn.Linear(d, 3 * d)
        self.proj = nn.Linear(d, d)
        self.ln2 = nn.LayerNorm(d, elementwise_affine=False)
        self.film2 = FiLM(d, d)
        self.fc = nn.Linear(d, cfg.ff_mult * d)
        self.fc_out = nn.Linear(cfg.ff_mult * d, d)
        self.dropout = cfg.dropout

    def forward(self, x: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        """One block: x (B, L, d), condition embedding c (B, d) -> (B, L, d)."""
        b, n, d = x.shape
        h = self.film1(self.ln1(x), c)
        q, k, v = self.qkv(h).split(d, dim=-1)  # (B, L, d) each
        q, k, v = (z.view(b, n, self.n_head, d // self.n_head).transpose(1, 2) for z in (q, k, v))  # (B, H, L, dh)
        drop = self.dropout if self.training else 0.0
        a = F.scaled_dot_product_attention(q, k, v, dropout_p=drop)  # (B, H, L, dh); no mask: whole window
        x = x + self.proj(a.transpose(1, 2).reshape(b, n, d))
        h = self.film2(self.ln2(x), c)
        return x + F.dropout(self.fc_out(F.gelu(self.fc(h))), drop, self.training)


class MotionDenoiser(nn.Module):
    """x0-predicting denoiser: noisy window (B, 2N, D), step t (B,), waypoints (B, 18) -> clean window."""

    def __init__(self, cfg: DiffusionConfig) -> None:
        super().__init__()
        self.cfg = cfg
        d, feat = cfg.d_model, cfg.layout.dim
        self.inp = nn.Linear(feat, d)
        self.pos = nn.Parameter(torch.randn(cfg.n_frames, d) * 0.02)
        self.time_mlp = nn.Sequential(nn.Linear(d, d), nn.SiLU(), nn.Linear(d, d))
        self.cond_mlp = nn.Sequential(nn.Linear(COND_DIM, d), nn.SiLU(), nn.Linear(d, d))
        # Learned stand-in for "no waypoints", used for classifier-free guidance.
        self.null_cond = nn.Parameter(torch.zeros(d))
        self.blocks = nn.ModuleList(Block(cfg) for _ in range(cfg.n_layer))
        self.ln_out = nn.LayerNorm(d)
        self.out = nn.Linear(d, feat)

    def forward(
        self, z: torch.Tensor, t: torch.Tensor, cond: torch.Tensor, drop_mask: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Predict x0.

        Args:
            z: (B, 2N, D) noisy normalised features.
            t: (B,) integer diffusion steps in [0, T).
            cond: (B, 18) normalised waypoint condition.
            drop_mask: (B,) bool, True where the waypoints are replaced by the null token.

        Returns:
            (B, 2N, D) predicted clean normalised features.
        """
        d = self.cfg.d_model
        c_emb = self.cond_mlp(cond)  # (B, d)
        if drop_mask is not None:
            c_emb = torch.where(drop_mask[:, None], self.null_cond.expand_as(c_emb), c_emb)
        c = F.silu(self.time_mlp(timestep_embedding(t, d)) + c_emb)  # (B, d)
        h = self.inp(z) + self.pos  # (B, 2N, d)
        for blk in self.blocks:
            h = blk(h, c)
        return self.out(self.ln_out(h))  # (B, 2N, D)


def count_parameters(model: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)
