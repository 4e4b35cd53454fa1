"""Kernels of the public simulator stages and the fused physics step (one thread per world): semi-implicit
Euler, and classic RK4 of the smooth dynamics with the stable-PD and constraint impulses split off (rk4_*)."""

import warp as wp

from kernels.constraint import (apply_impulses_world, block_row, clear_contacts, collide_pair, collide_world,
                                contact_rows, contact_rows_fit, efc_a_row, efc_x_row, impulse_dof, impulse_world,
                                keep_contact, keep_contact_force, limit_rows_world, make_rows_world, order_contact,
                                pgs_group_world, pgs_world, row_groups_world, warm_velocity_row, warm_velocity_world)
from kernels.layout import (FLAG_CONTACT_OVERFLOW, FLAG_FELL_THROUGH, FLAG_NAN, FRC_FORWARD, FRC_PD, FRC_STAGE,
                            FRC_STEP, JNT_BALL, JNT_FREE, JNT_HINGE, JNT_SLIDE, ControlArrays, ModelArrays,
                            StateArrays, param_row)
from kernels.math import quat_angle, quat_exp, quat_from_qpos, quat_log, rotvec_rate
from kernels.smooth import (bias_world, euler_kick_dof, factor_world, kinematics_world, mass_matrix_world,
                            smooth_acceleration_world, solve_vec, velocity_world)

# Blocks of 64 threads: at 16384 worlds a per-world stage is 16384 threads, 64 blocks of 256 on 64 of an H100's
# 132 SMs, where blocks of 64 spread them over all (session 23 on an H200: 4 % less profiled time a step, 0.6 %
# more steps/s standing, 1.9 % with boxes; docs/benchmarks.md). Threads do the same work at any size.
wp.set_module_options({"enable_backward": False, "block_dim": 64})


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
    smooth_acceleration_world(m, s, c, w, FRC_FORWARD)
    for i in range(m.nv):
        s.qacc[w, i] = s.tmp_v[i, w]


@wp.func
def integrate_joint(m: ModelArrays, q_in: wp.array2d(dtype=float), v: wp.array2d(dtype=float), h: float, w: int,
                    j: int, q_out: wp.array2d(dtype=float)):
    """`integrate_pos` for joint j alone (its qpos entries depend on its own dofs only)."""
    jt = m.jnt_type[j]
    qa = m.jnt_qposadr[j]
    da = m.jnt_dofadr[j]
    if jt == JNT_FREE:
        for k in range(3):
            q_out[w, qa + k] = q_in[w, qa + k] + h * v[w, da + k]
        q = quat_from_qpos(q_in[w, qa + 3], q_in[w, qa + 4], q_in[w, qa + 5], q_in[w, qa + 6])
        q = wp.normalize(q * quat_exp(wp.vec3(v[w, da + 3], v[w, da + 4], v[w, da + 5]), h))
        q_out[w, qa + 3] = q[3]
        q_out[w, qa + 4] = q[0]
        q_out[w, qa + 5] = q[1]
        q_out[w, qa + 6] = q[2]
    elif jt == JNT_BALL:
        q = quat_from_qpos(q_in[w, qa], q_in[w, qa + 1], q_in[w, qa + 2], q_in[w, qa + 3])
        q = wp.normalize(q * quat_exp(wp.vec3(v[w, da], v[w, da + 1], v[w, da + 2]), h))
        q_out[w, qa] = q[3]
        q_out[w, qa + 1] = q[0]
        q_out[w, qa + 2] = q[1]
        q_out[w, qa + 3] = q[2]
    else:
        q_out[w, qa] = q_in[w, qa] + h * v[w, da]


@wp.func
def integrate_pos(m: ModelArrays, q_in: wp.array2d(dtype=float), v: wp.array2d(dtype=float), h: float, w: int,
                  q_out: wp.array2d(dtype=float)):
    """q_out <- q_in (+) h v for world w (MuJoCo's mj_integratePos): free/ball quaternions integrate exactly
    (rotation by |omega| h about omega, in the body frame); q_out may be q_in."""
    for j in range(m.njnt):
        integrate_joint(m, q_in, v, h, w, j, q_out)


