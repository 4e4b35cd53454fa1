"""Smooth dynamics per world: kinematics, composite inertia, tree-sparse mass matrix, RNE bias forces,
tree-sparse LTDL factorisation and solves, stable PD.

Every function works on one world (`w`) and walks the kinematic tree serially; kernels launch one
thread per world. The mass matrix is stored tree-sparse: row i holds M[i, i], M[i, parent(i)],
M[i, parent(parent(i))], ... (dof ancestors only), which has no fill-in under LTDL (Featherstone,
RBDA section 6.3): 839 entries for the 59-DoF humanoid instead of 3481.
"""

import warp as wp

from kernels.layout import (FRC_PD, FRC_STAGE, FRC_STEP, JNT_BALL, JNT_FREE, JNT_HINGE, JNT_SLIDE, ControlArrays,
                            ModelArrays, StateArrays, param_row)
from kernels.math import force_cross, inertia_mul, motion_cross, quat_exp, quat_from_qpos, quat_log, spatial_dot
from kernels.native import ancestors_dot, ancestors_sub, factor_dof_rows, mass_row_entries

wp.set_module_options({"enable_backward": False})


@wp.func
def body_frame(m: ModelArrays, s: StateArrays, w: int, b: int, parent: wp.transform, write: int) -> wp.transform:
    """World frame of body b from its parent's, through b's joints; `write` stores the joint anchors/axes."""
    ppos = wp.transform_get_translation(parent)
    prot = wp.transform_get_rotation(parent)
    pos = ppos + wp.quat_rotate(prot, m.body_pos[b])
    rot = prot * m.body_quat[b]
    for jj in range(m.body_jntnum[b]):
        j = m.body_jntadr[b] + jj
        jt = m.jnt_type[j]
        qa = m.jnt_qposadr[j]
        if jt == JNT_FREE:
            pos = wp.vec3(s.qpos[w, qa], s.qpos[w, qa + 1], s.qpos[w, qa + 2])
            rot = quat_from_qpos(s.qpos[w, qa + 3], s.qpos[w, qa + 4], s.qpos[w, qa + 5], s.qpos[w, qa + 6])
            if write != 0:
                s.xanchor[j, w] = pos
                s.xaxis[j, w] = wp.vec3(0.0, 0.0, 1.0)
        else:
            anchor = pos + wp.quat_rotate(rot, m.jnt_pos[j])
            axis = wp.quat_rotate(rot, m.jnt_axis[j])
            if write != 0:
                s.xanchor[j, w] = anchor
                s.xaxis[j, w] = axis
            if jt == JNT_SLIDE:
                pos = pos + axis * (s.qpos[w, qa] - m.qpos0[qa])
            else:
                if jt == JNT_BALL:
                    rot = rot * quat_from_qpos(s.qpos[w, qa], s.qpos[w, qa + 1], s.qpos[w, qa + 2], s.qpos[w, qa + 3])
                else:
                    rot = rot * wp.quat_from_axis_angle(m.jnt_axis[j], s.qpos[w, qa] - m.qpos0[qa])
                pos = anchor - wp.quat_rotate(rot, m.jnt_pos[j])
    return wp.transform(pos, wp.normalize(rot))


@wp.func
def body_inertia(m: ModelArrays, s: StateArrays, w: int, b: int):
    """Body b's inertia about its tree's reference point (world orientation) and the motion axes of its dofs."""
    pw = param_row(w, m.body_mass.shape[0])
    ref = s.subtree_com[m.body_rootid[b], w]
    mb = m.body_mass[pw, b]
    c = s.xipos[b, w] - ref
    r = wp.quat_to_matrix(s.bxquat[b, w])
    inertia = r * m.body_inertia[param_row(w, m.body_inertia.shape[0]), b] * wp.transpose(r) + mb * (
        wp.dot(c, c) * wp.identity(3, dtype=float) - wp.outer(c, c))
    s.cinert_m[b, w] = mb
    s.cinert_h[b, w] = mb * c
    s.cinert_i[b, w] = inertia
    for jj in range(m.body_jntnum[b]):
        j = m.body_jntadr[b] + jj
        da = m.jnt_dofadr[j]
        jt = m.jnt_type[j]
        off = ref - s.xanchor[j, w]
        if jt == JNT_FREE:
            for k in range(3):
                e = wp.vec3(0.0)
                e[k] = 1.0
                s.cdof[da + k, w] = wp.spatial_vector(wp.vec3(0.0), e)
                ax = wp.vec3(r[0, k], r[1, k], r[2, k])
                s.cdof[da + 3 + k, w] = wp.spatial_vector(ax, wp.cross(ax, off))
        elif jt == JNT_BALL:
            for k in range(3):
                ax = wp.vec3(r[0, k], r[1, k], r[2, k])
                s.cdof[da + k, w] = wp.spatial_vector(ax, wp.cross(ax, off))
        elif jt == JNT_HINGE:
            ax = s.xaxis[j, w]
            s.cdof[da, w] = wp.spatial_vector(ax, wp.cross(ax, off))
        else:
            s.cdof[da, w] = wp.spatial_vector(wp.vec3(0.0), s.xaxis[j, w])


