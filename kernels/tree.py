"""Smooth dynamics with many threads per world: one per (body, world) or (dof, world).

The serial tree walks of `kernels/smooth.py` become independent per element: a body's thread composes
its ancestors' joint transforms itself, subtree sums run over the body's contiguous index range
(bodies are numbered depth first), and a dof's thread walks its own ancestor chain. That costs about
the tree depth in extra flops but gives 20-60 threads per world instead of one: at ~16k worlds one
thread per world leaves a GPU mostly idle, stalled on memory latency with no other warps to switch to.

Every kernel is launched with dim (n, nworld) so that the world index varies fastest across threads
and the world-last scratch arrays (`[k, w]`) are read and written coalesced. The results equal the
serial functions' (the per-body and per-dof pieces are the same functions of `kernels/smooth.py`, only the
summation order differs); tests run both against MuJoCo.
"""

import warp as wp

from kernels.layout import ControlArrays, ModelArrays, StateArrays, param_row
from kernels.math import force_cross, inertia_mul, spatial_dot
from kernels.smooth import (
    body_frame,
    body_inertia,
    body_velocity,
    dof_smooth_force,
    euler_kick_dof,
    factor_dof,
    mass_matrix_row,
    solve_down_dof,
    solve_up_dof,
    system_row,
)

# Blocks of 64 threads, as kernels.pipeline's (the reason and the measurement are there).
wp.set_module_options({"enable_backward": False, "block_dim": 64})


@wp.func
def world_frame(m: ModelArrays, s: StateArrays, w: int, b: int) -> wp.transform:
    """World frame of body b (identity for the world body), composing the local frames of its ancestors.

    Joint frames are covariant, so b's frame is parent's frame composed with b's frame relative to the
    parent; free joints sit only on children of the world, where relative and absolute coincide."""
    x = wp.transform_identity()
    a = b
    while a > 0:
        x = wp.transform_multiply(body_frame(m, s, w, a, wp.transform_identity(), 0), x)
        a = m.body_parentid[a]
    return x


@wp.kernel
def pose_kernel(m: ModelArrays, s: StateArrays):
    """Body poses, joint anchors/axes and body COMs."""
    b, w = wp.tid()
    if b == 0:
        s.bxpos[0, w] = wp.vec3(0.0)
        s.bxquat[0, w] = wp.quat_identity()
        s.xipos[0, w] = wp.vec3(0.0)
        return
    x = body_frame(m, s, w, b, world_frame(m, s, w, m.body_parentid[b]), 1)
    pos = wp.transform_get_translation(x)
    rot = wp.transform_get_rotation(x)
    s.bxpos[b, w] = pos
    s.bxquat[b, w] = rot
    s.xpos[w, b - 1] = pos
    s.xquat[w, b - 1] = wp.vec4(rot[3], rot[0], rot[1], rot[2])
    s.xipos[b, w] = pos + wp.quat_rotate(rot, m.body_ipos[param_row(w, m.body_ipos.shape[0]), b])


@wp.kernel
def subtree_kernel(m: ModelArrays, s: StateArrays):
    """Subtree masses and centres of mass (the tree reference points)."""
    b, w = wp.tid()
    pw = param_row(w, m.body_mass.shape[0])
    if b == 0:
        s.subtree_mass[0, w] = m.body_mass[pw, 0]
        s.subtree_com[0, w] = wp.vec3(0.0)
        return
    ms = float(0.0)
    mc = wp.vec3(0.0)
    for d in range(b, m.body_treeend[b]):
        md = m.body_mass[pw, d]
        ms += md
        mc += md * s.xipos[d, w]
    s.subtree_mass[b, w] = ms
    if ms > 1.0e-12:
        s.subtree_com[b, w] = mc / ms
    else:
        s.subtree_com[b, w] = s.xipos[b, w]


@wp.kernel
def inertia_kernel(m: ModelArrays, s: StateArrays):
    """Body inertias about the tree reference point (world orientation) and the motion axes of b's dofs."""
    b, w = wp.tid()
    if b == 0:
        return
    body_inertia(m, s, w, b)


