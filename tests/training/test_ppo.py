"""PPO maths against hand-computed values: GAE, Monte-Carlo returns, surrogate, normaliser, bootstrap."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from training.moe import ActorCritic, MoEConfig
from training.ppo import (
    PPO,
    EmpiricalNormalizer,
    PPOConfig,
    clipped_surrogate,
    compute_gae,
    compute_mc_returns,
    value_loss,
)

# One world, three steps, the episode fails after step 1 (worked by hand below).
R = torch.tensor([[1.0], [2.0], [3.0]])
V = torch.tensor([[0.5], [1.0], [1.5]])
D = torch.tensor([[0.0], [1.0], [0.0]])
LAST = torch.tensor([2.0])


def test_gae_hand_computed():
    """GAE on a 3-step rollout with a failure equals the values worked out by hand."""
    # t=2: delta = 3 + 0.9*2 - 1.5 = 3.3, A = 3.3
    # t=1: failure, delta = 2 - 1 = 1.0, A = 1.0
    # t=0: delta = 1 + 0.9*1.0 - 0.5 = 1.4, A = 1.4 + 0.9*0.8*1.0 = 2.12
    adv, ret = compute_gae(R, V, D, LAST, gamma=0.9, lam=0.8)
    torch.testing.assert_close(adv[:, 0], torch.tensor([2.12, 1.0, 3.3]))
    torch.testing.assert_close(ret[:, 0], torch.tensor([2.62, 2.0, 4.8]))


def test_mc_returns_hand_computed_and_equal_to_gae_lambda_one():
    """MC returns (zero after failure, V(s_T) at the end) match hand values and GAE with lambda = 1."""
    ret = compute_mc_returns(R, D, LAST, gamma=0.9)
    # G2 = 3 + 0.9*2 = 4.8; G1 = 2 (failure); G0 = 1 + 0.9*2 = 2.8
    torch.testing.assert_close(ret[:, 0], torch.tensor([2.8, 2.0, 4.8]))
    g = torch.Generator().manual_seed(0)
    r, v = torch.rand(7, 5, generator=g), torch.rand(7, 5, generator=g)
    d, last = (torch.rand(7, 5, generator=g) < 0.3).float(), torch.rand(5, generator=g)
    _, ret_gae = compute_gae(r, v, d, last, gamma=0.97, lam=1.0)
    torch.testing.assert_close(compute_mc_returns(r, d, last, 0.97), ret_gae)


def test_gae_lambda_zero_is_one_step_td():
    """With lambda = 0 the advantage is the one-step TD error r + gamma V' (1 - d) - V."""
    g = torch.Generator().manual_seed(1)
    r, v = torch.rand(6, 3, generator=g), torch.rand(6, 3, generator=g)
    d, last = (torch.rand(6, 3, generator=g) < 0.3).float(), torch.rand(3, generator=g)
    nxt = torch.cat([v[1:], last[None]])
    adv, _ = compute_gae(r, v, d, last, gamma=0.9, lam=0.0)
    torch.testing.assert_close(adv, r + 0.9 * nxt * (1 - d) - v)


def test_clipped_surrogate_and_value_loss_hand_computed():
    """Clipped surrogate picks the pessimistic term; value loss is 0.5 * MSE (and its clipped max)."""
    old = torch.zeros(3)
    logp = torch.log(torch.tensor([1.5, 0.5, 1.1]))  # ratios 1.5, 0.5, 1.1
    adv = torch.tensor([1.0, -1.0, 2.0])
    # min(1.5*1, 1.2*1) = 1.2; min(0.5*-1, 0.8*-1) = -0.8; min(2.2, 2.2) = 2.2 -> mean 0.8667
    torch.testing.assert_close(clipped_surrogate(logp, old, adv, 0.2), torch.tensor(-(1.2 - 0.8 + 2.2) / 3))
    v, v_old, ret = torch.tensor([1.0, 3.0]), torch.tensor([0.0, 2.9]), torch.tensor([2.0, 2.0])
    torch.testing.assert_close(value_loss(v, v_old, ret, None), torch.tensor(0.5 * (1.0 + 1.0) / 2))
    # clipped: v_clip = [0.2, 3.0] -> errors max(1, 3.24) and max(1, 1) -> 0.5 * (3.24 + 1) / 2
    torch.testing.assert_close(value_loss(v, v_old, ret, 0.2), torch.tensor(0.5 * (3.24 + 1.0) / 2))