@wp.func
def body_velocity(m: ModelArrays, s: StateArrays, w: int, b: int, vparent: wp.spatial_vector) -> wp.spatial_vector:
    """Body b's velocity from its parent's, writing the axis derivatives cdof_dot of b's dofs."""
    v = vparent
    for jj in range(m.body_jntnum[b]):
        j = m.body_jntadr[b] + jj
        da = m.jnt_dofadr[j]
        jt = m.jnt_type[j]
        if jt == JNT_FREE:
            for k in range(3):
                s.cdof_dot[da + k, w] = wp.spatial_vector()
                v = v + s.cdof[da + k, w] * s.qvel[w, da + k]
            for k in range(3):
                s.cdof_dot[da + 3 + k, w] = motion_cross(v, s.cdof[da + 3 + k, w])
            for k in range(3):
                v = v + s.cdof[da + 3 + k, w] * s.qvel[w, da + 3 + k]
        elif jt == JNT_BALL:
            for k in range(3):
                s.cdof_dot[da + k, w] = motion_cross(v, s.cdof[da + k, w])
            for k in range(3):
                v = v + s.cdof[da + k, w] * s.qvel[w, da + k]
        else:
            s.cdof_dot[da, w] = motion_cross(v, s.cdof[da, w])
            v = v + s.cdof[da, w] * s.qvel[w, da]
    return v


@wp.func
def kinematics_world(m: ModelArrays, s: StateArrays, w: int):
    """Body poses, joint anchors/axes, COMs, subtree COMs, cinert and cdof from qpos."""
    pw = param_row(w, m.body_mass.shape[0])
    s.bxpos[0, w] = wp.vec3(0.0)
    s.bxquat[0, w] = wp.quat_identity()
    s.xipos[0, w] = wp.vec3(0.0)
    for b in range(1, m.nbody):
        p = m.body_parentid[b]
        x = body_frame(m, s, w, b, wp.transform(s.bxpos[p, w], s.bxquat[p, w]), 1)
        pos = wp.transform_get_translation(x)
        rot = wp.transform_get_rotation(x)
        s.bxpos[b, w] = pos
        s.bxquat[b, w] = rot
        s.xpos[w, b - 1] = pos
        s.xquat[w, b - 1] = wp.vec4(rot[3], rot[0], rot[1], rot[2])
        s.xipos[b, w] = pos + wp.quat_rotate(rot, m.body_ipos[param_row(w, m.body_ipos.shape[0]), b])
    # subtree centres of mass (the reference point of each tree is its root's subtree COM)
    for b in range(m.nbody):
        mb = m.body_mass[pw, b]
        s.subtree_mass[b, w] = mb
        s.subtree_com[b, w] = mb * s.xipos[b, w]
    for bb in range(m.nbody - 1):
        b = m.nbody - 1 - bb
        p = m.body_parentid[b]
        if p > 0:
            s.subtree_mass[p, w] = s.subtree_mass[p, w] + s.subtree_mass[b, w]
            s.subtree_com[p, w] = s.subtree_com[p, w] + s.subtree_com[b, w]
    for b in range(1, m.nbody):
        ms = s.subtree_mass[b, w]
        if ms > 1.0e-12:
            s.subtree_com[b, w] = s.subtree_com[b, w] / ms
        else:
            s.subtree_com[b, w] = s.xipos[b, w]
    # composite-ready body inertias in the world orientation about the tree reference point, dof axes
    for b in range(1, m.nbody):
        body_inertia(m, s, w, b)


@wp.func
def velocity_world(m: ModelArrays, s: StateArrays, w: int):
    """Body spatial velocities cvel and the dof axis derivatives cdof_dot (MuJoCo's comVel)."""
    s.cvel[0, w] = wp.spatial_vector()
    for b in range(1, m.nbody):
        s.cvel[b, w] = body_velocity(m, s, w, b, s.cvel[m.body_parentid[b], w])


