"""Host launchers of the simulator stages: the public API of DESIGN.md.

    model = load_model(path, nworld, device); state = model.state(); control = model.control()
    kinematics(model, state); mass_matrix(model, state); bias_forces(model, state); step(model, state, control)
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import warp as wp

from kernels import factor_grouped, pgs_shared, pipeline, tree
from kernels.layout import FRC_FORWARD, FRC_PD, FRC_STAGE, FRC_STEP
from warp_boxloco.builder import SimOptions, finalize
from warp_boxloco.mjcf import load_spec
from warp_boxloco.types import Control, Model, State


class StateError(ValueError):
    """A state that cannot be simulated (non-finite or malformed qpos/qvel)."""


def load_model(path: str | os.PathLike | None = None, nworld: int = 1, device: str | None = "cpu",
               options: SimOptions | None = None) -> Model:
    """Load an MJCF file as a batch of `nworld` worlds on `device`.

    Args:
        path: MJCF file; None loads the shipped humanoid.
        nworld: number of parallel worlds.
        device: Warp device ("cpu", "cuda", "cuda:0", ...).
        options: solver settings MJCF does not carry.

    Raises:
        MJCFError: malformed or unsupported MJCF (file and line named).
        ValueError: a device that does not exist.
    """
    wp.init()
    if device is not None and str(device).startswith("cuda") and not wp.is_cuda_available():
        raise ValueError(f"device '{device}' requested but CUDA is not available on this machine")
    return finalize(load_spec(path), nworld=nworld, device=device, options=options)


def _check_shapes(model: Model, state: State) -> None:
    if state.qpos.shape != (model.nworld, model.nq):
        raise StateError(f"state.qpos has shape {state.qpos.shape}, the model needs ({model.nworld}, {model.nq})")


def validate_state(model: Model, state: State) -> None:
    """Raise StateError naming the worlds whose qpos or qvel is not finite (a host copy: not for hot loops)."""
    _check_shapes(model, state)
    q = state.qpos.numpy()
    v = state.qvel.numpy()
    bad = np.where(~np.isfinite(q).all(axis=1) | ~np.isfinite(v).all(axis=1))[0]
    if bad.size:
        w = int(bad[0])
        col = int(np.where(~np.isfinite(q[w]))[0][0]) if not np.isfinite(q[w]).all() else None
        what = f"qpos[{w}, {col}] = {q[w, col]}" if col is not None else f"qvel of world {w}"
        raise StateError(f"non-finite state in {bad.size} world(s), first: {what}")


def _tree_stages(model: Model, state: State, control: Control | None, mode: int, last: int | None = None) -> None:
    """The first `last` tree-parallel smooth stages (kernels/tree.py); all of them leave qfrc_bias, qM, the
    smooth force of kind `mode` (FRC_*) and the unfactorised system matrix."""
    if control is None:
        control = _zero_control(model)
    for _name, kernel, dim, inputs in _tree_launches(model, state, control, mode)[:last]:
        launch_stage(kernel, dim, inputs, model.device, block_dim=model.block_dim)


def _zero_control(model: Model) -> Control:
    """A cached all-zero control, for the diagnostics that take none (bias forces, mass matrix)."""
    ctrl = model.__dict__.get("_zero_control")
    if ctrl is None:
        ctrl = model.__dict__["_zero_control"] = model.control()
    return ctrl


def kinematics(model: Model, state: State) -> None:
    """Fill state.xpos / state.xquat (and the internal COM frames) from state.qpos."""
    _check_shapes(model, state)
    if model.tree_parallel:
        _tree_stages(model, state, None, FRC_FORWARD, last=3)
    else:
        _launch_worlds(model, pipeline.kinematics_kernel, [model.arrays, state.arrays])


def mass_matrix(model: Model, state: State, out: wp.array | None = None) -> wp.array:
    """MuJoCo's full joint-space inertia (armature included), shape (nworld, nv, nv)."""
    _check_shapes(model, state)
    if out is None:
        out = wp.zeros((model.nworld, model.nv, model.nv), dtype=float, device=model.device)
    if model.tree_parallel:
        _tree_stages(model, state, None, FRC_FORWARD)
        _launch_worlds(model, pipeline.dense_mass_kernel, [model.arrays, state.arrays, out])
    else:
        _launch_worlds(model, pipeline.mass_matrix_kernel, [model.arrays, state.arrays, out])
    return out


