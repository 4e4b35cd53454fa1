"""The captured PPO minibatch update (PPOConfig.update_graph): its device-side adaptive rate against the host
rule and hand-computed rates, optimiser state moving between eager and graphed learners, and (CUDA) the graphed
update against the eager one on the same rollout."""

from __future__ import annotations

import pytest
import torch

from training.moe import ActorCritic, MoEConfig
from training.ppo import PPO, PPOConfig

NET = MoEConfig(num_experts=2, expert_hidden=(16,), gate_hidden=(16,), init_log_std=-1.0)


def _learner(device: str, nworld: int = 64, **kw) -> PPO:
    torch.manual_seed(0)
    ac = ActorCritic(3, 2, NET).to(device)
    cfg = PPOConfig(**({"num_steps": 4, "num_epochs": 3, "num_minibatches": 4} | kw))
    ppo = PPO(ac, cfg, nworld=nworld, device=device)
    ppo.generator.manual_seed(0)
    return ppo


def _fill(ppo: PPO, seed: int) -> None:
    """One rollout of a bandit that pays for pushing action 0 up (the same data for every learner)."""
    g = torch.Generator().manual_seed(seed)
    n = ppo.storage.nworld
    for _ in range(ppo.cfg.num_steps):
        obs = torch.randn(n, 3, generator=g).to(ppo.device)
        a = ppo.act(obs)
        ppo.process_env_step(a[:, 0], torch.ones(n, dtype=torch.bool, device=ppo.device),
                             torch.zeros(n, dtype=torch.bool, device=ppo.device), obs)
    ppo.compute_returns(torch.zeros(n, 3, device=ppo.device))


@pytest.mark.parametrize(("kl", "expected"), [(0.05, 2e-4), (0.001, 4.5e-4), (0.02, 3e-4)])
def test_device_rate_follows_the_host_rule(kl, expected):
    """KL above 2x the target divides the rate by 1.5, below half multiplies it, in between keeps it (hand
    values from 3e-4 and desired_kl 0.02); the device rule equals the host one and leaves a fixed group alone."""
    host = _learner("cpu", std_lr=5e-2)
    dev = _learner("cpu", std_lr=5e-2)
    for g in dev.actor_opt.param_groups + dev.critic_opt.param_groups:  # as a graphed learner holds them
        if not g.get("fixed_lr", False):
            g["lr"] = torch.tensor(g["lr"], dtype=torch.float32)
    host._adapt_lr(kl)
    dev._adapt_lr_on_device(torch.tensor(kl))
    assert host.lr == pytest.approx(expected, rel=1e-12)
    assert float(dev.actor_opt.param_groups[0]["lr"]) == pytest.approx(expected, rel=1e-6)
    assert dev.actor_opt.param_groups[1]["lr"] == 5e-2  # the log-std's own fixed rate
    assert float(dev.critic_opt.param_groups[0]["lr"]) == pytest.approx(1e-3, rel=1e-6)  # adapt_value_lr off


def test_device_rate_clamps_and_scales_the_critic():
    """The bounds 1e-5 and 1e-2 hold, and with adapt_value_lr the critic's rate moves by the actor's factor."""
    for start, kl, expected in ((1.2e-5, 1.0, 1e-5), (9e-3, 0.0, 1e-2)):
        ppo = _learner("cpu", lr=start, adapt_value_lr=True)
        for g in ppo.actor_opt.param_groups + ppo.critic_opt.param_groups:
            g["lr"] = torch.tensor(g["lr"], dtype=torch.float32)
        ppo._adapt_lr_on_device(torch.tensor(kl))
        assert float(ppo.actor_opt.param_groups[0]["lr"]) == pytest.approx(expected, rel=1e-6)
        assert float(ppo.critic_opt.param_groups[0]["lr"]) == pytest.approx(1e-3 * expected / start, rel=1e-5)


def test_graphed_optimiser_state_loads_into_an_eager_learner():
    """A state saved by a graphed learner (device-tensor rates, capturable flag, device step counts) resumes
    eagerly with float rates, the flag off and host step counts, and trains on."""
    src = _learner("cpu")
    _fill(src, 1)
    src.update()
    state = src.state_dict()
    for key in ("actor_opt", "critic_opt"):
        for g in state[key]["param_groups"]:
            g["lr"], g["capturable"] = torch.tensor(g["lr"], dtype=torch.float32), True
    dst = _learner("cpu")
    dst.load_state_dict(state)
    for opt in (dst.actor_opt, dst.critic_opt):
        assert all(isinstance(g["lr"], float) and not g["capturable"] for g in opt.param_groups)
        assert all(st["step"].device.type == "cpu" for st in opt.state.values())
    _fill(dst, 2)
    dst.update()


def test_update_graph_on_the_cpu_is_the_eager_update():
    """The option only acts on CUDA: on the CPU the learner and its result are the eager ones, bit for bit."""
    a, b = _learner("cpu", update_graph=False), _learner("cpu", update_graph=True)
    assert not b.graphed
    for ppo in (a, b):
        _fill(ppo, 3)
        ppo.update()
    for pa, pb in zip(a.policy.parameters(), b.policy.parameters(), strict=True):
        assert torch.equal(pa, pb)