@wp.func
def limit_project_joint(m: ModelArrays, s: StateArrays, w: int, j: int):
    """Move joint j, if it is outside its limits, a fraction `contact_erp` of the way back, in position only.

    The limit rows only keep the velocity from deepening a violation; pushing out through the velocity
    (Baumgarte) would leave that push in qvel once the joint is back inside, and a joint started far
    outside its range (gymnasium's ant starts its ankles 30 degrees out) would swing through the range
    instead of settling. Joint coordinates are independent, so this projection moves nothing else."""
    if m.jnt_limited[j] == 0:
        return
    erp = m.contact_erp
    jt = m.jnt_type[j]
    qa = m.jnt_qposadr[j]
    rng = m.jnt_range[j]
    if jt == JNT_HINGE or jt == JNT_SLIDE:
        q = s.qpos[w, qa]
        if q < rng[0]:
            s.qpos[w, qa] = q + erp * (rng[0] - q)
        elif q > rng[1]:
            s.qpos[w, qa] = q - erp * (q - rng[1])
    elif jt == JNT_BALL:
        qb = quat_from_qpos(s.qpos[w, qa], s.qpos[w, qa + 1], s.qpos[w, qa + 2], s.qpos[w, qa + 3])
        ang = quat_angle(qb)
        if ang > rng[1] and ang > 1.0e-6:
            axis = wp.normalize(quat_log(qb))
            qn = wp.quat_from_axis_angle(axis, ang - erp * (ang - rng[1]))
            s.qpos[w, qa] = qn[3]
            s.qpos[w, qa + 1] = qn[0]
            s.qpos[w, qa + 2] = qn[1]
            s.qpos[w, qa + 3] = qn[2]


@wp.func
def limit_project_world(m: ModelArrays, s: StateArrays, w: int):
    """`limit_project_joint` for every joint of world w."""
    for j in range(m.njnt):
        limit_project_joint(m, s, w, j)


@wp.func
def joint_ndof(m: ModelArrays, j: int) -> int:
    """Degrees of freedom of joint j (free 6, ball 3, hinge and slide 1)."""
    jt = m.jnt_type[j]
    if jt == JNT_FREE:
        return 6
    if jt == JNT_BALL:
        return 3
    return 1


@wp.func
def freeze_joint(m: ModelArrays, v: wp.array2d(dtype=float), w: int, j: int):
    """A parked (inactive) object keeps its pose: joint j's dofs get zero velocity in v (qvel or a position
    velocity) when its body is parked in world w."""
    if m.body_frozen[param_row(w, m.body_frozen.shape[0]), m.jnt_bodyid[j]] != 0:
        da = m.jnt_dofadr[j]
        for k in range(joint_ndof(m, j)):
            v[w, da + k] = 0.0


@wp.func
def freeze_world(m: ModelArrays, v: wp.array2d(dtype=float), w: int):
    """`freeze_joint` for every joint of world w."""
    for j in range(m.njnt):
        freeze_joint(m, v, w, j)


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
        if s.bxpos[b, w][2] < m.fall_height and m.body_frozen[param_row(w, m.body_frozen.shape[0]), b] == 0:
            s.flags[w] = s.flags[w] | FLAG_FELL_THROUGH


@wp.func
def euler_kick_world(m: ModelArrays, s: StateArrays, w: int):
    """`euler_kick_dof` for every dof of world w."""
    for i in range(m.nv):
        euler_kick_dof(m, s, w, i)


@wp.func
def step_begin_world(m: ModelArrays, s: StateArrays, c: ControlArrays, w: int):
    """Smooth dynamics with stable PD, the unconstrained new velocity, contacts and constraint rows of world w
    (after the opening health check)."""
    smooth_acceleration_world(m, s, c, w, FRC_STEP)
    euler_kick_world(m, s, w)
    collide_world(m, s, w)
    make_rows_world(m, s, w)


@wp.kernel
def step_begin_kernel(m: ModelArrays, s: StateArrays, c: ControlArrays):
    """Smooth dynamics with stable PD, the unconstrained new velocity, contacts and constraint rows."""
    w = wp.tid()
    # a non-finite input state is flagged and parked before normalising quaternions could hide it
    check_world(m, s, w)
    step_begin_world(m, s, c, w)


@wp.kernel
def check_kernel(m: ModelArrays, s: StateArrays):
    """The step's opening health check alone (the tree-parallel Euler path's smooth stages follow it); the
    contact count is reset here for the pair-parallel narrow phase, which may run beside the smooth stages."""
    w = wp.tid()
    check_world(m, s, w)
    clear_contacts(s, w)