def find_overlaps(model: Model, state: State, tolerance: float = 0.005) -> list[tuple[int, str, str, float]]:
    """Pairs of geoms that interpenetrate by more than `tolerance` [m] in the current pose.

    Returns (world, body 1, body 2, depth) per overlapping pair (deepest contact), so that a scene with
    overlapping initial geometry can be reported with the bodies named before it is simulated.
    """
    _check_shapes(model, state)
    _launch_worlds(model, pipeline.collide_kernel, [model.arrays, state.arrays])
    ncon, depth, pair = state.ncon.numpy(), state.con_depth.numpy(), state.con_pair.numpy()
    names = model.spec.body_name
    found: dict[tuple[int, int], float] = {}
    for w in range(model.nworld):
        for c in range(ncon[w]):
            if depth[w, c] > tolerance:
                key = (w, int(pair[w, c]))
                found[key] = max(found.get(key, 0.0), float(depth[w, c]))
    out = []
    for (w, p), d in sorted(found.items()):
        g1, g2 = model.pair_geom[p]
        out.append((w, names[model.spec.geom_bodyid[g1]], names[model.spec.geom_bodyid[g2]], d))
    return out


def check_overlaps(model: Model, state: State, tolerance: float = 0.005) -> None:
    """Raise StateError naming the bodies of every overlap deeper than `tolerance` [m]."""
    bad = find_overlaps(model, state, tolerance)
    if bad:
        text = "; ".join(f"world {w}: '{a}' and '{b}' overlap by {100 * d:.1f} cm" for w, a, b, d in bad[:5])
        raise StateError(f"overlapping initial geometry ({len(bad)} pair(s)): {text}")


def bias_forces(model: Model, state: State) -> wp.array:
    """MuJoCo's qfrc_bias (gravity, Coriolis, centrifugal), shape (nworld, nv); also kept in state.qfrc_bias."""
    _check_shapes(model, state)
    if model.tree_parallel:
        _tree_stages(model, state, None, FRC_FORWARD)
    else:
        _launch_worlds(model, pipeline.bias_kernel, [model.arrays, state.arrays])
    return state.qfrc_bias


def forward(model: Model, state: State, control: Control) -> wp.array:
    """Contact-free, PD-free forward dynamics (MuJoCo's mj_forward qacc with contacts disabled):
    qacc = M^-1 (qfrc_applied + motors + passive - bias). Returns state.qacc."""
    _check_shapes(model, state)
    if model.tree_parallel:
        _tree_stages(model, state, control, FRC_FORWARD)
        _launch_worlds(model, pipeline.forward_solve_kernel, [model.arrays, state.arrays])
    else:
        _launch_worlds(model, pipeline.forward_kernel, [model.arrays, state.arrays, control.arrays])
    return state.qacc


def _tree_launches(model: Model, state: State, control: Control, mode: int, prefix: str = "") -> list:
    """The tree-parallel smooth stages as launches (names prefixed by `prefix`)."""
    args = [model.arrays, state.arrays]
    bodies = (model.nbody + 1, model.nworld)
    out = [(prefix + name, kernel, bodies, args)
           for name, kernel in (("pose", tree.pose_kernel), ("subtree", tree.subtree_kernel),
                                ("inertia", tree.inertia_kernel), ("velocity", tree.velocity_kernel),
                                ("body_force", tree.body_force_kernel), ("subtree_force", tree.subtree_force_kernel))]
    if model.nv > 0:
        out.append((prefix + "dof", tree.dof_kernel, (model.nv, model.nworld), args + [control.arrays, mode]))
    return out