@wp.func
def chain_velocity(m: ModelArrays, s: StateArrays, w: int, i: int) -> wp.spatial_vector:
    """Sum of cdof * qvel over dof i and its ancestors (-1: zero)."""
    v = wp.spatial_vector()
    while i >= 0:
        v = v + s.cdof[i, w] * s.qvel[w, i]
        i = m.dof_parentid[i]
    return v


@wp.kernel
def velocity_kernel(m: ModelArrays, s: StateArrays):
    """Body spatial velocities cvel and the derivatives cdof_dot of b's dof axes."""
    b, w = wp.tid()
    if b == 0:
        s.cvel[0, w] = wp.spatial_vector()
        return
    p = m.body_parentid[b]
    v = wp.spatial_vector()
    if p > 0:
        v = chain_velocity(m, s, w, m.body_lastdof[p])
    s.cvel[b, w] = body_velocity(m, s, w, b, v)


@wp.kernel
def body_force_kernel(m: ModelArrays, s: StateArrays):
    """Per-body RNE force (zero joint acceleration) and the composite inertia of b's subtree."""
    b, w = wp.tid()
    if b == 0:
        return
    a = wp.spatial_vector(wp.vec3(0.0), -m.gravity)
    i = m.body_lastdof[b]
    while i >= 0:
        a = a + s.cdof_dot[i, w] * s.qvel[w, i]
        i = m.dof_parentid[i]
    s.cacc[b, w] = a
    mb = s.cinert_m[b, w]
    h = s.cinert_h[b, w]
    inertia = s.cinert_i[b, w]
    v = s.cvel[b, w]
    s.cfrc_body[b, w] = inertia_mul(mb, h, inertia, a) + force_cross(v, inertia_mul(mb, h, inertia, v))
    cm = float(0.0)
    ch = wp.vec3(0.0)
    ci = wp.mat33()
    for d in range(b, m.body_treeend[b]):
        cm += s.cinert_m[d, w]
        ch += s.cinert_h[d, w]
        ci += s.cinert_i[d, w]
    s.crb_m[b, w] = cm
    s.crb_h[b, w] = ch
    s.crb_i[b, w] = ci


@wp.kernel
def subtree_force_kernel(m: ModelArrays, s: StateArrays):
    """The RNE force of b's subtree (cfrc), summed over its contiguous body range once per body: the dof
    threads of a ball joint, and the root's six, each summed it themselves before."""
    b, w = wp.tid()
    if b == 0:
        return
    fsub = wp.spatial_vector()
    for d in range(b, m.body_treeend[b]):
        fsub = fsub + s.cfrc_body[d, w]
    s.cfrc[b, w] = fsub


@wp.kernel
def dof_kernel(m: ModelArrays, s: StateArrays, c: ControlArrays, mode: int):
    """Per (dof, world): dof i's bias force, mass-matrix row, smooth force of kind `mode` (FRC_*) and
    system-matrix row (factorised per world next)."""
    i, w = wp.tid()
    cd = s.cdof[i, w]
    bias = spatial_dot(cd, s.cfrc[m.dof_bodyid[i], w])
    s.qfrc_bias[w, i] = bias
    s.qfrc_smooth[i, w] = dof_smooth_force(m, s, c, w, i, bias, mode)
    mass_matrix_row(m, s, w, i)
    system_row(m, s, w, i, mode)


# ---- branch-parallel LTDL factor and solve of the system matrix (the Euler step's "factor_solve") ----
#
# Featherstone's LTDL runs from the leaves up: dof k's row, once all its descendants are done, updates the
# rows of its ancestors. The rows of a branch (a dof chain below the last fork of its tree: a leg, an arm,
# the head, a free box) only receive updates from the branch itself, so the branches factorise in parallel
# (one thread per (branch, world)); what they owe the trunk rows above the forks, sum_k D_k L_ki L_kj over
# the branch dofs k below trunk row i, is gathered per trunk row (one thread per (trunk dof, world)), then one
# thread per world factorises the trunk. The solve follows the same order: L^T z = b along each branch, the
# trunk's share gathered, the trunk solved, then the branches root-down. The arithmetic is the serial
# factorisation's with the trunk updates summed in another order (round-off only).