@wp.func
def bias_world(m: ModelArrays, s: StateArrays, w: int):
    """qfrc_bias = C(q, qdot) + g(q) by recursive Newton-Euler with zero joint acceleration."""
    s.cacc[0, w] = wp.spatial_vector(wp.vec3(0.0), -m.gravity)
    for b in range(1, m.nbody):
        a = s.cacc[m.body_parentid[b], w]
        da = m.body_dofadr[b]
        for k in range(m.body_dofnum[b]):
            a = a + s.cdof_dot[da + k, w] * s.qvel[w, da + k]
        s.cacc[b, w] = a
        mb = s.cinert_m[b, w]
        h = s.cinert_h[b, w]
        inertia = s.cinert_i[b, w]
        v = s.cvel[b, w]
        s.cfrc[b, w] = inertia_mul(mb, h, inertia, a) + force_cross(v, inertia_mul(mb, h, inertia, v))
    for bb in range(m.nbody - 1):
        b = m.nbody - 1 - bb
        p = m.body_parentid[b]
        if p > 0:
            s.cfrc[p, w] = s.cfrc[p, w] + s.cfrc[b, w]
    for i in range(m.nv):
        s.qfrc_bias[w, i] = spatial_dot(s.cdof[i, w], s.cfrc[m.dof_bodyid[i], w])


@wp.func
def mass_matrix_world(m: ModelArrays, s: StateArrays, w: int):
    """Tree-sparse joint-space inertia by composite rigid bodies (armature on the diagonal)."""
    for b in range(1, m.nbody):
        s.crb_m[b, w] = s.cinert_m[b, w]
        s.crb_h[b, w] = s.cinert_h[b, w]
        s.crb_i[b, w] = s.cinert_i[b, w]
    for bb in range(m.nbody - 1):
        b = m.nbody - 1 - bb
        p = m.body_parentid[b]
        if p > 0:
            s.crb_m[p, w] = s.crb_m[p, w] + s.crb_m[b, w]
            s.crb_h[p, w] = s.crb_h[p, w] + s.crb_h[b, w]
            s.crb_i[p, w] = s.crb_i[p, w] + s.crb_i[b, w]
    for i in range(m.nv):
        mass_matrix_row(m, s, w, i)


@wp.func
def mass_matrix_row(m: ModelArrays, s: StateArrays, w: int, i: int):
    """Row i of the tree-sparse M from the composite inertias: dof i against itself and its ancestor dofs
    (qM[dof_madr[i] + k] for the k-th ancestor), armature on the diagonal. The row is written to qLD as well,
    where `system_row` adds the implicit terms (no separate copy pass)."""
    b = m.dof_bodyid[i]
    f = inertia_mul(s.crb_m[b, w], s.crb_h[b, w], s.crb_i[b, w], s.cdof[i, w])
    # the entries natively (`kernels.native`): Warp's per-access index code was most of their cost on the CPU
    mass_row_entries(s.qM, s.qLD, s.cdof, m.dof_ancestor, m.dof_madr, m.dof_depth, w, i, f, m.dof_armature[i])


@wp.func
def factor_dof(m: ModelArrays, s: StateArrays, w: int, k: int, lo: int, tail: int):
    """LTDL step of dof k on qLD (all of k's descendants done): its row becomes L (entries over D_k) and its
    ancestors i >= lo receive their updates; ancestors below lo (the trunk, for a branch's dof) are left to
    `kernels.tree.trunk_rows_kernel`, the last `tail` columns of the rows to `kernels.tree.branch_columns_kernel`."""
    # native (`kernels.native`): Warp's per-access index code was more than half of the factor's cost on the CPU
    factor_dof_rows(s.qLD, m.dof_ancestor, m.dof_madr, m.dof_depth, w, k, lo, tail)


@wp.func
def factor_world(m: ModelArrays, s: StateArrays, w: int):
    """In-place LTDL of qLD (Featherstone's sparse factorisation: M = L^T D L, no fill-in)."""
    for kk in range(m.nv):
        factor_dof(m, s, w, m.nv - 1 - kk, 0, 0)


@wp.func
def solve_up_dof(m: ModelArrays, ld: wp.array2d(dtype=float), w: int, x: wp.array2d(dtype=float), col: int, k: int,
                 lo: int):
    """Dof k's step of L^T z = b (leaves up): x_i -= L_ki x_k for its ancestors i >= lo."""
    ancestors_sub(ld, m.dof_ancestor, m.dof_madr, m.dof_depth, w, x, col, k, lo)


@wp.func
def solve_down_dof(m: ModelArrays, ld: wp.array2d(dtype=float), w: int, x: wp.array2d(dtype=float), col: int, k: int):
    """Dof k's step of L x = y (root down, its ancestors done)."""
    x[k, col] = ancestors_dot(ld, m.dof_ancestor, m.dof_madr, m.dof_depth, w, x, col, k)


