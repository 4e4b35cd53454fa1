"""Animation export: Xform and UsdSkel files against MuJoCo's FK, pxr readers, UsdValidation and bvhio."""

from __future__ import annotations

import os

import numpy as np
import pytest

pxr = pytest.importorskip("pxr")
mujoco = pytest.importorskip("mujoco")

from warp_boxloco.recording import Recording  # noqa: E402

T = 24  # frames of the `rec` fixture (tests/usd/conftest.py)
FPS = 30.0


def _rotate(q, v):
    w, x, y, z = q
    u = np.array([x, y, z])
    return v + 2.0 * np.cross(u, np.cross(u, v) + w * v)


def _same_rotation(q1, q2, tol):
    return np.all(np.abs(np.abs(np.sum(q1 * q2, axis=-1)) - 1.0) < tol)


def test_xform_export_reads_back_with_metadata(rec, tmp_path):
    """Xform file: 0 UsdValidation errors, metadata authored, no physics, poses back to 1e-6, frames 0..T-1."""
    from pxr import Usd, UsdGeom, UsdPhysics

    from usd.animation import read_animation, write_animation
    from usd.validate import metadata_problems, usd_validation_errors

    path = str(tmp_path / "anim.usda")
    write_animation(rec, path)
    stage = Usd.Stage.Open(path)
    assert usd_validation_errors(stage) == []
    assert metadata_problems(stage, fps=FPS) == []
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (0, T - 1) and stage.HasAuthoredTimeCodeRange()
    for prim in stage.Traverse():
        assert not prim.HasAPI(UsdPhysics.RigidBodyAPI) and not prim.HasAPI(UsdPhysics.CollisionAPI)
        assert not prim.HasAPI(UsdPhysics.MassAPI)
    pelvis = UsdGeom.Xformable(stage.GetPrimAtPath("/World/Character/pelvis"))
    assert [op.GetAttr().GetTimeSamples() for op in pelvis.GetOrderedXformOps()] == [list(map(float, range(T)))] * 2
    names, pos, quat = read_animation(path)
    assert names == rec.body_names
    assert np.abs(pos - rec.body_pos).max() < 1e-6 and _same_rotation(quat, rec.body_quat, 1e-6)
    onames, opos, oquat = read_animation(path, "/World/Objects")
    assert onames == rec.object_names and np.abs(opos - rec.object_pos).max() < 1e-6
    assert _same_rotation(oquat, rec.object_quat, 1e-6)
    # The mesh of a shape sits where its body pose says: foot box centre = body pose * geom offset.
    foot = rec.body_names.index("lankle")
    pts = np.array(UsdGeom.Mesh(stage.GetPrimAtPath("/World/Character/lankle/geom_0")).GetPointsAttr().Get())
    cache = UsdGeom.XformCache(T - 1)
    m = np.array(cache.GetLocalToWorldTransform(stage.GetPrimAtPath("/World/Character/lankle"))).T
    centre = (m[:3, :3] @ pts.mean(0)) + m[:3, 3]
    expect = rec.body_pos[-1, foot] + _rotate(rec.body_quat[-1, foot], rec.body_shapes[foot][0].pos)
    assert np.abs(centre - expect).max() < 1e-6


def test_crate_file_for_recordings(rec, tmp_path):
    """A .usd recording is a binary crate (header PXR-USDC, version 0.8+) that reads back."""
    from usd.animation import read_animation, write_animation

    path = tmp_path / "anim.usd"
    write_animation(rec, str(path))
    head = path.read_bytes()[:16]
    assert head[:8] == b"PXR-USDC" and tuple(head[8:11]) >= (0, 8, 0)
    assert np.abs(read_animation(str(path))[1] - rec.body_pos).max() < 1e-6