@wp.kernel
def clear_contacts_kernel(m: ModelArrays, s: StateArrays):
    """`check_kernel` without the health check, for the steps of one `physics.step` call after its first: the
    previous step's closing check already ran on the same state (nothing writes qpos, qvel or the body poses
    between the two), so the opening check there would flag nothing new and park nothing."""
    clear_contacts(s, wp.tid())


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
    """The tree-parallel step: factor, solve and the unconstrained velocity (`check_kernel` reset the contacts)."""
    w = wp.tid()
    factor_and_solve_world(m, s, w)
    euler_kick_world(m, s, w)


@wp.kernel
def collide_pairs_kernel(m: ModelArrays, s: StateArrays):
    """One thread per (pair, world); contacts are staged in scon_* in whatever order slots are taken."""
    p, w = wp.tid()
    collide_pair(m, s, w, p, s.ncon, s.con_overflow, s.scon_pos, s.scon_normal, s.scon_depth, s.scon_pair)


# At most REGISTER_CAP registers a thread (SimOptions.register_cap): ptxas gives efc_a_kernel 240 and the narrow
# phase 246, so an SM holds 4 of their 64-thread blocks (8 warps), while at 16384 worlds they have ~4000 busy
# warps (efc_a: ~8 of its 84 row blocks a world hold a contact, standing) and ~10000 (20 contact pairs a world,
# 134 with the boxes). At 128 an SM holds 8 blocks, at the price of ~450 bytes of spills (local memory, cached)
# a thread in efc_a and ~270 in the narrow phase (ptxas 12.9 -v on the module's PTX). The same code, so the same
# operations. Session 25's A/B on an H100 (16384 worlds): efc_a 2.2 / 4.3 ns faster (standing / boxes), the narrow
# phase 0.5 / 1.6: on by default since (docs/benchmarks.md "Session 25").
REGISTER_CAP = 128


@wp.kernel(cuda_max_registers=REGISTER_CAP)
def collide_pairs_capped_kernel(m: ModelArrays, s: StateArrays):
    """`collide_pairs_kernel` compiled with at most REGISTER_CAP registers a thread."""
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
    """Per world: the row count of the contacts, then the joint-limit rows after them, then the row groups."""
    w = wp.tid()
    nfit = contact_rows_fit(s, w)
    s.efc_overflow[w] = 0
    s.nefc[w] = 3 * nfit
    limit_rows_world(m, s, w, 3 * (s.ncon[w] - nfit))
    row_groups_world(m, s, w)


@wp.kernel
def efc_x_kernel(m: ModelArrays, s: StateArrays):
    """One thread per (row block, world): rows of Y = J L^-1 D^-1/2 are independent, a contact's three done
    together (`block_row`)."""
    b, w = wp.tid()
    r = block_row(s, w, b)
    if r >= 0:
        efc_x_row(m, s, w, r)


@wp.kernel
def efc_a_kernel(m: ModelArrays, s: StateArrays):
    """One thread per (row block, world): the block's Delassus entries (r, c >= r) and free velocities."""
    b, w = wp.tid()
    r = block_row(s, w, b)
    if r >= 0:
        efc_a_row(m, s, w, r)


@wp.kernel(cuda_max_registers=REGISTER_CAP)
def efc_a_capped_kernel(m: ModelArrays, s: StateArrays):
    """`efc_a_kernel` compiled with at most REGISTER_CAP registers a thread."""
    b, w = wp.tid()
    r = block_row(s, w, b)
    if r >= 0:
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
def pgs_group_kernel(m: ModelArrays, s: StateArrays):
    """Projected Gauss-Seidel, one thread per (row group, world): groups share no tree (`row_groups_world`)."""
    g, w = wp.tid()
    pgs_group_world(m, s, w, g)


# ---- the same constraint stages with one thread per world (the serial CPU path): the row loops run inside
# the thread, so a world's rows stay in cache and no thread is launched for the empty rows of the capacity ----


@wp.func
def efc_x_world(m: ModelArrays, s: StateArrays, w: int):
    for r in range(s.nefc[w]):
        efc_x_row(m, s, w, r)


@wp.func
def efc_a_world(m: ModelArrays, s: StateArrays, w: int):
    for r in range(s.nefc[w]):
        efc_a_row(m, s, w, r)


@wp.kernel
def efc_x_world_kernel(m: ModelArrays, s: StateArrays):
    efc_x_world(m, s, wp.tid())


@wp.kernel
def efc_a_world_kernel(m: ModelArrays, s: StateArrays):
    efc_a_world(m, s, wp.tid())


