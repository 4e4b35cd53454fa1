"""The tree-parallel step (one thread per body/dof/contact and world, the GPU default) against the
one-thread-per-world step: same MJCF, same start, the trajectories must agree to float32 round-off."""

from __future__ import annotations

import numpy as np
import pytest

import warp_boxloco as wb
from warp_boxloco.bench import contact_scene_xml
from warp_boxloco.builder import finalize
from warp_boxloco.mjcf import spec_from_string
from warp_boxloco.spec import JointType

NWORLD = 6
NSTEP = 90


def _run(xml: str, tree_parallel: bool, device: str,
         integrator: str = "Euler") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    spec = spec_from_string(xml)
    model = finalize(spec, nworld=NWORLD, device=device,
                     options=wb.SimOptions(tree_parallel=tree_parallel, integrator=integrator))
    state, control = model.state(), model.control()
    rng = np.random.default_rng(3)
    q = state.qpos.numpy()
    q[:, 2] += 0.02 + 0.03 * rng.random(NWORLD)  # humanoid dropped from different heights per world
    state.qpos.assign(q)
    target = np.tile(spec.qpos0, (NWORLD, 1)).astype(np.float32)
    control.pd_target.assign(target)
    # a small residual torque so the clamp and the residual path are exercised, not enough to topple it
    control.tau_residual.assign((rng.normal(size=(NWORLD, model.nv)) * 0.5).astype(np.float32))
    wb.step(model, state, control, nstep=NSTEP)
    return state.qpos.numpy(), state.con_force.numpy(), state.ncon.numpy()


@pytest.mark.parametrize("integrator", ["Euler", "RK4"])
def test_tree_parallel_step_matches_per_world_step(integrator, device):
    """Humanoid dropped among a box stack and a box on the ground: qpos after 0.75 s agree to 1e-4 and the
    contact sets and forces match, in every world (RK4: the four stages and the PD kick tree-parallel too)."""
    xml = contact_scene_xml()
    q0, f0, n0 = _run(xml, False, device, integrator)
    q1, f1, n1 = _run(xml, True, device, integrator)
    assert (n0 >= 8).all()  # feet, boxes on the platform and on the ground are in contact
    np.testing.assert_array_equal(n0, n1)
    np.testing.assert_allclose(q1, q0, atol=1e-4)
    for w in range(NWORLD):
        np.testing.assert_allclose(f1[w, : n0[w]], f0[w, : n0[w]], atol=1e-2 * np.abs(f0[w]).max())


def test_bodies_must_be_numbered_depth_first():
    """The subtree index ranges of the tree-parallel kernels need MJCF's depth-first body order."""
    spec = wb.load_spec()
    spec.body_parentid = spec.body_parentid.copy()
    spec.body_parentid[6] = 2  # body 6 now hangs off body 2 although body 5 (a child of 1) lies between
    with pytest.raises(ValueError, match="depth first"):
        finalize(spec, nworld=1, device="cpu")


def test_staged_contacts_are_sorted_by_pair_then_slot():
    """Pair threads on a GPU take contact slots in any order; the ordering pass restores (pair, slot)
    order, so the constraint rows and the PGS sweep order do not depend on thread timing."""
    import warp as wp

    from kernels import pipeline

    model = wb.load_model(nworld=2, device="cpu")
    state = model.state()
    pairs = np.array([[5, 2, 5, 0, 2, 5], [1, 1, 0, 0, 3, 2]], dtype=np.int32)
    n = pairs.shape[1]
    depth = np.zeros((2, model.ncon_max), np.float32)
    depth[:, :n] = np.arange(n) * 0.001 + np.array([[0.0], [0.1]])  # marks the staged slot
    spair = np.zeros((2, model.ncon_max), np.int32)
    spair[:, :n] = pairs
    state.arrays.scon_pair.assign(spair)
    state.arrays.scon_depth.assign(depth)
    state.ncon.assign(np.array([n, n], np.int32))
    wp.launch(pipeline.order_contacts_kernel, dim=(model.ncon_max, 2), inputs=[model.arrays, state.arrays],
              device="cpu")
    for w in range(2):
        expect = sorted(range(n), key=lambda k: (pairs[w, k], k))
        np.testing.assert_array_equal(state.con_pair.numpy()[w, :n], pairs[w, expect])
        np.testing.assert_allclose(state.con_depth.numpy()[w, :n], depth[w, expect])



