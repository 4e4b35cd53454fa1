"""Kernels of the public simulator stages and the fused physics step (one thread per world)."""

import warp as wp

from kernels.constraint import (apply_impulses_world, collide_pair, collide_world, contact_rows, contact_rows_fit,
                                efc_a_row, efc_x_row, impulse_dof, limit_rows_world, make_rows_world, order_contact,
                                pgs_world, warm_velocity_row)
from kernels.layout import FLAG_CONTACT_OVERFLOW, FLAG_FELL_THROUGH, FLAG_NAN, JNT_BALL, JNT_FREE, ControlArrays, ModelArrays, StateArrays
from kernels.math import quat_exp, quat_from_qpos
from kernels.smooth import (bias_world, factor_world, kinematics_world, mass_matrix_world, smooth_acceleration_world,
                            solve_vec, velocity_world)

wp.set_module_options({"enable_backward": False})


@wp.kernel
def kinematics_kernel(m: ModelArrays, s: StateArrays):
    w = wp.tid()
    kinematics_world(m, s, w)


@wp.kernel
def mass_matrix_kernel(m: ModelArrays, s: StateArrays, dense_out: wp.array3d(dtype=float)):
    w = wp.tid()
    kinematics_world(m, s, w)
    mass_matrix_world(m, s, w)
    dense_mass_world(m, s, w, dense_out)


@wp.kernel
def dense_mass_kernel(m: ModelArrays, s: StateArrays, dense_out: wp.array3d(dtype=float)):
    """The tree-sparse qM (already computed) expanded to a full matrix."""
    dense_mass_world(m, s, wp.tid(), dense_out)


@wp.func
def dense_mass_world(m: ModelArrays, s: StateArrays, w: int, dense_out: wp.array3d(dtype=float)):
    for i in range(m.nv):
        for j in range(m.nv):
            dense_out[w, i, j] = 0.0
    for i in range(m.nv):
        adr = m.dof_madr[i]
        j = i
        k = int(0)
        while j >= 0:
            v = s.qM[adr + k, w]
            dense_out[w, i, j] = v
            dense_out[w, j, i] = v
            j = m.dof_parentid[j]
            k += 1


@wp.kernel
def collide_kernel(m: ModelArrays, s: StateArrays):
    """Kinematics and narrow phase only (contacts of the current pose, for overlap reports)."""
    w = wp.tid()
    kinematics_world(m, s, w)
    collide_world(m, s, w)


@wp.kernel
def bias_kernel(m: ModelArrays, s: StateArrays):
    w = wp.tid()
    kinematics_world(m, s, w)
    velocity_world(m, s, w)
    bias_world(m, s, w)


@wp.kernel
def forward_kernel(m: ModelArrays, s: StateArrays, c: ControlArrays):
    """Contact-free, PD-free forward dynamics: qacc = M^-1 (applied + motors + passive - bias)."""
    w = wp.tid()
    smooth_acceleration_world(m, s, c, w, 0)
    for i in range(m.nv):
        s.qacc[w, i] = s.tmp_v[i, w]


@wp.func
def integrate_world(m: ModelArrays, s: StateArrays, w: int):
    """Semi-implicit Euler: qpos advances with the new qvel; free/ball quaternions integrate exactly."""
    h = m.dt
    for j in range(m.njnt):
        jt = m.jnt_type[j]
        qa = m.jnt_qposadr[j]
        da = m.jnt_dofadr[j]
        if jt == JNT_FREE:
            for k in range(3):
                s.qpos[w, qa + k] = s.qpos[w, qa + k] + h * s.qvel[w, da + k]
            q = quat_from_qpos(s.qpos[w, qa + 3], s.qpos[w, qa + 4], s.qpos[w, qa + 5], s.qpos[w, qa + 6])
            q = wp.normalize(q * quat_exp(wp.vec3(s.qvel[w, da + 3], s.qvel[w, da + 4], s.qvel[w, da + 5]), h))
            s.qpos[w, qa + 3] = q[3]
            s.qpos[w, qa + 4] = q[0]
            s.qpos[w, qa + 5] = q[1]
            s.qpos[w, qa + 6] = q[2]
        elif jt == JNT_BALL:
            q = quat_from_qpos(s.qpos[w, qa], s.qpos[w, qa + 1], s.qpos[w, qa + 2], s.qpos[w, qa + 3])
            q = wp.normalize(q * quat_exp(wp.vec3(s.qvel[w, da], s.qvel[w, da + 1], s.qvel[w, da + 2]), h))
            s.qpos[w, qa] = q[3]
            s.qpos[w, qa + 1] = q[0]
            s.qpos[w, qa + 2] = q[1]
            s.qpos[w, qa + 3] = q[2]
        else:
            s.qpos[w, qa] = s.qpos[w, qa] + h * s.qvel[w, da]


