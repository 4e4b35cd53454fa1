"""Builds the batched device `Model` (and fresh States/Controls) from a host `ModelSpec`."""

from __future__ import annotations

import dataclasses
import os

import numpy as np
import warp as wp

from kernels.geometry import PAIR_MAX_CONTACTS
from kernels.layout import ControlArrays, ModelArrays, StateArrays
from warp_boxloco.spec import GeomType, JointType, ModelSpec
from warp_boxloco.types import Control, Model, State


@dataclasses.dataclass(frozen=True)
class SimOptions:
    """Solver settings that MJCF does not carry."""

    solver_iterations: int = 30
    """Projected Gauss-Seidel sweeps per step (at most)."""
    solver_tolerance: float = 1.0e-5
    """[m/s | rad/s] PGS sweeps of a group stop once no row's velocity changes by more than this in a sweep
    (A_rr |d lambda|: the same for light and heavy bodies). 1e-5 m/s creeps at most 0.1 mm in 10 s; the
    standing humanoid needs 5 sweeps for it (1e-6: 8, 1e-7: 11)."""
    contact_erp: float = 0.2
    """Fraction of penetration (beyond the slop) removed per step."""
    contact_slop: float = 0.001
    """Penetration [m] left uncorrected, so resting contacts do not jitter."""
    contact_margin: float = 0.01
    """Contacts are made while surfaces are closer than this [m] (speculative contacts)."""
    ncon_max: int | None = None
    """Contact capacity per world; None: estimated from the pair list (at most 64)."""
    nefc_max: int | None = None
    """Constraint-row capacity per world; None: 3 ncon_max + limited joints."""
    spd_kp_implicit: bool = True
    """Add dt^2 Kp to the system matrix (fully implicit stable PD) besides dt Kd."""
    fall_height: float = -5.0
    """[m] a body below this height flags its world as fallen through."""
    self_collision: bool = False
    """Collide the bodies of one articulation with each other (filtered by contype/conaffinity)."""
    pgs_groups: bool = True
    """Solve independent groups of constraint rows (kinematic trees linked by rows: the humanoid, a box stack,
    a lone box) as separate PGS problems, each stopping when its own impulses settle; on the tree-parallel
    path one thread per (group, world). False: one PGS over all rows of a world, stopped together."""
    pgs_shared: bool | None = None
    """With pgs_groups, on a GPU: each group's sweeps run in shared memory (`kernels/pgs_shared.py`: the thread
    copies its group's Delassus block, row velocities, impulses, biases and friction there first; groups of up to
    24 rows, larger ones from memory as before). The same sweeps and operations as one thread from memory, so the
    same results up to the compiler's contraction; on the CPU the same kernel sweeps from memory. None: on where
    a world holds one row-group tree (`Model.ntree == 1`: a character alone, as the walk task) on a GPU, off
    otherwise: its 48.5 KB a 32-thread block let an SM hold 4 blocks, one wave at one group a world but five with
    the benchmark's boxes (H100, session 25, 16384 worlds: standing 1.010x, boxes 0.982x; H200, session 24:
    1.049x, 0.971x; `docs/benchmarks.md`)."""
    register_cap: bool = True
    """On a GPU (tree-parallel path): the Delassus-block stage (efc_a) and the narrow phase from kernels compiled
    with at most `kernels.pipeline.REGISTER_CAP` registers a thread (their own builds take 240-246, which lets
    an SM hold 8 warps of a stage that has thousands busy), spilling the rest to cached local memory. The same
    code. On since session 25's A/B on an H100 (16384 worlds, medians of two runs: standing 1.005x, efc_a -2.2 ns
    a world-step; boxes 1.028x, efc_a -4.3 ns, narrow phase -1.6 ns; `docs/benchmarks.md`). The CPU ignores it."""
    branch_factor: bool = True
    """On the tree-parallel path (Euler), factorise and solve the system matrix branch-parallel: one thread per
    (branch, world) for the legs, arms, head and objects, then the trunk (`kernels/tree.py`); False: one
    thread per world walks every dof. The per-world path always factorises serially."""
    grouped_stages: tuple[str, ...] = ()
    """On the tree-parallel path with branch_factor, stages (of GROUPED_STAGES: "trunk_rows") whose threads are
    launched in blocks of one group of 32 worlds' elements instead of the row kernels' (element, world) order
    (`kernels.factor_grouped`): the branch rows that every trunk row of a world sums then come from L2 once a block.
    The same thread code. Session 26's A/B on an H200 (one run a side, 16384 worlds) had the trunk rows so 2.2 ns a
    world-step faster (of 10.4), the dof rows and branch columns so 1.6-1.9 and 0.6-0.7 ns slower (removed, with
    the trunk rows one thread per world: 8 ns slower); off until the trunk rows alone are timed (`python -m
    warp_boxloco.bench physics --grouped trunk_rows`)."""
    block_dim: int = 0
    """CUDA threads per block of the step's launches; 0: the kernel modules' own, 64 (`kernels.pipeline`,
    `kernels.tree`: at 16384 worlds a per-world stage's 16384 threads in blocks of 256 fill 64 of an H100's 132
    SMs, in blocks of 64 all of them). For tuning on other cards (`python -m warp_boxloco.bench physics
    --block-dim 128`); a module runs compiled for the block size of its launch (`bash tools/gpu_aot.sh` with
    BLOCK_DIM=N builds that variant). The results do not depend on it."""
    concurrent_contacts: bool = True
    """On a GPU (tree-parallel Euler path), run the narrow phase and the contact rows on a second stream beside
    the smooth stages and the factor, which they do not depend on (`physics.step`); False: all in one stream.
    The same kernels either way, so the same results."""
    cpu_threads: int | None = None
    """CPU threads of the per-world step (`physics.step`): the worlds are split into contiguous chunks, one
    Warp launch each, run side by side (Warp's CPU launches release the GIL). The worlds are independent,
    so the results are the same bits for any count. None: the cores this process may run on; 1: one launch
    in the calling thread. Only the fused per-world Euler path (the CPU default) uses it."""
    tree_parallel: bool | None = None
    """Smooth dynamics with one thread per (body | dof, world) rather than one per world; None: on CUDA
    devices only (a GPU needs the threads; the single-threaded CPU backend only pays the extra flops)."""
    integrator: str | None = None
    """Time integrator, "Euler" or "RK4"; None: MJCF's `<option integrator>` ("implicitfast" loads as "Euler").

    "Euler" is semi-implicit Euler: qvel advances with the smooth acceleration, the damping and the stable-PD
    terms implicit in M + dt (Kd + D) + dt^2 Kp, then the contact / limit impulses; qpos advances with the
    new qvel (MuJoCo's Euler with implicit damping). First order: energy errors scale with dt.

    "RK4" is MuJoCo's classic four-stage Runge-Kutta (mj_RungeKutta) of the smooth dynamics (gravity,
    Coriolis, applied, motor, passive and residual forces; damping explicit, as in MuJoCo), with the ball
    and free-joint rotations of each stage on SO(3) (the stage angular velocities pass through dexp^-1, as
    MuJoCo 4 does), so contact-free trajectories follow mj_step with integrator="RK4". The stable PD and
    the contact / limit impulses are velocity-level, not smooth forces, so they are split off: computed once
    per step at the start pose from the RK4 velocity v* (the PD kick in M + dt Kd + dt^2 Kp, then PGS in
    that metric, exactly as the Euler step does with its free velocity) and applied as an impulse D held
    constant over the step: qvel <- v* + D, qpos <- q0 (+) dt (sum b_i k_i + D / 2). Without PD gains and
    constraint rows that is MuJoCo's RK4 step (4th order); with them the split part is first order, a body
    resting on contacts or held by PD against a constant load such as gravity stays at rest (zero velocity,
    unchanged pose), and a contact made during a step can sink by up to dt v / 2 before erp pushes it out
    (Euler: none). Costs 5 smooth-dynamics evaluations per step instead of 1 and is explicit in the damping: stiff
    dampers need a smaller dt than under "Euler". docs/integrators.md has the measurements."""


