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


def _torch_step(env: WalkEnv, actions: torch.Tensor, starts: torch.Tensor, acc: dict) -> tuple:
    """The control step as it was before the fused kernels (torch ops between the env's Warp stages), with the
    start frames of finished worlds given; statistics go to `acc` (torch sums per step, as before)."""
    c = env.cfg.action_filter
    env.act_prev.copy_(env.act)
    env.act.mul_(c).add_(actions.clamp(-1.0, 1.0), alpha=1.0 - c)
    env.tau[:, 6:].copy_(env.act * env.tau_scale)
    env._physics()
    env.ep_step.add_(1)
    env.ref_time.add_(env.frames_per_step)
    env._reward()
    code = env.done.clone()
    done, truncated = code != 0, code == 2
    env.ep_return += env.reward
    acc["stats"] += torch.cat(
        [
            torch.stack(
                [
                    done.sum(),
                    (code == 1).sum(),
                    truncated.sum(),
                    (code == 3).sum(),
                    env.reward.sum(),
                    torch.where(done, env.ep_step, 0).sum(),
                ]
            ).double(),
            env.terms.sum(0).double(),
            torch.where(done, env.ep_return, 0.0).sum()[None],
            torch.where(done, env.start_weight * env.ep_return, 0.0).sum()[None],
            torch.where(done, env.start_weight, 0.0).sum()[None],
        ]
    )
    env.ep_return.masked_fill_(done, 0.0)
    env.counts.index_add_(0, env.ep_start.long(), torch.where(done, env.ep_step, 0).double())
    env._observe()
    final_obs = env.obs.clone()
    idx = starts.long()
    cdf = env.cdf
    p = (cdf[idx] - torch.where(idx > 0, cdf[(idx - 1).clamp(min=0)], 0.0)) / cdf[-1]
    env.start.copy_(torch.where(done, starts, env.start))
    env.start_weight.copy_(torch.where(done, 1.0 / (p * env.nvalid), env.start_weight))
    env._reset_done()
    env._observe()
    return env.obs.clone(), env.reward.clone(), done, truncated, final_obs, env.terms.clone(), code


def test_fused_step_matches_the_torch_step():
    """The fused Warp control step (action filter, statistics, sampler in kernels/episode.py) gives the old torch
    step's observations, rewards, masks, final observations, torques, returns, counts and statistics over steps
    with failures, time limits and a non-finite world: bit for bit (only the statistics' summation order differs)."""
    import warp as wp

    from warp_boxloco.motion.corpus import synthesize_corpus

    topo = Topology.from_spec(load_spec())
    lib = ReferenceLibrary.from_clips([c.to_qpos() for c in synthesize_corpus(0.5, seed=3)], 30.0, topo)
    cfg = WalkEnvConfig(episode_seconds=0.2, max_root_err=0.08)  # 6-step episodes, early failures
    fused, ref = (WalkEnv(cfg, lib, nworld=6, device="cpu", seed=0) for _ in range(2))
    starts = torch.tensor([10, 20, 30, 40, 50, 60])
    for e in (fused, ref):
        e.reset(starts)
        e.pop_stats()
    acc = {"stats": torch.zeros(len(ref.stat_keys), dtype=torch.float64)}
    g = torch.Generator().manual_seed(1)
    seen = set()
    for t in range(12):
        a = torch.rand(6, fused.nact, generator=g) * 2.4 - 1.2  # beyond [-1, 1]: the clamp matters
        if t == 3:
            for e in (fused, ref):
                wp.to_torch(e.state.qvel)[4, 12] = float("nan")
        obs, reward, done, extras = fused.step(a)
        got = (obs, reward, done, extras["truncated"], extras["final_obs"], extras["terms"], extras["code"])
        want = _torch_step(ref, a, fused.start.clone(), acc)
        names = ("obs", "reward", "done", "truncated", "final_obs", "terms", "code")
        for name, x, y in zip(names, got, want, strict=True):
            assert torch.equal(x, y), f"step {t}: {name}"
        for name in ("tau", "act", "ep_return", "start_weight", "counts", "ep_step", "ref_time", "pd_target"):
            assert torch.equal(getattr(fused, name), getattr(ref, name)), f"step {t}: {name}"
        assert bool(fused.start_valid[fused.start[done].long()].all())
        seen.update(extras["code"].tolist())
    assert {1, 2, 3} <= seen
    stats = fused.pop_stats()
    # the old step summed float32 rewards and terms over worlds per step; the fused one sums float64 per world
    got = torch.tensor([stats[k] for k in fused.stat_keys], dtype=torch.float64)
    torch.testing.assert_close(got, acc["stats"], rtol=1e-6, atol=1e-6)
    assert stats["steps"] == 12 * 6