@wp.func
def freeze_world(m: ModelArrays, s: StateArrays, w: int):
    """Parked (inactive) objects keep their pose: their dofs get zero velocity."""
    pw = w % m.body_frozen.shape[0]
    for j in range(m.njnt):
        b = m.jnt_bodyid[j]
        if m.body_frozen[pw, b] != 0:
            da = m.jnt_dofadr[j]
            n = 1
            if m.jnt_type[j] == JNT_FREE:
                n = 6
            elif m.jnt_type[j] == JNT_BALL:
                n = 3
            for k in range(n):
                s.qvel[w, da + k] = 0.0


@wp.func
def check_world(m: ModelArrays, s: StateArrays, w: int):
    """Flag a world whose state went non-finite (and park it at qpos0 so it stays finite) or fell through."""
    bad = int(0)
    for i in range(m.nq):
        if not wp.isfinite(s.qpos[w, i]):
            bad = 1
    for i in range(m.nv):
        if not wp.isfinite(s.qvel[w, i]):
            bad = 1
    if bad != 0:
        s.flags[w] = s.flags[w] | FLAG_NAN
        for i in range(m.nq):
            s.qpos[w, i] = m.qpos0[i]
        for i in range(m.nv):
            s.qvel[w, i] = 0.0
            s.qacc[w, i] = 0.0
    for b in range(1, m.nbody):
        if s.bxpos[b, w][2] < m.fall_height and m.body_frozen[w % m.body_frozen.shape[0], b] == 0:
            s.flags[w] = s.flags[w] | FLAG_FELL_THROUGH


@wp.kernel
def step_begin_kernel(m: ModelArrays, s: StateArrays, c: ControlArrays):
    """Smooth dynamics with stable PD, the unconstrained new velocity, contacts and constraint rows."""
    w = wp.tid()
    # a non-finite input state is flagged and parked before normalising quaternions could hide it
    check_world(m, s, w)
    smooth_acceleration_world(m, s, c, w, 1)
    for i in range(m.nv):
        s.qacc_smooth[i, w] = s.tmp_v[i, w]
        s.qacc[w, i] = s.qvel[w, i]  # keep the old velocity for qacc
        s.qvel[w, i] = s.qvel[w, i] + m.dt * s.qacc_smooth[i, w]
    collide_world(m, s, w)
    make_rows_world(m, s, w)


@wp.kernel
def check_kernel(m: ModelArrays, s: StateArrays):
    """The step's opening health check alone (the tree-parallel path's smooth stages follow it)."""
    check_world(m, s, wp.tid())


@wp.func
def factor_and_solve_world(m: ModelArrays, s: StateArrays, w: int):
    """tmp_v <- qLD^-1 qfrc_smooth, factorising qLD (filled by kernels.tree.dof_kernel) first."""
    factor_world(m, s, w)
    for i in range(m.nv):
        s.tmp_v[i, w] = s.qfrc_smooth[i, w]
    solve_vec(m, s.qLD, w, s.tmp_v, w)


@wp.kernel
def forward_solve_kernel(m: ModelArrays, s: StateArrays):
    """The tree-parallel forward(): the factor and solve after kernels.tree's stages."""
    w = wp.tid()
    factor_and_solve_world(m, s, w)
    for i in range(m.nv):
        s.qacc[w, i] = s.tmp_v[i, w]


