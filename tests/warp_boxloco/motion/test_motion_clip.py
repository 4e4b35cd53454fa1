"""MotionClip, quaternion maths and FK against MuJoCo C and hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest

from warp_boxloco.motion import MotionClip, concatenate, fk, fk_torch, humanoid_skeleton
from warp_boxloco.motion import quat as Q
from warp_boxloco.motion.skeleton import HUMANOID_XML


def _random_clip(t: int = 12, seed: int = 0) -> MotionClip:
    rng = np.random.default_rng(seed)
    skel = humanoid_skeleton()
    jq = Q.from_rotvec(rng.normal(scale=0.5, size=(t, skel.njoint, 3)))
    for j, kind in enumerate(skel.joint_type):
        if kind == "hinge":  # a hinge clip only rotates about its axis
            jq[:, j] = Q.from_axis_angle(skel.joint_axis[j], rng.uniform(-1, 1, t))
    return MotionClip(fps=30.0, root_pos=rng.normal(size=(t, 3)), root_quat=Q.from_rotvec(rng.normal(size=(t, 3))),
                      joint_quat=jq, skeleton=skel,
                      contacts=rng.uniform(size=(t, 2)) > 0.5, contact_names=["lankle", "rankle"])


def test_euler_round_trip_all_orders():
    """to_euler inverts from_euler for all six BVH rotation orders (away from gimbal lock)."""
    rng = np.random.default_rng(1)
    ang = rng.uniform(-1.2, 1.2, size=(50, 3))
    for order in ["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"]:
        q = Q.from_euler(ang, order)
        np.testing.assert_allclose(Q.to_euler(q, order), ang, atol=1e-10)


def test_matrix_and_rotvec_round_trip():
    """Quaternion <-> matrix <-> rotation vector agree with each other and with rotate()."""
    rng = np.random.default_rng(2)
    q = Q.canonical(Q.normalize(rng.normal(size=(100, 4))))
    np.testing.assert_allclose(Q.from_matrix(Q.to_matrix(q)), q, atol=1e-12)
    np.testing.assert_allclose(Q.canonical(Q.from_rotvec(Q.to_rotvec(q))), q, atol=1e-12)
    v = rng.normal(size=(100, 3))
    np.testing.assert_allclose(Q.rotate(q, v), np.einsum("nij,nj->ni", Q.to_matrix(q), v), atol=1e-12)


def test_fk_matches_mujoco():
    """Numpy FK of random poses equals MuJoCo's xpos/xquat for the shipped humanoid."""
    mujoco = pytest.importorskip("mujoco")
    m = mujoco.MjModel.from_xml_path(str(HUMANOID_XML))
    d = mujoco.MjData(m)
    clip = _random_clip()
    qpos = clip.to_qpos()
    assert qpos.shape == (clip.num_frames, m.nq)
    xpos, xquat = clip.fk()
    for t in range(clip.num_frames):
        d.qpos[:] = qpos[t]
        mujoco.mj_kinematics(m, d)
        np.testing.assert_allclose(xpos[t], d.xpos[1:], atol=1e-12)
        np.testing.assert_allclose(Q.canonical(xquat[t]), Q.canonical(d.xquat[1:]), atol=1e-12)


def test_fk_torch_agrees_with_numpy_and_has_gradients():
    """Torch FK (batched, float64) matches numpy FK to 1e-6 and back-propagates to joint rotations."""
    torch = pytest.importorskip("torch")
    clip = _random_clip(t=8)
    skel = clip.skeleton
    jq = torch.tensor(clip.joint_quat.reshape(2, 4, skel.njoint, 4), requires_grad=True)
    rp, rq = torch.tensor(clip.root_pos.reshape(2, 4, 3)), torch.tensor(clip.root_quat.reshape(2, 4, 4))
    xp, xq = fk_torch(skel, rp, rq, jq)
    ref_p, ref_q = fk(skel, clip.root_pos, clip.root_quat, clip.joint_quat)
    np.testing.assert_allclose(xp.detach().numpy().reshape(ref_p.shape), ref_p, atol=1e-6)
    np.testing.assert_allclose(xq.detach().numpy().reshape(ref_q.shape), ref_q, atol=1e-6)
    xp[..., 3, 2].sum().backward()  # left ankle height depends on hip and knee rotations
    assert jq.grad[..., 0, :].abs().sum() > 0 and jq.grad[..., 1, :].abs().sum() > 0
    assert jq.grad[..., 6:, :].abs().sum() == 0  # spine/arms do not move the ankle


