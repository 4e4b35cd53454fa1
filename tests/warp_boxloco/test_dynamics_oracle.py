"""Kinematics, mass matrix, bias forces and forward dynamics against MuJoCo C on the same MJCF."""

from __future__ import annotations

import os

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")
import warp as wp  # noqa: E402

import warp_boxloco as wb  # noqa: E402

NSTATE = 20  # random states, one per world
REL_TOL = 1e-4  # float32 against MuJoCo's float64


def _models() -> list[str]:
    paths = [wb.HUMANOID_PATH]
    try:
        import gymnasium

        paths.append(os.path.join(os.path.dirname(gymnasium.__file__), "envs/mujoco/assets/humanoid.xml"))
    except ImportError:
        pass
    try:
        import dm_control

        paths.append(os.path.join(os.path.dirname(dm_control.__file__), "suite/humanoid_CMU.xml"))
    except ImportError:
        pass
    return paths


def _random_states(mjm, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    q = np.tile(mjm.qpos0, (n, 1))
    for j in range(mjm.njnt):
        a = mjm.jnt_qposadr[j]
        t = mjm.jnt_type[j]
        if t == mujoco.mjtJoint.mjJNT_FREE:
            q[:, a : a + 3] += rng.normal(size=(n, 3)) * 0.5
            x = rng.normal(size=(n, 4))
            q[:, a + 3 : a + 7] = x / np.linalg.norm(x, axis=1, keepdims=True)
        elif t == mujoco.mjtJoint.mjJNT_BALL:
            x = rng.normal(size=(n, 4))
            q[:, a : a + 4] = x / np.linalg.norm(x, axis=1, keepdims=True)
        else:
            q[:, a] = rng.uniform(-1.5, 1.5, size=n)
    v = rng.normal(size=(n, mjm.nv)) * 2.0
    f = rng.normal(size=(n, mjm.nv)) * 10.0
    return q, v, f


@pytest.mark.parametrize("tree_parallel", [False, True], ids=["per_world", "tree_parallel"])
@pytest.mark.parametrize("path", _models(), ids=os.path.basename)
def test_smooth_dynamics_match_mujoco(path, device, tree_parallel):
    """xpos, xquat, full M, qfrc_bias and contact-free qacc agree with MuJoCo at 20 random states (rel 1e-4),
    for both the one-thread-per-world kernels and the tree-parallel ones."""
    model = assert_matches_mujoco(path, NSTATE, seed=7, device=device, tree_parallel=tree_parallel)
    assert model.tree_parallel == tree_parallel


def assert_matches_mujoco(path: str, n: int, seed: int, device: str = "cpu", tree_parallel: bool = False,
                          bias_floor: float = 0.0) -> wb.Model:
    """xpos, xquat, full M, qfrc_bias and contact-free qacc of `path` at n random states (one per world)
    agree with MuJoCo's (constraints off there) to REL_TOL of each quantity's largest entry (qfrc_bias: at
    least `bias_floor`, for models whose bias is zero, e.g. without gravity). Returns our model."""
    mjm = mujoco.MjModel.from_xml_path(path)
    mjm.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
    mjd = mujoco.MjData(mjm)
    q, v, f = _random_states(mjm, n, np.random.default_rng(seed))
    model = wb.load_model(path, nworld=n, device=device, options=wb.SimOptions(tree_parallel=tree_parallel))
    assert (model.nq, model.nv, model.nbody) == (mjm.nq, mjm.nv, mjm.nbody - 1)
    state, control = model.state(), model.control()
    state.qpos.assign(q.astype(np.float32))
    state.qvel.assign(v.astype(np.float32))
    control.qfrc_applied.assign(f.astype(np.float32))
    wb.kinematics(model, state)
    xpos, xquat = state.xpos.numpy(), state.xquat.numpy()
    mass = wb.mass_matrix(model, state).numpy()
    bias = wb.bias_forces(model, state).numpy().copy()
    qacc = wb.forward(model, state, control).numpy()
    for w in range(n):
        # MuJoCo sees the float32-rounded state we simulate
        mjd.qpos[:] = q[w].astype(np.float32)
        mjd.qvel[:] = v[w].astype(np.float32)
        mjd.qfrc_applied[:] = f[w].astype(np.float32)
        mujoco.mj_forward(mjm, mjd)
        full = np.zeros((mjm.nv, mjm.nv))
        mujoco.mj_fullM(mjm, full, mjd.qM) if hasattr(mjd, "qM") else mujoco.mj_fullM(mjm, mjd, full)
        scale = max(1.0, np.abs(mjd.xpos).max())
        np.testing.assert_allclose(xpos[w], mjd.xpos[1:], atol=REL_TOL * scale)
        sign = np.sign(np.sum(xquat[w] * mjd.xquat[1:], axis=1, keepdims=True))
        np.testing.assert_allclose(xquat[w] * sign, mjd.xquat[1:], atol=REL_TOL)
        np.testing.assert_allclose(mass[w], full, atol=REL_TOL * np.abs(full).max())
        np.testing.assert_allclose(bias[w], mjd.qfrc_bias, atol=REL_TOL * max(np.abs(mjd.qfrc_bias).max(), bias_floor))
        np.testing.assert_allclose(qacc[w], mjd.qacc, atol=REL_TOL * np.abs(mjd.qacc).max())
    return model


def test_humanoid_matches_the_contract():
    """The shipped humanoid: 20 bodies, 17 ball joints, 2 wrist hinges, free root, nq 77, nv 59, 50-70 kg, ~1.7 m."""
    spec = wb.load_spec()
    types = list(spec.jnt_type)
    assert (spec.nbody - 1, spec.nq, spec.nv) == (20, 77, 59)
    assert types.count(wb.spec.JointType.BALL) == 17 and types.count(wb.spec.JointType.HINGE) == 2
    assert types[0] == wb.spec.JointType.FREE
    assert 50.0 <= spec.body_mass.sum() <= 70.0
    mjm = mujoco.MjModel.from_xml_path(wb.HUMANOID_PATH)
    mjd = mujoco.MjData(mjm)
    mujoco.mj_forward(mjm, mjd)
    top = max(mjd.geom_xpos[g][2] + mjm.geom_rbound[g] for g in range(mjm.ngeom) if mjm.geom_bodyid[g] > 0)
    assert 1.6 <= top <= 1.8
    kp = spec.dof_kp
    hip = spec.jnt_dofadr[spec.joint_id("lhip")]
    assert kp[hip] == 250 and spec.dof_kd[hip] == pytest.approx(12.5) and spec.dof_taumax[hip] == 375


@pytest.mark.cuda
def test_smooth_dynamics_match_mujoco_on_cuda():
    """The same oracle comparison on the GPU (skipped without CUDA)."""
    wp.init()
    for tree_parallel in (False, True):
        test_smooth_dynamics_match_mujoco(wb.HUMANOID_PATH, "cuda", tree_parallel)