INTEGRATORS = ("Euler", "RK4")

# pairs (type1 <= type2) the narrow phase implements, with their most contacts
_SUPPORTED = {(GeomType(a), GeomType(b)): n for (a, b), n in PAIR_MAX_CONTACTS.items()}


def _collision_type(t: int) -> int:
    return int(GeomType.SPHERE) if t == GeomType.ELLIPSOID else int(t)


def geom_rbound(types: np.ndarray, sizes: np.ndarray) -> np.ndarray:
    """Bounding-sphere radius of each geom about its centre (0 for planes, which bound nothing)."""
    out = np.zeros(len(types))
    for g, (t, s) in enumerate(zip(types, sizes, strict=True)):
        if t == GeomType.SPHERE:
            out[g] = s[0]
        elif t == GeomType.ELLIPSOID:
            out[g] = s.max()
        elif t == GeomType.CAPSULE:
            out[g] = s[0] + s[1]
        elif t == GeomType.CYLINDER:
            out[g] = np.hypot(s[0], s[1])
        elif t == GeomType.BOX:
            out[g] = np.linalg.norm(s)
    return out


def _static(spec: ModelSpec) -> np.ndarray:
    """Bodies that cannot move (welded to the world through joint-less ancestors)."""
    static = np.zeros(spec.nbody, dtype=bool)
    static[0] = True
    for b in range(1, spec.nbody):
        static[b] = spec.body_jntnum[b] == 0 and static[spec.body_parentid[b]]
    return static


