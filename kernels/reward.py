"""Per-world tracking reward and termination of the walk task (paper section 4.2.1).

    r = exp(-k_joint ||q_ref (-) q||^2) * exp(-k_trans ||t_ref - t||^2) * exp(-k_orient ||d_ref (-) d||^2)
        + w_smooth * exp(-||a_t - a_{t-1}||^2)

with the paper's k = 3, 1, 2. The quaternion difference (-) is measured by the vector part of
q^-1 * q_ref (|xyz| = sin(angle / 2)), the released code's convention; a hinge is treated as the
rotation it is, so its term is sin^2(delta / 2). ||q_ref (-) q||^2 sums over all joints. The smoothness
term compares the filtered residual action (normalised units, the quantity the simulator applies)
between consecutive control steps.

Done codes written per world: 0 running, 1 failure (fall / tracking lost), 2 time limit (episode
length or end of the reference clip), 3 non-finite state (counted separately, treated as failure):
a non-finite or exploding qpos/qvel, or the simulator's FLAG_NAN bit (it parks such worlds at qpos0).
"""

from __future__ import annotations

import warp as wp

from kernels.observation import qdiff, qget

wp.set_module_options({"enable_backward": False})

DONE_RUNNING = wp.constant(0)
DONE_FAILURE = wp.constant(1)
DONE_TIMEOUT = wp.constant(2)
DONE_NONFINITE = wp.constant(3)


@wp.kernel
def reward_walk(
    # Model:
    ball_qadr: wp.array[int],
    hinge_qadr: wp.array[int],
    # Parameters:
    k_joint: float,
    k_trans: float,
    k_orient: float,
    w_smooth: float,
    max_root_err: float,
    min_root_cos: float,
    min_root_height: float,
    max_joint_err: float,
    qvel_max: float,
    max_steps: int,
    frames_per_step: float,
    # State in:
    qpos_in: wp.array2d[float],
    qvel_in: wp.array2d[float],
    flags_in: wp.array[int],
    # Reference and task in:
    ref_qpos_in: wp.array2d[float],
    act_in: wp.array2d[float],
    act_prev_in: wp.array2d[float],
    ep_step_in: wp.array[int],
    ref_time_in: wp.array[float],
    clip_end_in: wp.array[int],
    # Out:
    reward_out: wp.array[float],
    terms_out: wp.array2d[float],
    done_out: wp.array[int],
):
    """Reward terms (r_joint, r_translation, r_orientation, r_smooth) and done code of one world."""
    w = wp.tid()
    finite = int(1)  # noqa: UP018 - Warp: a dynamic (mutable) variable
    if flags_in[w] & 1 != 0:  # the simulator's FLAG_NAN: it parked a diverged world at qpos0
        finite = 0
    for i in range(qpos_in.shape[1]):
        if not wp.isfinite(qpos_in[w, i]):
            finite = 0
    for i in range(qvel_in.shape[1]):
        if not wp.isfinite(qvel_in[w, i]) or wp.abs(qvel_in[w, i]) > qvel_max:
            finite = 0
    if finite == 0:
        reward_out[w] = 0.0
        for c in range(4):
            terms_out[w, c] = 0.0
        done_out[w] = DONE_NONFINITE
        return

    # joint term: sum over joints of sin^2(angle / 2) of the local difference
    err_joint = float(0.0)  # noqa: UP018 - Warp: a dynamic (mutable) variable
    for j in range(ball_qadr.shape[0]):
        adr = ball_qadr[j]
        e = qdiff(wp.normalize(qget(qpos_in, w, adr)), wp.normalize(qget(ref_qpos_in, w, adr)))
        err_joint += e[0] * e[0] + e[1] * e[1] + e[2] * e[2]
    for j in range(hinge_qadr.shape[0]):
        s = wp.sin(0.5 * (ref_qpos_in[w, hinge_qadr[j]] - qpos_in[w, hinge_qadr[j]]))
        err_joint += s * s
    # root translation (3-D, metres) and orientation
    dp = wp.vec3(
        ref_qpos_in[w, 0] - qpos_in[w, 0], ref_qpos_in[w, 1] - qpos_in[w, 1], ref_qpos_in[w, 2] - qpos_in[w, 2]
    )
    err_trans = wp.dot(dp, dp)
    dq = qdiff(wp.normalize(qget(qpos_in, w, 3)), wp.normalize(qget(ref_qpos_in, w, 3)))
    err_orient = dq[0] * dq[0] + dq[1] * dq[1] + dq[2] * dq[2]
    # smoothness of the applied (filtered) residual action
    err_smooth = float(0.0)  # noqa: UP018 - Warp: a dynamic (mutable) variable
    for i in range(act_in.shape[1]):
        d = act_in[w, i] - act_prev_in[w, i]
        err_smooth += d * d

    r_joint = wp.exp(-k_joint * err_joint)
    r_trans = wp.exp(-k_trans * err_trans)
    r_orient = wp.exp(-k_orient * err_orient)
    r_smooth = wp.exp(-err_smooth)
    reward_out[w] = r_joint * r_trans * r_orient + w_smooth * r_smooth
    terms_out[w, 0] = r_joint
    terms_out[w, 1] = r_trans
    terms_out[w, 2] = r_orient
    terms_out[w, 3] = r_smooth

    failed = (
        wp.sqrt(err_trans) > max_root_err
        or dq[3] < min_root_cos
        or qpos_in[w, 2] < min_root_height
        or err_joint > max_joint_err
    )
    if failed:
        done_out[w] = DONE_FAILURE
    elif ep_step_in[w] >= max_steps or ref_time_in[w] + frames_per_step > float(clip_end_in[w]):
        done_out[w] = DONE_TIMEOUT
    else:
        done_out[w] = DONE_RUNNING