@wp.kernel
def efc_warm_world_kernel(m: ModelArrays, s: StateArrays):
    warm_velocity_world(m, s, wp.tid())


@wp.func
def pgs_groups_world(m: ModelArrays, s: StateArrays, w: int):
    """PGS group after group in one thread: each group stops when its own impulses settle."""
    for g in range(s.ngroup[w]):
        pgs_group_world(m, s, w, g)


@wp.kernel
def pgs_groups_world_kernel(m: ModelArrays, s: StateArrays):
    """PGS group after group in one thread per world: each group stops when its own impulses settle."""
    pgs_groups_world(m, s, wp.tid())


@wp.kernel
def impulse_world_kernel(m: ModelArrays, s: StateArrays):
    impulse_world(m, s, wp.tid())


@wp.kernel
def impulse_kernel(m: ModelArrays, s: StateArrays):
    """One thread per (dof, world): D^-1/2 Y^T lambda."""
    i, w = wp.tid()
    impulse_dof(m, s, w, i)


@wp.func
def step_end_world(m: ModelArrays, s: StateArrays, w: int):
    """`step_end_kernel` for world w."""
    apply_impulses_world(m, s, w)
    freeze_world(m, s.qvel, w)
    for i in range(m.nv):
        s.qacc[w, i] = (s.qvel[w, i] - s.qacc[w, i]) / m.dt
    # semi-implicit Euler: qpos advances with the new qvel
    integrate_pos(m, s.qpos, s.qvel, m.dt, w, s.qpos)
    limit_project_world(m, s, w)
    check_world(m, s, w)


@wp.kernel
def step_end_kernel(m: ModelArrays, s: StateArrays):
    """The constrained velocity, integration and the per-world health check."""
    step_end_world(m, s, wp.tid())


@wp.kernel
def step_end_joints_kernel(m: ModelArrays, s: StateArrays):
    """`step_end_world` after a solve that left the constrained velocity in qvel, one thread per (joint |
    contact, world): joint k's freeze, acceleration, integration and limit projection; contact k's force from its
    normal row 3k (the only rows that give one) and the contact kept for the warm start. Each touches only its
    own entries, in the same order as the per-world loops (same bits); on a GPU one thread walking all of them
    waited a memory latency at every load behind a store, and one thread per row launched nefc_max threads a
    world for ncon_max normal rows. `step_end_check_kernel` follows."""
    k, w = wp.tid()
    if k < m.njnt:
        freeze_joint(m, s.qvel, w, k)
        da = m.jnt_dofadr[k]
        for q in range(joint_ndof(m, k)):
            s.qacc[w, da + q] = (s.qvel[w, da + q] - s.qacc[w, da + q]) / m.dt
        integrate_joint(m, s.qpos, s.qvel, m.dt, w, k, s.qpos)
        limit_project_joint(m, s, w, k)
    if 3 * k < s.nefc[w]:
        keep_contact_force(m, s, w, 3 * k)
    if k < s.ncon[w]:
        keep_contact(s, w, k)


@wp.kernel
def step_end_check_kernel(m: ModelArrays, s: StateArrays):
    """The rest of `step_end_world` per world, after `step_end_joints_kernel`: the contact count kept, the health
    check."""
    w = wp.tid()
    s.con_prev_n[w] = s.ncon[w]
    check_world(m, s, w)


@wp.kernel
def step_world_kernel(m: ModelArrays, s: StateArrays, c: ControlArrays, nstep: int, groups: int, w0: int):
    """`nstep` whole Euler steps of one world in one thread (the serial CPU path): the same stages, in the same
    order, as its separate launches step_begin .. integrate (`groups` != 0: PGS per row group), but a world's
    state, rows and Delassus matrix stay in cache from stage to stage and step to step, where separate launches
    sweep all worlds' data through the cache once per stage (worlds are independent, so the results are the
    same bit for bit). Thread i steps world w0 + i: `physics.step` splits the worlds over CPU threads."""
    w = w0 + wp.tid()
    for step in range(nstep):
        if step == 0:
            check_world(m, s, w)  # later steps start where the previous one's closing check left the state
        step_begin_world(m, s, c, w)
        efc_x_world(m, s, w)
        efc_a_world(m, s, w)
        warm_velocity_world(m, s, w)
        if groups != 0:
            pgs_groups_world(m, s, w)
        else:
            pgs_world(m, s, w)
        impulse_world(m, s, w)
        step_end_world(m, s, w)