def _block_dim(n: int) -> int:
    if n != 0 and (n < 32 or n > 1024 or n % 32 != 0):
        raise ValueError(f"SimOptions.block_dim must be 0 or a multiple of 32 from 32 to 1024, got {n}")
    return int(n)


def contact_pairs(spec: ModelSpec, self_collision: bool = False) -> np.ndarray:
    """The explicit contact pair list (MuJoCo's filters: contype/conaffinity, same body, parent-child,
    static-static, <exclude>), ordered so that geom 1 has the lower collision type."""
    static = _static(spec)
    excl = {tuple(sorted(p)) for p in spec.exclude_pairs}
    ctype = [_collision_type(t) for t in spec.geom_type]
    pairs = []
    for g1 in range(spec.ngeom):
        for g2 in range(g1 + 1, spec.ngeom):
            b1, b2 = spec.geom_bodyid[g1], spec.geom_bodyid[g2]
            if b1 == b2 or (static[b1] and static[b2]):
                continue
            if not ((spec.geom_contype[g1] & spec.geom_conaffinity[g2])
                    or (spec.geom_contype[g2] & spec.geom_conaffinity[g1])):
                continue
            if tuple(sorted((b1, b2))) in excl:
                continue
            p1, p2 = spec.body_parentid[b1], spec.body_parentid[b2]
            if (p1 == b2 and b2 != 0) or (p2 == b1 and b1 != 0):
                continue
            same_tree = spec.body_rootid[b1] == spec.body_rootid[b2]
            if not self_collision and not static[b1] and not static[b2] and same_tree:
                continue
            a, b = (g1, g2) if ctype[g1] <= ctype[g2] else (g2, g1)
            if (GeomType(ctype[a]), GeomType(ctype[b])) not in _SUPPORTED:
                continue
            pairs.append((a, b))
    return np.array(pairs, dtype=np.int64).reshape(-1, 2)


def _dof_ancestors(parent: np.ndarray, madr: np.ndarray) -> np.ndarray:
    """The dof of every entry of the tree-sparse matrix: entry madr[i] + p of row i is i's p-th ancestor (p = 0: i
    itself). Walks along a dof chain then read consecutive entries instead of chasing dof_parentid (whose
    dependent loads set the pace of the serial CPU loops)."""
    out = np.zeros(int(madr[-1]), dtype=np.int64)
    for i in range(len(parent)):
        j, p = i, 0
        while j >= 0:
            out[madr[i] + p] = j
            j, p = parent[j], p + 1
    return out


def _dof_tree(spec: ModelSpec) -> tuple[np.ndarray, np.ndarray]:
    depth = np.zeros(spec.nv, dtype=np.int64)
    for i in range(spec.nv):
        p = spec.dof_parentid[i]
        depth[i] = 0 if p < 0 else depth[p] + 1
    madr = np.concatenate([[0], np.cumsum(depth + 1)]).astype(np.int64)
    lastdof = np.full(spec.nbody, -1, dtype=np.int64)
    for b in range(1, spec.nbody):
        if spec.body_dofnum[b] > 0:
            lastdof[b] = spec.body_dofadr[b] + spec.body_dofnum[b] - 1
        else:
            lastdof[b] = lastdof[spec.body_parentid[b]]
    return madr, lastdof


def _tree_end(spec: ModelSpec) -> np.ndarray:
    """One past the last body of each body's subtree; bodies must be numbered depth first (MJCF order)."""
    end = np.arange(1, spec.nbody + 1, dtype=np.int64)
    for b in range(spec.nbody - 1, 0, -1):
        p = spec.body_parentid[b]
        if p > 0:
            end[p] = max(end[p], end[b])
    end[0] = spec.nbody
    for b in range(1, spec.nbody):
        for d in range(b + 1, end[b]):
            a = d
            while a > b:
                a = spec.body_parentid[a]
            if a != b:
                raise ValueError(f"{spec.path}: bodies are not numbered depth first (body {d} lies inside the "
                                 f"index range of body {b}'s subtree)")
    return end


