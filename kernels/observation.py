"""Per-world tracking-task kernels: reference interpolation and the walk policy's observation.

Quaternions in qpos are MuJoCo's (w, x, y, z); Warp's `wp.quat` is (x, y, z, w), so every read and
write goes through `qget`. The "character frame" is the heading frame: the root's yaw about world z
(the pelvis x axis projected on the ground), as the released code builds it from the hip line.

Walk observation layout (nobs = 23 + 2 * nq_joint + nv_joint, 216 for the shipped humanoid with
nq_joint = 70 joint coordinates and nv_joint = 53 joint velocities), in order:

| slots | quantity | frame |
| --- | --- | --- |
| 1 | root height z [m] | world |
| 3 | world up axis (gravity direction) | root body |
| 3 | root linear velocity [m/s] | heading |
| 3 | root angular velocity [rad/s] | heading |
| nq_joint | joint coordinates: ball quaternions (w, x, y, z) with w >= 0, hinge angles | joint |
| nv_joint | joint velocities qvel[6:] | joint |
| 3 | reference root position minus root position [m] | heading |
| 4 | root orientation error q^-1 * q_ref (w, x, y, z), w >= 0 | root body |
| nq_joint | joint errors: q^-1 * q_ref per ball joint (w >= 0), angle differences per hinge | joint |
| 6 | reference root linear and angular velocity | reference heading |

The reference is the interpolated frame the policy should reach at the next control step. With
`WalkEnvConfig.lookahead_points` K > 0, 4 K slots follow (`observation_lookahead`): for k = 1 .. K, the
reference root k spacings beyond that frame (clamped to the clip's last), as its xy offset from the root in the
heading frame [m] and the cosine and sine of its heading relative to the character's.
Non-finite inputs (a diverged world) produce zeros, never NaN, so no NaN reaches the networks.
"""

from __future__ import annotations

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.func
def qget(a: wp.array2d[float], w: int, adr: int) -> wp.quat:
    """Quaternion stored (w, x, y, z) at a[w, adr:adr + 4], as a Warp quat (x, y, z, w)."""
    return wp.quat(a[w, adr + 1], a[w, adr + 2], a[w, adr + 3], a[w, adr])


@wp.func
def qcanon(q: wp.quat) -> wp.quat:
    """The same rotation with a non-negative scalar part."""
    if q[3] < 0.0:
        return wp.quat(-q[0], -q[1], -q[2], -q[3])
    return q


@wp.func
def qdiff(q: wp.quat, q_ref: wp.quat) -> wp.quat:
    """Local-frame difference q_ref (-) q = q^-1 * q_ref with w >= 0."""
    return qcanon(wp.mul(wp.quat_inverse(q), q_ref))


@wp.func
def yaw(q: wp.quat) -> float:
    """Yaw of the body x axis about world z [rad]."""
    f = wp.quat_rotate(q, wp.vec3(1.0, 0.0, 0.0))
    return wp.atan2(f[1], f[0])


@wp.func
def heading(q: wp.quat) -> wp.quat:
    """Rotation about world z by the yaw of the body x axis."""
    return wp.quat_from_axis_angle(wp.vec3(0.0, 0.0, 1.0), yaw(q))


@wp.func
def frame_position(ref_time: float, offset: float, clip_end: int):
    """Frames f0, f1 = f0 + 1 (both clamped to the clip's last) and weight a of f1 at ref_time + offset."""
    t = wp.min(ref_time + offset, float(clip_end))
    f0 = int(wp.floor(t))
    return f0, wp.min(f0 + 1, clip_end), t - float(f0)


@wp.func
def qlerp(ref_qpos: wp.array2d[float], f0: int, f1: int, adr: int, a: float) -> wp.quat:
    """Quaternion at ref_qpos[:, adr:adr + 4] between frames f0 and f1: normalised lerp in the same hemisphere
    (slerp-accurate at 30 fps)."""
    q0 = qget(ref_qpos, f0, adr)
    q1 = qget(ref_qpos, f1, adr)
    if wp.dot(q0, q1) < 0.0:
        q1 = wp.quat(-q1[0], -q1[1], -q1[2], -q1[3])
    return wp.normalize(
        wp.quat(
            (1.0 - a) * q0[0] + a * q1[0],
            (1.0 - a) * q0[1] + a * q1[1],
            (1.0 - a) * q0[2] + a * q1[2],
            (1.0 - a) * q0[3] + a * q1[3],
        )
    )