def test_skel_export_matches_xform_export(rec, tmp_path):
    """UsdSkel joint world transforms and rigidly skinned points equal the Xform export to 1e-6."""
    from pxr import Usd, UsdGeom, UsdSkel

    from usd.animation import read_animation, write_animation, write_skel_animation
    from usd.validate import usd_validation_errors

    xf_path, sk_path = str(tmp_path / "a.usda"), str(tmp_path / "a.skel.usda")
    write_animation(rec, xf_path)
    write_skel_animation(rec, sk_path)
    _, pos, quat = read_animation(xf_path)
    stage = Usd.Stage.Open(sk_path)
    assert usd_validation_errors(stage) == []
    cache = UsdSkel.Cache()
    root = UsdSkel.Root(stage.GetPrimAtPath("/World/Character"))
    cache.Populate(root, Usd.PrimDefaultPredicate)
    query = cache.GetSkelQuery(UsdSkel.Skeleton(stage.GetPrimAtPath("/World/Character/Skeleton")))
    anim = UsdSkel.Animation(stage.GetPrimAtPath("/World/Character/Skeleton/Anim"))
    times = [a.GetTimeSamples() for a in (anim.GetTranslationsAttr(), anim.GetRotationsAttr(), anim.GetScalesAttr())]
    assert times[0] == times[1] == times[2] == list(map(float, range(T)))  # Blender needs equal samples
    bind = np.array(query.GetSkeleton().GetBindTransformsAttr().Get())
    assert np.all(np.linalg.det(bind[:, :3, :3]) > 0)
    from usd.meshes import quat_to_mat

    worst_joint = worst_point = 0.0
    for f in (0, T // 2, T - 1):
        xf = UsdGeom.XformCache(f)
        world = np.array(query.ComputeJointWorldTransforms(xf))  # (B, 4, 4) row-vector matrices
        mine_pos = world[:, 3, :3]
        mine_rot = np.swapaxes(world[:, :3, :3], 1, 2)
        worst_joint = max(worst_joint, np.abs(mine_pos - pos[f]).max(), np.abs(mine_rot - quat_to_mat(quat[f])).max())
        prim = stage.GetPrimAtPath("/World/Character/Geom/lankle_geom_0")
        skinning = cache.GetSkinningQuery(prim)
        pts = np.array(UsdGeom.Mesh(prim).GetPointsAttr().Get(), dtype=np.float64)
        skinned = pxr.Vt.Vec3fArray(pts.astype(np.float32).tolist())
        assert skinning.ComputeSkinnedPoints(query.ComputeSkinningTransforms(f), skinned, f)
        b = rec.body_names.index("lankle")
        rigid = pts @ quat_to_mat(quat[f, b]).T + pos[f, b]
        worst_point = max(worst_point, np.abs(np.array(skinned) - rigid).max())
    assert worst_joint < 1e-6 and worst_point < 1e-6, (worst_joint, worst_point)


def test_bvh_joint_positions_match_in_bvhio(rec, tmp_path):
    """The BVH (Y-up cm) read by bvhio gives every body's world position to 1e-4 cm."""
    bvhio = pytest.importorskip("bvhio")
    from usd.bvh import write_recording_bvh

    path = str(tmp_path / "anim.bvh")
    write_recording_bvh(rec, path)
    root = bvhio.readAsHierarchy(path)
    layout = root.layout()
    names = [j.Name for j, _, _ in layout]
    assert sorted(names) == sorted(rec.body_names)
    idx = [rec.body_names.index(n) for n in names]
    worst = 0.0
    for f in range(0, T, 5):
        root.loadPose(f)
        theirs = np.array([[j.PositionWorld.x, j.PositionWorld.y, j.PositionWorld.z] for j, _, _ in layout])
        p = rec.body_pos[f][idx]
        mine = 100.0 * np.column_stack([p[:, 0], p[:, 2], -p[:, 1]])  # Z-up m -> Y-up cm
        worst = max(worst, float(np.abs(theirs - mine).max()))
    assert worst < 1e-4, worst


def test_recording_npz_round_trip(rec, tmp_path):
    """save/load keeps every array, name and shape exactly."""
    path = str(tmp_path / "r.npz")
    rec.save(path)
    back = Recording.load(path)
    assert back.body_names == rec.body_names and back.object_names == rec.object_names
    for key in ("body_pos", "body_quat", "object_pos", "object_quat", "body_parent"):
        assert np.array_equal(getattr(back, key), getattr(rec, key))
    assert [[s.kind for s in ss] for ss in back.body_shapes] == [[s.kind for s in ss] for ss in rec.body_shapes]
    assert np.array_equal(back.body_shapes[4][0].size, rec.body_shapes[4][0].size)
    assert back.static_shapes[0][0] == "platform_0" and np.array_equal(back.paths[0], rec.paths[0])


class _State:
    """Stand-in for the simulator's State: (nworld, nbody, 3/4) arrays with a .numpy() like wp.array."""

    class _A:
        def __init__(self, a):
            self.a = a

        def numpy(self):
            return self.a

    def __init__(self, xpos, xquat):
        self.xpos, self.xquat = self._A(xpos), self._A(xquat)


def test_usd_recorder_protocol_writes_all_files(rec, tmp_path):
    """UsdRecorder fed through begin_frame/log_state/end_frame/close writes USD, UsdSkel and BVH that read back."""
    from usd.animation import read_animation
    from usd.recorder import UsdRecorder

    path = str(tmp_path / "run.usd")
    r = UsdRecorder(
        path,
        skel=True,
        bvh=True,
        fps=rec.fps,
        body_names=rec.body_names,
        body_parent=rec.body_parent,
        body_shapes=rec.body_shapes,
        world=1,
    )
    for f in range(rec.num_frames):
        r.begin_frame(f / rec.fps)
        other = np.zeros_like(rec.body_pos[f])  # world 0 is someone else's: world=1 must be recorded
        r.log_state(None, _State(np.stack([other, rec.body_pos[f]]), np.stack([rec.body_quat[f], rec.body_quat[f]])))
        r.end_frame()
    r.close()
    assert os.path.exists(str(tmp_path / "run.skel.usd")) and os.path.exists(str(tmp_path / "run.bvh"))
    assert np.abs(read_animation(path)[1] - rec.body_pos).max() < 1e-6


def test_animation_command(rec, tmp_path):
    """`python -m usd.animation REC.npz --out x.usda --skel --bvh` writes three files and reports them."""
    import json
    import subprocess
    import sys

    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    npz = str(tmp_path / "r.npz")
    rec.save(npz)
    res = subprocess.run(
        [sys.executable, "-m", "usd.animation", npz, "--out", str(tmp_path / "x.usda"), "--skel", "--bvh"],
        cwd=root,
        env={**os.environ, "PYTHONPATH": root},
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout.splitlines()[-1])
    assert out["frames"] == rec.num_frames and all(os.path.exists(f) for f in out["files"]) and len(out["files"]) == 3


def test_recorder_from_spec_splits_character_and_objects(tmp_path):
    """For a model of the humanoid plus a free box, the character gets the humanoid's bodies, the box its pose."""
    from warp_boxloco.mjcf import load_spec
    from warp_boxloco.recording import RecordingRecorder

    xml = open(load_spec().path).read()
    box = '<body name="crate" pos="1 0.5 0.2"><freejoint/><geom type="box" size="0.2 0.2 0.2" mass="1"/></body>'
    path = tmp_path / "scene.xml"
    path.write_text(xml.replace("</worldbody>", box + "</worldbody>"))
    spec = load_spec(str(path))
    m = mujoco.MjModel.from_xml_path(str(path))
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    r = RecordingRecorder.from_spec(spec, 30.0)
    r.begin_frame(0.0)
    r.log_state(None, _State(d.xpos[None, 1:], d.xquat[None, 1:]))
    r.end_frame()
    rec = r.recording
    assert rec.body_names == load_spec().body_name[1:] and rec.object_names == ["crate"]
    assert np.allclose(rec.object_pos[0, 0], [1, 0.5, 0.2]) and rec.object_shapes[0].kind == "box"
    assert np.array_equal(rec.body_pos[0], d.xpos[1:21]) and rec.body_parent[0] == -1
