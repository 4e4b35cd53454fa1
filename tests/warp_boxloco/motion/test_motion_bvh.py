"""BVH reader/writer: exact round trips, the independent bvhio reader, foreign skeletons, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from warp_boxloco.motion import quat as Q
from warp_boxloco.motion.bvh import BvhError, read_bvh, write_bvh
from warp_boxloco.motion.retarget import BVH_MAP, RetargetError, RetargetMap, retarget, to_humanoid
from warp_boxloco.motion.synth import synthesize_clip

# +90 deg about x: Y-up -> Z-up
_C = Q.from_axis_angle(np.array([1.0, 0, 0]), np.pi / 2)


@pytest.fixture(scope="module")
def clip():
    """Four seconds of synthesized humanoid walking."""
    return synthesize_clip(4.0, 11)


@pytest.mark.parametrize("units,up,order",
                         [("cm", "y", "ZXY"), ("m", "z", "XYZ"), ("cm", "z", "YZX"), ("m", "y", "ZYX")])
def test_round_trip_exact(tmp_path, clip, units, up, order):
    """Writing then reading our BVH reproduces root, joint rotations and FK to 1e-5 for any units/up/order."""
    f = write_bvh(clip, tmp_path / "a.bvh", units=units, up=up, order=order)
    back = read_bvh(f, units=units, up=up)
    assert back.skeleton.joint_names == clip.skeleton.joint_names
    assert abs(back.fps - clip.fps) < 1e-6 and back.num_frames == clip.num_frames
    np.testing.assert_allclose(back.root_pos, clip.root_pos, atol=1e-5)
    np.testing.assert_allclose(Q.canonical(back.root_quat), Q.canonical(clip.root_quat), atol=1e-5)
    np.testing.assert_allclose(Q.canonical(back.joint_quat), Q.canonical(clip.joint_quat), atol=1e-5)
    np.testing.assert_allclose(back.fk()[0], clip.fk()[0], atol=1e-5)
    # auto detection of units and up axis agrees with what was written
    auto = read_bvh(f)
    np.testing.assert_allclose(auto.root_pos, clip.root_pos, atol=1e-5)
    # back onto the MJCF skeleton: hinges are hinges again and qpos matches
    np.testing.assert_allclose(to_humanoid(back).to_qpos()[:, 7:], clip.to_qpos()[:, 7:], atol=2e-5)


def test_bvhio_reads_our_file(tmp_path, clip):
    """The independent bvhio reader gives the same world joint positions as our FK, to 1e-4 cm."""
    bvhio = pytest.importorskip("bvhio")
    f = write_bvh(clip.slice(0, 20), tmp_path / "b.bvh", units="cm", up="y", order="ZXY")
    root = bvhio.readAsHierarchy(str(f))
    layout = root.layout()
    names = [j.Name for j, _, _ in layout]
    xpos, _ = clip.fk()
    ours = {n: i for i, n in enumerate(clip.skeleton.body_names)}
    worst = 0.0
    for t in range(0, 20, 3):
        root.loadPose(t)
        theirs = np.array([[j.PositionWorld.x, j.PositionWorld.y, j.PositionWorld.z] for j, _, _ in layout])
        mine = Q.rotate(Q.conj(_C), xpos[t][[ours[n] for n in names]]) * 100.0  # Z-up m -> Y-up cm
        worst = max(worst, float(np.abs(theirs - mine).max()))
    assert worst < 1e-4


FOREIGN = """HIERARCHY
ROOT Hips
{
  OFFSET 0 95 0
  CHANNELS 6 Zrotation Xposition Yposition Zposition Xrotation Yrotation
  JOINT LeftUpLeg
  {
    OFFSET 9 0 0
    CHANNELS 3 Xrotation Yrotation Zrotation
    JOINT LeftLeg
    {
      OFFSET 0 -42 0
      CHANNELS 3 Xrotation Yrotation Zrotation
      JOINT LeftFoot
      {
        OFFSET 0 -42 0
        CHANNELS 3 Xrotation Yrotation Zrotation
        End Site
        {
          OFFSET 0 -8 12
        }
      }
    }
  }
  JOINT RightUpLeg
  {
    OFFSET -9 0 0
    CHANNELS 6 Xposition Yposition Zposition Yrotation Xrotation Zrotation
    JOINT RightLeg
    {
      OFFSET 0 -42 0
      CHANNELS 3 Xrotation Yrotation Zrotation
      JOINT RightFoot
      {
        OFFSET 0 -42 0
        CHANNELS 3 Xrotation Yrotation Zrotation
        End Site
        {
          OFFSET 0 -8 12
        }
      }
    }
  }
  JOINT Spine
  {
    OFFSET 0 10 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    JOINT LeftArm
    {
      OFFSET 15 30 0
      CHANNELS 3 Zrotation Xrotation Yrotation
      End Site
      {
        OFFSET 28 0 0
      }
    }
  }
}
MOTION
Frames: 3
Frame Time: 0.0333333
"""


def _foreign_file(tmp_path, rows=None):
    if rows is None:
        rng = np.random.default_rng(0)
        rows = []
        for t in range(3):
            r = rng.uniform(-25, 25, size=33)
            r[1:4] = [2.0 * t, 95.0, 1.0 * t]  # root position channels sit after Zrotation
            r[15:18] = [-9.0, 0.0, 0.0]  # RightUpLeg position channels (constant offset)
            rows.append(" ".join(f"{x:.5f}" for x in r))
    f = tmp_path / "foreign.bvh"
    f.write_text(FOREIGN + "\n".join(rows) + "\n")
    return f


def test_foreign_skeleton_any_channel_order_matches_bvhio(tmp_path):
    """A hand-written Y-up cm BVH with mixed channel orders and position channels reads like bvhio does."""
    bvhio = pytest.importorskip("bvhio")
    f = _foreign_file(tmp_path)
    clip = read_bvh(f)
    assert clip.skeleton.joint_names == ["LeftUpLeg", "LeftLeg", "LeftFoot", "RightUpLeg", "RightLeg", "RightFoot",
                                         "Spine", "LeftArm"]
    root = bvhio.readAsHierarchy(str(f))
    layout = root.layout()
    xpos, _ = clip.fk()
    for t in range(3):
        root.loadPose(t)
        theirs = np.array([[j.PositionWorld.x, j.PositionWorld.y, j.PositionWorld.z] for j, _, _ in layout])
        mine = Q.rotate(Q.conj(_C), xpos[t]) * 100.0
        np.testing.assert_allclose(mine, theirs, atol=1e-3)


def test_retarget_foreign_bvh_keeps_bone_directions(tmp_path):
    """Retargeting the foreign BVH by name map points each mapped thigh/shin along the source bone."""
    clip = read_bvh(_foreign_file(tmp_path))
    rmap = RetargetMap.parse("\n".join(line for line in BVH_MAP.to_text().splitlines()
                                       if line.split("<-")[1].split()[0] in clip.skeleton.body_names))
    out = retarget(clip, rmap, clamp=False)
    sp, _ = clip.fk()
    tp, _ = out.fk()
    s = {n: i for i, n in enumerate(clip.skeleton.body_names)}
    t = {n: i for i, n in enumerate(out.skeleton.body_names)}
    for (ta, tb_), (sa, sb_) in [(("lhip", "lknee"), ("LeftUpLeg", "LeftLeg")),
                                 (("lknee", "lankle"), ("LeftLeg", "LeftFoot")),
                                 (("rhip", "rknee"), ("RightUpLeg", "RightLeg"))]:
        vt = tp[:, t[tb_]] - tp[:, t[ta]]
        vs = sp[:, s[sb_]] - sp[:, s[sa]]
        cos = np.sum(vt * vs, axis=1) / np.linalg.norm(vt, axis=1) / np.linalg.norm(vs, axis=1)
        np.testing.assert_allclose(cos, 1.0, atol=1e-9)


def test_bad_input_errors_name_file_and_line(tmp_path):
    """Truncated files, wrong value counts, unknown channels and bad maps raise clear ValueErrors."""
    f = _foreign_file(tmp_path)
    lines = f.read_text().splitlines()
    trunc = tmp_path / "trunc.bvh"
    trunc.write_text("\n".join(lines[:-1]) + "\n")
    with pytest.raises(BvhError, match=r"trunc\.bvh: line \d+: truncated: 2 of 3 frames"):
        read_bvh(trunc)
    bad = tmp_path / "count.bvh"
    bad.write_text("\n".join(lines[:-1] + [lines[-1] + " 1.0"]) + "\n")
    with pytest.raises(BvhError, match=rf"count\.bvh: line {len(lines)}: 34 values, but the hierarchy declares 33"):
        read_bvh(bad)
    cut = tmp_path / "cut.bvh"
    cut.write_text(FOREIGN.split("JOINT Spine")[0])
    with pytest.raises(BvhError, match="cut.bvh: line .*unexpected end of file"):
        read_bvh(cut)
    ch = tmp_path / "chan.bvh"
    ch.write_text(f.read_text().replace("CHANNELS 3 Zrotation Xrotation Yrotation\n    JOINT LeftArm",
                                        "CHANNELS 3 Zrotation Wrotation Yrotation\n    JOINT LeftArm"))
    with pytest.raises(BvhError, match=r"line \d+: joint 'Spine': unknown channel 'Wrotation'"):
        read_bvh(ch)
    clip = read_bvh(f)
    with pytest.raises(RetargetError, match="unknown source joint 'LeftToe'"):
        retarget(clip, RetargetMap.parse("hips <- LeftUpLeg RightUpLeg\nlankle <- LeftToe"))
    with pytest.raises(RetargetError, match="unknown target joint 'lfoot'"):
        retarget(clip, RetargetMap.parse("hips <- LeftUpLeg RightUpLeg\nlfoot <- LeftFoot"))
    with pytest.raises(RetargetError, match="line 2: expected 'target ... <- source'"):
        RetargetMap.parse("lhip <- LeftUpLeg\nlknee = LeftLeg", name="m.txt")


def test_non_finite_values_encodings_and_animated_offsets(tmp_path):
    """NaN/inf values are errors naming line and channel; Latin-1 names and a UTF-8 BOM read; a child joint
    whose position channels move is read at its frame-0 offset with a warning naming it."""
    f = _foreign_file(tmp_path)
    lines = f.read_text().splitlines()
    row = lines[-1].split()
    row[4] = "nan"
    nan = tmp_path / "nan.bvh"
    nan.write_text("\n".join([*lines[:-1], " ".join(row)]) + "\n")
    with pytest.raises(BvhError, match=rf"nan\.bvh: line {len(lines)}: value 'nan' of channel 5 is not finite"):
        read_bvh(nan)
    inf = tmp_path / "inf.bvh"
    inf.write_text(f.read_text().replace("OFFSET 9 0 0", "OFFSET 9 inf 0"))
    with pytest.raises(BvhError, match=r"inf\.bvh: line 8: expected a finite number, found 'inf'"):
        read_bvh(inf)
    latin = tmp_path / "latin.bvh"
    latin.write_bytes(f.read_text().replace("LeftArm", "ArmLinksÄ").encode("latin-1"))
    assert read_bvh(latin).skeleton.joint_names[-1] == "ArmLinksÄ"
    bom = tmp_path / "bom.bvh"
    bom.write_bytes(b"\xef\xbb\xbf" + f.read_bytes())
    assert read_bvh(bom).skeleton.joint_names == read_bvh(f).skeleton.joint_names
    rows = [line.split() for line in lines[-3:]]
    for t, r in enumerate(rows):
        r[15] = f"{-9.0 - 2.0 * t:.5f}"  # RightUpLeg's Xposition moves by 2 cm per frame
    moving = tmp_path / "moving.bvh"
    moving.write_text("\n".join([*lines[:-3], *(" ".join(r) for r in rows)]) + "\n")
    with pytest.warns(UserWarning, match=r"moving\.bvh: joint 'RightUpLeg': animated position channels .* 40 mm"):
        clip = read_bvh(moving)
    np.testing.assert_allclose(clip.skeleton.offsets[3], read_bvh(f).skeleton.offsets[3])


SHORT_CHAIN_CM = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Xrotation Yrotation Zrotation
  JOINT Spine
  {
    OFFSET 0 10 0
    CHANNELS 3 Xrotation Yrotation Zrotation
    End Site
    {
      OFFSET 0 10 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.041667
0 90 0 0 0 0 0 0 0
0 90 2 0 0 0 0 0 0
"""


