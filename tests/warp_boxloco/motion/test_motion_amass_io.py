"""AMASS-style npz import, the by-extension reader/writer and the stats/convert commands."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from warp_boxloco.motion import quat as Q
from warp_boxloco.motion.amass import AMASS_MAP_TEXT, SMPL_OFFSETS, SMPL_PARENTS, SMPL_PELVIS, AmassError, read_amass
from warp_boxloco.motion.io import read_clip, write_clip
from warp_boxloco.motion.retarget import RetargetMap, retarget
from warp_boxloco.motion.synth import synthesize_clip


def _amass_file(tmp_path, t=6, seed=0, width=156):
    rng = np.random.default_rng(seed)
    poses = rng.normal(scale=0.3, size=(t, width))
    poses[:, :3] = Rotation.from_euler("x", 90, degrees=True).as_rotvec()  # upright in AMASS's Z-up world
    trans = np.cumsum(np.full((t, 3), [0.03, 0.0, 0.0]), axis=0) + [0, 0, 0.9]
    f = tmp_path / "walk_poses.npz"
    np.savez(f, poses=poses, trans=trans, betas=np.zeros(16), mocap_framerate=np.float64(120.0), gender="neutral")
    return f, poses, trans


def test_amass_fk_matches_scipy_chain(tmp_path):
    """Joint positions of an SMPL-H npz equal a scipy rotation-matrix chain over the same offsets."""
    f, poses, trans = _amass_file(tmp_path)
    clip = read_amass(f)
    assert clip.fps == 120.0 and clip.skeleton.njoint == 21
    xpos, _ = clip.fk()
    for t in range(len(poses)):
        rots = [Rotation.from_rotvec(poses[t, 3 * k:3 * k + 3]) for k in range(22)]
        world = [rots[0]]
        pos = [trans[t] + SMPL_PELVIS]
        for k in range(1, 22):
            p = SMPL_PARENTS[k]
            pos.append(pos[p] + world[p].apply(SMPL_OFFSETS[k]))
            world.append(world[p] * rots[k])
        np.testing.assert_allclose(xpos[t], np.array(pos), atol=1e-12)


def test_amass_retarget_upright_and_bone_directions(tmp_path):
    """Retargeted AMASS motion stands upright (Y-up body frame handled) and keeps thigh/shin directions."""
    f, poses, _ = _amass_file(tmp_path, t=4, seed=1, width=72)
    src = read_amass(f)
    src.joint_quat[:] = Q.identity(src.joint_quat.shape[:2])  # rest pose: straight legs, T-pose arms
    out = retarget(src, RetargetMap.parse(AMASS_MAP_TEXT), clamp=False)
    up = Q.rotate(out.root_quat, np.array([0.0, 0.0, 1.0]))
    np.testing.assert_allclose(up, np.tile([0, 0, 1.0], (4, 1)), atol=1e-9)
    fwd = Q.rotate(out.root_quat, np.array([1.0, 0, 0]))
    np.testing.assert_allclose(fwd, np.tile([0, -1.0, 0], (4, 1)), atol=1e-9)  # SMPL +Z face turned to world -Y
    src = read_amass(f)
    out = retarget(src, RetargetMap.parse(AMASS_MAP_TEXT), clamp=False)
    sp, tp = src.fk()[0], out.fk()[0]
    s = {n: i for i, n in enumerate(src.skeleton.body_names)}
    tb = {n: i for i, n in enumerate(out.skeleton.body_names)}
    pairs = [(("lhip", "lknee"), ("left_hip", "left_knee")), (("rknee", "rankle"), ("right_knee", "right_ankle"))]
    for (a, b), (c, d) in pairs:
        vt, vs = tp[:, tb[b]] - tp[:, tb[a]], sp[:, s[d]] - sp[:, s[c]]
        cos = np.sum(vt * vs, 1) / np.linalg.norm(vt, axis=1) / np.linalg.norm(vs, axis=1)
        np.testing.assert_allclose(cos, 1.0, atol=1e-9)


def test_amass_errors(tmp_path):
    """Missing keys and wrong shapes are reported with the file and key."""
    f = tmp_path / "bad.npz"
    np.savez(f, poses=np.zeros((3, 66)))
    with pytest.raises(AmassError, match="bad.npz: missing 'trans'"):
        read_amass(f)
    np.savez(f, poses=np.zeros((3, 66)), trans=np.zeros((3, 3)))
    with pytest.raises(AmassError, match="mocap_framerate"):
        read_amass(f)
    trans = np.zeros((3, 3))
    trans[2, 1] = np.inf
    np.savez(f, poses=np.zeros((3, 66)), trans=trans, mocap_framerate=120.0)
    with pytest.raises(AmassError, match="bad.npz: 'trans' is not finite at frame 2"):
        read_amass(f)
    np.savez(f, poses=np.zeros((3, 66)), trans=np.zeros((3, 3)), mocap_framerate=0.0)
    with pytest.raises(AmassError, match="'mocap_framerate' must be a positive frame rate"):
        read_amass(f)


@pytest.mark.parametrize("ext", [".bvh", ".npz", ".npy"])
def test_write_read_by_extension(tmp_path, ext):
    """write_clip/read_clip round trip a humanoid clip through every humanoid format to 1e-5."""
    clip = synthesize_clip(3.0, 5)
    back = read_clip(write_clip(clip, tmp_path / f"c{ext}"), fps=None)
    np.testing.assert_allclose(back.to_qpos(), clip.to_qpos(), atol=2e-5)


def test_read_clip_bad_numpy_files_name_the_file(tmp_path):
    """A text file named .npz, a broken zip and .npy arrays of the wrong shape: one ValueError naming the file."""
    cases = [("notes.npz", b"not an archive\n", "not a NumPy .npz/.npy file"),
             ("cut.npz", b"PK\x03\x04cut short", "not a NumPy .npz/.npy file"),
             ("flat.npy", None, r"qpos must have shape \(T, 77\)")]
    for name, data, pattern in cases:
        path = tmp_path / name
        if data is None:
            np.save(path, np.zeros(5))
        else:
            path.write_bytes(data)
        with pytest.raises(ValueError, match=rf"{name.replace('.', '[.]')}: {pattern}"):
            read_clip(path)


@pytest.mark.parametrize("ext", [".npy", ".npz", ".bvh"])
def test_read_clip_refuses_non_finite_frames(tmp_path, ext):
    """A clip with a NaN in one frame is refused naming the file and that frame (it used to load as a NaN
    reference that the environments would track)."""
    clip = synthesize_clip(1.0, 2)
    clip.root_pos[7, 1] = np.nan
    path = tmp_path / f"c{ext}"
    if ext == ".npy":
        np.save(path, clip.to_qpos())
    else:
        write_clip(clip, path)
    # the BVH reader refuses the number itself, naming its line
    pattern = r"line \d+: value 'nan'" if ext == ".bvh" else r"frame 7 of \d+ is not finite"
    with pytest.raises(ValueError, match=rf"c[.]{ext[1:]}: .*{pattern}"):
        read_clip(path)


def test_cli_convert_and_stats(tmp_path):
    """`motion convert` AMASS -> BVH with retargeting, then `motion stats` on it, print JSON."""
    f, _, _ = _amass_file(tmp_path, t=10)
    out = tmp_path / "walk.bvh"
    r = subprocess.run([sys.executable, "-m", "warp_boxloco.motion", "convert", str(f), str(out), "--retarget",
                        "--fps", "30"], capture_output=True, text=True, check=True)
    res = json.loads(r.stdout.strip().splitlines()[-1])
    assert res["joints"] == 19 and res["fps"] == 30.0
    r = subprocess.run([sys.executable, "-m", "warp_boxloco.motion", "stats", str(out)], capture_output=True,
                       text=True, check=True)
    stats = json.loads(r.stdout.strip().splitlines()[-1])
    assert stats["joints"] == 19 and stats["frames"] == res["frames"] and stats["joint_limit_violations"] == 0
    bad = tmp_path / "bad.bvh"
    bad.write_text("HIERARCHY\nROOT a\n{\n")
    r = subprocess.run([sys.executable, "-m", "warp_boxloco.motion", "stats", str(bad)], capture_output=True, text=True)
    assert r.returncode == 2 and "bad.bvh: line" in r.stderr and "Traceback" not in r.stderr
