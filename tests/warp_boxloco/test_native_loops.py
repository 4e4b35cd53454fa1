"""The native inner loops (kernels/native.py) give the same bits in either memory order of the scratch arrays,
and the fused CPU step the same bits as its separate launches.

On the CPU the scratch is world-major, so the native loops run their contiguous copies there; a state built
world-last (the GPU's order) runs their strided copies, the ones a GPU uses, on the CPU."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp

import warp_boxloco as wb
from warp_boxloco.bench import contact_scene_xml
from warp_boxloco.builder import finalize, make_control, make_state
from warp_boxloco.mjcf import spec_from_string

NWORLD = 3
NSTEP = 25


def _run(tree_parallel: bool, world_last: bool | None, fused: bool, monkeypatch) -> dict:
    monkeypatch.setenv("BOXLOCO_FUSED_STEP", "1" if fused else "0")
    model = finalize(spec_from_string(contact_scene_xml()), nworld=NWORLD, device="cpu",
                     options=wb.SimOptions(tree_parallel=tree_parallel))
    state, control = make_state(model, world_last=world_last), make_control(model, world_last=world_last)
    if world_last:  # the GPU's order: neighbouring worlds are neighbouring words of every per-world array
        for arr in (state.qpos, state.qvel, state.xpos, state.con_pos, state.con_force, state.arrays.scon_pair,
                    state.arrays.con_prev_lambda, control.pd_target, control.tau_residual):
            assert arr.strides[0] == wp.types.type_size_in_bytes(arr.dtype) < arr.strides[1]
    rng = np.random.default_rng(0)
    q = state.qpos.numpy()
    q[:, 2] += 0.02 + 0.03 * rng.random(NWORLD)  # the humanoid dropped onto the ground beside the resting boxes
    state.qpos.assign(q)
    control.tau_residual.assign((rng.normal(size=(NWORLD, model.nv)) * 0.5).astype(np.float32))
    wb.step(model, state, control, nstep=NSTEP)
    assert state.ncon.numpy().min() >= 20  # feet and boxes in contact: every constraint stage ran
    return {"qpos": state.qpos.numpy(), "qvel": state.qvel.numpy(), "force": state.con_force.numpy()}


@pytest.mark.parametrize("tree_parallel", [False, True])
def test_world_last_scratch_gives_the_same_bits(tree_parallel, monkeypatch):
    """The strided copies of the native loops (a GPU's) agree bit for bit with the contiguous ones (the CPU's),
    and so do the per-world state, control and contact arrays stored world-fastest (a GPU's order)."""
    a = _run(tree_parallel, None, True, monkeypatch)
    b = _run(tree_parallel, True, True, monkeypatch)
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def test_fused_step_equals_separate_launches(monkeypatch):
    """The CPU's one-thread-per-world fused step and its separate launches are the same stages: the same bits."""
    a = _run(False, None, True, monkeypatch)
    b = _run(False, None, False, monkeypatch)
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def test_world_major_override_and_its_errors(monkeypatch):
    """BOXLOCO_WORLD_MAJOR keeps the named groups world-major in the GPU's order (the A/B's old layout); an unknown
    group name is refused by name."""
    model = finalize(spec_from_string(contact_scene_xml()), nworld=2, device="cpu")
    monkeypatch.setenv("BOXLOCO_WORLD_MAJOR", "contacts")
    state = make_state(model, world_last=True)
    assert state.con_pos.is_contiguous and not state.qpos.is_contiguous
    monkeypatch.setenv("BOXLOCO_WORLD_MAJOR", "contacts,state")
    state, control = make_state(model, world_last=True), make_control(model, world_last=True)
    assert state.con_pos.is_contiguous and state.qpos.is_contiguous and control.pd_target.is_contiguous
    np.testing.assert_array_equal(state.qpos.numpy()[1], model.spec.qpos0.astype(np.float32))
    monkeypatch.setenv("BOXLOCO_WORLD_MAJOR", "qpos")
    with pytest.raises(ValueError, match="BOXLOCO_WORLD_MAJOR.*qpos"):
        make_state(model, world_last=True)
