"""DeepMimic JSON import against pybullet's own kinematics, and retargeting onto the humanoid."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from warp_boxloco.motion import quat as Q
from warp_boxloco.motion.deepmimic import (
    DeepMimicError,
    deepmimic_skeleton,
    pybullet_motion_dir,
    read_deepmimic,
    write_deepmimic,
)
from warp_boxloco.motion.metrics import joint_limit_violations
from warp_boxloco.motion.retarget import DEEPMIMIC_MAP, retarget

MOTIONS = pybullet_motion_dir()
needs_pybullet = pytest.mark.skipif(MOTIONS is None, reason="pybullet (optional extra 'deepmimic') not installed")
_C = Q.from_axis_angle(np.array([1.0, 0, 0]), np.pi / 2)


@needs_pybullet
def test_fk_matches_pybullet():
    """Our FK of DeepMimic walk frames equals pybullet's link frames of the URDF at scale 0.25."""
    import pybullet as p
    import pybullet_data

    clip = read_deepmimic(MOTIONS / "humanoid3d_walk.txt")
    raw = np.array(json.loads((MOTIONS / "humanoid3d_walk.txt").read_text())["Frames"])
    cid = p.connect(p.DIRECT)
    try:
        body = p.loadURDF(pybullet_data.getDataPath() + "/humanoid/humanoid.urdf", globalScaling=0.25,
                          physicsClientId=cid)
        links = {p.getJointInfo(body, j, physicsClientId=cid)[12].decode(): j
                 for j in range(p.getNumJoints(body, physicsClientId=cid))}
        xpos, _ = clip.fk()
        names = clip.skeleton.body_names
        for t in (0, 10, 25):
            f = raw[t]
            p.resetBasePositionAndOrientation(body, f[1:4], [*f[5:8], f[4]], physicsClientId=cid)
            col = 8
            for name in names[1:]:
                j = links[name]
                if p.getJointInfo(body, j, physicsClientId=cid)[2] == p.JOINT_SPHERICAL:
                    p.resetJointStateMultiDof(body, j, [*f[col + 1:col + 4], f[col]], physicsClientId=cid)
                    col += 4
                else:
                    p.resetJointState(body, j, f[col], physicsClientId=cid)
                    col += 1
            for b, name in enumerate(names[1:], start=1):
                theirs = np.array(p.getLinkState(body, links[name], computeForwardKinematics=True,
                                                 physicsClientId=cid)[4])
                np.testing.assert_allclose(Q.rotate(_C, theirs), xpos[t, b], atol=1e-6)
    finally:
        p.disconnect(cid)


@needs_pybullet
def test_skeleton_table_matches_urdf():
    """The built-in DeepMimic joint-offset table equals the origins in pybullet's humanoid.urdf."""
    import pybullet_data

    text = open(pybullet_data.getDataPath() + "/humanoid/humanoid.urdf", encoding="latin-1").read()
    skel = deepmimic_skeleton()
    for j, name in enumerate(skel.joint_names):
        m = re.search(rf'<joint\s+name\s*=\s*"{name}".*?<origin[^>]*xyz\s*=\s*"([^"]+)"', text, re.S)
        xyz = np.array([float(v) for v in m.group(1).split()]) * 0.25
        np.testing.assert_allclose(Q.rotate(Q.conj(_C), skel.offsets[j]), xyz, atol=1e-9)