@wp.kernel
def branch_factor_kernel(m: ModelArrays, s: StateArrays):
    """Per (branch, world): LTDL of the branch's rows in the branch's own columns, and L^T z = b along the
    branch (tmp_v, before D^-1); the rows' trunk columns follow in `branch_columns_kernel`."""
    br, w = wp.tid()
    span = m.branch_dofs[br]
    first = span[0]
    n = span[1] - first + 1
    for kk in range(n):
        factor_dof(m, s, w, span[1] - kk, first, m.dof_depth[first])  # trunk columns: branch_columns_kernel
    for k in range(first, first + n):
        s.tmp_v[k, w] = s.qfrc_smooth[k, w]
    for kk in range(n):
        solve_up_dof(m, s.qLD, w, s.tmp_v, w, span[1] - kk, first)


@wp.kernel
def branch_columns_kernel(m: ModelArrays, s: StateArrays):
    """Per (branch column e, world) (`branch_column[e]`: a branch and its c-th trunk ancestor j): the LTDL of the
    branch rows' entries in column j, after `branch_factor_kernel` has done the branch's own columns.

    Those entries take no part in the branch's own columns, and each depends only on the branch's L and D and
    its own column: for k from the branch's last dof up, each branch ancestor i of k loses H_kj L_ki, then
    H_kj becomes L_kj = H_kj / D_k -- the serial factor's operations on them, in its order. A leg's rows carry
    6 such columns, an arm's 15 of their up to 25 entries: one thread per column instead of the branch's one."""
    e, w = wp.tid()
    if e >= m.nbranch_column:
        return
    bc = m.branch_column[e]
    span = m.branch_dofs[bc[0]]
    c = bc[1]
    df = m.dof_depth[span[0]] - 1  # depth of the fork (the branch's parent dof): column c sits nb + c into row k
    for kk in range(span[1] - span[0] + 1):
        k = span[1] - kk
        adrk = m.dof_madr[k]
        nb = m.dof_depth[k] - df  # row k's entries in the branch (k and its branch ancestors)
        h = s.qLD[adrk + nb + c, w]
        for pk in range(1, nb):
            i = m.dof_ancestor[adrk + pk]
            at = m.dof_madr[i] + m.dof_depth[i] - df + c
            s.qLD[at, w] = s.qLD[at, w] - h * s.qLD[adrk + pk, w]
        s.qLD[adrk + nb + c, w] = h / s.qLD[adrk, w]


@wp.func
def trunk_row(m: ModelArrays, s: StateArrays, t: int, w: int):
    """Row i = trunk_dof[t] of qLD and b_i of world w less the branches' share, sum over branch dofs k below i
    of D_k L_ki L_k(i's row) and L_ki z_k."""
    i = m.trunk_dof[t]
    adri = m.dof_madr[i]
    di = m.dof_depth[i]
    b = s.qfrc_smooth[i, w]
    # row i's entries four at a time in registers, each updated by the branch dofs k in order as when row i was
    # read, changed and written back per k (the same operations per entry, so the same bits): written in place,
    # every k waited for the previous k's stores, since row k's loads may alias them for the compiler
    q0 = int(0)
    while q0 <= di:
        a0 = s.qLD[adri + q0, w]
        a1 = float(0.0)
        a2 = float(0.0)
        a3 = float(0.0)
        if q0 + 1 <= di:
            a1 = s.qLD[adri + q0 + 1, w]
        if q0 + 2 <= di:
            a2 = s.qLD[adri + q0 + 2, w]
        if q0 + 3 <= di:
            a3 = s.qLD[adri + q0 + 3, w]
        for k in range(i + 1, m.dof_treeend[i]):
            if m.dof_branch[k] < 0:
                continue
            adrk = m.dof_madr[k]
            off = adrk + m.dof_depth[k] - di  # L_ki: i is the (depth_k - depth_i)-th entry of row k
            lki = s.qLD[off, w]
            dl = s.qLD[adrk, w] * lki
            a0 = a0 - dl * s.qLD[off + q0, w]
            if q0 + 1 <= di:
                a1 = a1 - dl * s.qLD[off + q0 + 1, w]
            if q0 + 2 <= di:
                a2 = a2 - dl * s.qLD[off + q0 + 2, w]
            if q0 + 3 <= di:
                a3 = a3 - dl * s.qLD[off + q0 + 3, w]
            if q0 == 0:
                b -= lki * s.tmp_v[k, w]
        s.qLD[adri + q0, w] = a0
        if q0 + 1 <= di:
            s.qLD[adri + q0 + 1, w] = a1
        if q0 + 2 <= di:
            s.qLD[adri + q0 + 2, w] = a2
        if q0 + 3 <= di:
            s.qLD[adri + q0 + 3, w] = a3
        q0 += 4
    s.tmp_v[i, w] = b