def test_captured_step_replays_the_eager_step():
    """The control step captured as one graph (CUDA's path; here Warp's experimental CPU capture, skipped where
    unsupported) replays the eager step: same observations, statistics and sampler state, with the sampler
    rebuilt in place between replays."""
    import warp as wp

    from warp_boxloco.motion.corpus import synthesize_corpus

    topo = Topology.from_spec(load_spec())
    lib = ReferenceLibrary.from_clips([c.to_qpos() for c in synthesize_corpus(0.5, seed=3)], 30.0, topo)
    cfg = WalkEnvConfig(episode_seconds=0.2, max_root_err=0.1)
    eager, graphed = (WalkEnv(cfg, lib, nworld=4, device="cpu", seed=5) for _ in range(2))
    try:
        with wp.ScopedCapture(device="cpu"):
            pass
    except Exception as exc:  # noqa: BLE001
        pytest.skip(f"no CPU graph capture in this Warp: {exc}")
    graphed._use_graph = True
    for e in (eager, graphed):
        e.reset()
    g = torch.Generator().manual_seed(2)
    for t in range(9):
        a = torch.rand(4, eager.nact, generator=g) * 2.0 - 1.0
        for e in (eager, graphed):
            e.step(a)
            if t % 3 == 2:
                e.update_sampler()
        for name in ("obs", "final_obs", "reward", "done_mask", "start", "start_weight", "counts", "pd_target"):
            assert torch.equal(getattr(eager, name), getattr(graphed, name)), f"step {t}: {name}"
    assert list(graphed._graphs) == [(True, True)]
    assert eager.pop_stats() == graphed.pop_stats()


def test_solver_settings_reach_the_model_and_older_configs_keep_theirs(env):
    """The env's PGS cap and stop go to its model; sweeps never exceed the cap; a config saved before these
    fields existed (session 8's shipped policy) rebuilds with the simulator defaults it was trained with."""
    import dataclasses

    from training.config import RunConfig
    from training.runner import config_from_dict

    cfg = env.cfg
    assert (env.model.arrays.solver_iterations, env.model.arrays.solver_tolerance) == pytest.approx(
        (cfg.solver_iterations, cfg.solver_tolerance))
    env.reset(torch.tensor([10, 20, 30, 40]))
    for _ in range(3):
        env.step(torch.zeros(4, env.nact), auto_reset=False)
    a = env.state.arrays
    sweeps = a.group_sweeps.numpy()
    used = np.concatenate([sweeps[:k, w] for w, k in enumerate(a.ngroup.numpy()) if k > 0])
    assert used.size > 0 and 1 <= used.min() and used.max() <= cfg.solver_iterations
    saved = dataclasses.asdict(RunConfig())
    assert config_from_dict(saved).env.solver_iterations == WalkEnvConfig().solver_iterations
    for k in ("solver_iterations", "solver_tolerance"):
        del saved["env"][k]
    old = config_from_dict(saved).env
    assert (old.solver_iterations, old.solver_tolerance) == (30, 1.0e-5)
    with pytest.raises(ValueError, match="solver_iterations"):
        WalkEnvConfig(solver_iterations=0)