@wp.func
def reference_frame(
    w: int,
    ref_qpos: wp.array2d[float],
    ref_qvel: wp.array2d[float],
    quat_qadr: wp.array[int],
    ref_time_in: wp.array[float],
    clip_end_in: wp.array[int],
    offset: float,
    qpos_out: wp.array2d[float],
    qvel_out: wp.array2d[float],
):
    """Reference pose of world w at frame position ref_time + offset (clamped to the clip's last frame)."""
    f0, f1, a = frame_position(ref_time_in[w], offset, clip_end_in[w])
    for i in range(ref_qpos.shape[1]):
        qpos_out[w, i] = (1.0 - a) * ref_qpos[f0, i] + a * ref_qpos[f1, i]
    for i in range(ref_qvel.shape[1]):
        qvel_out[w, i] = (1.0 - a) * ref_qvel[f0, i] + a * ref_qvel[f1, i]
    for j in range(quat_qadr.shape[0]):
        adr = quat_qadr[j]
        q = qlerp(ref_qpos, f0, f1, adr, a)
        qpos_out[w, adr] = q[3]
        qpos_out[w, adr + 1] = q[0]
        qpos_out[w, adr + 2] = q[1]
        qpos_out[w, adr + 3] = q[2]


@wp.kernel
def reference_frames(
    # Reference (whole corpus, frames stacked):
    ref_qpos: wp.array2d[float],
    ref_qvel: wp.array2d[float],
    quat_qadr: wp.array[int],
    # World in:
    ref_time_in: wp.array[float],
    clip_end_in: wp.array[int],
    offset: float,
    # Out:
    qpos_out: wp.array2d[float],
    qvel_out: wp.array2d[float],
):
    """Reference pose at frame position ref_time + offset (clamped to the clip's last frame)."""
    w = wp.tid()
    reference_frame(w, ref_qpos, ref_qvel, quat_qadr, ref_time_in, clip_end_in, offset, qpos_out, qvel_out)


@wp.func
def observation_row(
    w: int,
    ball_qadr: wp.array[int],
    hinge_qadr: wp.array[int],
    qpos_in: wp.array2d[float],
    qvel_in: wp.array2d[float],
    ref_qpos_in: wp.array2d[float],
    ref_qvel_in: wp.array2d[float],
    obs_out: wp.array2d[float],
):
    """Walk observation of world w (layout in the module docstring)."""
    nv = qvel_in.shape[1]
    q_root = wp.normalize(qget(qpos_in, w, 3))
    h_inv = wp.quat_inverse(heading(q_root))
    p = wp.vec3(qpos_in[w, 0], qpos_in[w, 1], qpos_in[w, 2])
    v = wp.vec3(qvel_in[w, 0], qvel_in[w, 1], qvel_in[w, 2])  # world frame
    om = wp.quat_rotate(q_root, wp.vec3(qvel_in[w, 3], qvel_in[w, 4], qvel_in[w, 5]))  # body -> world
    up = wp.quat_rotate_inv(q_root, wp.vec3(0.0, 0.0, 1.0))
    vh = wp.quat_rotate(h_inv, v)
    omh = wp.quat_rotate(h_inv, om)
    k = int(0)  # noqa: UP018 - Warp: a dynamic (mutable) loop variable
    obs_out[w, k] = p[2]
    k += 1
    for c in range(3):
        obs_out[w, k + c] = up[c]
        obs_out[w, k + 3 + c] = vh[c]
        obs_out[w, k + 6 + c] = omh[c]
    k += 9
    # joint coordinates
    for j in range(ball_qadr.shape[0]):
        q = qcanon(wp.normalize(qget(qpos_in, w, ball_qadr[j])))
        obs_out[w, k] = q[3]
        obs_out[w, k + 1] = q[0]
        obs_out[w, k + 2] = q[1]
        obs_out[w, k + 3] = q[2]
        k += 4
    for j in range(hinge_qadr.shape[0]):
        obs_out[w, k] = qpos_in[w, hinge_qadr[j]]
        k += 1
    for i in range(6, nv):
        obs_out[w, k] = qvel_in[w, i]
        k += 1
    # deviations from the reference
    q_ref = wp.normalize(qget(ref_qpos_in, w, 3))
    dp = wp.quat_rotate(h_inv, wp.vec3(ref_qpos_in[w, 0], ref_qpos_in[w, 1], ref_qpos_in[w, 2]) - p)
    dq = qdiff(q_root, q_ref)
    for c in range(3):
        obs_out[w, k + c] = dp[c]
    obs_out[w, k + 3] = dq[3]
    obs_out[w, k + 4] = dq[0]
    obs_out[w, k + 5] = dq[1]
    obs_out[w, k + 6] = dq[2]
    k += 7
    for j in range(ball_qadr.shape[0]):
        adr = ball_qadr[j]
        e = qdiff(wp.normalize(qget(qpos_in, w, adr)), wp.normalize(qget(ref_qpos_in, w, adr)))
        obs_out[w, k] = e[3]
        obs_out[w, k + 1] = e[0]
        obs_out[w, k + 2] = e[1]
        obs_out[w, k + 3] = e[2]
        k += 4
    for j in range(hinge_qadr.shape[0]):
        obs_out[w, k] = ref_qpos_in[w, hinge_qadr[j]] - qpos_in[w, hinge_qadr[j]]
        k += 1
    # reference root velocity in the reference's heading frame
    hr_inv = wp.quat_inverse(heading(q_ref))
    vr = wp.quat_rotate(hr_inv, wp.vec3(ref_qvel_in[w, 0], ref_qvel_in[w, 1], ref_qvel_in[w, 2]))
    omr = wp.quat_rotate(
        hr_inv, wp.quat_rotate(q_ref, wp.vec3(ref_qvel_in[w, 3], ref_qvel_in[w, 4], ref_qvel_in[w, 5]))
    )
    for c in range(3):
        obs_out[w, k + c] = vr[c]
        obs_out[w, k + 3 + c] = omr[c]
    k += 6
    # a diverged world must not feed NaN/inf to the networks
    for i in range(k):
        if not wp.isfinite(obs_out[w, i]):
            obs_out[w, i] = 0.0