@wp.func
def solve_vec(m: ModelArrays, ld: wp.array2d(dtype=float), w: int, x: wp.array2d(dtype=float), col: int):
    """Solve (L^T D L) x = b in place for the vector x[:nv, col] (ld and x are dof-major, world last)."""
    # L^T z = b, from the leaves up
    for kk in range(m.nv):
        solve_up_dof(m, ld, w, x, col, m.nv - 1 - kk, 0)
    for k in range(m.nv):
        x[k, col] = x[k, col] / ld[m.dof_madr[k], w]
    solve_root_down(m, ld, w, x, col)


@wp.func
def solve_root_down(m: ModelArrays, ld: wp.array2d(dtype=float), w: int, x: wp.array2d(dtype=float), col: int):
    """The last stage of the LTDL solve alone: L x = y in place, from the root down."""
    for k in range(m.nv):
        solve_down_dof(m, ld, w, x, col, k)


@wp.func
def euler_kick_dof(m: ModelArrays, s: StateArrays, w: int, i: int):
    """Dof i's unconstrained new velocity qvel + dt tmp_v (tmp_v: the smooth acceleration just solved);
    qacc keeps the old velocity until the step's end turns it into the acceleration."""
    s.qacc_smooth[i, w] = s.tmp_v[i, w]
    s.qacc[w, i] = s.qvel[w, i]
    s.qvel[w, i] = s.qvel[w, i] + m.dt * s.qacc_smooth[i, w]


@wp.func
def ball_errors(m: ModelArrays, s: StateArrays, c: ControlArrays, w: int, j: int, mode: int) -> wp.mat33:
    """The rotation vectors a ball joint j's dofs need, once per joint: row 0 the joint's log map (its spring),
    row 1 the stable-PD error log((q exp(h omega))^-1 q_target) against the predicted pose (zero where the
    force kind `mode` or the gains leave them out)."""
    pw = param_row(w, m.dof_kp.shape[0])
    qa = m.jnt_qposadr[j]
    da = m.jnt_dofadr[j]
    out = wp.mat33()
    q = quat_from_qpos(s.qpos[w, qa], s.qpos[w, qa + 1], s.qpos[w, qa + 2], s.qpos[w, qa + 3])
    if mode != FRC_PD and m.jnt_stiffness[j] != 0.0:
        out[0] = quat_log(q)
    if (mode == FRC_STEP or mode == FRC_PD) and m.dof_kp[pw, da] > 0.0:
        om = wp.vec3(s.qvel[w, da], s.qvel[w, da + 1], s.qvel[w, da + 2])
        tgt = quat_from_qpos(c.pd_target[w, qa], c.pd_target[w, qa + 1], c.pd_target[w, qa + 2], c.pd_target[w, qa + 3])
        out[1] = quat_log(wp.quat_inverse(q * quat_exp(om, m.dt)) * tgt)
    return out


@wp.func
def dof_smooth_force(m: ModelArrays, s: StateArrays, c: ControlArrays, w: int, i: int, bias: float, mode: int) -> float:
    """Dof i's generalised force of kind `mode` (FRC_*): applied, motor, passive and residual forces minus its
    bias force `bias`, and/or the stable-PD force against the predicted pose q (+) dt qdot."""
    j = m.dof_jntid[i]
    berr = wp.mat33()
    if m.jnt_type[j] == JNT_BALL:
        berr = ball_errors(m, s, c, w, j, mode)
    return dof_force(m, s, c, w, i, bias, mode, berr)