# ---- RK4 (MuJoCo's mj_RungeKutta with N = 4) of the smooth dynamics ----
#
# Stage i (c = 0, 1/2, 1/2, 1; b = 1/6, 1/3, 1/3, 1/6) evaluates a_i = M(q_i)^-1 f(q_i, v_i) (FRC_STAGE:
# applied, motor, passive, residual and bias forces, damping explicit) at q_i = q0 (+) c_i dt k_{i-1},
# v_i = v0 + c_i dt a_{i-1}, and the final state is q0 (+) dt sum b_i k_i, v0 + dt sum b_i a_i. For hinge,
# slide and free-joint translation dofs k_i = v_i. Ball and free-joint rotations live on SO(3): q_i =
# q0 exp(u_i) with the rotation vector u_i = c_i dt k_{i-1}, whose rate is k_i = dexp^-1_{-u_i}(v_i), not
# the body angular velocity v_i itself (Runge-Kutta-Munthe-Kaas; adding up the v_i directly is only second
# order in the rotation). This is what MuJoCo 4's mj_step does with integrator="RK4" (matched to 1e-12
# per step in float64 against its stage states).
#
# The stable-PD force and the contact / limit impulses are not smooth: they are computed once per step at
# the start pose q0 from the RK4 velocity v* = v0 + dt sum b_i a_i (the PD kick with the Euler step's
# implicit matrix, then PGS in that metric) and act as an impulse D spread evenly over the step, i.e. a
# constant generalised acceleration D / dt added to every stage. Integrated exactly that adds D to the
# velocity and dt D / 2 to the position (sum b_i = 1, sum b_i c_i = 1/2):
#     v <- v* + D,    q <- q0 (+) dt (sum b_i k_i + D / 2).
# Without PD gains and constraint rows D = 0 and this is MuJoCo's RK4 step; with them a body resting on
# the ground or held by PD against gravity stays at rest (zero velocity, unchanged pose), which adding the
# whole D to the position would not (a resting box would hover g dt^2 / 2 up with qvel -g dt / 2).


@wp.func
def rk4_weight(stage: int) -> float:
    """b_i of the classic RK4 tableau."""
    if stage == 0 or stage == 3:
        return 1.0 / 6.0
    return 1.0 / 3.0


@wp.func
def rk4_node(stage: int) -> float:
    """c_i of the classic RK4 tableau: the stage's fraction of the step."""
    if stage == 0:
        return 0.0
    if stage == 3:
        return 1.0
    return 0.5


@wp.func
def rk4_init_world(m: ModelArrays, s: StateArrays, w: int):
    """Keep the start state (q0, v0) and clear the stage sums."""
    for i in range(m.nq):
        s.rk_qpos[w, i] = s.qpos[w, i]
    for i in range(m.nv):
        s.rk_qvel[w, i] = s.qvel[w, i]
        s.rk_k[w, i] = 0.0
        s.rk_vsum[w, i] = 0.0
        s.rk_asum[w, i] = 0.0


@wp.func
def rk4_tangent_world(m: ModelArrays, s: StateArrays, w: int, stage: int):
    """rk_k <- k_i, stage `stage`'s velocity qvel as the rate of its displacement from q0: dexp^-1 of the
    stage rotation u_i = c_i dt k_{i-1} (rk_k on entry) for ball and free-joint rotations, qvel elsewhere."""
    h = rk4_node(stage) * m.dt
    for j in range(m.njnt):
        jt = m.jnt_type[j]
        da = m.jnt_dofadr[j]
        r = int(-1)  # first rotational dof of a ball or free joint
        if jt == JNT_FREE:
            for k in range(3):
                s.rk_k[w, da + k] = s.qvel[w, da + k]
            r = da + 3
        elif jt == JNT_BALL:
            r = da
        else:
            s.rk_k[w, da] = s.qvel[w, da]
        if r >= 0:
            u = h * wp.vec3(s.rk_k[w, r], s.rk_k[w, r + 1], s.rk_k[w, r + 2])
            rate = rotvec_rate(u, wp.vec3(s.qvel[w, r], s.qvel[w, r + 1], s.qvel[w, r + 2]))
            for a in range(3):
                s.rk_k[w, r + a] = rate[a]