def test_normalizer_matches_numpy_over_batches():
    """Running mean/var merged over uneven batches equals numpy's over the concatenation."""
    rng = np.random.default_rng(0)
    batches = [rng.normal(3.0, 2.0, size=(n, 4)) for n in (5, 17, 1, 40)]
    norm = EmpiricalNormalizer(4, clip=100.0, eps=0.0)
    for b in batches:
        norm.update(torch.tensor(b, dtype=torch.float32))
    allx = np.concatenate(batches).astype(np.float32).astype(np.float64)
    np.testing.assert_allclose(norm.mean.numpy(), allx.mean(0), rtol=1e-9)
    np.testing.assert_allclose(norm.var.numpy(), allx.var(0), rtol=1e-7)
    x = torch.tensor(allx[:3], dtype=torch.float32)
    want = (allx[:3] - allx.mean(0)) / allx.std(0)
    np.testing.assert_allclose(norm(x).numpy(), want, rtol=1e-4, atol=1e-5)


def test_time_limit_bootstrap_folds_value_into_reward():
    """process_env_step adds gamma * V(final obs) where truncated, nothing where failed or running."""
    torch.manual_seed(0)
    ac = ActorCritic(4, 2, MoEConfig(kind="mlp", mlp_hidden=(8,)))
    ppo = PPO(ac, PPOConfig(num_steps=1, gamma=0.9), nworld=3, device="cpu")
    obs, final = torch.randn(3, 4), torch.randn(3, 4)
    ppo.act(obs)
    dones = torch.tensor([True, True, False])
    trunc = torch.tensor([True, False, False])
    ppo.process_env_step(torch.ones(3), dones, trunc, final)
    with torch.no_grad():
        vf = ac.value(final)
    torch.testing.assert_close(ppo.storage.rewards[0], torch.tensor([1 + 0.9 * vf[0].item(), 1.0, 1.0]))
    torch.testing.assert_close(ppo.storage.dones[0], torch.tensor([1.0, 1.0, 0.0]))


def test_update_improves_a_bandit():
    """A few PPO updates raise the mean action toward the rewarded direction of a one-step bandit."""
    torch.manual_seed(0)
    ac = ActorCritic(
        2, 1, MoEConfig(kind="moe", num_experts=2, expert_hidden=(16,), gate_hidden=(16,), init_log_std=-1.0)
    )
    cfg = PPOConfig(num_steps=4, num_epochs=4, num_minibatches=2, lr=3e-3, mean_penalty=0.0)
    ppo = PPO(ac, cfg, nworld=64, device="cpu")
    ppo.generator.manual_seed(0)
    obs = torch.zeros(64, 2)
    start = ac.actor(obs[:1]).item()
    for _ in range(15):
        for _ in range(cfg.num_steps):
            a = ppo.act(obs)
            ppo.process_env_step(a[:, 0], torch.ones(64, dtype=torch.bool), torch.zeros(64, dtype=torch.bool), obs)
        ppo.compute_returns(obs)
        ppo.update()
    assert ac.actor(obs[:1]).item() > start + 0.3


