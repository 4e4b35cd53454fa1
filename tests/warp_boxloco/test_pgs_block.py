"""PGS with one block of 32 lanes per row group (SimOptions.pgs_tiled) against one thread per group: the same
impulses, velocities and sweep counts, with contacts of the humanoid and a box stack and joint-limit rows."""

import numpy as np
import pytest
import warp as wp

import warp_boxloco as wb
from warp_boxloco.bench import contact_scene_xml
from warp_boxloco.builder import finalize
from warp_boxloco.mjcf import spec_from_string
from warp_boxloco.spec import JointType

NWORLD = 3


@pytest.fixture
def cpu_blocks():
    """On the CPU a block has one lane unless Warp is asked for more (its tiles then run the lanes in turn)."""
    old = wp.config.enable_cpu_blocks
    wp.config.enable_cpu_blocks = True
    yield
    wp.config.enable_cpu_blocks = old


def _run(spec, device: str, tiled: bool, limits: bool) -> tuple:
    model = finalize(spec, nworld=NWORLD, device=device,
                     options=wb.SimOptions(tree_parallel=True, pgs_tiled=tiled))
    assert model.pgs_tiled == tiled
    state, control = model.state(), model.control()
    rng = np.random.default_rng(11)
    q = state.qpos.numpy()
    q[:, 2] += 0.02
    if limits:  # a few joints bent past their ranges: limit rows in the humanoid's group
        for j in range(1, spec.njnt):
            a = spec.jnt_qposadr[j]
            if spec.jnt_limited[j] and spec.jnt_type[j] == JointType.HINGE:
                q[:, a] = spec.jnt_range[j][1] + 0.3
    state.qpos.assign(q)
    state.qvel.assign((0.3 * rng.standard_normal((NWORLD, spec.nv))).astype(np.float32))
    control.pd_target.assign(np.tile(spec.qpos0, (NWORLD, 1)).astype(np.float32))
    wb.step(model, state, control, nstep=25)
    a = state.arrays
    return (state.qpos.numpy(), state.qvel.numpy(), a.efc_lambda.numpy(), a.group_sweeps.numpy(), a.nefc.numpy(),
            state.flags.numpy())


@pytest.mark.parametrize("limits", [False, True])
def test_block_pgs_matches_one_thread_per_group(limits, device, cpu_blocks):
    spec = spec_from_string(contact_scene_xml())
    ref, got = (_run(spec, device, tiled, limits) for tiled in (False, True))
    assert ref[4].min() > 30 and ref[3].max() >= 2  # contacts of the humanoid and the boxes, sweeps that iterate
    for name, a, b in zip(("qpos", "qvel", "lambda", "sweeps", "nefc", "flags"), ref, got, strict=True):
        assert np.array_equal(a, b), name
