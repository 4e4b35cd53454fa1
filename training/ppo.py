"""PPO with a clipped surrogate (Schulman et al. 2017), GAE or the released Monte-Carlo returns.

The four verbs follow rsl_rl's shape: `act`, `process_env_step`, `compute_returns`, `update`.
Returns and advantages are pure functions (`compute_gae`, `compute_mc_returns`) with the equations
as comments. Time limits are bootstrapped by folding ``gamma * V(s_final)`` into the reward of the
truncated step, so both estimators only need one `dones` mask (failure = zero future, as released).
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Callable

import torch
from torch import nn

from training.moe import ActorCritic
from training.storage import RolloutStorage

ADAPTIVE_LR_MIN, ADAPTIVE_LR_MAX = 1e-5, 1e-2
"""Bounds of the KL-adaptive learning rate (rsl_rl's)."""


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    """PPO hyper-parameters (released values in REFERENCE.md 1.10 where they exist)."""

    num_steps: int = 32
    """Control steps per environment per iteration (rollout length)."""
    num_epochs: int = 4
    """Passes over each rollout."""
    num_minibatches: int = 4
    """Minibatches per pass."""
    gamma: float = 0.99
    """Discount factor (released 0.99)."""
    lam: float = 0.95
    """GAE lambda (unused by ``returns='mc'``)."""
    returns: str = "gae"
    """``gae`` or ``mc`` (the released Monte-Carlo return; advantage = return - V_old)."""
    normalize_advantages: bool = True
    """Normalise advantages per minibatch (released: no)."""
    clip: float = 0.2
    """Surrogate clipping epsilon (released 0.2)."""
    value_coef: float = 0.5
    """Weight of the value loss 0.5 * MSE (released 0.5)."""
    clip_value: bool = False
    """Clip the value update around V_old like the surrogate."""
    entropy_coef: float = 0.0
    """Entropy bonus weight (only matters with a learned std)."""
    mean_penalty: float = 0.01
    """Weight of mean(mu^2), the released action-mean regulariser."""
    lr: float = 3e-4
    """AdamW learning rate of the actor (released 1e-4)."""
    value_lr: float | None = 1e-3
    """Learning rate of the critic (None: the actor's); fixed unless adapt_value_lr."""
    weight_decay: float = 0.0
    """AdamW weight decay."""
    adam_eps: float = 1e-5
    """AdamW's epsilon, both optimisers (the common PPO choice; torch's default is 1e-8). With 1e-8, the critic's
    second-moment estimates of weights that get no gradient for long (dead units) had decayed to ~1e-42 after
    366 k updates of the walk run, where the next gradient through one moves it by ~3 learning rates at once:
    the likely start of that critic's drift (value loss 4 -> 50 over 400 iterations, ~1e4 after a warm start on
    new clips; `docs/walk_gpu.md` "Session 20"). 1e-5 damps such steps for gradients below ~3e-4.
    Configs saved without this field ran 1e-8 and keep it (`training.runner.config_from_dict`)."""
    bound_values: bool = True
    """Clamp the critic's predictions where they enter the returns and advantages (the time-limit bootstrap, the
    rollout end, GAE's V(s_t)) to the discounted range of the task's per-step reward, [r_min, r_max] / (1 - gamma)
    (`PPO`'s `reward_range`), which every true value lies in. Unclamped, an over-estimate at the bootstrap feeds
    its own target: session 21's walk run (rewards in [0, 2], gamma 0.995, so values <= 400) logged a mean
    return of 450 and a value loss 4 -> 1700 within 800 iterations (`docs/walk_gpu.md` "Session 21"). The stored
    V_old (value clipping, explained variance) stays the raw prediction. Configs saved without this field ran
    unclamped and keep that (`training.runner.config_from_dict`)."""
    max_grad_norm: float = 1.0
    """Gradient-norm clip, applied to actor and critic separately (released 1.0)."""
    schedule: str = "adaptive"
    """``adaptive``: scale the learning rate by 1.5 to keep the policy KL near desired_kl, or ``fixed`` (released).
    With 53 action dims at sigma 0.1 a fixed 3e-4 let the per-update KL reach 0.5-1.5 and r_joint decay
    (0.89 -> 0.83 in the 8-minute CPU run); adaptive kept it at 0.88 with longer episodes."""
    desired_kl: float = 0.02
    """Target KL divergence per minibatch of the adaptive schedule."""
    desired_kl_final: float | None = None
    """Where the adaptive schedule's KL target ends (None: desired_kl throughout). From iteration
    kl_anneal_start to kl_anneal_end the target falls geometrically from desired_kl to this, then stays: the
    trust region narrows once the reward has flattened, as a decayed step size does in SGD. The walk run from
    scratch plateaued at ~1500 iterations with the policy still moving by a KL of 0.02 per minibatch, its
    held-out score swinging 0.88-0.94 between evaluations a minute apart (`docs/walk_gpu.md` "Session 25");
    the rate is floored at ADAPTIVE_LR_MIN either way."""
    kl_anneal_start: int = 0
    """Iteration where the KL target starts to fall (see desired_kl_final)."""
    kl_anneal_end: int = 0
    """Iteration where it reaches desired_kl_final."""
    std_lr: float | None = None
    """Own fixed learning rate of a learned log-std (None: in the actor's group, under its schedule); the CPU
    profile (training/config.py) sets 3e-3."""
    min_log_std: float | None = None
    """Lower bound of a learned log-std, enforced after every step (None: none; the CPU profile: -2.7)."""
    adapt_value_lr: bool = False
    """Let the adaptive schedule scale the critic's learning rate by the actor's factor (rsl_rl: one optimiser).
    Off by default: at 32 worlds the KL target pins the actor's rate to its 1e-5 floor within the first update,
    which took the critic from 1e-3 to 3e-5 as well (value loss 11 vs 8 after 200 iterations)."""

    update_graph: bool = True
    """Replay each minibatch update (gather, forward, backward, KL-adaptive rate, clipping, both AdamW steps) as
    one captured CUDA graph instead of issuing its few hundred torch ops from Python (`training.graphed_update`;
    1.45x the whole loop's env-steps/s at 16384 worlds on an H100, 1.64x at 4096, `training.bench
    --compare-update-graph`).
    Used on CUDA in one process where num_minibatches divides num_steps * nworld; the CPU, `--nproc` > 1 and
    other minibatch counts run the eager update (the last with a warning). The learning rates then live on
    the device as float32 tensors."""

    def __post_init__(self) -> None:
        if self.schedule not in ("fixed", "adaptive"):
            raise ValueError(f"PPOConfig.schedule must be 'fixed' or 'adaptive', got {self.schedule!r}")
        if self.returns not in ("gae", "mc"):
            raise ValueError(f"PPOConfig.returns must be 'gae' or 'mc', got {self.returns!r}")
        for name in ("num_steps", "num_epochs", "num_minibatches"):
            if getattr(self, name) < 1:
                raise ValueError(f"PPOConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.desired_kl_final is not None:
            if not self.desired_kl_final > 0.0:
                raise ValueError(f"PPOConfig.desired_kl_final must be > 0, got {self.desired_kl_final}")
            if not 0 <= self.kl_anneal_start < self.kl_anneal_end:
                raise ValueError("PPOConfig.desired_kl_final needs 0 <= kl_anneal_start < kl_anneal_end, got "
                                 f"{self.kl_anneal_start} and {self.kl_anneal_end}")

    def desired_kl_at(self, iteration: int) -> float:
        """The adaptive schedule's KL target in (1-based) `iteration`: desired_kl, falling geometrically to
        desired_kl_final between kl_anneal_start and kl_anneal_end where that is set."""
        if self.desired_kl_final is None or iteration <= self.kl_anneal_start:
            return self.desired_kl
        if iteration >= self.kl_anneal_end:
            return self.desired_kl_final
        f = (iteration - self.kl_anneal_start) / (self.kl_anneal_end - self.kl_anneal_start)
        return self.desired_kl * (self.desired_kl_final / self.desired_kl) ** f


def compute_gae(
    rewards: torch.Tensor,
    values: torch.Tensor,
    dones: torch.Tensor,
    last_values: torch.Tensor,
    gamma: float,
    lam: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Generalised advantage estimation over a (T, N) rollout.

    Args:
        rewards: r_t, shape (T, N) (time-limit bootstrap already folded in).
        values: V(s_t), shape (T, N).
        dones: d_t = 1 where the episode ended after step t, shape (T, N).
        last_values: V(s_T) of the observation after the last step, shape (N,).
        gamma: discount.
        lam: GAE lambda.

    Returns:
        (advantages, returns), each (T, N); returns = advantages + values.
    """
    num_steps = rewards.shape[0]
    adv = torch.zeros_like(rewards)
    next_adv = torch.zeros_like(last_values)  # A_{T} = 0
    next_value = last_values
    for t in reversed(range(num_steps)):
        notdone = 1.0 - dones[t]
        # delta_t = r_t + gamma * V(s_{t+1}) * (1 - d_t) - V(s_t)
        delta = rewards[t] + gamma * next_value * notdone - values[t]
        # A_t = delta_t + gamma * lambda * (1 - d_t) * A_{t+1}
        next_adv = delta + gamma * lam * notdone * next_adv
        adv[t] = next_adv
        next_value = values[t]
    return adv, adv + values


def compute_mc_returns(
    rewards: torch.Tensor, dones: torch.Tensor, last_values: torch.Tensor, gamma: float
) -> torch.Tensor:
    """Discounted Monte-Carlo returns (the released estimator), bootstrapped at the rollout end.

    Args:
        rewards: r_t, shape (T, N) (time-limit bootstrap already folded in).
        dones: d_t, shape (T, N).
        last_values: V(s_T), shape (N,), the bootstrap of unfinished episodes.
        gamma: discount.

    Returns:
        G_t, shape (T, N).
    """
    ret = torch.zeros_like(rewards)
    g = last_values  # G_T = V(s_T)
    for t in reversed(range(rewards.shape[0])):
        # G_t = r_t + gamma * (1 - d_t) * G_{t+1}: zero future after a failure
        g = rewards[t] + gamma * (1.0 - dones[t]) * g
        ret[t] = g
    return ret


def clipped_surrogate(
    log_prob: torch.Tensor, old_log_prob: torch.Tensor, advantages: torch.Tensor, clip: float
) -> torch.Tensor:
    """PPO's clipped surrogate loss (to minimise) from (B,) log densities and advantages."""
    ratio = torch.exp(log_prob - old_log_prob)  # pi / pi_old
    # L = -E[min(ratio * A, clip(ratio, 1 - eps, 1 + eps) * A)]
    return -torch.min(ratio * advantages, ratio.clamp(1.0 - clip, 1.0 + clip) * advantages).mean()


def value_loss(value: torch.Tensor, old_value: torch.Tensor, returns: torch.Tensor, clip: float | None) -> torch.Tensor:
    """0.5 * MSE of values (B,) against returns (B,), optionally clipped around old values."""
    err = (value - returns).square()
    if clip is not None:
        v_clip = old_value + (value - old_value).clamp(-clip, clip)
        err = torch.max(err, (v_clip - returns).square())
    return 0.5 * err.mean()


class EmpiricalNormalizer(nn.Module):
    """Running mean / variance of observations (Chan et al. parallel merge), clipped output."""

    def __init__(self, size: int, clip: float = 5.0, eps: float = 1e-2) -> None:
        super().__init__()
        self.register_buffer("mean", torch.zeros(size, dtype=torch.float64))  # (nobs,)
        self.register_buffer("var", torch.ones(size, dtype=torch.float64))  # (nobs,)
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))
        self.clip, self.eps = clip, eps

    @staticmethod
    def batch_stats(x: torch.Tensor) -> torch.Tensor:
        """[count, sum, sum of squares] of a batch (B, nobs) in float64, shape (1 + 2 nobs,); these add up
        over batches and processes, so a rollout can be merged with one `merge` (and one collective)."""
        x = x.double()
        return torch.cat([x.new_full((1,), x.shape[0]), x.sum(0), x.square().sum(0)])

    @torch.no_grad()
    def update(self, x: torch.Tensor, reduce: Callable[[torch.Tensor], torch.Tensor] | None = None) -> None:
        """Merge a batch (B, nobs) into the running statistics.

        Args:
            x: observations (B, nobs).
            reduce: optional sum over processes (torch.distributed) of a stacked [count, sum, sumsq]
                tensor, so all ranks keep identical statistics.
        """
        self.merge(self.batch_stats(x), reduce)

    @torch.no_grad()
    def merge(self, stats: torch.Tensor, reduce: Callable[[torch.Tensor], torch.Tensor] | None = None) -> None:
        """Merge summed `batch_stats` (1 + 2 nobs,) into the running statistics (optionally summed over ranks)."""
        if reduce is not None:
            stats = reduce(stats)
        n = stats[0]
        size = self.mean.shape[0]
        b_mean = stats[1 : 1 + size] / n
        b_var = (stats[1 + size :] / n - b_mean.square()).clamp_min(0.0)
        total = self.count + n
        delta = b_mean - self.mean
        self.mean += delta * n / total
        # M2 = M2_a + M2_b + delta^2 * n_a * n_b / n
        self.var.copy_((self.var * self.count + b_var * n + delta.square() * self.count * n / total) / total)
        self.count.copy_(total)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Normalised, clipped observations (B, nobs), float32."""
        std = (self.var + self.eps**2).sqrt()
        return ((x - self.mean.float()) / std.float()).clamp(-self.clip, self.clip)


class PPO:
    """PPO learner around an `ActorCritic`, with separate AdamW optimisers for actor and critic."""

    def __init__(
        self,
        policy: ActorCritic,
        cfg: PPOConfig,
        nworld: int,
        device: torch.device | str,
        reward_range: tuple[float, float] | None = None,
    ) -> None:
        """`reward_range`: (min, max) of one step's reward, which bounds the values under `cfg.bound_values`
        (None: unbounded)."""
        self.policy, self.cfg, self.device = policy, cfg, torch.device(device)
        self.value_range: tuple[float, float] | None = None
        if cfg.bound_values and reward_range is not None:
            lo, hi = reward_range
            if not lo <= hi:
                raise ValueError(f"PPO reward_range must be (min, max) with min <= max, got {reward_range}")
            self.value_range = (lo / (1.0 - cfg.gamma), hi / (1.0 - cfg.gamma))
        actor_params = list(policy.actor.parameters())
        groups: list[dict] = [{"params": list(actor_params)}]
        if isinstance(policy.log_std, nn.Parameter):
            actor_params.append(policy.log_std)
            if cfg.std_lr is None:
                groups[0]["params"].append(policy.log_std)
            else:  # own, fixed rate: the adaptive schedule leaves it alone
                groups.append({"params": [policy.log_std], "lr": cfg.std_lr, "fixed_lr": True})
        self.actor_params = actor_params
        self.critic_params = list(policy.critic.parameters())
        # a captured update keeps its step counts and adaptive rates on the device (capturable AdamW:
        # `_fit_optimizers` sets the flag and the rates)
        self.graphed = cfg.update_graph and self.device.type == "cuda"
        if self.graphed and (cfg.num_steps * nworld) % cfg.num_minibatches:
            warnings.warn(f"PPOConfig.update_graph: {cfg.num_minibatches} minibatches do not divide {cfg.num_steps} "
                          f"steps x {nworld} worlds (a graph replays one minibatch size): the update runs eagerly",
                          stacklevel=2)
            self.graphed = False
        self.actor_opt = torch.optim.AdamW(groups, lr=cfg.lr, weight_decay=cfg.weight_decay, eps=cfg.adam_eps)
        self.critic_opt = torch.optim.AdamW(
            self.critic_params, lr=cfg.value_lr or cfg.lr, weight_decay=cfg.weight_decay, eps=cfg.adam_eps
        )
        self._fit_optimizers()
        # the KL target: a float for the eager rule, a device tensor that a captured update reads at its address
        self.kl_target = cfg.desired_kl
        self._kl_target = torch.tensor(cfg.desired_kl, dtype=torch.float32, device=self.device)
        self.storage = RolloutStorage(cfg.num_steps, nworld, policy.nobs, policy.nact, self.device)
        self.generator = torch.Generator(device=self.device)
        # set by distributed runs: average the gradients over ranks and sum the optional (K,) extra values
        # in the same collective (the KL of the adaptive schedule rides along: one all-reduce per minibatch)
        self.grad_reduce: Callable[[list[torch.Tensor], torch.Tensor | None], torch.Tensor | None] | None = None
        self.world_size = 1
        self._pending: dict[str, torch.Tensor] = {}
        self._graph: object | None = None  # training.graphed_update.GraphedUpdate, made by the first update

    @torch.no_grad()
    def act(self, obs: torch.Tensor) -> torch.Tensor:
        """Sample actions (N, nact) in [-1, 1] for normalised observations (N, nobs), remembering them."""
        mean, value = self.policy(obs)  # (N, nact), (N,)
        noise = torch.randn(mean.shape, generator=self.generator, device=mean.device)
        actions = (mean + noise * self.policy.log_std.exp()).clamp(-1.0, 1.0)
        self._pending = {
            "obs": obs,
            "means": mean,
            "actions": actions,
            "log_probs": self.policy.log_prob(mean, actions),
            "values": value,
        }
        return actions

    @torch.no_grad()
    def process_env_step(
        self, rewards: torch.Tensor, dones: torch.Tensor, truncated: torch.Tensor, final_obs: torch.Tensor
    ) -> None:
        """Store the step; at time limits add gamma * V(s_final) so the return is bootstrapped there.

        Args:
            rewards: (N,) step rewards.
            dones: (N,) bool, episode ended (failure or time limit).
            truncated: (N,) bool, ended by the time limit only.
            final_obs: (N, nobs) normalised observation before the reset (used where truncated).
        """
        bootstrap = self.cfg.gamma * self._bounded(self.policy.value(final_obs)) * truncated.float()  # (N,)
        p = self._pending
        self.storage.add(
            p["obs"], p["means"], p["actions"], p["log_probs"], p["values"], rewards + bootstrap, dones.float()
        )

    @torch.no_grad()
    def compute_returns(self, last_obs: torch.Tensor) -> None:
        """Fill advantages and returns of the full storage; last_obs (N, nobs) normalised."""
        s, c = self.storage, self.cfg
        last_values = self._bounded(self.policy.value(last_obs))  # (N,)
        # into the storage's own tensors: a captured update reads them at fixed addresses
        if c.returns == "gae":
            adv, ret = compute_gae(s.rewards, self._bounded(s.values), s.dones, last_values, c.gamma, c.lam)
            s.advantages.copy_(adv)
            s.returns.copy_(ret)
        else:
            s.returns.copy_(compute_mc_returns(s.rewards, s.dones, last_values, c.gamma))
            s.advantages.copy_(s.returns - self._bounded(s.values))  # released: A = G - V_old, not normalised

    def _bounded(self, values: torch.Tensor) -> torch.Tensor:
        """Values clamped to `value_range` (unchanged without one)."""
        if self.value_range is None:
            return values
        return values.clamp(*self.value_range)

    def update(self) -> dict[str, float]:
        """Clipped-surrogate and value updates over minibatches; returns mean losses."""
        c = self.cfg
        stats = []
        if self.graphed:
            if self.grad_reduce is not None:
                raise RuntimeError("PPOConfig.update_graph runs in one process: it cannot average gradients over ranks")
            if self._graph is None:
                from training.graphed_update import GraphedUpdate

                self._graph = GraphedUpdate(self)
            for idx in self.storage.minibatch_indices(c.num_minibatches, c.num_epochs, self.generator):
                stats.append(self._graph(idx))
        else:
            for mb in self.storage.minibatches(c.num_minibatches, c.num_epochs, self.generator):
                stats.append(self.minibatch_step(mb))
        critic = self.critic_health()
        self.storage.clear()
        means = torch.cat([torch.stack(stats).mean(0), critic]).tolist()  # one host sync per update
        keys = ("loss/surrogate", "loss/value", "loss/mean_penalty", "approx_kl", "value/explained_variance",
                "value/mean", "return/mean")
        return {**dict(zip(keys, means, strict=True)), "lr": self.lr}

    @torch.no_grad()
    def critic_health(self) -> torch.Tensor:
        """(3,) tensor: the explained variance 1 - Var(G - V) / Var(G) of the stored rollout's value predictions
        V_old against its returns G (1: exact; 0: no better than their mean; below 0: worse), the mean V_old
        and the mean G. A critic that drifts off shows here iterations before the policy degrades."""
        ret, val = self.storage.returns.flatten(), self.storage.values.flatten()
        ev = 1.0 - (ret - val).var() / ret.var().clamp_min(1e-12)
        return torch.stack([ev, val.mean(), ret.mean()])

    def minibatch_step(self, mb: dict[str, torch.Tensor]) -> torch.Tensor:
        """One minibatch (`RolloutStorage.minibatches`' dict): losses, backward, the KL-adaptive rate, clipping,
        both AdamW steps. Returns the (4,) surrogate, value loss, mean penalty and approximate KL, detached."""
        c, pol = self.cfg, self.policy
        mean, value = pol(mb["obs"])  # (B, nact), (B,)
        log_prob = pol.log_prob(mean, mb["actions"])  # (B,)
        adv = mb["advantages"]
        if c.normalize_advantages:
            adv = (adv - adv.mean()) / (adv.std() + 1e-8)
        surrogate = clipped_surrogate(log_prob, mb["log_probs"], adv, c.clip)
        v_loss = value_loss(value, mb["values"], mb["returns"], c.clip if c.clip_value else None)
        mean_penalty = mean.square().mean()
        adapt = c.schedule == "adaptive"
        kl = self._kl(mb["means"], mean.detach()) if adapt else None
        loss = surrogate + c.value_coef * v_loss + c.mean_penalty * mean_penalty - c.entropy_coef * pol.entropy()
        self.actor_opt.zero_grad(set_to_none=False)
        self.critic_opt.zero_grad(set_to_none=False)
        loss.backward()
        if self.grad_reduce is not None:
            summed = self.grad_reduce(self.actor_params + self.critic_params, kl[None] if adapt else None)
            kl = summed[0] / self.world_size if adapt else None
        if adapt:  # before this minibatch's step, as rsl_rl
            if self.graphed:
                self._adapt_lr_on_device(kl)
            else:
                self._adapt_lr(float(kl))
        nn.utils.clip_grad_norm_(self.actor_params, c.max_grad_norm)
        nn.utils.clip_grad_norm_(self.critic_params, c.max_grad_norm)
        self.actor_opt.step()
        self.critic_opt.step()
        with torch.no_grad():
            if c.min_log_std is not None and isinstance(pol.log_std, nn.Parameter):
                pol.log_std.clamp_(min=c.min_log_std)
            return torch.stack([surrogate, v_loss, mean_penalty, (mb["log_probs"] - log_prob).mean()]).detach()

    @torch.no_grad()
    def _kl(self, old_mean: torch.Tensor, new_mean: torch.Tensor) -> torch.Tensor:
        """Mean KL of two diagonal Gaussians with the same std, a scalar tensor."""
        var = (2.0 * self.policy.log_std).exp()  # (nact,)
        return (0.5 * (new_mean - old_mean).square() / var).sum(-1).mean()

    def _adapt_lr(self, kl: float) -> None:
        """rsl_rl-style KL-adaptive step size from the (rank-averaged) KL of this minibatch."""
        lr = self.actor_opt.param_groups[0]["lr"]
        if kl > 2.0 * self.kl_target:
            new = max(ADAPTIVE_LR_MIN, lr / 1.5)
        elif kl < 0.5 * self.kl_target:
            new = min(ADAPTIVE_LR_MAX, lr * 1.5)
        else:
            return
        for opt in (self.actor_opt, self.critic_opt) if self.cfg.adapt_value_lr else (self.actor_opt,):
            for g in opt.param_groups:
                if not g.get("fixed_lr", False):
                    g["lr"] = g["lr"] * new / lr

    @torch.no_grad()
    def _adapt_lr_on_device(self, kl: torch.Tensor) -> None:
        """`_adapt_lr` on the device, without reading the KL back (the rates are float32 tensors there)."""
        d = self._kl_target
        lr = self.actor_opt.param_groups[0]["lr"].clone()
        new = torch.where(kl > 2.0 * d, (lr / 1.5).clamp(min=ADAPTIVE_LR_MIN),
                          torch.where(kl < 0.5 * d, (lr * 1.5).clamp(max=ADAPTIVE_LR_MAX), lr))
        for opt in (self.actor_opt, self.critic_opt) if self.cfg.adapt_value_lr else (self.actor_opt,):
            for g in opt.param_groups:
                if not g.get("fixed_lr", False):
                    g["lr"].copy_(g["lr"] * new / lr)

    def _fit_optimizers(self) -> None:
        """Rates, step counts and the capturable flag as this learner runs them, whichever kind of run saved
        the optimiser state: device tensors for a captured update, Python floats and host step counts else."""
        for opt in (self.actor_opt, self.critic_opt):
            for g in opt.param_groups:
                g["eps"] = self.cfg.adam_eps  # a loaded state brings its run's epsilon: this run's config decides
                g["capturable"] = self.graphed
                if g.get("fixed_lr", False) or not self.graphed:
                    g["lr"] = float(g["lr"])
                elif not isinstance(g["lr"], torch.Tensor) or g["lr"].device != self.device:
                    g["lr"] = torch.tensor(float(g["lr"]), dtype=torch.float32, device=self.device)
            for st in opt.state.values():
                if isinstance(st.get("step"), torch.Tensor):
                    st["step"] = st["step"].to(self.device if self.graphed else "cpu", torch.float32)

    def set_kl_target(self, kl: float) -> None:
        """Set the adaptive schedule's KL target (`PPOConfig.desired_kl_at`) for the next update."""
        if kl != self.kl_target:
            self.kl_target = float(kl)
            self._kl_target.fill_(self.kl_target)  # in place: a captured update reads it at its address

    def set_actor_lr(self, lr: float) -> None:
        """Set the actor's scheduled learning rate (its fixed-rate groups, a learned std's, keep theirs)."""
        for g in self.actor_opt.param_groups:
            if g.get("fixed_lr", False):
                continue
            if isinstance(g["lr"], torch.Tensor):  # a captured update reads it at its address
                g["lr"].fill_(lr)
            else:
                g["lr"] = lr

    @property
    def lr(self) -> float:
        """Current learning rate."""
        return float(self.actor_opt.param_groups[0]["lr"])

    def state_dict(self) -> dict:
        """Optimiser and generator state (the policy is saved separately)."""
        return {
            "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
            "generator": self.generator.get_state(),
        }

    def load_state_dict(self, state: dict) -> None:
        """Restore what `state_dict` saved."""
        self.actor_opt.load_state_dict(state["actor_opt"])
        self.critic_opt.load_state_dict(state["critic_opt"])
        self._fit_optimizers()
        self._graph = None  # a capture holds the replaced state tensors' addresses: the next update captures anew
        try:
            self.generator.set_state(state["generator"])
        except RuntimeError:  # a generator of another device type (a CUDA run continued on the CPU): reseed
            self.generator.manual_seed(int(state["generator"].long().sum()))