def test_sixty_hz_control_steps_half_a_reference_frame(env):
    """At 60 Hz (the paper's rate) a control step is 2 physics steps and half a 30-fps frame: the target after a
    reset is the midpoint of two frames (root position linear, hand-computed), after one step the next frame
    exactly; a rate that is no whole fraction of the 120-Hz physics is refused."""
    import warp as wp

    fast = WalkEnv(WalkEnvConfig(policy_hz=60.0), env.library, nworld=2, device="cpu", seed=0)
    assert fast.substeps == 2 and fast.frames_per_step == 0.5 and env.substeps == 4
    starts = torch.tensor([10, 50])
    fast.reset(starts)
    q = env.library.qpos
    mid = 0.5 * (q[[10, 50], 0:3] + q[[11, 51], 0:3])
    np.testing.assert_allclose(fast.ref_next_t[:, 0:3].numpy(), mid, rtol=0, atol=1e-6)
    t0 = wp.to_torch(fast.state.qpos)[:, 0:3].clone()
    fast.step(torch.zeros(2, fast.nact), auto_reset=False)
    np.testing.assert_allclose(fast.ref_time.numpy() - starts.numpy(), 0.5, atol=1e-6)
    np.testing.assert_allclose(fast.ref_next_t[:, 0:3].numpy(), q[[11, 51], 0:3], rtol=0, atol=1e-6)
    assert int(fast.ep_step[0]) == 1 and not torch.equal(wp.to_torch(fast.state.qpos)[:, 0:3], t0)
    with pytest.raises(ValueError, match="not a whole fraction"):
        WalkEnv(WalkEnvConfig(policy_hz=50.0), env.library, nworld=2, device="cpu", seed=0)


def test_lookahead_slots_follow_the_reference_after_resets_and_steps(env):
    """With lookahead points the first slots are the plain observation, bit for bit, and the 4 K slots after
    them the reference root 0.5 s, 1 s, ... beyond the next control step's frame (hand-computed from the
    library at 30 Hz control: start + 1 + 15 k frames), after a reset and after a step, also for a world
    that the step restarted."""
    import warp as wp

    cfg = WalkEnvConfig(lookahead_points=2, lookahead_spacing=0.5)
    look = WalkEnv(cfg, env.library, nworld=4, device="cpu", seed=0)
    assert look.nobs == env.nobs + 8 and look.nobs_base == env.nobs
    q = env.library.qpos

    def expected(frames: np.ndarray) -> np.ndarray:
        root = wp.to_torch(look.state.qpos)[:, :7].numpy().astype(np.float64)
        out = []
        for w, f in enumerate(frames):
            fw = np.array(
                [1 - 2 * (root[w, 5] ** 2 + root[w, 6] ** 2), 2 * (root[w, 4] * root[w, 5] + root[w, 3] * root[w, 6])]
            )
            yaw = np.arctan2(fw[1], fw[0])
            row = []
            for k in (1, 2):
                g = min(f + 1 + 15 * k, int(env.library.frame_clip_end[f]))
                r = q[g]
                fr = np.array([1 - 2 * (r[5] ** 2 + r[6] ** 2), 2 * (r[4] * r[5] + r[3] * r[6])])
                d = r[:2] - root[w, :2]
                c, s = np.cos(-yaw), np.sin(-yaw)
                dyaw = np.arctan2(fr[1], fr[0]) - yaw
                row += [c * d[0] - s * d[1], s * d[0] + c * d[1], np.cos(dyaw), np.sin(dyaw)]
            out.append(row)
        return np.array(out)

    starts = torch.tensor([10, 40, 70, 100])
    obs_plain, obs_look = env.reset(starts), look.reset(starts)
    assert torch.equal(obs_look[:, : env.nobs], obs_plain)
    np.testing.assert_allclose(obs_look[:, env.nobs :].numpy(), expected(starts.numpy()), atol=1e-4)
    wp.to_torch(look.state.qvel)[2, 10] = float("nan")  # world 2 is restarted by the step
    obs, _, done, _ = look.step(torch.zeros(4, look.nact))
    assert bool(done[2]) and not bool(done[0])
    frames = np.floor(look.ref_time.numpy() + 1e-6).astype(int)  # whole frames at 30 Hz control
    np.testing.assert_allclose(look.ref_time.numpy(), frames, atol=1e-5)
    np.testing.assert_allclose(obs[:, env.nobs :].numpy(), expected(frames), atol=1e-4)


def test_reward_range_holds_the_rewards_of_random_actions(env):
    """The per-step reward bound the critic's values are clamped by (`PPOConfig.bound_values`): [0, 1 + w_smooth]
    for the paper's non-negative weight; random actions (rough tracking, jerky residuals) stay inside it."""
    assert env.reward_range == (0.0, 1.0 + env.cfg.w_smooth)
    g = torch.Generator().manual_seed(5)
    env.reset(torch.tensor([3, 40, 77, 120]))
    for _ in range(4):
        _, reward, _, _ = env.step(torch.rand(4, env.nact, generator=g) * 2 - 1)
        lo, hi = env.reward_range
        assert bool(((reward >= lo) & (reward <= hi)).all()), reward
