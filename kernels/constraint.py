"""Contacts and joint limits as one velocity-level system per world, solved by projected Gauss-Seidel.

All constraint rows of a world (3 per contact: normal + two tangents, 1 per active joint limit) act
through the same stable-PD system matrix M~ = M + h(Kd + D) + h^2 Kp whose factor the smooth step
already holds, so contact impulses see the PD terms (Tan et al. 2011, with contacts in the solve).
Rows:  J qdot_new >= bias (normal, limit)  and  |lambda_t| <= mu lambda_n  (Coulomb, circular cone).
"""

import warp as wp

from kernels.geometry import collide_geoms
from kernels.layout import (FLAG_CONTACT_OVERFLOW, FLAG_EFC_OVERFLOW, JNT_BALL, JNT_HINGE, JNT_SLIDE, ModelArrays,
                            StateArrays, param_row)
from kernels.math import orthonormal_tangents, quat_angle, quat_from_qpos, quat_log
from kernels.native import (add_row_span, add_rows3_span, chain_add_row, chain_copy, chain_dot_row, chain_dots3,
                            chain_eliminate, chain_jv, chain_point_jacobian, chain_scale, chain_zero, pgs_contact_step,
                            previous_impulse, store_block3)
from kernels.smooth import solve_root_down

wp.set_module_options({"enable_backward": False})

EFC_NORMAL = wp.constant(0)
EFC_FRICTION = wp.constant(1)
EFC_LIMIT = wp.constant(2)


@wp.func
def geom_frame(m: ModelArrays, s: StateArrays, w: int, g: int) -> wp.transform:
    """World position and orientation of geom g."""
    b = m.geom_bodyid[g]
    pos = s.bxpos[b, w] + wp.quat_rotate(s.bxquat[b, w], m.geom_pos[param_row(w, m.geom_pos.shape[0]), g])
    return wp.transform(pos, s.bxquat[b, w] * m.geom_quat[g])


@wp.func
def collide_posed(m: ModelArrays, s: StateArrays, w: int, p: int, frame1: wp.transform, ncon: wp.array(dtype=int),
                  overflow: wp.array(dtype=int), con_pos: wp.array2d(dtype=wp.vec3),
                  con_normal: wp.array2d(dtype=wp.vec3), con_depth: wp.array2d(dtype=float),
                  con_pair: wp.array2d(dtype=int)):
    """Narrow phase of pair p given its first geom's frame (`geom_frame`), with a bounding-sphere pre-test on
    the second's position; contacts take slots atomically."""
    g1 = m.pair_geom1[p]
    g2 = m.pair_geom2[p]
    pa = param_row(w, m.geom_active.shape[0])
    if m.geom_active[pa, g1] == 0 or m.geom_active[pa, g2] == 0:
        return
    pg = param_row(w, m.geom_size.shape[0])
    b2 = m.geom_bodyid[g2]
    pos1 = wp.transform_get_translation(frame1)
    pos2 = s.bxpos[b2, w] + wp.quat_rotate(s.bxquat[b2, w], m.geom_pos[param_row(w, m.geom_pos.shape[0]), g2])
    r1 = m.geom_rbound[param_row(w, m.geom_rbound.shape[0]), g1]
    r2 = m.geom_rbound[param_row(w, m.geom_rbound.shape[0]), g2]
    if r1 > 0.0 and r2 > 0.0:
        if wp.length(pos2 - pos1) > r1 + r2 + m.contact_margin:
            return
    rot2 = s.bxquat[b2, w] * m.geom_quat[g2]
    collide_geoms(w, m.geom_type[g1], pos1, wp.transform_get_rotation(frame1), m.geom_size[pg, g1], m.geom_type[g2],
                  pos2, rot2, m.geom_size[pg, g2], m.contact_margin, p, ncon, overflow, con_pos, con_normal, con_depth,
                  con_pair)


@wp.func
def collide_pair(m: ModelArrays, s: StateArrays, w: int, p: int, ncon: wp.array(dtype=int),
                 overflow: wp.array(dtype=int), con_pos: wp.array2d(dtype=wp.vec3),
                 con_normal: wp.array2d(dtype=wp.vec3), con_depth: wp.array2d(dtype=float),
                 con_pair: wp.array2d(dtype=int)):
    """`collide_posed` of pair p alone (one thread per pair)."""
    collide_posed(m, s, w, p, geom_frame(m, s, w, m.pair_geom1[p]), ncon, overflow, con_pos, con_normal, con_depth,
                  con_pair)


@wp.func
def clear_contacts(s: StateArrays, w: int):
    """Empty world w's contact buffer and its overflow count before a narrow phase fills them."""
    s.ncon[w] = 0
    s.con_overflow[w] = 0


@wp.func
def collide_world(m: ModelArrays, s: StateArrays, w: int):
    """Narrow phase over the model's explicit pair list, one pair after the other."""
    clear_contacts(s, w)
    # consecutive pairs that share their first geom reuse its frame (builder.contact_pairs lists them geom by geom)
    g1 = int(-1)
    frame1 = wp.transform_identity()
    for p in range(m.npair):
        if m.pair_geom1[p] != g1:
            g1 = m.pair_geom1[p]
            frame1 = geom_frame(m, s, w, g1)
        collide_posed(m, s, w, p, frame1, s.ncon, s.con_overflow, s.con_pos, s.con_normal, s.con_depth, s.con_pair)
    if s.con_overflow[w] > 0:
        s.flags[w] = s.flags[w] | FLAG_CONTACT_OVERFLOW


