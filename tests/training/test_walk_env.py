"""Walk environment on the simulator: zero-copy views, NaN worlds, adaptive start sampling, action path."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from training.envs.reference import ReferenceLibrary, Topology
from training.envs.walk import WalkEnv, WalkEnvConfig
from warp_boxloco.mjcf import load_spec


@pytest.fixture(scope="module")
def env() -> WalkEnv:
    from warp_boxloco.motion.corpus import synthesize_corpus

    topo = Topology.from_spec(load_spec())
    clips = synthesize_corpus(0.5, seed=3)
    lib = ReferenceLibrary.from_clips([c.to_qpos() for c in clips], 30.0, topo)
    return WalkEnv(WalkEnvConfig(), lib, nworld=4, device="cpu", seed=0)


def test_views_are_zero_copy(env):
    """Observation, reward and control tensors are views of the Warp arrays, not copies."""
    assert env.obs.data_ptr() == env.obs_wp.ptr and env.reward.data_ptr() == env.reward_wp.ptr
    assert env.tau.data_ptr() == env.control.tau_residual.ptr
    env.reset()
    assert torch.equal(env.obs, torch.from_numpy(env.obs_wp.numpy()))


def test_nan_world_is_reset_and_counted(env):
    """A world whose state is NaN is flagged, reset to a reference frame and counted; others continue."""
    import warp as wp

    env.reset(torch.tensor([10, 20, 30, 40]))
    env.pop_stats()
    qpos, qvel = wp.to_torch(env.state.qpos), wp.to_torch(env.state.qvel)
    qvel[2, 10] = float("nan")  # a diverged velocity: the simulator flags the world and parks it
    before = qpos.clone()
    obs, reward, done, extras = env.step(torch.zeros(4, env.nact))
    assert extras["code"].tolist()[2] == 3 and bool(done[2]) and reward[2].item() == 0.0
    assert env.pop_stats()["nonfinite"] == 1.0
    assert torch.isfinite(obs).all() and torch.isfinite(qpos).all()
    start = int(env.ep_start[2])
    np.testing.assert_array_equal(qpos[2].numpy(), env.library.qpos[start])
    assert int(env.ep_step[2]) == 0 and int(env.state.flags.numpy()[2]) == 0
    assert not torch.equal(qpos[0], before[0])  # the healthy worlds were stepped, not reset
    assert int(env.ep_step[0]) == 1


def test_residual_torque_is_filtered_and_scaled(env):
    """tau_residual = limit * (0.3 * previous + 0.7 * action) per dof, the limits from the MJCF."""
    env.reset()
    spec = load_spec()
    a1 = torch.full((4, env.nact), 0.5)
    a2 = torch.full((4, env.nact), -1.0)
    env.step(a1, auto_reset=False)
    env.step(a2, auto_reset=False)
    want = torch.tensor(spec.dof_taumax[6:], dtype=torch.float32) * (0.3 * 0.7 * 0.5 + 0.7 * -1.0)
    torch.testing.assert_close(env.tau[0, 6:], want)
    assert not env.tau[:, :6].any()


def test_adaptive_start_sampling_favours_short_episodes(env):
    """Start frames are drawn ∝ 1/count over valid training frames (empirical frequencies match)."""
    valid = env.start_valid.clone()
    counts = torch.ones_like(env.counts)
    counts[: env.library.nframe // 2] = 9.0  # first half: long episodes started there
    env.counts.copy_(counts)
    env.update_sampler()
    p = env.start_probabilities()
    want = torch.where(valid, 1.0 / counts, 0.0)
    torch.testing.assert_close(p, want / want.sum())
    draws, weights = [], []
    for _ in range(200):
        env._sample_starts()
        draws.append(env.start.clone())
        weights.append(env.start_weight.clone())
    s = torch.cat(draws).long()
    assert bool(valid[s].all())
    frac_first = (s < env.library.nframe // 2).double().mean().item()
    expect = (want[: env.library.nframe // 2].sum() / want.sum()).item()
    assert abs(frac_first - expect) < 0.05  # 800 draws: ~4 sigma
    # importance weights uniform/p: exact per frame, and E_p[u/p] = 1
    wts = torch.cat(weights)
    torch.testing.assert_close(wts, 1.0 / (p[s].double() * int(valid.sum())))
    assert abs(wts.mean().item() - 1.0) < 0.1


def test_gain_scale_sets_per_world_gains_and_stiffens_tracking(env):
    """gain_scale multiplies the MJCF's kp and kd on the model; with zero residual x2 holds the pose closer."""
    spec = load_spec()
    np.testing.assert_allclose(env.model.per_world("dof_kp").numpy()[0], spec.dof_kp * env.cfg.gain_scale, rtol=1e-6)
    np.testing.assert_allclose(env.model.per_world("dof_kd").numpy()[0], spec.dof_kd * env.cfg.gain_scale, rtol=1e-6)
    soft = WalkEnv(WalkEnvConfig(gain_scale=1.0), env.library, nworld=4, device="cpu", seed=0)
    np.testing.assert_allclose(soft.model.per_world("dof_kp").numpy()[0], spec.dof_kp, rtol=1e-6)
    starts = torch.tensor([10, 20, 30, 40])
    err = []  # summed joint error sum sin^2(angle / 2) = -ln(r_joint) / k_joint
    for e in (soft, env):
        e.reset(starts)
        for _ in range(6):  # 0.2 s: the soft character sags under its weight
            _, _, _, extras = e.step(torch.zeros(4, e.nact), auto_reset=False)
        err.append((-extras["terms"][:, 0].log() / e.cfg.k_joint).mean().item())
    assert env.cfg.gain_scale == 2.0 and err[1] < 0.5 * err[0]
    with pytest.raises(ValueError, match="gain_scale"):
        WalkEnvConfig(gain_scale=0.0)
