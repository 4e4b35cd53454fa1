"""Device-side layout of the batched model and state: Warp structs of arrays passed to every kernel.

Per-world randomisable model fields have a leading axis of 1 or nworld and are read with
`arr[param_row(worldid, arr.shape[0]), i]`. State arrays have the world axis first. Body index 0 is MuJoCo's
world body in the internal arrays (`bx*`, `cinert_*`, `cvel`, ...); the public `xpos`/`xquat` drop it.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.func
def param_row(w: int, n: int) -> int:
    """Row of world w in a per-world model field whose leading axis is n = 1 (shared) or nworld (its own): the
    same as w % n for both, without an integer division at every read in the per-world CPU loops (the narrow
    phase's pre-test spent 30 % of its time in them)."""
    return wp.min(w, n - 1)


JNT_FREE = wp.constant(0)
JNT_BALL = wp.constant(1)
JNT_SLIDE = wp.constant(2)
JNT_HINGE = wp.constant(3)

# status flags per world (bit field)
FLAG_NAN = wp.constant(1)
FLAG_CONTACT_OVERFLOW = wp.constant(2)
FLAG_EFC_OVERFLOW = wp.constant(4)
FLAG_FELL_THROUGH = wp.constant(8)

# which generalised forces a smooth-dynamics evaluation includes (kernels/smooth.py `dof_smooth_force`) and
# what its system matrix holds (`system_diag`)
FRC_FORWARD = wp.constant(0)  # MuJoCo's mj_forward: applied + motors + passive - bias; matrix M
FRC_STEP = wp.constant(1)  # the Euler step: + residual + stable PD; matrix M + dt (Kd + D) + dt^2 Kp
FRC_STAGE = wp.constant(2)  # an RK4 stage: applied + motors + passive + residual - bias; matrix M
FRC_PD = wp.constant(3)  # the RK4 step's stable-PD kick: stable PD alone; matrix M + dt Kd + dt^2 Kp


@wp.struct
class ModelArrays:
    nbody: int  # including the world body
    nv: int
    nq: int
    njnt: int
    npair: int
    nu: int
    ntrunk: int  # dofs outside the branches
    nbranch_column: int  # trunk columns of the branches' rows, all branches (branch_column)
    dt: float
    gravity: wp.vec3
    spd_kp_implicit: int  # 1: add dt^2 kp to the diagonal (fully implicit stable PD)
    solver_iterations: int
    solver_tolerance: float  # [m/s | rad/s] PGS stops once no row's velocity changes by more than this in a sweep
    contact_erp: float  # fraction of penetration removed per step
    contact_slop: float  # penetration [m] left uncorrected (avoids jitter)
    contact_margin: float  # [m] contacts are made up to this distance apart
    fall_height: float  # [m] a body origin below this height flags the world
    # bodies
    body_parentid: wp.array(dtype=int)
    body_rootid: wp.array(dtype=int)
    body_jntadr: wp.array(dtype=int)
    body_jntnum: wp.array(dtype=int)
    body_dofadr: wp.array(dtype=int)
    body_dofnum: wp.array(dtype=int)
    body_treeend: wp.array(dtype=int)  # one past the last body of b's subtree (bodies are depth-first)
    body_lastdof: wp.array(dtype=int)  # last dof of the body or of its nearest ancestor with dofs, -1: none
    body_pos: wp.array(dtype=wp.vec3)
    body_quat: wp.array(dtype=wp.quat)
    body_mass: wp.array2d(dtype=float)  # (1 | nworld, nbody)
    body_ipos: wp.array2d(dtype=wp.vec3)
    body_inertia: wp.array2d(dtype=wp.mat33)  # about the COM, body frame
    body_frozen: wp.array2d(dtype=int)  # (1 | nworld, nbody) 1: parked object, its free joint does not move
    # joints
    jnt_type: wp.array(dtype=int)
    jnt_qposadr: wp.array(dtype=int)
    jnt_dofadr: wp.array(dtype=int)
    jnt_bodyid: wp.array(dtype=int)
    jnt_pos: wp.array(dtype=wp.vec3)
    jnt_axis: wp.array(dtype=wp.vec3)
    jnt_limited: wp.array(dtype=int)
    jnt_range: wp.array(dtype=wp.vec2)
    jnt_stiffness: wp.array(dtype=float)
    # dofs
    dof_bodyid: wp.array(dtype=int)
    dof_jntid: wp.array(dtype=int)
    dof_parentid: wp.array(dtype=int)
    dof_madr: wp.array(dtype=int)  # start of the dof's row in the tree-sparse mass matrix
    # branch-parallel LTDL (kernels/tree.py branch_* / trunk_*): a branch is a maximal dof chain below the last
    # fork of its tree (a leg, an arm, the head, a whole box), the trunk is every other dof
    dof_depth: wp.array(dtype=int)  # number of dof ancestors (the row of dof i has dof_depth[i] + 1 entries)
    dof_ancestor: wp.array(dtype=int)  # (nM,) dof of each tree-sparse entry: madr[i] + p holds i's p-th ancestor
    dof_treeend: wp.array(dtype=int)  # one past the last dof of i's subtree (dofs are depth-first)
    dof_branch: wp.array(dtype=int)  # branch of the dof, -1: trunk
    branch_dofs: wp.array(dtype=wp.vec2i)  # (nbranch,) first and last dof of each branch (a contiguous chain)
    trunk_dof: wp.array(dtype=int)  # (ntrunk,) the trunk dofs, ascending
    branch_column: wp.array(dtype=wp.vec2i)  # (nbranch_column,) (branch, c): the branch rows' column of its c-th trunk ancestor
    dof_armature: wp.array(dtype=float)
    dof_damping: wp.array(dtype=float)
    dof_kp: wp.array2d(dtype=float)  # (1 | nworld, nv)
    dof_kd: wp.array2d(dtype=float)
    dof_taumax: wp.array2d(dtype=float)
    qpos0: wp.array(dtype=float)
    qpos_spring: wp.array(dtype=float)  # (nq,) joint spring rest positions (MuJoCo's qpos_spring)
    # geoms and the explicit contact pair list (type1 <= type2)
    geom_type: wp.array(dtype=int)  # collision type (ellipsoids collide as spheres)
    geom_bodyid: wp.array(dtype=int)
    geom_size: wp.array2d(dtype=wp.vec3)  # (1 | nworld, ngeom)
    geom_pos: wp.array2d(dtype=wp.vec3)  # (1 | nworld, ngeom), body frame
    geom_quat: wp.array(dtype=wp.quat)
    geom_friction: wp.array2d(dtype=float)  # (1 | nworld, ngeom) sliding friction
    geom_active: wp.array2d(dtype=int)  # (1 | nworld, ngeom) 0: excluded from contact
    geom_rbound: wp.array2d(dtype=float)  # (1 | nworld, ngeom) bounding-sphere radius, 0 for planes
    pair_geom1: wp.array(dtype=int)
    pair_geom2: wp.array(dtype=int)
    # motors
    actuator_dofadr: wp.array(dtype=int)
    actuator_gear: wp.array(dtype=float)
    actuator_ctrlrange: wp.array(dtype=wp.vec2)


@wp.struct
class StateArrays:
    qpos: wp.array2d(dtype=float)  # (nworld, nq)
    qvel: wp.array2d(dtype=float)  # (nworld, nv)
    qacc: wp.array2d(dtype=float)  # (nworld, nv) acceleration of the last step [incl. constraints]
    xpos: wp.array2d(dtype=wp.vec3)  # (nworld, nbody - 1) public, world body dropped
    xquat: wp.array2d(dtype=wp.vec4)  # (nworld, nbody - 1) public, (w, x, y, z)
    flags: wp.array(dtype=int)  # (nworld,) FLAG_* bits, sticky until reset
    # internal scratch, world axis LAST ([k, w], coalesced across worlds on the GPU); world body at index 0
    bxpos: wp.array2d(dtype=wp.vec3)
    bxquat: wp.array2d(dtype=wp.quat)
    xipos: wp.array2d(dtype=wp.vec3)
    subtree_com: wp.array2d(dtype=wp.vec3)
    subtree_mass: wp.array2d(dtype=float)
    xanchor: wp.array2d(dtype=wp.vec3)  # (njnt, nworld)
    xaxis: wp.array2d(dtype=wp.vec3)
    cinert_m: wp.array2d(dtype=float)
    cinert_h: wp.array2d(dtype=wp.vec3)
    cinert_i: wp.array2d(dtype=wp.mat33)
    crb_m: wp.array2d(dtype=float)
    crb_h: wp.array2d(dtype=wp.vec3)
    crb_i: wp.array2d(dtype=wp.mat33)
    cdof: wp.array2d(dtype=wp.spatial_vector)  # (nv, nworld)
    cdof_dot: wp.array2d(dtype=wp.spatial_vector)
    cvel: wp.array2d(dtype=wp.spatial_vector)  # (nbody, nworld)
    cacc: wp.array2d(dtype=wp.spatial_vector)
    cfrc: wp.array2d(dtype=wp.spatial_vector)
    cfrc_body: wp.array2d(dtype=wp.spatial_vector)  # (nbody, nworld) one body's RNE force (tree-parallel path)
    qM: wp.array2d(dtype=float)  # (nM, nworld) tree-sparse joint-space inertia (armature included)
    qLD: wp.array2d(dtype=float)  # (nM, nworld) LTDL factor of the stable-PD system matrix
    qfrc_bias: wp.array2d(dtype=float)
    qfrc_smooth: wp.array2d(dtype=float)  # total generalised force of the smooth dynamics
    qacc_smooth: wp.array2d(dtype=float)
    tmp_v: wp.array2d(dtype=float)  # (nv, nworld) scratch
    # RK4 (kernels/pipeline.py rk4_*): world axis first, like qpos/qvel, so one integration function serves both
    rk_qpos: wp.array2d(dtype=float)  # (nworld, nq) qpos at the start of the step
    rk_qvel: wp.array2d(dtype=float)  # (nworld, nv) qvel at the start of the step
    rk_k: wp.array2d(dtype=float)  # (nworld, nv) the last stage's velocity in the tangent space at q0 (RKMK)
    rk_vsum: wp.array2d(dtype=float)  # (nworld, nv) sum_i b_i k_i of the stage velocities, then the position velocity
    rk_asum: wp.array2d(dtype=float)  # (nworld, nv) sum_i b_i a_i of the stage accelerations
    # contacts
    ncon: wp.array(dtype=int)
    con_overflow: wp.array(dtype=int)
    con_pos: wp.array2d(dtype=wp.vec3)  # (nworld, ncon_max)
    con_normal: wp.array2d(dtype=wp.vec3)
    con_depth: wp.array2d(dtype=float)
    con_pair: wp.array2d(dtype=int)
    # parallel narrow phase: pair threads take slots here in any order, then contacts are sorted into con_*
    scon_pos: wp.array2d(dtype=wp.vec3)
    scon_normal: wp.array2d(dtype=wp.vec3)
    scon_depth: wp.array2d(dtype=float)
    scon_pair: wp.array2d(dtype=int)
    con_force: wp.array2d(dtype=wp.vec3)  # (nworld, ncon_max) normal, tangent1, tangent2 impulse / dt [N]
    # the previous step's contacts and impulses, for warm-starting PGS
    con_prev_n: wp.array(dtype=int)
    con_prev_pair: wp.array2d(dtype=int)
    con_prev_pos: wp.array2d(dtype=wp.vec3)
    con_prev_lambda: wp.array2d(dtype=wp.vec3)
    # constraint rows (contacts: 3 rows each; joint limits: 1 row)
    nefc: wp.array(dtype=int)
    efc_overflow: wp.array(dtype=int)
    efc_type: wp.array2d(dtype=int)  # 0 normal, 1 friction, 2 limit
    efc_id: wp.array2d(dtype=int)  # contact index (or joint)
    efc_tree: wp.array2d(dtype=wp.vec2i)  # trees (root bodies) of the row's two bodies, -1: the world
    efc_body: wp.array2d(dtype=wp.vec2i)  # bodies whose dof chains carry the row (0: none); -1 in x: dense row
    efc_bias: wp.array2d(dtype=float)  # velocity the row must reach [m/s | rad/s]
    efc_mu: wp.array2d(dtype=float)  # friction coefficient of the row's contact
    efc_j: wp.array3d(dtype=float)  # (nefc_max, nv, nworld)
    efc_y: wp.array3d(dtype=float)  # (nefc_max, nv, nworld) Y = J L^-1 D^-1/2 (rows sparse like J)
    efc_a: wp.array3d(dtype=float)  # (nefc_max, nefc_max, nworld) Delassus matrix
    efc_v: wp.array2d(dtype=float)  # row velocities during PGS
    efc_lambda: wp.array2d(dtype=float)  # impulses
    efc_span: wp.array2d(dtype=wp.vec2i)  # first and last row coupled to the row (same kinematic tree)
    # row groups (kernels/constraint.py `row_groups_world`): trees are keyed by their root body id
    tree_span: wp.array2d(dtype=wp.vec2i)  # (nbody + 1, nworld) first and last row on the tree (empty: lo > hi)
    tree_comp: wp.array2d(dtype=int)  # (nbody + 1, nworld) union-find parent of the tree (trees linked by rows)
    tree_group: wp.array2d(dtype=int)  # (nbody + 1, nworld) group of a union-find root, -1: none
    efc_group: wp.array2d(dtype=int)  # (nefc_max, nworld) independent PGS sub-problem of the row
    group_span: wp.array2d(dtype=wp.vec2i)  # (nbody + 1, nworld) first and last row of each group
    ngroup: wp.array(dtype=int)  # (nworld,) groups in use
    group_sweeps: wp.array2d(dtype=int)  # (nbody + 1, nworld) PGS sweeps each group took in the last solve


@wp.struct
class ControlArrays:
    qfrc_applied: wp.array2d(dtype=float)  # (nworld, nv) [N | N m]
    pd_target: wp.array2d(dtype=float)  # (nworld, nq)
    tau_residual: wp.array2d(dtype=float)  # (nworld, nv), clamped to the per-dof limit
    ctrl: wp.array2d(dtype=float)  # (nworld, nu) motor controls