def test_graphed_data_path_equals_the_eager_minibatches():
    """The graphed update's plumbing on the CPU (where its body runs without a graph): minibatches gathered
    through the fixed index buffer from the storage's own tensors, over several rollouts, give bit for bit the
    eager loop's result with the same device-side rate rule."""
    eager, graphed = _learner("cpu"), _learner("cpu")
    for ppo in (eager, graphed):
        ppo.graphed = True  # as on CUDA, minus the capturable optimiser the CPU lacks
        for g in ppo.actor_opt.param_groups + ppo.critic_opt.param_groups:
            g["lr"] = torch.tensor(g["lr"], dtype=torch.float32)
    for it in range(3):
        for ppo in (eager, graphed):
            _fill(ppo, 30 + it)
        c = eager.cfg
        stats = [eager.minibatch_step(mb) for mb in eager.storage.minibatches(c.num_minibatches, c.num_epochs,
                                                                               eager.generator)]
        eager.storage.clear()
        got = graphed.update()
        want = torch.stack(stats).mean(0).tolist()
        assert [got[k] for k in ("loss/surrogate", "loss/value", "loss/mean_penalty", "approx_kl")] == want
    for pe, pg in zip(eager.policy.parameters(), graphed.policy.parameters(), strict=True):
        assert torch.equal(pe, pg)
    assert eager.lr == graphed.lr and eager.lr != 3e-4  # the schedule moved, the same way


@pytest.mark.cuda
def test_graphed_update_matches_the_eager_update_on_cuda():
    """Same weights, same rollouts: the graphed learner (3 eager warm-up minibatches, then the capture and its
    replays) ends where the eager one does, to float32 rounding of the device-side rates, and it did replay."""
    eager, graphed = _learner("cuda", update_graph=False), _learner("cuda", update_graph=True)
    assert graphed.graphed
    for it in range(3):  # 12 minibatches per update: the capture happens in the first
        for ppo in (eager, graphed):
            _fill(ppo, 10 + it)
            if it == 2:  # a new KL target after the capture: the replays must read it, not a baked constant
                ppo.set_kl_target(1e-7)
        le, lg = eager.update(), graphed.update()
        for k in le:
            assert lg[k] == pytest.approx(le[k], rel=1e-3, abs=1e-6), k
    assert graphed._graph.graph is not None and graphed._graph.eager_steps == 3
    assert graphed.lr == pytest.approx(eager.lr, rel=1e-5)
    for pe, pg in zip(eager.policy.parameters(), graphed.policy.parameters(), strict=True):
        torch.testing.assert_close(pg, pe, rtol=1e-4, atol=1e-6)
    # and the graphed state resumes eagerly, the eager state graphed
    again = _learner("cuda", update_graph=True)
    again.load_state_dict(eager.state_dict())
    assert all(isinstance(g["lr"], torch.Tensor) for g in again.actor_opt.param_groups)
    _fill(again, 20)
    again.update()
    with pytest.warns(UserWarning, match="do not divide"):
        odd = _learner("cuda", num_minibatches=3, update_graph=True)  # 4 x 64 samples
    assert not odd.graphed


def test_kl_target_falls_geometrically_and_both_rules_follow_it():
    """desired_kl_at: 0.02 up to the anneal's start, 0.02 * 0.1^(1/2) half way, 0.002 from its end (hand
    values); a KL of 0.005 raises the rate under the 0.02 target and cuts it under 0.002, host and device alike."""
    cfg = PPOConfig(desired_kl=0.02, desired_kl_final=0.002, kl_anneal_start=100, kl_anneal_end=300)
    for it, want in ((1, 0.02), (100, 0.02), (200, 0.006324555320336759), (300, 0.002), (5000, 0.002)):
        assert cfg.desired_kl_at(it) == pytest.approx(want, rel=1e-12), it
    assert PPOConfig().desired_kl_at(10**6) == 0.02  # no anneal by default
    for bad in ({"desired_kl_final": 0.0, "kl_anneal_end": 1}, {"desired_kl_final": 1e-3},
                {"desired_kl_final": 1e-3, "kl_anneal_start": 5, "kl_anneal_end": 5}):
        with pytest.raises(ValueError, match="desired_kl_final"):
            PPOConfig(**bad)
    for target, expected in ((0.02, 4.5e-4), (0.002, 2e-4)):
        host, dev = _learner("cpu"), _learner("cpu")
        for g in dev.actor_opt.param_groups:
            g["lr"] = torch.tensor(g["lr"], dtype=torch.float32)
        host.set_kl_target(target)
        dev.set_kl_target(target)
        host._adapt_lr(0.005)
        dev._adapt_lr_on_device(torch.tensor(0.005))
        assert host.lr == pytest.approx(expected, rel=1e-12)
        assert float(dev.actor_opt.param_groups[0]["lr"]) == pytest.approx(expected, rel=1e-6)