def test_qvel_matches_mj_differentiate_pos():
    """Forward and central finite-difference qvel equal MuJoCo's mj_differentiatePos of the same frames."""
    mujoco = pytest.importorskip("mujoco")
    m = mujoco.MjModel.from_xml_path(str(HUMANOID_XML))
    clip = _random_clip(t=6, seed=3)
    qpos = clip.to_qpos()
    fwd = clip.to_qvel("forward")
    cen = clip.to_qvel("central")
    dt = 1.0 / clip.fps
    for t in range(clip.num_frames - 1):
        v = np.zeros(m.nv)
        mujoco.mj_differentiatePos(m, v, dt, qpos[t], qpos[t + 1])
        np.testing.assert_allclose(fwd[t], v, atol=1e-9)
    for t in range(1, clip.num_frames - 1):
        v = np.zeros(m.nv)
        mujoco.mj_differentiatePos(m, v, 2 * dt, qpos[t - 1], qpos[t + 1])
        np.testing.assert_allclose(cen[t], v, atol=1e-9)


def test_qpos_round_trip_and_hinge_twist():
    """from_qpos(to_qpos) is the identity; a hinge stored with off-axis swing keeps only its twist."""
    clip = _random_clip()
    back = MotionClip.from_qpos(clip.to_qpos(), clip.fps)
    np.testing.assert_allclose(back.to_qpos(), clip.to_qpos(), atol=1e-12)
    skel = clip.skeleton
    j = skel.index("lwrist")
    c2 = clip.copy()
    # 0.3 rad about the hinge axis (x) after a 0.2 rad swing about y: the twist about x is 0.3
    swing, twist = Q.from_axis_angle(np.array([0.0, 1, 0]), 0.2), Q.from_axis_angle(np.array([1.0, 0, 0]), 0.3)
    c2.joint_quat[:, j] = Q.mul(swing, twist)
    a = 7 + 4 * sum(1 for k in skel.joint_type[:j] if k == "ball") + sum(1 for k in skel.joint_type[:j] if k == "hinge")
    np.testing.assert_allclose(c2.to_qpos()[:, a], 0.3, atol=1e-12)


def test_mirror_is_exact_involution_and_reflects_fk():
    """Mirroring twice gives the original bit for bit; mirrored FK is the reflected FK with sides swapped."""
    clip = _random_clip()
    twice = clip.mirror().mirror()
    assert np.array_equal(twice.root_pos, clip.root_pos) and np.array_equal(twice.joint_quat, clip.joint_quat)
    assert np.array_equal(twice.root_quat, clip.root_quat) and np.array_equal(twice.contacts, clip.contacts)
    xp, _ = clip.fk()
    mp, _ = clip.mirror().fk()
    perm = np.concatenate([[0], 1 + clip.skeleton.mirror_map()])
    np.testing.assert_allclose(mp[:, perm], xp * np.array([1, -1, 1]), atol=1e-12)
    np.testing.assert_array_equal(clip.mirror().contacts, clip.contacts[:, ::-1])


def test_resample_keeps_endpoints_and_interpolates():
    """Resampling 30 -> 60 fps keeps the original frames at even indices and slerps halfway between."""
    clip = _random_clip(t=10)
    up = clip.resample(60.0)
    assert up.num_frames == 19 and up.fps == 60.0
    np.testing.assert_allclose(up.root_pos[::2], clip.root_pos, atol=1e-12)
    np.testing.assert_allclose(Q.canonical(up.joint_quat[::2]), Q.canonical(clip.joint_quat), atol=1e-12)
    mid = Q.slerp(clip.joint_quat[3], clip.joint_quat[4], 0.5)
    np.testing.assert_allclose(Q.canonical(up.joint_quat[7]), Q.canonical(mid), atol=1e-12)
    down = up.resample(30.0)
    np.testing.assert_allclose(down.root_pos, clip.root_pos, atol=1e-12)


def test_concatenate_aligns_and_blends():
    """Concatenation with a blend has sum(T) - k frames, starts like clip a, ends like the aligned clip b."""
    a = _random_clip(t=10, seed=4)
    b = _random_clip(t=8, seed=5)
    out = concatenate([a, b], blend_frames=3)
    assert out.num_frames == 15
    np.testing.assert_allclose(out.root_pos[:7], a.root_pos[:7])
    # b is moved so its first frame sits at a's frame 7 (same ground point and heading)
    dyaw = Q.yaw(a.root_quat[7]) - Q.yaw(b.root_quat[0])
    bb = b.transformed(dyaw, np.zeros(3))
    off = a.root_pos[7] - bb.root_pos[0]
    off[2] = 0
    np.testing.assert_allclose(out.root_pos[10:], bb.root_pos[3:] + off, atol=1e-12)
    np.testing.assert_allclose(Q.yaw(out.root_quat[10:]), Q.yaw(bb.root_quat[3:]), atol=1e-9)
    # frames inside the seam lie between the two sources
    assert np.all(np.linalg.norm(out.root_pos[7:10] - a.root_pos[7:10], axis=1) > 0)
    with pytest.raises(ValueError):
        concatenate([a, b], blend_frames=20)