@pytest.mark.parametrize("nefc_max", [30, 80])
def test_row_blocks_at_the_row_capacity_match_per_world_step(nefc_max, device):
    """The block-parallel stages (one thread per contact or joint-limit row, `block_row`) against the per-world
    loops with every joint bent past its limit: 30 rows hold 10 of the contacts and no limit row (overflow
    flagged); 80 hold every contact's rows and the limit rows after them. Same row counts, flags and qpos. The
    reference is the CPU's per-world step; the block-parallel one runs on the test's device."""
    spec = spec_from_string(contact_scene_xml())
    out = []
    for tree_parallel, dev in ((False, "cpu"), (True, device)):
        model = finalize(spec, nworld=NWORLD, device=dev,
                         options=wb.SimOptions(tree_parallel=tree_parallel, nefc_max=nefc_max))
        state, control = model.state(), model.control()
        rng = np.random.default_rng(5)
        q = state.qpos.numpy()
        q[:, 2] += 0.01
        for j in range(spec.njnt):
            if not spec.jnt_limited[j]:
                continue
            a = spec.jnt_qposadr[j]
            if spec.jnt_type[j] == JointType.BALL:  # 2.5 rad about a random axis: past every ball's range
                axis = rng.standard_normal((NWORLD, 3))
                axis /= np.linalg.norm(axis, axis=1, keepdims=True)
                q[:, a : a + 4] = np.concatenate([np.full((NWORLD, 1), np.cos(1.25)), np.sin(1.25) * axis], axis=1)
            else:
                q[:, a] = spec.jnt_range[j][1] + 0.5
        state.qpos.assign(q)
        control.pd_target.assign(np.tile(spec.qpos0, (NWORLD, 1)).astype(np.float32))
        wb.step(model, state, control, nstep=1)
        a = state.arrays
        out.append((state.qpos.numpy(), state.flags.numpy(), a.nefc.numpy(), state.ncon.numpy(), a.efc_a.numpy(),
                    a.efc_v.numpy(), a.efc_lambda.numpy()))
    (q0, f0, n0, c0, a0, v0, l0), (q1, f1, n1, *_, a1, v1, l1) = out
    if nefc_max == 30:
        assert (n0 == 30).all() and (c0 > 10).all() and (f0 & wb.FLAG_CONSTRAINT_OVERFLOW).all()
    else:
        assert (n0 - 3 * c0 >= 8).all()  # limit-row blocks after the contacts' (block_row's second part)
    np.testing.assert_array_equal(n0, n1)
    np.testing.assert_array_equal(f0, f1)
    # every row's Delassus entries, velocity and impulse (rows past nefc are stale), to the float32 round-off of
    # the two factorisations' different summation orders
    for w in range(NWORLD):
        n = n0[w]
        np.testing.assert_allclose(a1[:n, :n, w], a0[:n, :n, w], rtol=1e-4, atol=1e-5)
        np.testing.assert_allclose(v1[:n, w], v0[:n, w], rtol=1e-4, atol=1e-5)
        np.testing.assert_allclose(l1[:n, w], l0[:n, w], rtol=1e-3, atol=1e-5)
    np.testing.assert_allclose(q1, q0, atol=1e-5)


def test_later_steps_of_a_call_skip_only_the_repeated_check(device):
    """The steps of one `step` call after its first open with the contact reset alone (the health check ran at
    the close of the step before, on the same state): n steps in one call give the same bits as n calls of one
    step, with a world under a NaN applied force flagged and parked at every step and no other world touched."""
    from warp_boxloco.physics import _without_opening_check, step_launches

    spec = spec_from_string(contact_scene_xml())
    runs = []
    for calls, nstep in ((1, 12), (12, 1)):
        model = finalize(spec, nworld=3, device=device, options=wb.SimOptions(tree_parallel=True))
        state, control = model.state(), model.control()
        control.pd_target.assign(np.tile(spec.qpos0, (3, 1)).astype(np.float32))
        force = np.zeros((3, model.nv), np.float32)
        force[2, 8] = np.nan  # goes non-finite inside every step, after its opening
        control.qfrc_applied.assign(force)
        for _ in range(calls):
            wb.step(model, state, control, nstep=nstep)
        runs.append((state.qpos.numpy(), state.qvel.numpy(), state.flags.numpy(), state.ncon.numpy()))
    later = _without_opening_check(step_launches(model, state, control))
    assert later[0][0] == "clear_contacts" and "check" not in [name for name, *_ in later]
    for a, b in zip(runs[0], runs[1], strict=True):
        np.testing.assert_array_equal(a, b)
    flags = runs[0][2]
    assert flags[2] & wb.FLAG_NAN and flags[0] == 0 and flags[1] == 0
    assert np.isfinite(runs[0][0]).all() and (runs[0][3][:2] >= 8).all()


@pytest.mark.parametrize("tree_parallel", [False, True])
def test_row_spans_and_groups_match_a_union_find_over_the_rows(tree_parallel, device):
    """Each tree's first and last row, and PGS's groups (trees linked by rows, numbered by first row, each with
    its first and last row), against a plain union-find over the rows' trees: the humanoid's feet, the stack
    on the platform and the box on the ground are three groups."""
    spec = spec_from_string(contact_scene_xml())
    model = finalize(spec, nworld=3, device=device, options=wb.SimOptions(tree_parallel=tree_parallel))
    state, control = model.state(), model.control()
    control.pd_target.assign(np.tile(spec.qpos0, (3, 1)).astype(np.float32))
    wb.step(model, state, control, nstep=30)
    a = state.arrays
    nefc, ngroup = a.nefc.numpy(), a.ngroup.numpy()
    efc_tree, efc_group = a.efc_tree.numpy(), a.efc_group.numpy()
    tree_span, group_span = a.tree_span.numpy(), a.group_span.numpy()
    for w in range(3):
        n = int(nefc[w])
        trees = efc_tree[:n, w]
        parent = {}

        def find(t, parent=parent):
            while parent.setdefault(t, t) != t:
                t = parent[t]
            return t

        for t1, t2 in trees:
            if t1 >= 0 and t2 >= 0:
                parent[max(find(t1), find(t2))] = min(find(t1), find(t2))
        order, rows_of = [], {}
        for r, (t1, t2) in enumerate(trees):
            root = find(t1 if t1 >= 0 else t2)
            if root not in rows_of:
                order.append(root)
                rows_of[root] = []
            rows_of[root].append(r)
        assert ngroup[w] == len(order) == 3
        for g, root in enumerate(order):
            rows = rows_of[root]
            assert tuple(group_span[g, w]) == (rows[0], rows[-1])
            assert (efc_group[rows, w] == g).all()
        for b in range(model.nbody):
            rows = [r for r, t in enumerate(trees) if b in t]
            assert tuple(tree_span[b, w]) == ((rows[0], rows[-1]) if rows else (n, -1))