@wp.func
def dof_force(m: ModelArrays, s: StateArrays, c: ControlArrays, w: int, i: int, bias: float, mode: int,
              berr: wp.mat33) -> float:
    """`dof_smooth_force` given its ball joint's `ball_errors` (ignored for other joints)."""
    pw = param_row(w, m.dof_kp.shape[0])
    h = m.dt
    smooth = mode != FRC_PD
    pd = mode == FRC_STEP or mode == FRC_PD
    f = float(0.0)
    if smooth:
        f = c.qfrc_applied[w, i] - bias - m.dof_damping[i] * s.qvel[w, i]
        for a in range(m.nu):
            if m.actuator_dofadr[a] == i:
                cr = m.actuator_ctrlrange[a]
                f += m.actuator_gear[a] * wp.clamp(c.ctrl[w, a], cr[0], cr[1])
    if mode == FRC_STEP or mode == FRC_STAGE:
        tmax = m.dof_taumax[param_row(w, m.dof_taumax.shape[0]), i]
        f += wp.clamp(c.tau_residual[w, i], -tmax, tmax)
    j = m.dof_jntid[i]
    jt = m.jnt_type[j]
    qa = m.jnt_qposadr[j]
    da = m.jnt_dofadr[j]
    stiff = m.jnt_stiffness[j]
    kp = m.dof_kp[pw, i]
    kd = m.dof_kd[param_row(w, m.dof_kd.shape[0]), i]
    if jt == JNT_HINGE or jt == JNT_SLIDE:
        if smooth and stiff != 0.0:
            f -= stiff * (s.qpos[w, qa] - m.qpos_spring[qa])
        if pd and kp > 0.0:
            qd = s.qvel[w, i]
            f += kp * (c.pd_target[w, qa] - (s.qpos[w, qa] + h * qd)) - kd * qd
    elif jt == JNT_BALL:
        k = i - da
        if smooth and stiff != 0.0:
            f -= stiff * berr[0, k]
        if pd and m.dof_kp[pw, da] > 0.0:
            f += kp * berr[1, k] - kd * s.qvel[w, i]
    return f


@wp.func
def passive_and_control_world(m: ModelArrays, s: StateArrays, c: ControlArrays, w: int, mode: int):
    """qfrc_smooth of kind `mode` (FRC_*) for every dof.

    With stable PD (FRC_STEP) the position error is taken against the predicted pose q (+) h qdot, and the
    dt Kd (+ dt^2 Kp) and dt damping terms are moved to the system matrix (see `system_diag`). FRC_FORWARD
    is MuJoCo's smooth force for mj_forward (damping explicit); FRC_STAGE adds the residual torques (an RK4
    stage); FRC_PD is the stable-PD force alone (the RK4 step's kick, damping stays in the stages).
    """
    for j in range(m.njnt):
        berr = wp.mat33()
        if m.jnt_type[j] == JNT_BALL:
            berr = ball_errors(m, s, c, w, j, mode)  # once for the joint's three dofs
        da = m.jnt_dofadr[j]
        n = int(1)
        if m.jnt_type[j] == JNT_FREE:
            n = 6
        elif m.jnt_type[j] == JNT_BALL:
            n = 3
        for k in range(n):
            s.qfrc_smooth[da + k, w] = dof_force(m, s, c, w, da + k, s.qfrc_bias[w, da + k], mode, berr)


@wp.func
def system_diag(m: ModelArrays, w: int, i: int, mode: int) -> float:
    """What the force kind `mode` adds to dof i's diagonal of M: the implicit PD (and, in the Euler step,
    damping) terms dt (Kd + D) + dt^2 Kp; nothing for the explicit kinds."""
    extra = float(0.0)
    if mode == FRC_STEP or mode == FRC_PD:
        extra = m.dt * m.dof_kd[param_row(w, m.dof_kd.shape[0]), i]
        if mode == FRC_STEP:
            extra += m.dt * m.dof_damping[i]
        if m.spd_kp_implicit != 0:
            extra += m.dt * m.dt * m.dof_kp[param_row(w, m.dof_kp.shape[0]), i]
    return extra


@wp.func
def system_row(m: ModelArrays, s: StateArrays, w: int, i: int, mode: int):
    """Row i of qLD <- M + `system_diag` (unfactorised), right after `mass_matrix_row` wrote M's row into qLD."""
    adr = m.dof_madr[i]
    s.qLD[adr, w] = s.qLD[adr, w] + system_diag(m, w, i, mode)


@wp.func
def system_matrix_world(m: ModelArrays, s: StateArrays, w: int, mode: int):
    """qLD <- M + `system_diag` on the diagonal (qLD holds M from `mass_matrix_world`), then factorised."""
    for i in range(m.nv):
        system_row(m, s, w, i, mode)
    factor_world(m, s, w)


@wp.func
def smooth_acceleration_world(m: ModelArrays, s: StateArrays, c: ControlArrays, w: int, mode: int):
    """The whole smooth dynamics: tmp_v <- (M~)^-1 qfrc_smooth for the force kind `mode` (FRC_*): with stable
    PD and implicit damping in the Euler step, MuJoCo's explicit mj_forward acceleration in forward()."""
    kinematics_world(m, s, w)
    velocity_world(m, s, w)
    bias_world(m, s, w)
    mass_matrix_world(m, s, w)
    passive_and_control_world(m, s, c, w, mode)
    system_matrix_world(m, s, w, mode)
    for i in range(m.nv):
        s.tmp_v[i, w] = s.qfrc_smooth[i, w]
    solve_vec(m, s.qLD, w, s.tmp_v, w)