def _grouped_dim(model: Model) -> tuple[int, int, int]:
    """Launch shape of `kernels.factor_grouped`: (world groups, ROWS, LANES), a block being one group's threads."""
    lanes = factor_grouped.LANES
    return ((model.nworld + lanes - 1) // lanes, factor_grouped.ROWS, lanes)


def step_launches(model: Model, state: State, control: Control) -> list[tuple[str, object, tuple, list]]:
    """The kernel launches of one step, in order, as (stage name, kernel, dim, inputs) — `step` runs them;
    the benchmark's profile times them one by one."""
    args = [model.arrays, state.arrays]
    nw = model.nworld
    rk4 = model.integrator == "RK4"
    rows = (model.nefc_max, nw)  # row-parallel stages (tree-parallel path): one thread per (constraint row, world)
    if model.tree_parallel:
        contacts = (model.ncon_max, nw)
        collide = pipeline.collide_pairs_capped_kernel if model.register_cap else pipeline.collide_pairs_kernel
        narrow = [("collide", collide, (model.npair, nw), args)] if model.npair > 0 else []
        narrow += [("order_contacts", pipeline.order_contacts_kernel, contacts, args),
                   ("contact_rows", pipeline.contact_rows_kernel, contacts, args)]
        if rk4:
            out = [("rk4_init", pipeline.rk4_init_kernel, (nw,), args)]
            for k in range(4):
                out += _tree_launches(model, state, control, FRC_STAGE, f"rk4_stage{k}_")
                out.append((f"rk4_stage{k}_solve", pipeline.rk4_stage_solve_kernel, (nw,), args + [k]))
            out += _tree_launches(model, state, control, FRC_PD, "rk4_kick_")
            out.append(("rk4_kick_solve", pipeline.rk4_kick_solve_kernel, (nw,), args))
        else:
            out = [("check", pipeline.check_kernel, (nw,), args)]
            smooth = _tree_launches(model, state, control, FRC_STEP)
            # the narrow phase and the contact Jacobians need only the poses, COMs and motion axes (the first
            # three smooth stages), and nothing after them reads what they write until the joint-limit rows:
            # listed here, they run beside the rest of the smooth stages and the factor on a GPU (`step`)
            fork = [name for name, *_ in smooth].index("inertia") + 1
            out += smooth[:fork] + narrow + smooth[fork:]
            if model.branch_factor and model.nbranch > 0:
                per_branch = (model.nbranch, nw)
                trunk_rows = ("trunk_rows", tree.trunk_rows_kernel, (max(model.ntrunk, 1), nw), args)
                if "trunk_rows" in model.grouped_stages:
                    trunk_rows = ("trunk_rows", factor_grouped.trunk_rows_grouped_kernel, _grouped_dim(model), args)
                columns = ("branch_columns", tree.branch_columns_kernel, (max(model.nbranch_column, 1), nw), args)
                out += [("branch_factor", tree.branch_factor_kernel, per_branch, args),
                        columns,
                        trunk_rows,
                        ("trunk_factor", tree.trunk_factor_kernel, (nw,), args),
                        ("branch_solve", tree.branch_solve_kernel, per_branch, args)]
            else:
                out.append(("factor_solve", pipeline.step_solve_kernel, (nw,), args))
        if rk4:
            out += narrow  # after rk4_kick_solve, which resets the contacts
        out.append(("limit_rows", pipeline.limit_rows_kernel, (nw,), args))  # reads the kicked qvel
    elif rk4:
        out = [("rk4_begin", pipeline.rk4_begin_kernel, (nw,), args + [control.arrays])]
    else:
        out = [("step_begin", pipeline.step_begin_kernel, (nw,), args + [control.arrays])]
    branches = model.tree_parallel and not rk4 and model.branch_factor and model.nbranch > 0
    if model.tree_parallel or wp.get_device(model.device).is_cuda:
        # one thread per (row | row group | dof, world): the tree-parallel path, and any path on a GPU
        pgs = (pipeline.pgs_group_kernel, (model.ntree, nw)) if model.pgs_groups else (pipeline.pgs_kernel, (nw,))
        if model.pgs_shared:  # (on the CPU the same kernel sweeps from memory)
            pgs = (pgs_shared.pgs_group_shared_kernel, (model.ntree, nw))
        # a contact's three rows are one thread's (kernels.constraint.block_row); a Model made without the block
        # count launches one thread per row, which block_row also covers (the blocks past the last are idle)
        blocks = (model.nblock_max if model.nblock_max > 0 else model.nefc_max, nw)
        efc_a = pipeline.efc_a_capped_kernel if model.register_cap else pipeline.efc_a_kernel
        out += [("efc_x", pipeline.efc_x_kernel, blocks, args), ("efc_a", efc_a, blocks, args),
                ("efc_warm", pipeline.efc_warm_kernel, rows, args), ("pgs", pgs[0], pgs[1], args)]
        if model.nv > 0:
            out.append(("impulse", pipeline.impulse_kernel, (model.nv, nw), args))
        if branches:  # qvel += L^-1 (impulse): the trunk root down, then the branches in parallel
            out += [("impulse_trunk", tree.impulse_trunk_kernel, (nw,), args),
                    ("impulse_branch", tree.impulse_branch_kernel, (model.nbranch, nw), args)]
    else:
        # the serial path on the CPU: the same stages with the row loops inside one thread per world
        pgs = pipeline.pgs_groups_world_kernel if model.pgs_groups else pipeline.pgs_kernel
        out += [("efc_x", pipeline.efc_x_world_kernel, (nw,), args),
                ("efc_a", pipeline.efc_a_world_kernel, (nw,), args),
                ("efc_warm", pipeline.efc_warm_world_kernel, (nw,), args), ("pgs", pgs, (nw,), args),
                ("impulse", pipeline.impulse_world_kernel, (nw,), args)]
    if rk4:
        out.append(("rk4_end", pipeline.rk4_end_kernel, (nw,), args))
    elif branches:  # qvel is solved: integration joint by joint, then the per-world check
        ends = (max(model.njnt, model.ncon_max, 1), nw)
        out += [("integrate", pipeline.step_end_joints_kernel, ends, args),
                ("end_check", pipeline.step_end_check_kernel, (nw,), args)]
    else:
        out.append(("integrate", pipeline.step_end_kernel, (nw,), args))
    return out


def _fused_cpu_step(model: Model) -> bool:
    """Whether `step` runs as one per-world launch (`pipeline.step_world_kernel`): the serial Euler path on the
    CPU, whose separate launches (`step_launches`, which the profile still times one by one) are all one thread
    per world. Off with BOXLOCO_FUSED_STEP=0."""
    return (not wp.get_device(model.device).is_cuda and not model.tree_parallel and model.integrator != "RK4"
            and os.environ.get("BOXLOCO_FUSED_STEP", "1") != "0")


def world_chunks(nworld: int, nthread: int) -> list[tuple[int, int]]:
    """Contiguous (first, count) world ranges for `nthread` CPU threads, as even as 16-world granules allow: the
    state arrays keep the world index last (or per-world rows), so chunk edges on multiples of 16 worlds keep
    two threads off each other's cache lines."""
    nthread = max(1, min(nthread, nworld))
    granule = 16 if nworld >= 16 * nthread else 1
    units = -(-nworld // granule)
    edges = [min(nworld, granule * (units * k // nthread)) for k in range(nthread + 1)]
    return [(a, b - a) for a, b in zip(edges[:-1], edges[1:], strict=True) if b > a]


_POOLS: dict[int, ThreadPoolExecutor] = {}
if hasattr(os, "register_at_fork"):
    # a forked child has none of the parent's pool threads: it makes its own pools
    os.register_at_fork(after_in_child=_POOLS.clear)


def _fused_step(model: Model, state: State, control: Control, nstep: int) -> None:
    """`pipeline.step_world_kernel` over all worlds, in model.cpu_threads launches side by side."""
    args = [model.arrays, state.arrays, control.arrays, nstep, int(model.pgs_groups)]
    chunks = world_chunks(model.nworld, model.cpu_threads)
    # a graph capture (Warp's CPU capture) records the launches of its own thread only
    if len(chunks) == 1 or wp.get_device(model.device).is_capturing:
        launch_stage(pipeline.step_world_kernel, model.nworld, args + [0], model.device, block_dim=model.block_dim)
        return
    pool = _POOLS.get(len(chunks))
    if pool is None:
        pool = _POOLS[len(chunks)] = ThreadPoolExecutor(len(chunks), thread_name_prefix="boxloco-step")

    def run(chunk: tuple[int, int]) -> None:
        launch_stage(pipeline.step_world_kernel, chunk[1], args + [chunk[0]], model.device, block_dim=model.block_dim)

    for f in [pool.submit(run, c) for c in chunks]:
        f.result()


def step(model: Model, state: State, control: Control, nstep: int = 1) -> None:
    """Advance every world by `nstep` steps of model.dt: smooth dynamics, stable PD, contacts, limits, with
    model.integrator (semi-implicit "Euler" or "RK4"; see SimOptions.integrator).

    Worlds that go non-finite are flagged (State.flags & FLAG_NAN) and parked at qpos0; they never
    affect other worlds.
    """
    if _fused_cpu_step(model):
        # the serial CPU path: the whole step of a world (all nstep of them) in one thread, its data hot in cache
        _fused_step(model, state, control, nstep)
        return
    first = step_launches(model, state, control)
    later = _without_opening_check(first)
    side = _contact_stream(model)
    if side is None:
        for k in range(nstep):
            for _name, kernel, dim, inputs in first if k == 0 else later:
                launch_stage(kernel, dim, inputs, model.device, block_dim=model.block_dim)
        return
    # on a GPU the contact stages run on a second stream beside the smooth stages and the factor, most of
    # which keep only a few threads per world busy (the trunk factor one): forked after the motion axes,
    # joined before the joint-limit rows (captured into a CUDA graph, the two become parallel branches)
    main = wp.get_stream(model.device)
    for k in range(nstep):
        forked = False
        for name, kernel, dim, inputs in first if k == 0 else later:
            if name in CONTACT_STAGES:
                if not forked:
                    side.wait_stream(main)
                    forked = True
                launch_stage(kernel, dim, inputs, model.device, stream=side, block_dim=model.block_dim)
                continue
            if forked and name == "limit_rows":
                main.wait_stream(side)
                forked = False
            launch_stage(kernel, dim, inputs, model.device, stream=main, block_dim=model.block_dim)
        if forked:
            main.wait_stream(side)


def module_block_dim(module, block_dim: int = 0) -> int:
    """CUDA threads per block with which the stages of Warp module `module` launch: `block_dim` > 0
    (SimOptions.block_dim), else the module's own (64 for `kernels.pipeline` and `kernels.tree`, Warp's 256 for
    the rest); `kernels.pgs_shared` keeps its 32 always, which size its shared memory, and `kernels.factor_grouped`
    its ROWS * LANES, which its launch's shape assumes. A module runs compiled for that size, so
    `tools/gpu_aot.sh` and `tools/gpu_cache_check.sh` build and look up the variant this names."""
    own = module.options.get("block_dim", 256)
    fixed = (pgs_shared.__name__, factor_grouped.__name__)
    return block_dim if block_dim > 0 and module.name not in fixed else own


def _launch_worlds(model: Model, kernel, inputs: list) -> None:
    """One thread per world, in the blocks `step` launches the kernel's module with: on a GPU a module is
    compiled per block size, and Warp's default of 256 would build (minutes of NVRTC) and load a second copy of
    `kernels.pipeline` for the diagnostics (session 26: the first CUDA test of them stood for minutes)."""
    launch_stage(kernel, model.nworld, inputs, model.device, block_dim=model.block_dim)


def launch_stage(kernel, dim, inputs, device, stream=None, block_dim: int = 0) -> None:
    """Launch one stage of `step_launches` with `module_block_dim` threads a block; on the CPU, one."""
    block = module_block_dim(kernel.module, block_dim) if wp.get_device(device).is_cuda else None
    wp.launch(kernel, dim=dim, inputs=inputs, device=device, stream=stream, block_dim=block)


def _without_opening_check(launches: list) -> list:
    """The launches of a step that follows another in the same `step` call: where the step opens with the
    health check alone (`pipeline.check_kernel`) and closes with one (`step_end_check_kernel` or
    `step_end_kernel`), the opening one only repeats the closing one of the step before on the same state, so
    it gives way to the contact reset it also does (~5 ns of the ~210 ns world-step with boxes on an H100, a
    serial walk over qpos, qvel and the body heights). A NaN written between two `step` calls is still
    caught, by the first step of the second call."""
    if not launches or launches[0][1] is not pipeline.check_kernel:
        return launches
    if launches[-1][1] not in (pipeline.step_end_check_kernel, pipeline.step_end_kernel):
        return launches
    _name, _kernel, dim, inputs = launches[0]
    return [("clear_contacts", pipeline.clear_contacts_kernel, dim, inputs), *launches[1:]]


# the stages `step` may run on a second stream (the tree-parallel Euler path on a GPU, SimOptions.concurrent_contacts)
CONTACT_STAGES = ("collide", "order_contacts", "contact_rows")


def _contact_stream(model: Model) -> wp.Stream | None:
    """The model's second stream for the contact stages, or None where they run in line (CPU, RK4, the
    per-world path, SimOptions.concurrent_contacts off)."""
    if not model.tree_parallel or model.integrator == "RK4":
        return None
    # made by builder.finalize on CUDA with concurrent_contacts, outside any graph capture
    return model.__dict__.get("_contact_stream")