@wp.kernel
def observation_walk(
    # Model:
    ball_qadr: wp.array[int],
    hinge_qadr: wp.array[int],
    # State in:
    qpos_in: wp.array2d[float],
    qvel_in: wp.array2d[float],
    # Reference in:
    ref_qpos_in: wp.array2d[float],
    ref_qvel_in: wp.array2d[float],
    # Out:
    obs_out: wp.array2d[float],
):
    """Walk observation of one world (layout in the module docstring)."""
    w = wp.tid()
    observation_row(w, ball_qadr, hinge_qadr, qpos_in, qvel_in, ref_qpos_in, ref_qvel_in, obs_out)


@wp.kernel
def observation_walk_after_reset(
    # Model:
    ball_qadr: wp.array[int],
    hinge_qadr: wp.array[int],
    # Reference (whole corpus, frames stacked):
    ref_qpos: wp.array2d[float],
    ref_qvel: wp.array2d[float],
    quat_qadr: wp.array[int],
    offset: float,
    # World in:
    done_in: wp.array[int],
    ref_time_in: wp.array[float],
    clip_end_in: wp.array[int],
    qpos_in: wp.array2d[float],
    qvel_in: wp.array2d[float],
    final_obs_in: wp.array2d[float],
    # Out:
    ref_next_out: wp.array2d[float],
    ref_next_qvel_out: wp.array2d[float],
    obs_out: wp.array2d[float],
):
    """Observation after the resets: worlds that restarted get their new reference and observation, the
    others keep the observation computed before the resets (final_obs_in: same state, same reference)."""
    w = wp.tid()
    if done_in[w] == 0:
        for i in range(obs_out.shape[1]):
            obs_out[w, i] = final_obs_in[w, i]
        return
    reference_frame(w, ref_qpos, ref_qvel, quat_qadr, ref_time_in, clip_end_in, offset, ref_next_out, ref_next_qvel_out)
    observation_row(w, ball_qadr, hinge_qadr, qpos_in, qvel_in, ref_next_out, ref_next_qvel_out, obs_out)


@wp.kernel
def observation_lookahead(
    # Reference (whole corpus, frames stacked):
    ref_qpos: wp.array2d[float],
    # World in:
    ref_time_in: wp.array[float],
    clip_end_in: wp.array[int],
    qpos_in: wp.array2d[float],
    offset: float,
    spacing: float,
    npoints: int,
    first: int,
    # Out:
    obs_out: wp.array2d[float],
):
    """Slots first .. first + 4 npoints - 1 of the walk observation: the reference root at frame positions
    ref_time + offset + k spacing (k = 1 .. npoints; clamped to the clip's last frame), so the policy sees a
    start or a turn coming before the next frame shows it."""
    w = wp.tid()
    q_root = wp.normalize(qget(qpos_in, w, 3))
    yaw_root = yaw(q_root)
    h_inv = wp.quat_inverse(heading(q_root))
    p = wp.vec3(qpos_in[w, 0], qpos_in[w, 1], 0.0)
    for k in range(npoints):
        f0, f1, a = frame_position(ref_time_in[w], offset + float(k + 1) * spacing, clip_end_in[w])
        x = (1.0 - a) * ref_qpos[f0, 0] + a * ref_qpos[f1, 0]
        y = (1.0 - a) * ref_qpos[f0, 1] + a * ref_qpos[f1, 1]
        dyaw = yaw(qlerp(ref_qpos, f0, f1, 3, a)) - yaw_root
        dp = wp.quat_rotate(h_inv, wp.vec3(x, y, 0.0) - p)
        j = first + 4 * k
        obs_out[w, j] = dp[0]
        obs_out[w, j + 1] = dp[1]
        obs_out[w, j + 2] = wp.cos(dyaw)
        obs_out[w, j + 3] = wp.sin(dyaw)
        for i in range(4):
            if not wp.isfinite(obs_out[w, j + i]):
                obs_out[w, j + i] = 0.0