@wp.func
def order_contact(s: StateArrays, w: int, c: int):
    """Move staged contact c to its place in (pair, slot) order: the order the serial narrow phase gives,
    whatever order parallel pair threads took their slots in (a thread's own slots only increase)."""
    n = s.ncon[w]
    pc = s.scon_pair[w, c]
    rank = int(0)
    for k in range(n):
        pk = s.scon_pair[w, k]
        if pk < pc or (pk == pc and k < c):
            rank += 1
    s.con_pos[w, rank] = s.scon_pos[w, c]
    s.con_normal[w, rank] = s.scon_normal[w, c]
    s.con_depth[w, rank] = s.scon_depth[w, c]
    s.con_pair[w, rank] = pc


@wp.func
def warm_start_impulse(s: StateArrays, w: int, c: int, pair: int, pos: wp.vec3) -> wp.vec3:
    """Impulse of the same contact in the previous step, or zero: the k-th contact of a pair matches the
    previous step's k-th contact of that pair if it moved less than 2 cm. Resting contacts then start PGS
    converged and its sweeps stop after one or two."""
    # natively (`kernels.native`): two scans of the contact lists, Warp's per-access index code most of their cost
    return previous_impulse(s.con_pair, s.con_prev_n, s.con_prev_pair, s.con_prev_pos, s.con_prev_lambda, w, c, pair,
                            pos)


@wp.func
def add_point_jacobian(m: ModelArrays, s: StateArrays, w: int, b: int, p: wp.vec3, frame: wp.mat33, sign: float,
                       r0: int):
    """efc_j[r0 + k] += sign * frame[k] . d(velocity of the point p fixed to body b)/d(qdot), k = 0, 1, 2 (a
    contact's normal and tangent rows, one walk along b's dof chain)."""
    if b == 0:
        return
    # natively (`kernels.native`): Warp's per-access index code was most of this walk's cost on the CPU
    chain_point_jacobian(s.efc_j, s.cdof, m.dof_ancestor, m.dof_madr, m.dof_depth, w, r0, m.body_lastdof[b], p,
                         s.subtree_com[m.body_rootid[b], w], frame, sign)


@wp.func
def body_tree(m: ModelArrays, b: int) -> int:
    """Kinematic tree (root body) of body b; -1 for the world and for static bodies (no dofs on their chain:
    rows on them do not couple through them)."""
    if b <= 0:
        return -1
    if m.body_lastdof[b] < 0:
        return -1
    return m.body_rootid[b]


@wp.func
def set_row_bodies(m: ModelArrays, s: StateArrays, w: int, r: int, b1: int, b2: int):
    """Record which dof chains and trees a row lives on; rows inside one tree (self-contact) fall back to
    dense loops over the dofs."""
    t1 = body_tree(m, b1)
    t2 = body_tree(m, b2)
    if t1 >= 0 and t1 == t2:
        s.efc_body[r, w] = wp.vec2i(-1, -1)
    else:
        s.efc_body[r, w] = wp.vec2i(b2, b1)
    s.efc_tree[r, w] = wp.vec2i(t2, t1)


@wp.func
def rows_coupled(a: wp.vec2i, b: wp.vec2i) -> bool:
    """Whether two rows (given by their trees) share a kinematic tree; else their Delassus entry is exactly zero."""
    return (a[0] >= 0 and (a[0] == b[0] or a[0] == b[1])) or (a[1] >= 0 and (a[1] == b[0] or a[1] == b[1]))


@wp.func
def chain_start(m: ModelArrays, body: int) -> int:
    """Deepest dof of a row body's chain; -1 for the world (no dofs) and for the dense-row marker."""
    if body <= 0:
        return -1
    return m.body_lastdof[body]


@wp.func
def zero_jacobian_row(m: ModelArrays, s: StateArrays, w: int, r: int):
    """Zero row r of efc_j where it can be non-zero: on the dof chains of its bodies (efc_body set), every dof
    of a dense row. Entries off the chains are never read (`row_has_dof`), so they are not cleared."""
    bodies = s.efc_body[r, w]
    if bodies[0] < 0:
        for i in range(m.nv):
            s.efc_j[r, i, w] = 0.0
    else:
        for side in range(2):
            k = chain_start(m, bodies[side])
            while k >= 0:
                s.efc_j[r, k, w] = 0.0
                k = m.dof_parentid[k]


@wp.func
def new_row(m: ModelArrays, s: StateArrays, w: int) -> int:
    """The next free row (its efc_j is cleared by `zero_jacobian_row` once its bodies are known); -1: full."""
    r = s.nefc[w]
    if r >= s.efc_j.shape[0]:
        s.efc_overflow[w] = s.efc_overflow[w] + 1
        s.flags[w] = s.flags[w] | FLAG_EFC_OVERFLOW
        return -1
    s.nefc[w] = r + 1
    return r