def test_std_learns_at_its_own_rate_down_to_its_floor():
    """With std_lr the log-std keeps its own fixed rate under the adaptive schedule; a reward that pays for
    quiet actions (as r_smooth does) lowers it, and min_log_std bounds it."""
    torch.manual_seed(0)
    ac = ActorCritic(2, 3, MoEConfig(num_experts=2, expert_hidden=(16,), gate_hidden=(16,), init_log_std=-1.0))
    cfg = PPOConfig(num_steps=4, num_epochs=4, num_minibatches=2, lr=3e-4, std_lr=2e-2, min_log_std=-1.3)
    ppo = PPO(ac, cfg, nworld=64, device="cpu")
    ppo.generator.manual_seed(0)
    obs = torch.zeros(64, 2)
    lrs = set()
    for _ in range(10):
        for _ in range(cfg.num_steps):
            a = ppo.act(obs)
            done = torch.ones(64, dtype=torch.bool)
            ppo.process_env_step(-a.square().sum(-1), done, torch.zeros(64, dtype=torch.bool), obs)
        ppo.compute_returns(obs)
        ppo.update()
        lrs.add(ppo.lr)
    groups = ppo.actor_opt.param_groups
    assert len(groups) == 2 and groups[1]["params"][0] is ac.log_std
    assert len(lrs) > 1 and groups[1]["lr"] == 2e-2  # the schedule moved the actor's rate only
    assert torch.allclose(ac.log_std.detach(), torch.full((3,), -1.3))  # lowered to the floor, not past it


def test_critic_health_hand_computed():
    """The update reports the stored rollout's explained variance 1 - Var(G - V) / Var(G) (unbiased variances),
    mean V and mean G: worked by hand on a 2-step, 2-world rollout."""
    ac = ActorCritic(2, 1, MoEConfig(num_experts=2, expert_hidden=(8,), gate_hidden=(8,)))
    ppo = PPO(ac, PPOConfig(num_steps=2, num_minibatches=1, num_epochs=1), nworld=2, device="cpu")
    ppo.storage.returns.copy_(torch.tensor([[1.0, 2.0], [3.0, 6.0]]))  # mean 3, Var = (4+1+0+9)/3 = 14/3
    ppo.storage.values.copy_(torch.tensor([[1.0, 3.0], [3.0, 5.0]]))  # G - V = 0, -1, 0, 1: Var = 2/3
    ev, v_mean, g_mean = ppo.critic_health().tolist()
    assert abs(ev - (1.0 - (2.0 / 3.0) / (14.0 / 3.0))) < 1e-6  # 6/7
    assert abs(v_mean - 3.0) < 1e-6 and abs(g_mean - 3.0) < 1e-6


def test_adam_eps_follows_the_config_and_old_configs_keep_torchs():
    """Both optimisers run PPOConfig.adam_eps, also after loading a state saved with another epsilon; a config
    saved before the field existed resumes with the 1e-8 it ran."""
    import dataclasses

    from training.config import RunConfig
    from training.runner import config_from_dict

    ac = ActorCritic(2, 1, MoEConfig(num_experts=2, expert_hidden=(8,), gate_hidden=(8,)))
    old = PPO(ac, PPOConfig(adam_eps=1e-8), nworld=4, device="cpu")
    new = PPO(ac, PPOConfig(), nworld=4, device="cpu")
    assert PPOConfig().adam_eps == 1e-5
    new.load_state_dict(old.state_dict())
    assert {g["eps"] for opt in (new.actor_opt, new.critic_opt) for g in opt.param_groups} == {1e-5}
    saved = dataclasses.asdict(RunConfig())
    del saved["ppo"]["adam_eps"]
    assert config_from_dict(saved).ppo.adam_eps == 1e-8
    assert config_from_dict(dataclasses.asdict(RunConfig())).ppo.adam_eps == 1e-5


