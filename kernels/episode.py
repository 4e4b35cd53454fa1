"""Per-world episode bookkeeping of the tracking tasks: action filter, statistics, start-frame sampling.

These kernels replace the torch ops that ran between the simulator and the observation on every
control step, so that one control step (action in -> substeps -> reward -> statistics -> resets ->
observation) is a fixed sequence of Warp launches that CUDA captures as one graph:

* `action_filter`: the residual-action low-pass filter f <- c f + (1 - c) clamp(a, -1, 1), its scaling
  by the per-dof torque limits into the simulator's residual torque, and the episode clocks;
* `episode_stats`: done / truncated masks, the episode return, per-world running sums of the logged
  statistics (summed over worlds once per iteration, so no atomics on hot addresses and no host sync)
  and the adaptive sampler's episode-length counts per start frame;
* `sample_starts`: new start frames of finished worlds drawn from the cumulative start weights
  (inverse-CDF, the same `searchsorted(right=True)` rule as torch) with one counter-based random
  stream per world, and the importance weight uniform / sampled of each draw.

Per-world statistic slots (`stats_out` columns), in order: episodes, failures, timeouts, nonfinite,
reward, ep_len, r_joint, r_trans, r_orient, r_smooth, ep_return, w_return, w. Slots 1-3 are indexed
by the done code itself (kernels/reward.py: 1 failure, 2 time limit, 3 non-finite).
"""

from __future__ import annotations

import warp as wp

wp.set_module_options({"enable_backward": False})

NSTAT = wp.constant(13)


@wp.func
def uniform64(state: wp.uint32) -> tuple[wp.float64, wp.uint32]:
    """A uniform double in [0, 1) with 53 random bits (two 32-bit draws, numpy's rule), and the new state."""
    s = state
    a = wp.randu(s) >> wp.uint32(5)  # 27 bits
    b = wp.randu(s) >> wp.uint32(6)  # 26 bits
    u = (wp.float64(a) * wp.float64(67108864.0) + wp.float64(b)) / wp.float64(9007199254740992.0)
    return u, s


@wp.kernel
def rng_init(
    # Parameters:
    seed: int,
    # Out:
    rng_out: wp.array[int],
):
    """One random stream per world (its 32-bit state stored as int32)."""
    w = wp.tid()
    rng_out[w] = int(wp.rand_init(seed, w))


@wp.kernel
def action_filter(
    # Model:
    tau_scale: wp.array[float],
    # Parameters:
    keep: float,
    gain: float,
    frames_per_step: float,
    # Policy in:
    action_in: wp.array2d[float],
    # Task in and out:
    act_out: wp.array2d[float],
    act_prev_out: wp.array2d[float],
    ep_step_out: wp.array[int],
    ref_time_out: wp.array[float],
    # Control out:
    tau_out: wp.array2d[float],
):
    """f_prev <- f, f <- keep f + gain clamp(a, -1, 1), tau[6:] <- f * limit; advance the episode clocks."""
    w = wp.tid()
    nact = act_out.shape[1]
    off = tau_out.shape[1] - nact  # the free root's 6 dofs get no residual
    for i in range(nact):
        f = act_out[w, i]
        act_prev_out[w, i] = f
        # torch's act.mul_(keep).add_(a, alpha=gain) rounds f * keep, then adds gain * a in one fused
        # multiply-add; the product of two floats is exact in double, so this rounds as torch did
        fk = f * keep
        f = float(wp.float64(fk) + wp.float64(gain) * wp.float64(wp.clamp(action_in[w, i], -1.0, 1.0)))
        act_out[w, i] = f
        tau_out[w, off + i] = f * tau_scale[i]
    ep_step_out[w] = ep_step_out[w] + 1
    ref_time_out[w] = ref_time_out[w] + frames_per_step


@wp.kernel
def episode_stats(
    # Parameters:
    train: int,
    # Task in:
    code_in: wp.array[int],
    reward_in: wp.array[float],
    terms_in: wp.array2d[float],
    ep_step_in: wp.array[int],
    ep_start_in: wp.array[int],
    start_weight_in: wp.array[wp.float64],
    # Out:
    done_out: wp.array[wp.bool],
    truncated_out: wp.array[wp.bool],
    # Task in and out:
    ep_return_out: wp.array[wp.float64],
    stats_out: wp.array2d[wp.float64],
    counts_out: wp.array[wp.float64],
):
    """Masks, episode return and this world's running statistic sums after the reward of one control step."""
    w = wp.tid()
    code = code_in[w]
    done = code != 0
    done_out[w] = done
    truncated_out[w] = code == 2
    ret = ep_return_out[w] + wp.float64(reward_in[w])
    stats_out[w, 4] = stats_out[w, 4] + wp.float64(reward_in[w])
    for c in range(4):
        stats_out[w, 6 + c] = stats_out[w, 6 + c] + wp.float64(terms_in[w, c])
    if done:
        length = wp.float64(ep_step_in[w])
        sw = start_weight_in[w]
        stats_out[w, 0] = stats_out[w, 0] + wp.float64(1.0)
        stats_out[w, code] = stats_out[w, code] + wp.float64(1.0)
        stats_out[w, 5] = stats_out[w, 5] + length
        stats_out[w, 10] = stats_out[w, 10] + ret
        stats_out[w, 11] = stats_out[w, 11] + sw * ret
        stats_out[w, 12] = stats_out[w, 12] + sw
        if train != 0:  # episode lengths started at each frame: the adaptive sampler's counts
            wp.atomic_add(counts_out, ep_start_in[w], length)
        ret = wp.float64(0.0)
    ep_return_out[w] = ret


@wp.kernel
def sample_starts(
    # Sampler:
    cdf: wp.array[wp.float64],
    last_valid: int,
    nvalid: int,
    # Parameters:
    force: int,
    # World in:
    code_in: wp.array[int],
    # Out:
    rng_out: wp.array[int],
    start_out: wp.array[int],
    start_weight_out: wp.array[wp.float64],
):
    """New start frame of world w (if it is done, or `force`): P(frame) = cdf increment / cdf[-1]."""
    w = wp.tid()
    if force == 0 and code_in[w] == 0:
        return
    u, s = uniform64(wp.uint32(rng_out[w]))
    rng_out[w] = int(s)
    nf = cdf.shape[0]
    total = cdf[nf - 1]
    x = u * total
    # first index with cdf[i] > x (torch.searchsorted(..., right=True))
    lo = int(0)  # noqa: UP018 - Warp: a dynamic (mutable) variable
    hi = int(nf)  # noqa: UP018
    while lo < hi:
        mid = (lo + hi) // 2
        if cdf[mid] > x:
            hi = mid
        else:
            lo = mid + 1
    idx = wp.min(lo, last_valid)
    below = wp.float64(0.0)
    if idx > 0:
        below = cdf[idx - 1]
    p = (cdf[idx] - below) / total
    start_out[w] = idx
    # importance weight uniform / sampled probability (the log's returns under uniform starts)
    start_weight_out[w] = wp.float64(1.0) / (p * wp.float64(nvalid))
