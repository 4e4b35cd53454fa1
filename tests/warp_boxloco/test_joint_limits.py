"""Joint limits: a joint outside its range is brought back to the nearest limit and stays there (no velocity
left over from the correction), a joint inside moves freely, and mirrored setups stay mirrored."""

from __future__ import annotations

import numpy as np
import pytest

import warp_boxloco as wb

HINGE = """<mujoco><option timestep="0.01"><flag gravity="disable"/></option><worldbody><body pos="0 0 1">
<joint type="hinge" axis="{axis}" range="{lo} {hi}" damping="1" armature="1"/>
<geom type="capsule" fromto="0 0 0 0.4 0.4 0" size="0.08"/></body></worldbody></mujoco>"""


def _run(tmp_path, xml: str, steps: int, qpos=None, qvel=None, **options) -> np.ndarray:
    path = tmp_path / "m.xml"
    path.write_text(xml)
    model = wb.load_model(path, nworld=1, options=wb.SimOptions(**options))
    state, control = model.state(), model.control()
    if qpos is not None:
        state.qpos.assign(np.asarray([qpos], dtype=np.float32))
    if qvel is not None:
        state.qvel.assign(np.asarray([qvel], dtype=np.float32))
    out = []
    for _ in range(steps):
        wb.step(model, state, control)
        out.append(state.qpos.numpy()[0].copy())
    return np.array(out)


@pytest.mark.parametrize("tree_parallel", [False, True], ids=["per_world", "tree_parallel"])
@pytest.mark.parametrize("lo,hi,axis", [(30, 70, "-1 1 0"), (-70, -30, "1 1 0")])
def test_hinge_started_outside_its_range_settles_at_the_nearest_limit(lo, hi, axis, tree_parallel, tmp_path):
    """gymnasium's ant starts its ankles at 0 with ranges 30..70 and -70..-30 degrees: each comes back to
    its nearest limit monotonically, 20 % of the remaining violation per step, and stops there (both the
    one-thread-per-world step and the tree-parallel one the GPU runs)."""
    q = _run(tmp_path, HINGE.format(lo=lo, hi=hi, axis=axis), 60, tree_parallel=tree_parallel)[:, 0]
    near = np.radians(lo if lo > 0 else hi)
    err = np.abs(q - near)
    assert np.all(np.diff(err) <= 1e-7) and err[-1] < 1e-4  # no overshoot into the range, no swing through
    np.testing.assert_allclose(err[:5], abs(near) * 0.8 ** np.arange(1, 6), rtol=1e-3, atol=1e-6)


def test_hinge_inside_its_range_is_free_and_stops_at_the_limit(tmp_path):
    """Moving at 2 rad/s inside a -30..30 degree range: free motion (damping only), then held at the limit."""
    q = _run(tmp_path, HINGE.format(lo=-30, hi=30, axis="0 0 1"), 80, qvel=[2.0])[:, 0]
    assert q[0] == pytest.approx(0.01 * 2.0, rel=0.02)  # first step: free (damping 1 against inertia >= 1)
    assert q.max() <= np.radians(30) + 1e-3 and abs(q[-1] - np.radians(30)) < 1e-3


def test_ball_swing_beyond_its_cone_returns_to_the_cone(tmp_path):
    """A ball joint rotated 90 degrees with a 45 degree cone comes back to 45 degrees about the same axis."""
    xml = """<mujoco><option timestep="0.01"><flag gravity="disable"/></option><worldbody><body pos="0 0 1">
    <joint type="ball" range="0 45" damping="1" armature="1"/>
    <geom type="capsule" fromto="0 0 0 0.4 0 0" size="0.05"/></body></worldbody></mujoco>"""
    q0 = [np.cos(np.pi / 4), 0.0, np.sin(np.pi / 4), 0.0]  # 90 degrees about y
    q = _run(tmp_path, xml, 60, qpos=q0)
    ang = 2 * np.arccos(np.clip(np.abs(q[:, 0]), 0, 1))
    assert np.all(np.diff(ang) <= 1e-6) and abs(ang[-1] - np.pi / 4) < 1e-3
    axis = q[-1, 1:] / np.linalg.norm(q[-1, 1:])
    np.testing.assert_allclose(axis, [0, 1, 0], atol=1e-4)
