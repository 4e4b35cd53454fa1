"""Layer-wise mixture-of-experts actor and critic (Xie et al. 2022, as in the paper's released code).

Each MoE layer holds E expert weight sets as one stacked parameter of shape (E, in, out); a gating
network over the whole observation produces softmax weights g (B, E) and the layer computes
``act(sum_e g_e * (x @ W_e + b_e))``. Blending the expert *outputs* is mathematically the same as
blending the expert *weights* (the layer is linear before the activation) and needs B*E*out memory
instead of B*in*out, which matters for 10k-sample minibatches.

Released sizes (REFERENCE.md 1.9): 8 experts, expert layers 128-128, gate 256-256, ELU, tanh on the
actor output, orthogonal init with gain 1.0 for ELU layers and 0.1 for the tanh output.
A plain MLP (``kind="mlp"``) is kept for comparison.
"""

from __future__ import annotations

import dataclasses
import math

import torch
from torch import nn


@dataclasses.dataclass(frozen=True)
class MoEConfig:
    """Network sizes of the actor and the critic."""

    kind: str = "moe"
    """``moe`` (layer-wise mixture of experts) or ``mlp`` (plain ELU MLP)."""
    num_experts: int = 8
    """Experts per MoE layer."""
    expert_hidden: tuple[int, ...] = (128, 128)
    """Hidden widths of every expert (MoE) network."""
    gate_hidden: tuple[int, ...] = (256, 256)
    """Hidden widths of the gating network (input: the whole observation)."""
    mlp_hidden: tuple[int, ...] = (512, 512)
    """Hidden widths of the plain MLP option."""
    init_log_std: float = -2.3
    """Initial log standard deviation of the Gaussian exploration noise (released: fixed -2.7). At -1.6
    (σ 0.2, i.e. 75 N m of random hip torque) the noise alone shortens PD-held episodes by 15 % and
    r_smooth, which sees the sampled residual, drops to ~0.15; σ 0.1 keeps r_smooth near 0.7."""
    learn_std: bool = True
    """Learn the log standard deviation (default) or keep it fixed (--net.no-learn-std, released behaviour)."""

    def __post_init__(self) -> None:
        if self.kind not in ("moe", "mlp"):
            raise ValueError(f"MoEConfig.kind must be 'moe' or 'mlp', got {self.kind!r}")
        if self.num_experts < 1:
            raise ValueError(f"MoEConfig.num_experts must be >= 1, got {self.num_experts}")


def _orthogonal_(weight: torch.Tensor, gain: float) -> None:
    """Orthogonal init of a (in, out) matrix (torch's init expects (out, in), hence the transpose)."""
    with torch.no_grad():
        tmp = torch.empty(weight.shape[1], weight.shape[0])
        nn.init.orthogonal_(tmp, gain=gain)
        weight.copy_(tmp.t())


class MoELayer(nn.Module):
    """One linear layer with E stacked expert weight sets, blended by externally given gate weights."""

    def __init__(self, num_experts: int, in_features: int, out_features: int, gain: float) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.empty(num_experts, in_features, out_features))  # (E, in, out)
        self.bias = nn.Parameter(torch.zeros(num_experts, out_features))  # (E, out)
        for e in range(num_experts):
            _orthogonal_(self.weight.data[e], gain)

    def forward(self, x: torch.Tensor, gate: torch.Tensor) -> torch.Tensor:
        """Blend the experts' affine maps.

        Args:
            x: Inputs, shape (B, in).
            gate: Expert weights (rows sum to 1), shape (B, E).

        Returns:
            ``sum_e gate[:, e] * (x @ W_e + b_e)``, shape (B, out).
        """
        e, nin, nout = self.weight.shape
        # einsum("bi,eio->beo") as the one GEMM einsum itself runs, without its dispatch of ~20 view ops
        # (26 -> 9 torch ops per layer forward, 51 -> 24 with backward; bit-identical outputs and gradients)
        w = self.weight.transpose(0, 1).reshape(nin, e * nout)  # (in, E * out)
        y = (x @ w).view(-1, e, nout) + self.bias  # (B, E, out)
        return torch.bmm(gate[:, None, :], y).squeeze(1)  # (B, out)


def _mlp(sizes: list[int], out_gain: float) -> nn.Sequential:
    """ELU MLP with orthogonal init (gain 1 on hidden layers, ``out_gain`` on the last)."""
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        lin = nn.Linear(sizes[i], sizes[i + 1])
        last = i == len(sizes) - 2
        nn.init.orthogonal_(lin.weight, gain=out_gain if last else 1.0)
        nn.init.zeros_(lin.bias)
        layers.append(lin)
        if not last:
            layers.append(nn.ELU())
    return nn.Sequential(*layers)