@wp.kernel
def trunk_rows_kernel(m: ModelArrays, s: StateArrays):
    """Per (trunk dof, world): `trunk_row`."""
    t, w = wp.tid()
    if t < m.ntrunk:
        trunk_row(m, s, t, w)


@wp.kernel
def trunk_factor_kernel(m: ModelArrays, s: StateArrays):
    """Per world: LTDL of the trunk rows, the trunk's solve, the trunk dofs' unconstrained velocity."""
    w = wp.tid()
    nt = m.ntrunk
    for tt in range(nt):
        factor_dof(m, s, w, m.trunk_dof[nt - 1 - tt], 0, 0)
    for tt in range(nt):
        solve_up_dof(m, s.qLD, w, s.tmp_v, w, m.trunk_dof[nt - 1 - tt], 0)
    for t in range(nt):
        k = m.trunk_dof[t]
        s.tmp_v[k, w] = s.tmp_v[k, w] / s.qLD[m.dof_madr[k], w]
        solve_down_dof(m, s.qLD, w, s.tmp_v, w, k)  # ascending: k's (trunk) ancestors are done
        euler_kick_dof(m, s, w, k)


@wp.kernel
def branch_solve_kernel(m: ModelArrays, s: StateArrays):
    """Per (branch, world): D^-1 and L x = y down the branch (the trunk is solved), then the branch dofs'
    unconstrained velocity."""
    br, w = wp.tid()
    span = m.branch_dofs[br]
    for k in range(span[0], span[1] + 1):
        s.tmp_v[k, w] = s.tmp_v[k, w] / s.qLD[m.dof_madr[k], w]
        solve_down_dof(m, s.qLD, w, s.tmp_v, w, k)
        euler_kick_dof(m, s, w, k)


@wp.kernel
def impulse_trunk_kernel(m: ModelArrays, s: StateArrays):
    """Per world: the trunk's share of qvel += L^-1 tmp_v (tmp_v: D^-1/2 Y^T lambda from the impulse stage),
    root down; the branches follow in `impulse_branch_kernel`."""
    w = wp.tid()
    if s.nefc[w] == 0:
        return
    for t in range(m.ntrunk):
        k = m.trunk_dof[t]
        solve_down_dof(m, s.qLD, w, s.tmp_v, w, k)
        s.qvel[w, k] = s.qvel[w, k] + s.tmp_v[k, w]


@wp.kernel
def impulse_branch_kernel(m: ModelArrays, s: StateArrays):
    """Per (branch, world): the branch's share of qvel += L^-1 tmp_v, root down (the trunk is done)."""
    br, w = wp.tid()
    if s.nefc[w] == 0:
        return
    span = m.branch_dofs[br]
    for k in range(span[0], span[1] + 1):
        solve_down_dof(m, s.qLD, w, s.tmp_v, w, k)
        s.qvel[w, k] = s.qvel[w, k] + s.tmp_v[k, w]
