"""Typed configuration of `python -m training.run --task walk` (parsed with tyro).

`RunConfig` nests the task (`WalkEnvConfig`), learner (`PPOConfig`) and network (`MoEConfig`)
settings; flags are kebab-case (`--ppo.num-steps 16`, `--net.kind mlp`). The defaults are the
CPU job of the README: a few minutes on 2 cores with a small batch of worlds. The resolved config
is written into every checkpoint.
"""

from __future__ import annotations

import dataclasses

from training.envs.walk import WalkEnvConfig
from training.moe import MoEConfig
from training.ppo import PPOConfig

__all__ = ["RunConfig", "WalkEnvConfig", "PPOConfig", "MoEConfig", "BUDGET_FIELDS"]


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """One training run of the walk-only tracking policy."""

    device: str = "cpu"
    """Warp and torch device: cpu, cuda or cuda:N."""
    nworld: int = 32
    """Simulated worlds (environments) stepped in parallel."""
    minutes: float | None = None
    """Wall-clock budget of this call [min]; with neither this nor --iterations: 6 minutes."""
    iterations: int | None = None
    """PPO iterations to run in this call (added to a resumed run's count)."""
    resume: str | None = None
    """Checkpoint to continue from (same schedule, bit for bit on the same device)."""
    out: str = "runs/walk"
    """Output folder: checkpoint.pt, policy.pt, log.csv, config.json, rollout.usd."""
    seed: int = 0
    """Seed of every random generator of the run."""
    checkpoint_minutes: float = 3.0
    """Write a checkpoint every this many minutes (and always at the end)."""
    corpus: str | None = None
    """Motion corpus folder (python -m warp_boxloco.motion corpus); None: synthesize one in memory."""
    corpus_minutes: float = 6.0
    """Minutes of motion to synthesize when no corpus folder is given."""
    corpus_seed: int = 0
    """Seed of the synthesized corpus."""
    heldout_every: int = 10
    """Hold out every k-th clip of the corpus for evaluation (0: none)."""
    usd: bool = True
    """Write a USD animation of a rollout of the final policy."""
    usd_seconds: float = 6.0
    """Length of that rollout [s]."""
    progress: bool = True
    """Show a tqdm progress bar."""
    nproc: int = 1
    """Processes (one per GPU, or CPU processes with gloo) for data-parallel training."""
    checkpoint_env: bool = True
    """Save the worlds' states in checkpoints (bit-for-bit resume); --no-checkpoint-env keeps large batches
    under 16 MiB and resumes with fresh episodes."""
    strict_corpus: bool = True
    """Refuse to resume on a motion corpus other than the checkpoint's (--no-strict-corpus: allow, fresh sampler)."""
    env: WalkEnvConfig = dataclasses.field(default_factory=WalkEnvConfig)
    ppo: PPOConfig = dataclasses.field(default_factory=PPOConfig)
    net: MoEConfig = dataclasses.field(default_factory=MoEConfig)

    def __post_init__(self) -> None:
        if self.nworld < 1:
            raise ValueError(f"--nworld must be >= 1, got {self.nworld}")
        if self.minutes is not None and self.minutes <= 0:
            raise ValueError(f"--minutes must be positive, got {self.minutes}")
        if self.iterations is not None and self.iterations < 0:
            raise ValueError(f"--iterations must be >= 0, got {self.iterations}")
        if self.nproc < 1:
            raise ValueError(f"--nproc must be >= 1, got {self.nproc}")

    def budget_seconds(self) -> float | None:
        """Wall-clock budget of this call [s], or None when only an iteration count limits it."""
        if self.minutes is not None:
            return 60.0 * self.minutes
        return None if self.iterations is not None else 6.0 * 60.0


BUDGET_FIELDS = frozenset(
    {"device", "minutes", "iterations", "resume", "out", "checkpoint_minutes", "usd", "usd_seconds", "progress", "nproc",
               "strict_corpus", "checkpoint_env"}
)
"""Fields a resumed run may change; all others must match the checkpoint (they define the schedule)."""