@wp.kernel
def step_solve_kernel(m: ModelArrays, s: StateArrays):
    """The tree-parallel step: factor, solve and the unconstrained velocity; the contact count is reset
    for the pair-parallel narrow phase that follows."""
    w = wp.tid()
    factor_and_solve_world(m, s, w)
    for i in range(m.nv):
        s.qacc_smooth[i, w] = s.tmp_v[i, w]
        s.qacc[w, i] = s.qvel[w, i]
        s.qvel[w, i] = s.qvel[w, i] + m.dt * s.qacc_smooth[i, w]
    s.ncon[w] = 0
    s.con_overflow[w] = 0


@wp.kernel
def collide_pairs_kernel(m: ModelArrays, s: StateArrays):
    """One thread per (pair, world); contacts are staged in scon_* in whatever order slots are taken."""
    p, w = wp.tid()
    collide_pair(m, s, w, p, s.ncon, s.con_overflow, s.scon_pos, s.scon_normal, s.scon_depth, s.scon_pair)


@wp.kernel
def order_contacts_kernel(m: ModelArrays, s: StateArrays):
    """One thread per (contact slot, world): staged contacts into (pair, slot) order, deterministic."""
    c, w = wp.tid()
    if c == 0 and s.con_overflow[w] > 0:
        s.flags[w] = s.flags[w] | FLAG_CONTACT_OVERFLOW
    if c < s.ncon[w]:
        order_contact(s, w, c)


@wp.kernel
def contact_rows_kernel(m: ModelArrays, s: StateArrays):
    """One thread per (contact, world): its normal and friction rows."""
    c, w = wp.tid()
    if c < contact_rows_fit(s, w):
        contact_rows(m, s, w, c, 3 * c)


@wp.kernel
def limit_rows_kernel(m: ModelArrays, s: StateArrays):
    """Per world: the row count of the contacts, then the joint-limit rows after them."""
    w = wp.tid()
    nfit = contact_rows_fit(s, w)
    s.efc_overflow[w] = 0
    s.nefc[w] = 3 * nfit
    limit_rows_world(m, s, w, 3 * (s.ncon[w] - nfit))


@wp.kernel
def efc_x_kernel(m: ModelArrays, s: StateArrays):
    """One thread per (row, world): rows of Y = J L^-1 D^-1/2 are independent."""
    r, w = wp.tid()
    if r < s.nefc[w]:
        efc_x_row(m, s, w, r)


@wp.kernel
def efc_a_kernel(m: ModelArrays, s: StateArrays):
    """One thread per (row, world): Delassus entries (r, c >= r) and the row's free velocity."""
    r, w = wp.tid()
    if r < s.nefc[w]:
        efc_a_row(m, s, w, r)


@wp.kernel
def efc_warm_kernel(m: ModelArrays, s: StateArrays):
    """One thread per (row, world): the row velocity with the warm-start impulses applied."""
    r, w = wp.tid()
    if r < s.nefc[w]:
        warm_velocity_row(s, w, r)


@wp.kernel
def pgs_kernel(m: ModelArrays, s: StateArrays):
    """Projected Gauss-Seidel, one thread per world (the sweeps are sequential by nature)."""
    pgs_world(m, s, wp.tid())


@wp.kernel
def impulse_kernel(m: ModelArrays, s: StateArrays):
    """One thread per (dof, world): D^-1/2 Y^T lambda."""
    i, w = wp.tid()
    impulse_dof(m, s, w, i)


@wp.kernel
def step_end_kernel(m: ModelArrays, s: StateArrays):
    """The constrained velocity, integration and the per-world health check."""
    w = wp.tid()
    apply_impulses_world(m, s, w)
    freeze_world(m, s, w)
    for i in range(m.nv):
        s.qacc[w, i] = (s.qvel[w, i] - s.qacc[w, i]) / m.dt
    integrate_world(m, s, w)
    check_world(m, s, w)