def test_units_auto_counts_end_sites(tmp_path):
    """A short chain in centimetres (10 cm between its joints, 20 cm to the End Site) reads as centimetres: the
    root 90 cm up is 0.9 m and 2 cm a frame at 24 fps is 0.48 m/s (read without the End Site it looked like 10 m)."""
    path = tmp_path / "short.bvh"
    path.write_text(SHORT_CHAIN_CM)
    clip = read_bvh(path)
    assert clip.fps == pytest.approx(24.0)
    np.testing.assert_allclose(clip.root_pos[:, 2], 0.9, atol=1e-12)  # Y-up file, Z-up clip
    assert np.linalg.norm(clip.root_pos[1] - clip.root_pos[0]) * clip.fps == pytest.approx(0.48, rel=1e-4)
    np.testing.assert_allclose(read_bvh(path, units="m").root_pos[:, 2], 90.0, atol=1e-9)


def test_read_clip_retarget_without_a_map_names_file_and_the_fix(tmp_path):
    """Retargeting a skeleton the default BVH map does not know names the file, the missing joint and --map."""
    from warp_boxloco.motion.io import read_clip

    path = tmp_path / "short.bvh"
    path.write_text(SHORT_CHAIN_CM)
    with pytest.raises(RetargetError, match=r"short\.bvh: BVH_MAP: unknown source joint .*needs a map: --map FILE"):
        read_clip(path, retarget=True)