def _wxyz_to_xyzw(q: np.ndarray) -> np.ndarray:
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


def finalize(spec: ModelSpec, nworld: int = 1, device: str | None = None, options: SimOptions | None = None) -> Model:
    """Copy a host spec to the device as a batch of `nworld` worlds."""
    if nworld < 1:
        raise ValueError(f"nworld must be >= 1, got {nworld}")
    opt = options or SimOptions()
    integrator = opt.integrator if opt.integrator is not None else spec.integrator
    if integrator not in INTEGRATORS:
        raise ValueError(f"SimOptions.integrator must be one of {', '.join(INTEGRATORS)} or None, got {integrator!r}")
    device = str(wp.get_device(device))
    f32 = np.float32

    def arr(x, dtype=float):
        return wp.array(np.ascontiguousarray(x), dtype=dtype, device=device)

    def iarr(x):
        return wp.array(np.asarray(x, dtype=np.int32), dtype=int, device=device)

    madr, lastdof = _dof_tree(spec)
    pairs = contact_pairs(spec, opt.self_collision)
    ctype = np.array([_collision_type(t) for t in spec.geom_type])
    csize = spec.geom_size.copy()
    ell = spec.geom_type == GeomType.ELLIPSOID
    csize[ell, 0] = spec.geom_size[ell].mean(axis=1)
    ncon_max = opt.ncon_max
    if ncon_max is None:
        est = sum(_SUPPORTED[(GeomType(ctype[a]), GeomType(ctype[b]))] for a, b in pairs)
        ncon_max = int(min(max(est, 8), 64))
    nlimited = int(spec.jnt_limited.sum())
    nefc_max = opt.nefc_max if opt.nefc_max is not None else 3 * ncon_max + min(2 * nlimited, 32)

    m = ModelArrays()
    m.nbody, m.nv, m.nq, m.njnt = spec.nbody, spec.nv, spec.nq, spec.njnt
    m.npair, m.nu = len(pairs), len(spec.actuator_name)
    m.dt = float(spec.timestep)
    m.gravity = wp.vec3(*spec.gravity.astype(f32))
    m.spd_kp_implicit = int(opt.spd_kp_implicit)
    m.solver_iterations = int(opt.solver_iterations)
    m.solver_tolerance = float(opt.solver_tolerance)
    m.contact_erp, m.contact_slop, m.contact_margin = opt.contact_erp, opt.contact_slop, opt.contact_margin
    m.fall_height = opt.fall_height
    m.body_parentid = iarr(spec.body_parentid)
    m.body_rootid = iarr(spec.body_rootid)
    m.body_jntadr = iarr(spec.body_jntadr)
    m.body_jntnum = iarr(spec.body_jntnum)
    m.body_dofadr = iarr(spec.body_dofadr)
    m.body_dofnum = iarr(spec.body_dofnum)
    m.body_lastdof = iarr(lastdof)
    m.body_treeend = iarr(_tree_end(spec))
    m.body_pos = arr(spec.body_pos.astype(f32), wp.vec3)
    m.body_quat = arr(_wxyz_to_xyzw(spec.body_quat).astype(f32), wp.quat)
    m.body_mass = arr(spec.body_mass[None].astype(f32))
    m.body_ipos = arr(spec.body_ipos[None].astype(f32), wp.vec3)
    m.body_inertia = arr(spec.body_inertia[None].astype(f32), wp.mat33)
    m.body_frozen = iarr(np.zeros((1, spec.nbody)))
    m.jnt_type = iarr(spec.jnt_type)
    m.jnt_qposadr = iarr(spec.jnt_qposadr)
    m.jnt_dofadr = iarr(spec.jnt_dofadr)
    m.jnt_bodyid = iarr(spec.jnt_bodyid)
    m.jnt_pos = arr(spec.jnt_pos.astype(f32).reshape(-1, 3), wp.vec3)
    m.jnt_axis = arr(spec.jnt_axis.astype(f32).reshape(-1, 3), wp.vec3)
    m.jnt_limited = iarr(spec.jnt_limited)
    m.jnt_range = arr(spec.jnt_range.astype(f32).reshape(-1, 2), wp.vec2)
    m.jnt_stiffness = arr(spec.jnt_stiffness.astype(f32))
    m.dof_bodyid = iarr(spec.dof_bodyid)
    m.dof_jntid = iarr(spec.dof_jntid)
    m.dof_parentid = iarr(spec.dof_parentid)
    m.dof_madr = iarr(madr)
    branches = dof_branches(spec.dof_parentid)
    m.dof_depth = iarr(np.diff(madr) - 1 if spec.nv else np.zeros(1))
    m.dof_ancestor = iarr(_dof_ancestors(spec.dof_parentid, madr) if spec.nv else np.zeros(1))
    m.dof_treeend = iarr(branches["treeend"] if spec.nv else np.zeros(1))
    m.dof_branch = iarr(branches["branch"] if spec.nv else np.zeros(1))
    m.branch_dofs = arr(branches["range"].astype(np.int32).reshape(-1, 2) if len(branches["range"]) else
                        np.zeros((1, 2), np.int32), wp.vec2i)
    m.trunk_dof = iarr(branches["trunk"] if len(branches["trunk"]) else np.zeros(1))
    m.ntrunk = len(branches["trunk"])
    depth = np.diff(madr) - 1 if spec.nv else np.zeros(0, int)
    columns = [(b, c) for b, (first, _) in enumerate(branches["range"]) for c in range(int(depth[first]))]
    m.branch_column = arr(np.asarray(columns or [(0, 0)], np.int32).reshape(-1, 2), wp.vec2i)
    m.nbranch_column = len(columns)
    m.dof_armature = arr(spec.dof_armature.astype(f32))
    m.dof_damping = arr(spec.dof_damping.astype(f32))
    m.dof_kp = arr(spec.dof_kp[None].astype(f32))
    m.dof_kd = arr(spec.dof_kd[None].astype(f32))
    m.dof_taumax = arr(np.minimum(spec.dof_taumax, 1e30)[None].astype(f32))
    m.qpos0 = arr(spec.qpos0.astype(f32))
    m.qpos_spring = arr((spec.qpos0 if spec.qpos_spring is None else spec.qpos_spring).astype(f32))
    m.geom_type = iarr(ctype)
    m.geom_bodyid = iarr(spec.geom_bodyid)
    m.geom_size = arr(csize[None].astype(f32), wp.vec3)
    m.geom_pos = arr(spec.geom_pos[None].astype(f32), wp.vec3)
    m.geom_quat = arr(_wxyz_to_xyzw(spec.geom_quat).astype(f32), wp.quat)
    m.geom_friction = arr(spec.geom_friction[None, :, 0].astype(f32))
    m.geom_active = iarr(np.ones((1, spec.ngeom)))
    m.geom_rbound = arr(geom_rbound(ctype, csize)[None].astype(f32))
    m.pair_geom1 = iarr(pairs[:, 0] if len(pairs) else np.zeros(1))
    m.pair_geom2 = iarr(pairs[:, 1] if len(pairs) else np.zeros(1))
    nu = max(len(spec.actuator_name), 1)
    m.actuator_dofadr = iarr(spec.actuator_dofadr if len(spec.actuator_name) else np.zeros(nu))
    m.actuator_gear = arr((spec.actuator_gear if len(spec.actuator_name) else np.zeros(nu)).astype(f32))
    cr = spec.actuator_ctrlrange if len(spec.actuator_name) else np.zeros((nu, 2))
    m.actuator_ctrlrange = arr(np.clip(cr, -1e30, 1e30).astype(f32), wp.vec2)
    ntree = _ntree(spec, lastdof)
    is_cuda = wp.get_device(device).is_cuda
    model = Model(spec=spec, nworld=nworld, device=device, nq=spec.nq, nv=spec.nv, nbody=spec.nbody - 1,
                  njnt=spec.njnt, ngeom=spec.ngeom, nu=len(spec.actuator_name), npair=len(pairs), ncon_max=ncon_max,
                  nefc_max=nefc_max, nblock_max=_block_max(spec, ncon_max, nefc_max), nM=int(madr[-1]),
                  dt=float(spec.timestep), arrays=m, pair_geom=pairs,
                  tree_parallel=is_cuda if opt.tree_parallel is None else bool(opt.tree_parallel),
                  integrator=integrator, ntree=ntree, pgs_groups=bool(opt.pgs_groups),
                  pgs_shared=resolve_pgs_shared(opt, is_cuda, ntree), register_cap=bool(opt.register_cap),
                  nbranch=len(branches["range"]), ntrunk=m.ntrunk, nbranch_column=m.nbranch_column,
                  branch_factor=bool(opt.branch_factor),
                  concurrent_contacts=bool(opt.concurrent_contacts), cpu_threads=_cpu_threads(opt.cpu_threads),
                  block_dim=_block_dim(opt.block_dim),
                  grouped_stages=_grouped_stages(opt.grouped_stages))
    if model.concurrent_contacts and is_cuda:
        # the second stream of physics.step, made here: a stream created inside a graph capture could fail it
        model.__dict__["_contact_stream"] = wp.Stream(device)
    return model


