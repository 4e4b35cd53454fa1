"""The tree-parallel step (one thread per body/dof/contact and world, the GPU default) against the
one-thread-per-world step: same MJCF, same start, the trajectories must agree to float32 round-off."""

from __future__ import annotations

import numpy as np
import pytest

import warp_boxloco as wb
from warp_boxloco.bench import contact_scene_xml
from warp_boxloco.builder import finalize
from warp_boxloco.mjcf import spec_from_string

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
    wp.launch(pipeline.order_contacts_kernel, dim=(model.ncon_max, 2), inputs=[model.arrays, state.arrays], device="cpu")
    for w in range(2):
        expect = sorted(range(n), key=lambda k: (pairs[w, k], k))
        np.testing.assert_array_equal(state.con_pair.numpy()[w, :n], pairs[w, expect])
        np.testing.assert_allclose(state.con_depth.numpy()[w, :n], depth[w, expect])