@wp.func
def rk4_stage_world(m: ModelArrays, s: StateArrays, w: int, stage: int):
    """Stage `stage`'s velocity k_i and acceleration (tmp_v) into the sums, then the next stage's state
    q0 (+) c dt k_i, v0 + c dt a_i into qpos/qvel; after the last stage the kick's: q0 and v*."""
    rk4_tangent_world(m, s, w, stage)
    b = rk4_weight(stage)
    for i in range(m.nv):
        s.rk_vsum[w, i] = s.rk_vsum[w, i] + b * s.rk_k[w, i]
        s.rk_asum[w, i] = s.rk_asum[w, i] + b * s.tmp_v[i, w]
    if stage < 3:
        h = rk4_node(stage + 1) * m.dt
        integrate_pos(m, s.rk_qpos, s.rk_k, h, w, s.qpos)
        for i in range(m.nv):
            s.qvel[w, i] = s.rk_qvel[w, i] + h * s.tmp_v[i, w]
    else:
        for i in range(m.nq):
            s.qpos[w, i] = s.rk_qpos[w, i]
        for i in range(m.nv):
            s.qvel[w, i] = s.rk_qvel[w, i] + m.dt * s.rk_asum[w, i]


@wp.func
def rk4_kick_world(m: ModelArrays, s: StateArrays, w: int):
    """The unconstrained new velocity v* + dt tmp_v (tmp_v: the stable-PD acceleration solved at q0, v*);
    qacc keeps v0 for the step's acceleration, as in the Euler step."""
    for i in range(m.nv):
        v0 = s.rk_qvel[w, i]
        v = s.qvel[w, i] + m.dt * s.tmp_v[i, w]
        s.qacc_smooth[i, w] = (v - v0) / m.dt
        s.qacc[w, i] = v0
        s.qvel[w, i] = v


@wp.kernel
def rk4_begin_kernel(m: ModelArrays, s: StateArrays, c: ControlArrays):
    """RK4: the four smooth stages, the stable-PD kick at the start pose, contacts and constraint rows."""
    w = wp.tid()
    check_world(m, s, w)
    rk4_init_world(m, s, w)
    stage = int(0)
    while stage < 4:  # a loop, not unrolled: one copy of the smooth dynamics in the compiled kernel
        smooth_acceleration_world(m, s, c, w, FRC_STAGE)
        rk4_stage_world(m, s, w, stage)
        stage += 1
    smooth_acceleration_world(m, s, c, w, FRC_PD)
    rk4_kick_world(m, s, w)
    collide_world(m, s, w)
    make_rows_world(m, s, w)


@wp.kernel
def rk4_init_kernel(m: ModelArrays, s: StateArrays):
    """The tree-parallel RK4 step's opening: the health check, the start state kept, the sums cleared."""
    w = wp.tid()
    check_world(m, s, w)
    rk4_init_world(m, s, w)


@wp.kernel
def rk4_stage_solve_kernel(m: ModelArrays, s: StateArrays, stage: int):
    """Tree-parallel RK4: stage `stage`'s factor and solve after kernels.tree's stages, then the next state."""
    w = wp.tid()
    factor_and_solve_world(m, s, w)
    rk4_stage_world(m, s, w, stage)


@wp.kernel
def rk4_kick_solve_kernel(m: ModelArrays, s: StateArrays):
    """Tree-parallel RK4: the stable-PD kick's factor and solve; the contact count is reset for the
    pair-parallel narrow phase that follows."""
    w = wp.tid()
    factor_and_solve_world(m, s, w)
    rk4_kick_world(m, s, w)
    clear_contacts(s, w)


@wp.kernel
def rk4_end_kernel(m: ModelArrays, s: StateArrays):
    """The constrained velocity, the RK4 position update and the per-world health check."""
    w = wp.tid()
    apply_impulses_world(m, s, w)
    freeze_world(m, s.qvel, w)
    for i in range(m.nv):
        s.qacc[w, i] = (s.qvel[w, i] - s.qacc[w, i]) / m.dt
        # the kick D = qvel - v* (stable PD + constraints), held constant over the step, moves q by dt D / 2
        vstar = s.rk_qvel[w, i] + m.dt * s.rk_asum[w, i]
        s.rk_vsum[w, i] = s.rk_vsum[w, i] + 0.5 * (s.qvel[w, i] - vstar)
    freeze_world(m, s.rk_vsum, w)
    integrate_pos(m, s.rk_qpos, s.rk_vsum, m.dt, w, s.qpos)
    limit_project_world(m, s, w)
    check_world(m, s, w)