class MoENet(nn.Module):
    """Gating network + stack of MoE layers: ELU between layers, optional tanh on the output."""

    def __init__(
        self,
        in_features: int,
        out_features: int,
        num_experts: int,
        expert_hidden: tuple[int, ...],
        gate_hidden: tuple[int, ...],
        out_gain: float,
        tanh_out: bool,
    ) -> None:
        super().__init__()
        self.gate_net = _mlp([in_features, *gate_hidden, num_experts], out_gain=1.0)
        sizes = [in_features, *expert_hidden, out_features]
        self.layers = nn.ModuleList(
            MoELayer(num_experts, sizes[i], sizes[i + 1], out_gain if i == len(sizes) - 2 else 1.0)
            for i in range(len(sizes) - 1)
        )
        self.tanh_out = tanh_out

    def gate(self, x: torch.Tensor) -> torch.Tensor:
        """Softmax expert weights, shape (B, E), from observations (B, in)."""
        return torch.softmax(self.gate_net(x), dim=-1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Network output (B, out) for inputs (B, in)."""
        g = self.gate(x)  # (B, E)
        h = x
        for i, layer in enumerate(self.layers):
            h = layer(h, g)  # (B, width)
            if i < len(self.layers) - 1:
                h = nn.functional.elu(h)
        return torch.tanh(h) if self.tanh_out else h


class MLPNet(nn.Module):
    """Plain ELU MLP with the same output conventions as `MoENet`."""

    def __init__(self, in_features: int, out_features: int, hidden: tuple[int, ...], out_gain: float, tanh_out: bool):
        super().__init__()
        self.net = _mlp([in_features, *hidden, out_features], out_gain=out_gain)
        self.tanh_out = tanh_out

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Network output (B, out) for inputs (B, in)."""
        h = self.net(x)
        return torch.tanh(h) if self.tanh_out else h


def _make_net(cfg: MoEConfig, nin: int, nout: int, out_gain: float, tanh_out: bool) -> nn.Module:
    if cfg.kind == "moe":
        return MoENet(nin, nout, cfg.num_experts, cfg.expert_hidden, cfg.gate_hidden, out_gain, tanh_out)
    return MLPNet(nin, nout, cfg.mlp_hidden, out_gain, tanh_out)


class ActorCritic(nn.Module):
    """Gaussian policy with a tanh-bounded mean and a separate value network (each with its own gate).

    Attributes:
        actor: maps normalised observations (B, nobs) to action means in [-1, 1], (B, nact).
        critic: maps normalised observations (B, nobs) to values, (B, 1).
        log_std: per-action log standard deviation (parameter if learned, else buffer), (nact,).
    """

    def __init__(self, nobs: int, nact: int, cfg: MoEConfig) -> None:
        super().__init__()
        self.nobs, self.nact, self.cfg = nobs, nact, cfg
        self.actor = _make_net(cfg, nobs, nact, out_gain=0.1, tanh_out=True)
        self.critic = _make_net(cfg, nobs, 1, out_gain=1.0, tanh_out=False)
        log_std = torch.full((nact,), float(cfg.init_log_std))
        if cfg.learn_std:
            self.log_std = nn.Parameter(log_std)
        else:
            self.register_buffer("log_std", log_std)

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Action mean (B, nact) and value (B,) for normalised observations (B, nobs)."""
        return self.actor(obs), self.critic(obs).squeeze(-1)

    def value(self, obs: torch.Tensor) -> torch.Tensor:
        """Value estimates (B,) for normalised observations (B, nobs)."""
        return self.critic(obs).squeeze(-1)

    def log_prob(self, mean: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Diagonal-Gaussian log density of actions (B, nact) around means (B, nact), summed: (B,)."""
        std = self.log_std.exp()  # (nact,)
        z = (actions - mean) / std  # (B, nact)
        return (-0.5 * z.square() - self.log_std - 0.5 * math.log(2.0 * math.pi)).sum(-1)

    def entropy(self) -> torch.Tensor:
        """Entropy of the (state-independent) Gaussian, a scalar."""
        return (self.log_std + 0.5 * math.log(2.0 * math.pi * math.e)).sum()


def parameter_count(module: nn.Module) -> int:
    """Number of scalar parameters of `module`."""
    return sum(p.numel() for p in module.parameters())