def _cpu_threads(n: int | None) -> int:
    """SimOptions.cpu_threads resolved: None gives the cores this process may run on."""
    if n is None:
        try:
            return max(len(os.sched_getaffinity(0)), 1)
        except AttributeError:  # not on Linux
            return max(os.cpu_count() or 1, 1)
    if int(n) < 1:
        raise ValueError(f"SimOptions.cpu_threads must be >= 1 or None, got {n}")
    return int(n)


def _block_max(spec: ModelSpec, ncon_max: int, nefc_max: int) -> int:
    """The most row blocks of a world: contacts with rows (three each) plus joint-limit rows (two for a limited
    hinge or slide, one for a ball), within the row capacity."""
    limited = spec.jnt_limited.astype(bool)
    ball = np.asarray(spec.jnt_type) == JointType.BALL
    nlimit_rows = int(2 * (limited & ~ball).sum() + (limited & ball).sum())
    return max(1, min(nefc_max, min(ncon_max, nefc_max // 3) + nlimit_rows))


def dof_branches(parent: np.ndarray) -> dict[str, np.ndarray]:
    """Split the dof forest into branches and a trunk for the branch-parallel LTDL.

    A branch is a maximal chain of dofs whose subtree forks nowhere (a leg below the pelvis, an arm below
    the chest, a free box): its rows only meet other branches' rows in the trunk, every dof above a fork.
    Dofs must be numbered depth first (a chain is then a contiguous index range). Returns `branch` (per dof,
    -1: trunk), `range` (nbranch, 2) first and last dof per branch, `trunk` (ascending) and `treeend` (one
    past the last dof of each dof's subtree)."""
    parent = np.asarray(parent, dtype=np.int64)
    nv = len(parent)
    nchild = np.zeros(nv, dtype=np.int64)
    for i in range(nv):
        if parent[i] >= 0:
            nchild[parent[i]] += 1
    treeend = np.arange(1, nv + 1, dtype=np.int64)
    chain = nchild <= 1  # subtree of i is a simple chain (updated leaves up)
    for i in range(nv - 1, -1, -1):
        p = parent[i]
        if p >= 0:
            treeend[p] = max(treeend[p], treeend[i])
            chain[p] = chain[p] and chain[i] and nchild[p] == 1
    branch = np.full(nv, -1, dtype=np.int64)
    ranges = []
    for i in range(nv):
        if chain[i] and (parent[i] < 0 or not chain[parent[i]]):
            branch[i:treeend[i]] = len(ranges)
            ranges.append((i, treeend[i] - 1))
    return {"branch": branch, "range": np.array(ranges, dtype=np.int64).reshape(-1, 2),
            "trunk": np.where(branch < 0)[0], "treeend": treeend}


GROUPED_STAGES = ("trunk_rows",)
"""The stages SimOptions.grouped_stages may name."""


def check_grouped_stages(stages) -> tuple[str, ...]:
    """Stage names for SimOptions.grouped_stages (one name or several), in GROUPED_STAGES' order; a ValueError
    names any that is not one of them."""
    stages = (stages,) if isinstance(stages, str) else tuple(stages)
    unknown = [x for x in stages if x not in GROUPED_STAGES]
    if unknown:
        raise ValueError(f"unknown stage{'s' if len(unknown) > 1 else ''} {', '.join(map(repr, unknown))} "
                         f"(choose from {', '.join(GROUPED_STAGES)})")
    return tuple(x for x in GROUPED_STAGES if x in stages)


def _grouped_stages(stages) -> tuple[str, ...]:
    try:
        return check_grouped_stages(stages)
    except ValueError as exc:
        raise ValueError(f"SimOptions.grouped_stages: {exc}") from None


def resolve_pgs_shared(opt: SimOptions, is_cuda: bool, ntree: int) -> bool:
    """SimOptions.pgs_shared resolved for a model of `ntree` row-group trees a world: as asked, or (None) on a
    GPU where a world holds one; never without pgs_groups."""
    if not opt.pgs_groups:
        return False
    if opt.pgs_shared is None:
        return bool(is_cuda and ntree == 1)
    return bool(opt.pgs_shared)


def _ntree(spec: ModelSpec, lastdof: np.ndarray) -> int:
    """Kinematic trees that can carry constraint rows: root bodies with dofs on their chains."""
    return max(len({int(spec.body_rootid[b]) for b in range(1, spec.nbody) if lastdof[b] >= 0}), 1)


WORLD_MAJOR_GROUPS = ("contacts", "state")


def _world_fastest(device: str, world_last: bool | None, group: str) -> bool:
    """Whether a per-world array of `group` ("contacts" or "state") is stored world-fastest in memory.

    The arrays are indexed [w, k] either way (the public shapes). On a GPU the stages launch one thread per (k,
    world) with neighbouring threads in neighbouring worlds, so k-major memory makes a warp's 32 loads of one
    entry one to four sectors instead of 32 (order_contacts and the warm start scan whole contact lists that
    way); on the CPU one thread walks a world's entries, which world-major keeps contiguous. `world_last`
    overrides the device's choice (tests run the GPU's order on the CPU); BOXLOCO_WORLD_MAJOR (a comma list of
    groups) keeps those world-major on a GPU too, for the A/B of tools/gpu_ab.sh (sides L and S)."""
    fastest = wp.get_device(device).is_cuda if world_last is None else world_last
    keep = {g.strip() for g in os.environ.get("BOXLOCO_WORLD_MAJOR", "").split(",") if g.strip()}
    unknown = keep - set(WORLD_MAJOR_GROUPS)
    if unknown:
        raise ValueError(f"BOXLOCO_WORLD_MAJOR: unknown group(s) {sorted(unknown)}; known: {WORLD_MAJOR_GROUPS}")
    return fastest and group not in keep


def _per_world(shape: tuple[int, int], dtype, device: str, fastest: bool, value: np.ndarray | None = None):
    """A (nworld, n) array, zeros or `value`, stored world-fastest when `fastest` (a transposed view)."""
    arr = wp.zeros((shape[1], shape[0]), dtype=dtype, device=device).transpose() if fastest else \
        wp.zeros(shape, dtype=dtype, device=device)
    if value is not None and value.size:
        arr.assign(wp.array(value, dtype=dtype, device=device))
    return arr


def make_state(model: Model, world_last: bool | None = None) -> State:
    """A fresh state of `model`: qpos0 everywhere, zero velocity. `world_last`: the memory order of the internal
    scratch (see scratch() below) and of the per-world arrays (`_world_fastest`); None: world-last on a GPU only.
    Tests pass it to run the other order."""
    nw, dev = model.nworld, model.device
    nb = model.nbody + 1
    nv = max(model.nv, 1)

    def z(shape, dtype=float):
        return wp.zeros(shape, dtype=dtype, device=dev)

    world_last_in_memory = wp.get_device(dev).is_cuda if world_last is None else world_last
    nc, ne = model.ncon_max, model.nefc_max
    by_contact = _world_fastest(dev, world_last, "contacts")
    by_entry = _world_fastest(dev, world_last, "state")

    def per_contact(dtype=float):
        return _per_world((nw, nc), dtype, dev, by_contact)

    def per_entry(n, dtype=float, value=None):
        return _per_world((nw, n), dtype, dev, by_entry, value)

    def scratch(shape, dtype=float):
        """Internal scratch indexed [k, ..., w]. On a GPU the world axis is also last in memory, so that
        neighbouring threads (worlds) touch neighbouring words; on the CPU, where one thread runs world
        after world, each world's block is contiguous instead (the same indexing through strides)."""
        if world_last_in_memory:
            return z(shape, dtype)
        return z((shape[-1],) + tuple(shape[:-1]), dtype).transpose(tuple(range(1, len(shape))) + (0,))

    s = StateArrays()
    s.qpos = per_entry(model.spec.qpos0.size, value=np.tile(model.spec.qpos0.astype(np.float32), (nw, 1)))
    s.qvel = per_entry(nv)
    s.qacc = per_entry(nv)
    s.xpos = per_entry(max(model.nbody, 1), wp.vec3)
    s.xquat = per_entry(max(model.nbody, 1), wp.vec4)
    s.flags = z(nw, int)
    # internal scratch, indexed world-last ([k, w]); see scratch() for its memory order
    s.bxpos = scratch((nb, nw), wp.vec3)
    s.bxquat = scratch((nb, nw), wp.quat)
    s.xipos = scratch((nb, nw), wp.vec3)
    s.subtree_com = scratch((nb, nw), wp.vec3)
    s.subtree_mass = scratch((nb, nw))
    s.xanchor = scratch((max(model.njnt, 1), nw), wp.vec3)
    s.xaxis = scratch((max(model.njnt, 1), nw), wp.vec3)
    s.cinert_m, s.crb_m = scratch((nb, nw)), scratch((nb, nw))
    s.cinert_h, s.crb_h = scratch((nb, nw), wp.vec3), scratch((nb, nw), wp.vec3)
    s.cinert_i, s.crb_i = scratch((nb, nw), wp.mat33), scratch((nb, nw), wp.mat33)
    s.cdof, s.cdof_dot = scratch((nv, nw), wp.spatial_vector), scratch((nv, nw), wp.spatial_vector)
    s.cvel, s.cacc, s.cfrc, s.cfrc_body = (scratch((nb, nw), wp.spatial_vector) for _ in range(4))
    s.qM, s.qLD = scratch((max(model.nM, 1), nw)), scratch((max(model.nM, 1), nw))
    s.qfrc_bias = per_entry(nv)
    s.qfrc_smooth, s.qacc_smooth, s.tmp_v = (scratch((nv, nw)) for _ in range(3))
    # RK4 start state and stage sums, world axis first like qpos/qvel (a placeholder under Euler)
    nq_rk, nv_rk = (max(model.nq, 1), nv) if model.integrator == "RK4" else (1, 1)
    s.rk_qpos = z((nw, nq_rk))
    s.rk_qvel, s.rk_k, s.rk_vsum, s.rk_asum = (z((nw, nv_rk)) for _ in range(4))
    s.ncon, s.con_overflow = z(nw, int), z(nw, int)
    s.con_pos, s.con_normal, s.con_force = (per_contact(wp.vec3) for _ in range(3))
    s.con_depth = per_contact()
    s.con_pair = per_contact(int)
    s.scon_pos, s.scon_normal, s.scon_depth, s.scon_pair = (per_contact(wp.vec3), per_contact(wp.vec3), per_contact(),
                                                            per_contact(int))
    s.con_prev_n = z(nw, int)
    s.con_prev_pair = per_contact(int)
    s.con_prev_pos, s.con_prev_lambda = per_contact(wp.vec3), per_contact(wp.vec3)
    s.nefc, s.efc_overflow = z(nw, int), z(nw, int)
    s.efc_type, s.efc_id = scratch((ne, nw), int), scratch((ne, nw), int)
    s.efc_body, s.efc_tree = scratch((ne, nw), wp.vec2i), scratch((ne, nw), wp.vec2i)
    s.efc_bias, s.efc_mu, s.efc_v, s.efc_lambda = (scratch((ne, nw)) for _ in range(4))
    s.efc_span = scratch((ne, nw), wp.vec2i)
    s.tree_span, s.group_span = scratch((nb, nw), wp.vec2i), scratch((nb, nw), wp.vec2i)
    s.tree_comp, s.tree_group, s.efc_group = scratch((nb, nw), int), scratch((nb, nw), int), scratch((ne, nw), int)
    s.ngroup = z(nw, int)
    s.group_sweeps = z((nb, nw), int)
    s.efc_j, s.efc_y = scratch((ne, nv, nw)), scratch((ne, nv, nw))
    s.efc_a = scratch((ne, ne, nw))
    return State(qpos=s.qpos, qvel=s.qvel, qacc=s.qacc, xpos=s.xpos, xquat=s.xquat, qfrc_bias=s.qfrc_bias,
                 flags=s.flags, ncon=s.ncon, con_overflow=s.con_overflow, con_pos=s.con_pos, con_normal=s.con_normal,
                 con_depth=s.con_depth, con_pair=s.con_pair, con_force=s.con_force, arrays=s)


def make_control(model: Model, world_last: bool | None = None) -> Control:
    """A fresh control of `model`: zero forces, PD targets at qpos0. `world_last`: the memory order, as
    `make_state`'s (None: world-fastest on a GPU only)."""
    nw, dev = model.nworld, model.device
    fastest = _world_fastest(dev, world_last, "state")
    nv = max(model.nv, 1)
    c = ControlArrays()
    c.qfrc_applied = _per_world((nw, nv), float, dev, fastest)
    c.pd_target = _per_world((nw, model.spec.qpos0.size), float, dev, fastest,
                             np.tile(model.spec.qpos0.astype(np.float32), (nw, 1)))
    c.tau_residual = _per_world((nw, nv), float, dev, fastest)
    c.ctrl = _per_world((nw, max(model.nu, 1)), float, dev, fastest)
    return Control(qfrc_applied=c.qfrc_applied, pd_target=c.pd_target, tau_residual=c.tau_residual, ctrl=c.ctrl,
                   arrays=c)