def test_set_actor_lr_keeps_a_captured_rate_tensor_and_fixed_groups():
    """set_actor_lr writes into the device tensor a captured update reads (same object) and leaves a learned
    std's fixed-rate group and the critic alone."""
    ac = ActorCritic(2, 1, MoEConfig(num_experts=2, expert_hidden=(8,), gate_hidden=(8,), learn_std=True))
    ppo = PPO(ac, PPOConfig(std_lr=3e-3), nworld=4, device="cpu")
    g0, g_std = ppo.actor_opt.param_groups
    g0["lr"] = rate = torch.tensor(3e-4)  # as `_fit_optimizers` leaves it for a captured update
    ppo.set_actor_lr(1e-5)
    assert g0["lr"] is rate and abs(float(rate) - 1e-5) < 1e-12
    assert g_std["lr"] == 3e-3 and ppo.critic_opt.param_groups[0]["lr"] == 1e-3
    g0["lr"] = 3e-4  # an eager update's float rate is replaced
    ppo.set_actor_lr(2e-5)
    assert g0["lr"] == 2e-5


def test_values_are_bounded_by_the_discounted_reward_range_where_they_enter_returns():
    """With rewards in [0, 1] and gamma 0.9 every value lies in [0, 10]: a critic that predicts 50 bootstraps a
    time limit with 0.9 * 10 and ends the rollout at 10; GAE runs on the clamped V(s_t) while the stored V_old
    stays raw; returns never leave [0, 10]. Unbounded (and for resumes of configs saved before the field; not
    their warm starts) all stay raw."""
    import dataclasses

    from training.config import RunConfig, warm_start_config
    from training.runner import config_from_dict

    ac = ActorCritic(4, 2, MoEConfig(kind="mlp", mlp_hidden=(8,)))
    ac.value = lambda obs: torch.full((obs.shape[0],), 50.0)  # an over-estimating critic
    raw = torch.tensor([[-3.0, 20.0], [4.0, 50.0], [12.0, 1.0]])  # V_old of 3 steps x 2 worlds
    rewards = torch.tensor([[1.0, 0.5], [0.0, 1.0], [1.0, 1.0]])
    out = {}
    for bound in (True, False):
        ppo = PPO(ac, PPOConfig(num_steps=3, gamma=0.9, lam=0.8, bound_values=bound), nworld=2, device="cpu",
                  reward_range=(0.0, 1.0))
        assert ppo.value_range == (pytest.approx((0.0, 10.0)) if bound else None)
        for t in range(3):
            ppo.act(torch.randn(2, 4))
            ppo._pending["values"] = raw[t]
            trunc = torch.tensor([t == 1, False])
            ppo.process_env_step(rewards[t], trunc, trunc, torch.randn(2, 4))
        ppo.compute_returns(torch.randn(2, 4))
        out[bound] = ppo.storage
        torch.testing.assert_close(ppo.storage.values, raw)
    folded = rewards.clone()
    folded[1, 0] += 0.9 * 10.0  # the truncated step: r + gamma * min(50, 10)
    dones = torch.tensor([[0.0, 0.0], [1.0, 0.0], [0.0, 0.0]])
    adv, ret = compute_gae(folded, raw.clamp(0.0, 10.0), dones, torch.tensor([10.0, 10.0]), 0.9, 0.8)
    torch.testing.assert_close(out[True].advantages, adv)
    torch.testing.assert_close(out[True].returns, ret)
    assert float(out[True].returns.min()) >= 0.0 and float(out[True].returns.max()) <= 10.0 + 1e-5
    folded[1, 0] = rewards[1, 0] + 0.9 * 50.0
    adv, ret = compute_gae(folded, raw, dones, torch.tensor([50.0, 50.0]), 0.9, 0.8)
    torch.testing.assert_close(out[False].returns, ret)
    assert float(out[False].returns.max()) > 10.0
    saved = dataclasses.asdict(RunConfig())
    assert PPOConfig().bound_values and config_from_dict(saved).ppo.bound_values
    del saved["ppo"]["bound_values"]
    assert not config_from_dict(saved).ppo.bound_values  # a resume runs as it ran
    assert warm_start_config(RunConfig(), saved, []).ppo.bound_values  # a warm start takes the new default