@needs_pybullet
@pytest.mark.parametrize("name", ["humanoid3d_walk.txt", "walker/turn_left1.txt", "walker/turn_right0.txt"])
def test_retarget_keeps_feet_and_limits(name):
    """Retargeted DeepMimic walk/turn clips keep sole heights within 2 cm and need no joint-limit clamping."""
    src = read_deepmimic(MOTIONS / name)
    out = retarget(src, DEEPMIMIC_MAP, clamp=False)
    assert joint_limit_violations(out) == 0
    sp, sq = src.fk()
    tp, tq = out.fk()

    def sole(xpos, xquat, skel, body):
        pos, half = skel.boxes[body]
        sx, sy = np.array([1, 1, -1, -1]), np.array([1, -1, 1, -1])
        corners = np.stack([pos[0] + sx * half[0], pos[1] + sy * half[1], np.full(4, pos[2] - half[2])], 1)
        return (xpos[:, body, None] + Q.rotate(xquat[:, body, None], corners[None]))[..., 2].min(axis=1)

    sb = {n: i for i, n in enumerate(src.skeleton.body_names)}
    tb = {n: i for i, n in enumerate(out.skeleton.body_names)}
    for s_name, t_name in (("left_ankle", "lankle"), ("right_ankle", "rankle")):
        hs = sole(sp, sq, src.skeleton, sb[s_name])
        ht = sole(tp, tq, out.skeleton, tb[t_name])
        assert np.abs(hs - ht).max() < 0.02
        assert hs.max() > 0.05  # the swing foot really lifts: the comparison is not of two flat lines


def test_write_read_round_trip(tmp_path):
    """write_deepmimic then read_deepmimic reproduces a DeepMimic-skeleton clip (no pybullet needed)."""
    skel = deepmimic_skeleton()
    rng = np.random.default_rng(0)
    jq = Q.from_rotvec(rng.normal(scale=0.4, size=(5, skel.njoint, 3)))
    for j, k in enumerate(skel.joint_type):
        if k == "hinge":
            jq[:, j] = Q.from_axis_angle(skel.joint_axis[j], rng.uniform(-1, 1, 5))
    from warp_boxloco.motion import MotionClip

    clip = MotionClip(fps=30.0, root_pos=rng.normal(size=(5, 3)), root_quat=Q.from_rotvec(rng.normal(size=(5, 3))),
                      joint_quat=jq, skeleton=skel)
    back = read_deepmimic(write_deepmimic(clip, tmp_path / "m.txt"))
    np.testing.assert_allclose(back.fk()[0], clip.fk()[0], atol=1e-8)


def test_bad_frame_size(tmp_path):
    """A frame with the wrong number of values is reported with the file and frame index."""
    f = tmp_path / "bad.txt"
    f.write_text(json.dumps({"Loop": "wrap", "Frames": [[0.033] + [0.0] * 43, [0.033] * 40]}))
    with pytest.raises(DeepMimicError, match="bad.txt: frame 1 has 40 values, expected 44"):
        read_deepmimic(f)
    f.write_text(json.dumps({"Loop": "wrap", "Frames": [[0.033] + [0.0] * 43, [0.033] + [0.0] * 6 + [float("nan")]
                                                         + [0.0] * 36]}))
    with pytest.raises(DeepMimicError, match="bad.txt: frame 1 value 7 is nan"):
        read_deepmimic(f)


@needs_pybullet
def test_locomotion_eval_set():
    """The retargeted walk/turn set: mirrors turn the other way, looped cycles join without a jump."""
    from warp_boxloco.motion.deepmimic import deepmimic_locomotion
    from warp_boxloco.motion.metrics import root_rates

    clips = deepmimic_locomotion(mirror=True, cycles=3)
    assert len(clips) == 12
    by = {c.name: c for c in clips}
    _, turn = root_rates(by["turn_left1"])
    _, turn_m = root_rates(by["turn_left1_mirror"])
    assert turn.mean() > np.radians(30) and turn_m.mean() < -np.radians(30)
    walk = by["humanoid3d_walk"]
    step = np.linalg.norm(np.diff(walk.root_pos, axis=0), axis=1)
    one = deepmimic_locomotion(mirror=False, cycles=1)[0]
    assert step.max() <= 1.01 * np.linalg.norm(np.diff(one.root_pos, axis=0), axis=1).max()
    raw = read_deepmimic(MOTIONS / "humanoid3d_walk.txt")  # 39 frames at 30.0012 Hz, resampled to 30 Hz above
    assert walk.duration == pytest.approx(3 * raw.duration, abs=1.0 / walk.fps)