@wp.func
def contact_rows(m: ModelArrays, s: StateArrays, w: int, c: int, r0: int):
    """The normal and two friction rows of contact c at rows r0, r0 + 1, r0 + 2."""
    h = m.dt
    pg = param_row(w, m.geom_friction.shape[0])
    p = s.con_pair[w, c]
    g1 = m.pair_geom1[p]
    g2 = m.pair_geom2[p]
    b1 = m.geom_bodyid[g1]
    b2 = m.geom_bodyid[g2]
    frame = orthonormal_tangents(s.con_normal[w, c])
    pos = s.con_pos[w, c]
    depth = s.con_depth[w, c]
    mu = wp.max(m.geom_friction[pg, g1], m.geom_friction[pg, g2])
    warm = warm_start_impulse(s, w, c, p, pos)
    for k in range(3):
        set_row_bodies(m, s, w, r0 + k, b1, b2)
    bodies = s.efc_body[r0, w]
    if bodies[0] < 0:
        for k in range(3):
            zero_jacobian_row(m, s, w, r0 + k)
    else:  # the three rows share their chains: cleared together
        for side in range(2):
            chain_zero(s.efc_j, m.dof_ancestor, m.dof_madr, m.dof_depth, w, r0, 3, chain_start(m, bodies[side]))
    add_point_jacobian(m, s, w, b2, pos, frame, 1.0, r0)
    add_point_jacobian(m, s, w, b1, pos, frame, -1.0, r0)
    for k in range(3):
        r = r0 + k
        s.efc_lambda[r, w] = warm[k]
        s.efc_id[r, w] = c
        s.efc_mu[r, w] = mu
        if k == 0:
            s.efc_type[r, w] = EFC_NORMAL
            # separated contacts may close their gap this step; penetration beyond the slop is pushed out
            bias = depth / h
            if depth > 0.0:
                bias = m.contact_erp * wp.max(depth - m.contact_slop, 0.0) / h
            s.efc_bias[r, w] = bias
        else:
            s.efc_type[r, w] = EFC_FRICTION
            s.efc_bias[r, w] = 0.0


