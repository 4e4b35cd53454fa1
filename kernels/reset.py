"""Per-world episode resets on the device: worlds whose done code is non-zero restart at a sampled frame.

The character is put exactly on the reference (pose and finite-difference velocity) of the sampled
start frame, the episode counters restart and the residual-action filter is cleared. Worlds that
are still running are untouched, so no host round trip or per-world launch is needed.
"""

from __future__ import annotations

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.kernel
def reset_worlds(
    # Reference (whole corpus, frames stacked):
    ref_qpos: wp.array2d[float],
    ref_qvel: wp.array2d[float],
    frame_clip_end: wp.array[int],
    # World in:
    done_in: wp.array[int],
    start_in: wp.array[int],
    # State out:
    qpos_out: wp.array2d[float],
    qvel_out: wp.array2d[float],
    flags_out: wp.array[int],
    # Task out:
    ref_time_out: wp.array[float],
    clip_end_out: wp.array[int],
    ep_step_out: wp.array[int],
    ep_start_out: wp.array[int],
    act_out: wp.array2d[float],
    act_prev_out: wp.array2d[float],
):
    """Restart world w at frame start_in[w] if done_in[w] != 0."""
    w = wp.tid()
    if done_in[w] == 0:
        return
    f = start_in[w]
    for i in range(qpos_out.shape[1]):
        qpos_out[w, i] = ref_qpos[f, i]
    for i in range(qvel_out.shape[1]):
        qvel_out[w, i] = ref_qvel[f, i]
    for i in range(act_out.shape[1]):
        act_out[w, i] = 0.0
        act_prev_out[w, i] = 0.0
    flags_out[w] = 0  # the simulator's sticky status bits start clean with the episode
    ref_time_out[w] = float(f)
    clip_end_out[w] = frame_clip_end[f]
    ep_step_out[w] = 0
    ep_start_out[w] = f