@wp.func
def contact_rows_fit(s: StateArrays, w: int) -> int:
    """How many contacts get rows (3 each) within the row capacity."""
    return wp.min(s.ncon[w], s.efc_j.shape[0] // 3)


@wp.func
def make_rows_world(m: ModelArrays, s: StateArrays, w: int):
    """Constraint rows of the contacts and the violated (or nearly violated) joint limits."""
    s.efc_overflow[w] = 0
    nfit = contact_rows_fit(s, w)
    for c in range(nfit):
        contact_rows(m, s, w, c, 3 * c)
    s.nefc[w] = 3 * nfit
    limit_rows_world(m, s, w, 3 * (s.ncon[w] - nfit))
    row_groups_world(m, s, w)


@wp.func
def tree_find(s: StateArrays, w: int, t: int) -> int:
    """Union-find root of tree t (trees are linked by rows that touch two of them)."""
    while s.tree_comp[t, w] != t:
        t = s.tree_comp[t, w]
    return t


@wp.func
def row_groups_world(m: ModelArrays, s: StateArrays, w: int):
    """Per tree, its first and last row (`tree_span`: a row's coupled span is the union of its trees'); and
    the independent sub-problems of PGS: trees linked by rows form a group (a box stack, the humanoid and what
    it touches), rows of different groups share no tree, so their Delassus entries are exact zeros and the
    groups can be swept apart (`pgs_group_world`). Groups are numbered in the order of their first row."""
    n = s.nefc[w]
    for b in range(m.nbody):
        s.tree_comp[b, w] = b
        s.tree_group[b, w] = -1
        s.tree_span[b, w] = wp.vec2i(n, -1)
    # a contact's three rows share their trees: both walks go by row block (a contact, or one limit row), which
    # gives the spans and groups a walk row by row would, with a third of the loads and union-finds
    r = int(0)
    while r < n:
        last = r + wp.where(s.efc_type[r, w] == EFC_NORMAL, 2, 0)
        t = s.efc_tree[r, w]
        for side in range(2):
            ts = t[side]
            if ts >= 0:
                sp = s.tree_span[ts, w]
                s.tree_span[ts, w] = wp.vec2i(wp.min(sp[0], r), wp.max(sp[1], last))
        if t[0] >= 0 and t[1] >= 0:
            a = tree_find(s, w, t[0])
            c = tree_find(s, w, t[1])
            if a != c:
                s.tree_comp[wp.max(a, c), w] = wp.min(a, c)
        r = last + 1
    ngroup = int(0)
    r = int(0)
    while r < n:
        last = r + wp.where(s.efc_type[r, w] == EFC_NORMAL, 2, 0)
        t = s.efc_tree[r, w]
        ts = t[0]
        if ts < 0:
            ts = t[1]
        root = tree_find(s, w, ts)
        g = s.tree_group[root, w]
        if g < 0:
            g = ngroup
            s.tree_group[root, w] = g
            s.group_span[g, w] = wp.vec2i(r, last)
            ngroup += 1
        else:
            s.group_span[g, w] = wp.vec2i(s.group_span[g, w][0], last)
        for q in range(r, last + 1):
            s.efc_group[q, w] = g
        r = last + 1
    s.ngroup[w] = ngroup


@wp.func
def limit_rows_world(m: ModelArrays, s: StateArrays, w: int, contact_overflow: int):
    """Rows of the violated (or nearly violated) joint limits, after the contact rows (s.nefc of them)."""
    if contact_overflow > 0:
        s.efc_overflow[w] = s.efc_overflow[w] + contact_overflow
        s.flags[w] = s.flags[w] | FLAG_EFC_OVERFLOW
    limit_margin = 0.01
    h = m.dt
    for j in range(m.njnt):
        if m.jnt_limited[j] == 0:
            continue
        jt = m.jnt_type[j]
        qa = m.jnt_qposadr[j]
        da = m.jnt_dofadr[j]
        rng = m.jnt_range[j]
        if jt == JNT_HINGE or jt == JNT_SLIDE:
            q = s.qpos[w, qa]
            for side in range(2):
                dist = q - rng[0]
                sign = 1.0
                if side == 1:
                    dist = rng[1] - q
                    sign = -1.0
                # a row whenever this step could reach the limit (a fixed margin lets a fast joint overshoot)
                if dist < limit_margin + h * wp.abs(s.qvel[w, da]):
                    r = new_row(m, s, w)
                    if r >= 0:
                        s.efc_body[r, w] = wp.vec2i(m.jnt_bodyid[j], 0)
                        zero_jacobian_row(m, s, w, r)
                        s.efc_j[r, da, w] = sign
                        s.efc_tree[r, w] = wp.vec2i(body_tree(m, m.jnt_bodyid[j]), -1)
                        s.efc_type[r, w] = EFC_LIMIT
                        s.efc_id[r, w] = j
                        s.efc_mu[r, w] = 0.0
                        s.efc_lambda[r, w] = 0.0
                        s.efc_bias[r, w] = wp.where(dist < 0.0, 0.0, -dist / h)  # violated: held, `limit_project_world` moves it back
        elif jt == JNT_BALL:
            qb = quat_from_qpos(s.qpos[w, qa], s.qpos[w, qa + 1], s.qpos[w, qa + 2], s.qpos[w, qa + 3])
            ang = quat_angle(qb)
            dist = rng[1] - ang
            omega = wp.vec3(s.qvel[w, da], s.qvel[w, da + 1], s.qvel[w, da + 2])
            if dist < limit_margin + h * wp.length(omega) and ang > 1.0e-6:
                axis = quat_log(qb) / ang
                r = new_row(m, s, w)
                if r >= 0:
                    s.efc_body[r, w] = wp.vec2i(m.jnt_bodyid[j], 0)
                    zero_jacobian_row(m, s, w, r)
                    for k in range(3):
                        s.efc_j[r, da + k, w] = -axis[k]
                    s.efc_tree[r, w] = wp.vec2i(body_tree(m, m.jnt_bodyid[j]), -1)
                    s.efc_type[r, w] = EFC_LIMIT
                    s.efc_id[r, w] = j
                    s.efc_mu[r, w] = 0.0
                    s.efc_lambda[r, w] = 0.0
                    s.efc_bias[r, w] = wp.where(dist < 0.0, 0.0, -dist / h)  # violated: held, `limit_project_world` moves it back


@wp.func
def block_row(s: StateArrays, w: int, b: int) -> int:
    """First row of world w's row block b, -1 past its last: contact b's normal row 3 b for the contacts with rows,
    then the joint-limit rows one by one (`make_rows_world`'s order). The block-parallel stages launch one thread
    per block, since a contact's tangent rows are done by its normal row's thread."""
    nfit = contact_rows_fit(s, w)
    r = 3 * b
    if b >= nfit:
        r = 3 * nfit + (b - nfit)
    if r >= s.nefc[w]:
        return -1
    return r


@wp.func
def row_block(s: StateArrays, w: int, r: int) -> int:
    """Rows that share row r's bodies and are handled with it: 3 from a contact's normal row (its tangent
    rows follow), 0 for those tangent rows, 1 for a joint-limit row."""
    t = s.efc_type[r, w]
    if t == EFC_NORMAL:
        return 3
    if t == EFC_FRICTION:
        return 0
    return 1


@wp.func
def eliminate_to_ancestors(m: ModelArrays, s: StateArrays, w: int, r: int, nb: int, k: int):
    """One leaf-to-root step of L^T x = j on rows r .. r + nb - 1: x_i -= L_ki x_k for every ancestor i of dof k."""
    x0 = s.efc_y[r, k, w]
    x1 = float(0.0)
    x2 = float(0.0)
    if nb == 3:
        x1 = s.efc_y[r + 1, k, w]
        x2 = s.efc_y[r + 2, k, w]
    adr = m.dof_madr[k]
    i = m.dof_parentid[k]
    p = int(1)
    while i >= 0:
        lki = s.qLD[adr + p, w]
        s.efc_y[r, i, w] = s.efc_y[r, i, w] - lki * x0
        if nb == 3:
            s.efc_y[r + 1, i, w] = s.efc_y[r + 1, i, w] - lki * x1
            s.efc_y[r + 2, i, w] = s.efc_y[r + 2, i, w] - lki * x2
        i = m.dof_parentid[i]
        p += 1


@wp.func
def efc_x_row(m: ModelArrays, s: StateArrays, w: int, r: int):
    """Rows r .. r + nb - 1 (`row_block`: a contact's three rows, which share their dof chains, or a limit row)
    of Y = J L^-1 D^-1/2: solve L^T x = j from the leaves up along the rows' dof chains (Y keeps J's sparsity),
    then scale by D^-1/2. Tangent rows are done by their normal row's call."""
    nb = row_block(s, w, r)
    if nb == 0:
        return
    x = s.efc_y  # (nefc_max, nv, nworld); entries off the row's chains stay stale (`row_has_dof`)
    bodies = s.efc_body[r, w]
    if bodies[0] < 0:
        for q in range(nb):
            for i in range(m.nv):
                x[r + q, i, w] = s.efc_j[r + q, i, w]
        for kk in range(m.nv):
            eliminate_to_ancestors(m, s, w, r, nb, m.nv - 1 - kk)
    else:
        # the chain walks natively (`kernels.native`): Warp's per-access index code was most of their cost on the CPU
        for side in range(2):
            chain_copy(x, s.efc_j, m.dof_ancestor, m.dof_madr, m.dof_depth, w, r, nb,
                       chain_start(m, bodies[side]))
        for side in range(2):
            chain_eliminate(x, s.qLD, m.dof_ancestor, m.dof_madr, m.dof_depth, w, r, nb,
                            chain_start(m, bodies[side]))
    # scaled by D^-1/2, so that the Delassus entries are plain dot products: A = X D^-1 X^T = Y Y^T
    if bodies[0] < 0:
        for i in range(m.nv):
            sc = 1.0 / wp.sqrt(s.qLD[m.dof_madr[i], w])
            for q in range(nb):
                x[r + q, i, w] = x[r + q, i, w] * sc
    else:
        for side in range(2):
            chain_scale(x, s.qLD, m.dof_ancestor, m.dof_madr, m.dof_depth, w, r, nb,
                        chain_start(m, bodies[side]))


@wp.func
def block_dots(m: ModelArrays, s: StateArrays, w: int, r: int, nb: int, c: int, nc: int, walk: wp.vec2i,
               other: wp.vec2i, other_trees: wp.vec2i) -> wp.mat33:
    """Y[r + q] . Y[c + p] for q < nb, p < nc, summed over the dofs on both blocks' chains only (Y entries
    elsewhere are stale): along the chains of `walk` (the bodies of a sparse one of the two blocks), on each
    chain from the first dof whose body is an ancestor of the other block's body on that tree (`other`, trees
    `other_trees`; every dof if the other block is dense) up to the root. One walk serves the nb x nc entries
    of two contacts."""
    x = s.efc_y
    a00 = float(0.0)
    a01 = float(0.0)
    a02 = float(0.0)
    a10 = float(0.0)
    a11 = float(0.0)
    a12 = float(0.0)
    a20 = float(0.0)
    a21 = float(0.0)
    a22 = float(0.0)
    three = nb == 3 and nc == 3  # scalar sums: Warp's CPU code for mat33 accumulation is ~2x slower
    for side in range(2):
        b = walk[side]
        if b <= 0:
            continue
        t = body_tree(m, b)
        if t < 0:
            continue
        d = int(-1)
        if other[0] >= 0:
            if other_trees[0] == t:
                d = other[0]
            elif other_trees[1] == t:
                d = other[1]
            else:
                continue
        elif other_trees[0] != t and other_trees[1] != t:
            continue
        i = chain_start(m, b)
        on = d < 0
        if three:
            # two contacts: from the first dof on both blocks' chains up, the nine sums natively
            blk = chain_dots3(x, m.dof_ancestor, m.dof_madr, m.dof_depth, m.dof_bodyid, m.body_treeend, w, r, c, i, d,
                              wp.mat33(a00, a01, a02, a10, a11, a12, a20, a21, a22))
            a00 = blk[0, 0]
            a01 = blk[0, 1]
            a02 = blk[0, 2]
            a10 = blk[1, 0]
            a11 = blk[1, 1]
            a12 = blk[1, 2]
            a20 = blk[2, 0]
            a21 = blk[2, 1]
            a22 = blk[2, 2]
            continue
        while i >= 0:
            if not on:
                ab = m.dof_bodyid[i]
                on = ab <= d and d < m.body_treeend[ab]
            if on:
                r0 = x[r, i, w]
                c0 = x[c, i, w]
                if three:
                    r1 = x[r + 1, i, w]
                    r2 = x[r + 2, i, w]
                    c1 = x[c + 1, i, w]
                    c2 = x[c + 2, i, w]
                    a00 += r0 * c0
                    a01 += r0 * c1
                    a02 += r0 * c2
                    a10 += r1 * c0
                    a11 += r1 * c1
                    a12 += r1 * c2
                    a20 += r2 * c0
                    a21 += r2 * c1
                    a22 += r2 * c2
                else:
                    yr = block_column(x, w, r, nb, i)
                    yc = block_column(x, w, c, nc, i)
                    a00 += yr[0] * yc[0]
                    a01 += yr[0] * yc[1]
                    a02 += yr[0] * yc[2]
                    a10 += yr[1] * yc[0]
                    a20 += yr[2] * yc[0]
            i = m.dof_parentid[i]
    return wp.mat33(a00, a01, a02, a10, a11, a12, a20, a21, a22)


@wp.func
def block_column(x: wp.array3d(dtype=float), w: int, r: int, nb: int, i: int) -> wp.vec3:
    """Entries (r + q, i), q < nb, of a row-block array (efc_j or efc_y); zero beyond nb."""
    if nb == 3:
        return wp.vec3(x[r, i, w], x[r + 1, i, w], x[r + 2, i, w])
    return wp.vec3(x[r, i, w], 0.0, 0.0)


@wp.func
def block_outer(x: wp.array3d(dtype=float), w: int, r: int, nb: int, c: int, nc: int, i: int) -> wp.mat33:
    """Dof i's term of the nb x nc Delassus block of rows r.. against rows c.. (rows beyond nb / nc: zero)."""
    return wp.outer(block_column(x, w, r, nb, i), block_column(x, w, c, nc, i))


@wp.func
def efc_a_row(m: ModelArrays, s: StateArrays, w: int, r: int):
    """Rows r .. r + nb - 1 (`row_block`: a contact's three rows or a limit row; a contact's tangent rows are
    done by its normal row's call) of the Delassus matrix A = Y Y^T (its diagonal block and half of the coupled
    blocks of its span, each with its mirror) and their free velocities J qdot. Blocks share their bodies, so
    one walk along the shared chains gives a 3 x 3 block."""
    nb = row_block(s, w, r)
    if nb == 0:
        return
    x = s.efc_y
    n = s.nefc[w]
    bodies = s.efc_body[r, w]
    trees = s.efc_tree[r, w]
    # the rows these can couple to lie in [lo, hi], the union of their trees' row ranges: PGS and the warm
    # start only visit those (both ends are block boundaries: a tree's first and last rows)
    lo = n
    hi = int(-1)
    for side in range(2):
        t = trees[side]
        if t >= 0:
            sp = s.tree_span[t, w]
            lo = wp.min(lo, sp[0])
            hi = wp.max(hi, sp[1])
    for q in range(nb):
        s.efc_span[r + q, w] = wp.vec2i(lo, hi)
    c = lo
    while c <= hi:
        nc = row_block(s, w, c)
        if not rows_coupled(trees, s.efc_tree[c, w]):
            # exact zeros on both sides of the diagonal: an uncoupled block c < r whose own span ends before r
            # would not write them (block c writes the same zeros where its span reaches r)
            for q in range(nb):
                for p in range(nc):
                    s.efc_a[r + q, c + p, w] = 0.0
                    s.efc_a[c + p, r + q, w] = 0.0
            c += nc
            continue
        if c != r and (c > r) != ((c - r) % 2 != 0):
            # a coupled pair is computed by one of its two blocks: the lower one when they are an odd number of
            # rows apart, the upper one when even (a contact being 3 rows, rows and blocks are apart by the same
            # parity). Each block takes about half of its span's pairs, where the lower one took all of them: in
            # a stack of three boxes the first contact computed 12 blocks and the last 1. The same products in
            # the same order along the shared chains as from the other block (`block_dots`), so the same bits.
            c += nc
            continue
        cbodies = s.efc_body[c, w]
        blk = wp.mat33()
        if bodies[0] < 0 and cbodies[0] < 0:
            for i in range(m.nv):
                blk += block_outer(x, w, r, nb, c, nc, i)
        elif bodies[0] < 0:
            blk = block_dots(m, s, w, r, nb, c, nc, cbodies, bodies, trees)
        else:
            blk = block_dots(m, s, w, r, nb, c, nc, bodies, cbodies, s.efc_tree[c, w])
        if nb == 3 and nc == 3:  # two contacts: the whole block and its mirror, natively
            store_block3(s.efc_a, w, r, c, blk)
        else:
            for q in range(nb):
                for p in range(nc):
                    s.efc_a[r + q, c + p, w] = blk[q, p]
                    s.efc_a[c + p, r + q, w] = blk[q, p]
        c += nc
    # the rows' free velocities J qdot, one walk for the block
    v = wp.vec3(0.0)
    if bodies[0] < 0:
        for i in range(m.nv):
            v += block_column(s.efc_j, w, r, nb, i) * s.qvel[w, i]
    else:
        for side in range(2):
            v = chain_jv(s.efc_j, s.qvel, m.dof_ancestor, m.dof_madr, m.dof_depth, w, r, nb,
                         chain_start(m, bodies[side]), v)
    for q in range(nb):
        s.efc_v[r + q, w] = v[q]


@wp.func
def warm_velocity_row(s: StateArrays, w: int, r: int):
    """Row r's velocity with the warm-start impulses applied: efc_v[r] += sum_c A[r, c] lambda_c."""
    span = s.efc_span[r, w]
    acc = float(0.0)
    c = span[0]
    # four columns at a time, their loads issued together (a GPU thread otherwise waits a latency per column);
    # the same terms in the same order as one by one
    while c + 3 <= span[1]:
        l0 = s.efc_lambda[c, w]
        l1 = s.efc_lambda[c + 1, w]
        l2 = s.efc_lambda[c + 2, w]
        l3 = s.efc_lambda[c + 3, w]
        a0 = s.efc_a[r, c, w]
        a1 = s.efc_a[r, c + 1, w]
        a2 = s.efc_a[r, c + 2, w]
        a3 = s.efc_a[r, c + 3, w]
        if l0 != 0.0:
            acc += a0 * l0
        if l1 != 0.0:
            acc += a1 * l1
        if l2 != 0.0:
            acc += a2 * l2
        if l3 != 0.0:
            acc += a3 * l3
        c += 4
    while c <= span[1]:
        lc = s.efc_lambda[c, w]
        if lc != 0.0:
            acc += s.efc_a[r, c, w] * lc
        c += 1
    s.efc_v[r, w] = s.efc_v[r, w] + acc


@wp.func
def row_has_dof(trees: wp.vec2i, bodies: wp.vec2i, tree: int, a: int, end: int) -> bool:
    """Whether a dof of body `a` (on kinematic tree `tree`, `body_tree`; `end`: a's `body_treeend`) lies on the dof
    chains of a row with these trees and bodies (every dof of its trees for a dense row): elsewhere its efc_j and
    efc_y entries are stale, and rows on other trees have X[r, i] = 0. A chain holds the dofs of the body's
    ancestors, which depth-first numbering makes an index test."""
    if trees[0] != tree and trees[1] != tree:
        return False
    if bodies[0] < 0:
        return True
    for side in range(2):
        b = bodies[side]
        if b > 0 and a <= b and b < end:
            return True
    return False


@wp.func
def impulse_dof(m: ModelArrays, s: StateArrays, w: int, i: int):
    """tmp_v[i] = (D^-1/2 Y^T lambda)_i, the first half of M~^-1 J^T lambda = L^-1 D^-1/2 Y^T lambda."""
    u = float(0.0)
    a = m.dof_bodyid[i]
    tree = body_tree(m, a)
    end = m.body_treeend[a]
    # only the rows of the dof's tree can hold it, and they lie in its span (`row_groups_world`): with boxes most
    # rows are theirs, and every dof thread used to test all of a world's rows
    span = s.tree_span[tree, w]
    n = span[1] + 1
    # four rows at a time: their trees and bodies loaded together, then lambda and Y only for the rows that pass
    # (loading them for every row, as aefe2e7 did, cost 3 ns per world-step where most rows belong to boxes:
    # H200, session 11); the sum keeps the row order, so the bits are the same
    r = span[0]
    while r + 4 <= n:
        t0 = s.efc_tree[r, w]
        t1 = s.efc_tree[r + 1, w]
        t2 = s.efc_tree[r + 2, w]
        t3 = s.efc_tree[r + 3, w]
        b0 = s.efc_body[r, w]
        b1 = s.efc_body[r + 1, w]
        b2 = s.efc_body[r + 2, w]
        b3 = s.efc_body[r + 3, w]
        h0 = row_has_dof(t0, b0, tree, a, end)
        h1 = row_has_dof(t1, b1, tree, a, end)
        h2 = row_has_dof(t2, b2, tree, a, end)
        h3 = row_has_dof(t3, b3, tree, a, end)
        if h0:
            u += s.efc_lambda[r, w] * s.efc_y[r, i, w]
        if h1:
            u += s.efc_lambda[r + 1, w] * s.efc_y[r + 1, i, w]
        if h2:
            u += s.efc_lambda[r + 2, w] * s.efc_y[r + 2, i, w]
        if h3:
            u += s.efc_lambda[r + 3, w] * s.efc_y[r + 3, i, w]
        r += 4
    while r < n:
        if row_has_dof(s.efc_tree[r, w], s.efc_body[r, w], tree, a, end):
            u += s.efc_lambda[r, w] * s.efc_y[r, i, w]
        r += 1
    s.tmp_v[i, w] = u / wp.sqrt(s.qLD[m.dof_madr[i], w])


@wp.func
def yt_lambda_world(m: ModelArrays, s: StateArrays, w: int):
    """tmp_v <- Y^T lambda for world w, row by row along the rows' chains (the sums of `impulse_dof` in the same
    order, without testing every (row, dof) pair)."""
    for i in range(m.nv):
        s.tmp_v[i, w] = 0.0
    for r in range(s.nefc[w]):
        lam = s.efc_lambda[r, w]
        if lam == 0.0:
            continue
        bodies = s.efc_body[r, w]
        if bodies[0] < 0:
            for i in range(m.nv):
                s.tmp_v[i, w] = s.tmp_v[i, w] + lam * s.efc_y[r, i, w]
        else:
            for side in range(2):
                chain_add_row(s.tmp_v, s.efc_y, m.dof_ancestor, m.dof_madr, m.dof_depth, w, r,
                              chain_start(m, bodies[side]), lam)


@wp.func
def impulse_world(m: ModelArrays, s: StateArrays, w: int):
    """`impulse_dof` for every dof of world w at once: D^-1/2 Y^T lambda (the serial path's version)."""
    yt_lambda_world(m, s, w)
    for i in range(m.nv):
        s.tmp_v[i, w] = s.tmp_v[i, w] / wp.sqrt(s.qLD[m.dof_madr[i], w])


@wp.func
def warm_velocity_world(m: ModelArrays, s: StateArrays, w: int):
    """`warm_velocity_row` for every row of world w at once, as efc_v += Y (Y^T lambda) along the rows' chains:
    about 2 x (rows x chain length) multiply-adds instead of one per Delassus entry of each row's span (the same
    sums as A lambda, the uncoupled entries of A being exact zeros, in another order). tmp_v is free here (the
    smooth step's acceleration is in qacc_smooth) and holds Y^T lambda."""
    yt_lambda_world(m, s, w)
    for r in range(s.nefc[w]):
        bodies = s.efc_body[r, w]
        acc = float(0.0)
        if bodies[0] < 0:
            for i in range(m.nv):
                acc += s.efc_y[r, i, w] * s.tmp_v[i, w]
        else:
            for side in range(2):
                acc = chain_dot_row(s.efc_y, s.tmp_v, m.dof_ancestor, m.dof_madr, m.dof_depth, w, r,
                                    chain_start(m, bodies[side]), acc)
        s.efc_v[r, w] = s.efc_v[r, w] + acc


@wp.func
def pgs_world(m: ModelArrays, s: StateArrays, w: int):
    """Projected Gauss-Seidel sweeps over all rows of world w together (impulses in efc_lambda).

    On entry efc_v holds the rows' velocities with the warm start applied (`warm_velocity_row`); the
    impulses then go to qvel through `impulse_dof` and `apply_impulses_world`."""
    pgs_rows(m, s, w, -1, 0, s.nefc[w] - 1)


@wp.func
def pgs_group_world(m: ModelArrays, s: StateArrays, w: int, g: int):
    """PGS of group g of world w alone (`row_groups_world`): its rows share no tree with other groups' rows,
    so groups can be swept by different threads, and each stops when its own impulses settle."""
    if g < s.ngroup[w]:
        span = s.group_span[g, w]
        pgs_rows(m, s, w, g, span[0], span[1])


@wp.func
def limit_row_step(arr: float, lam: float, v: float, bias: float, change: float) -> wp.vec3:
    """A joint-limit row's projected step from its diagonal entry `arr`, impulse, velocity and bias: (the new
    impulse, its change, the sweep's largest row-velocity change including `change`)."""
    new = wp.max(0.0, lam - (v - bias) / arr)
    d = new - lam
    return wp.vec3(new, d, wp.max(change, arr * wp.abs(d)))


@wp.func
def pgs_rows(m: ModelArrays, s: StateArrays, w: int, g: int, lo: int, hi: int):
    """Projected Gauss-Seidel sweeps over rows lo..hi of group g (g < 0: every row)."""
    it = int(0)
    change = float(1.0e30)
    # sweeps stop early once no row velocity changes by more than the tolerance (resting contact converges fast)
    while it < m.solver_iterations and change > m.solver_tolerance:
        it += 1
        change = float(0.0)
        r = lo
        while r <= hi:
            # the row's group, type and span loaded together before any test of them: tested one after the other,
            # each load waited for the previous test (a GPU thread pays a memory latency per row for each)
            grp = g
            if g >= 0:
                grp = s.efc_group[r, w]
            t = s.efc_type[r, w]
            span = s.efc_span[r, w]  # rows outside it share no tree with r: exact zeros in A
            if grp != g or t == EFC_FRICTION:
                r += 1
                continue
            # A is symmetric, so row r's entries A[r, k] (contiguous in k on the CPU) stand for the column
            if t == EFC_NORMAL:
                # a contact: its normal row, then the two friction rows seeing the normal's change, an isotropic
                # step, then projection onto the disk (natively, `pgs_contact_step`). The isotropic metric makes the
                # fixed point of a sliding contact oppose its slip velocity (maximal dissipation); a full 2x2 block
                # step would not.
                res = pgs_contact_step(s.efc_a, s.efc_v, s.efc_lambda, s.efc_bias, s.efc_mu, w, r, change)
                change = res[0]
                if res[1] != 0.0 or res[2] != 0.0 or res[3] != 0.0:
                    # one pass applies the contact's three changes (its rows share their bodies, hence their span)
                    add_rows3_span(s.efc_a, s.efc_v, w, r, span[0], span[1], res[1], res[2], res[3])
                r += 3
                continue
            # a joint-limit row: unilateral
            arr = s.efc_a[r, r, w] + 1.0e-9
            step = limit_row_step(arr, s.efc_lambda[r, w], s.efc_v[r, w], s.efc_bias[r, w], change)
            d = step[1]
            change = step[2]
            s.efc_lambda[r, w] = step[0]
            if d != 0.0:
                add_row_span(s.efc_a, s.efc_v, w, r, span[0], span[1], d)
            r += 1
    s.group_sweeps[wp.max(g, 0), w] = it


@wp.func
def apply_impulses_world(m: ModelArrays, s: StateArrays, w: int):
    """qvel += L^-1 tmp_v (tmp_v from `impulse_dof`), contact forces out, contacts kept for the warm start (the
    branch-parallel path does the same in kernels.tree.impulse_*_kernel and `step_end_joints_kernel`)."""
    n = s.nefc[w]
    if n > 0:
        solve_root_down(m, s.qLD, w, s.tmp_v, w)
    for i in range(m.nv):
        s.qvel[w, i] = s.qvel[w, i] + s.tmp_v[i, w]
    for r in range(n):
        keep_contact_force(m, s, w, r)
    for c in range(s.ncon[w]):
        keep_contact(s, w, c)
    s.con_prev_n[w] = s.ncon[w]


@wp.func
def keep_contact_force(m: ModelArrays, s: StateArrays, w: int, r: int):
    """Row r, if it is a contact's normal row: that contact's force out and its impulse kept for the warm start."""
    if s.efc_type[r, w] == EFC_NORMAL:
        c = s.efc_id[r, w]
        impulse = wp.vec3(s.efc_lambda[r, w], s.efc_lambda[r + 1, w], s.efc_lambda[r + 2, w])
        s.con_force[w, c] = impulse / m.dt
        s.con_prev_lambda[w, c] = impulse


@wp.func
def keep_contact(s: StateArrays, w: int, c: int):
    """Contact c's pair and position kept for the next step's warm start (`warm_start_impulse`)."""
    s.con_prev_pair[w, c] = s.con_pair[w, c]
    s.con_prev_pos[w, c] = s.con_pos[w, c]
