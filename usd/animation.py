"""Animation export of a `Recording`: per-body Xform time samples (canonical), UsdSkel (optional), BVH.

    python -m usd.animation REC.npz --out anim.usd [--skel] [--bvh]

Xform file layout (no physics schemas, so DCCs play it instead of simulating it)::

    /World                     defaultPrim; upAxis Z, metersPerUnit 1, fps, start 0, end T-1
      Ground                   Mesh
      Scene/<name>             static Meshes (platforms, obstacles), world points
      Character/<body>         Xform: translate (double3) + orient (quatf) sampled at frames 0..T-1
          geom_<k>             Mesh in body coordinates
      Objects/<name>           the same, one Mesh
      Plan/path_<k>            BasisCurves (linear): planned root paths

The UsdSkel variant (`*.skel.usd`) has a SkelRoot with a Skeleton (bind pose = frame 0), a
SkelAnimation of local joint transforms, and one rigidly bound Mesh per shape.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

from usd.meshes import quat_to_mat, shape_mesh
from warp_boxloco.recording import Recording, Shape

GROUND_HALF = 10.0  # [m] ground quad half size


def _metadata(stage, fps: float, n_frames: int) -> None:
    from pxr import UsdGeom

    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, UsdGeom.LinearUnits.meters)
    stage.SetTimeCodesPerSecond(fps)
    stage.SetFramesPerSecond(fps)
    stage.SetStartTimeCode(0)
    stage.SetEndTimeCode(max(n_frames - 1, 1))  # start == end reads as "no animation" in usdview


def _mesh(stage, path: str, shape: Shape, world_pose: tuple[np.ndarray, np.ndarray] | None = None):
    from pxr import Gf, UsdGeom, Vt

    pts, counts, idx = shape_mesh(shape)
    if world_pose is not None:
        pts = pts @ quat_to_mat(world_pose[1]).T + world_pose[0]
    mesh = UsdGeom.Mesh.Define(stage, path)
    mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(pts.astype(np.float32)))
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray(counts.tolist()))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray(idx.tolist()))
    mesh.CreateSubdivisionSchemeAttr("none")
    mesh.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(*pts.min(0).tolist()), Gf.Vec3f(*pts.max(0).tolist())]))
    mesh.CreateDisplayColorAttr(Vt.Vec3fArray([Gf.Vec3f(*map(float, shape.rgba[:3]))]))
    return mesh


def _world_setup(stage, rec: Recording, root: str = "/World"):
    from pxr import Gf, Usd, UsdGeom, Vt

    world = UsdGeom.Xform.Define(stage, root)
    stage.SetDefaultPrim(world.GetPrim())
    Usd.ModelAPI(world.GetPrim()).SetKind("assembly")
    g = GROUND_HALF
    _mesh(stage, f"{root}/Ground", Shape("box", [g, g, 0.005], [0, 0, -0.005], rgba=[0.75, 0.75, 0.72, 1]))
    if rec.static_shapes:
        UsdGeom.Scope.Define(stage, f"{root}/Scene")
        for name, s in rec.static_shapes:
            local = Shape(s.kind, s.size, rgba=s.rgba)
            _mesh(stage, f"{root}/Scene/{name}", local, (s.pos, s.quat))
    if rec.paths:
        UsdGeom.Scope.Define(stage, f"{root}/Plan")
        for k, p in enumerate(rec.paths):
            curve = UsdGeom.BasisCurves.Define(stage, f"{root}/Plan/path_{k}")
            curve.CreateTypeAttr("linear")
            curve.CreateCurveVertexCountsAttr(Vt.IntArray([len(p)]))
            curve.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(np.asarray(p, np.float32)))
            curve.CreateWidthsAttr(Vt.FloatArray([0.03]))
            curve.SetWidthsInterpolation(UsdGeom.Tokens.constant)
            curve.CreateDisplayColorAttr(Vt.Vec3fArray([Gf.Vec3f(0.1, 0.7, 0.2)]))
    return world


def _animated_xforms(stage, parent: str, names: list[str], pos: np.ndarray, quat: np.ndarray, shapes) -> None:
    """Xforms with translate/orient samples at frames 0..T-1 and static child meshes."""
    from pxr import Gf, Sdf, UsdGeom

    UsdGeom.Xform.Define(stage, parent)
    ops = []
    for i, name in enumerate(names):
        x = UsdGeom.Xform.Define(stage, f"{parent}/{name}")
        ops.append((x.AddTranslateOp(UsdGeom.XformOp.PrecisionDouble), x.AddOrientOp(UsdGeom.XformOp.PrecisionFloat)))
        for k, s in enumerate(shapes[i]):
            _mesh(stage, f"{parent}/{name}/geom_{k}", s)
    with Sdf.ChangeBlock():
        for f in range(pos.shape[0]):
            for i in range(len(names)):
                p, q = pos[f, i], quat[f, i]
                ops[i][0].Set(Gf.Vec3d(float(p[0]), float(p[1]), float(p[2])), f)
                ops[i][1].Set(Gf.Quatf(float(q[0]), float(q[1]), float(q[2]), float(q[3])), f)


def _save(stage, path: str) -> None:
    """Export to a temporary file and move it into place (no half-written outputs)."""
    ext = os.path.splitext(path)[1]
    tmp = f"{path}.tmp{ext}"
    stage.GetRootLayer().Export(tmp)
    os.replace(tmp, path)


def write_animation(rec: Recording, path: str) -> None:
    """Write the Xform time-sample animation (`.usd`/`.usdc` crate for recordings, `.usda` for fixtures).

    Args:
        rec: the recording.
        path: output file.
    """
    from pxr import Usd

    stage = Usd.Stage.CreateInMemory()
    _metadata(stage, rec.fps, rec.num_frames)
    _world_setup(stage, rec)
    _animated_xforms(stage, "/World/Character", rec.body_names, rec.body_pos, rec.body_quat, rec.body_shapes)
    if rec.object_names:
        _animated_xforms(
            stage, "/World/Objects", rec.object_names, rec.object_pos, rec.object_quat, [[s] for s in rec.object_shapes]
        )
    _save(stage, path)


def joint_paths(names: list[str], parent: np.ndarray) -> list[str]:
    """UsdSkel joint tokens ("pelvis", "pelvis/lhip", ...) from body names and parents."""
    out: list[str] = []
    for i, n in enumerate(names):
        out.append(n if parent[i] < 0 else f"{out[parent[i]]}/{n}")
    return out


def _matrix(pos: np.ndarray, quat: np.ndarray) -> np.ndarray:
    """(..., 4, 4) row-vector (Gf) matrices of poses."""
    m = np.zeros((*pos.shape[:-1], 4, 4))
    m[..., :3, :3] = np.swapaxes(quat_to_mat(quat), -1, -2)  # Gf rows are the rotated axes
    m[..., 3, :3] = pos
    m[..., 3, 3] = 1.0
    return m


def local_transforms(rec: Recording) -> tuple[np.ndarray, np.ndarray]:
    """Parent-relative body poses (T, B, 3), (T, B, 4); the root's is its world pose."""
    from warp_boxloco.motion import quat as Q

    pos = rec.body_pos.copy()
    quat = rec.body_quat.copy()
    for i, p in enumerate(rec.body_parent):
        if p < 0:
            continue
        qp = rec.body_quat[:, p]
        pos[:, i] = Q.rotate(Q.conj(qp), rec.body_pos[:, i] - rec.body_pos[:, p])
        quat[:, i] = Q.mul(Q.conj(qp), rec.body_quat[:, i])
    return pos, Q.canonical(quat)


def write_skel_animation(rec: Recording, path: str) -> None:
    """Write the UsdSkel variant: Skeleton + SkelAnimation + rigidly bound meshes (bind pose = frame 0).

    Args:
        rec: the recording.
        path: output file.
    """
    from pxr import Gf, Sdf, Usd, UsdGeom, UsdSkel, Vt

    stage = Usd.Stage.CreateInMemory()
    _metadata(stage, rec.fps, rec.num_frames)
    _world_setup(stage, rec)
    root = UsdSkel.Root.Define(stage, "/World/Character")
    joints = joint_paths(rec.body_names, rec.body_parent)
    skel = UsdSkel.Skeleton.Define(stage, "/World/Character/Skeleton")
    skel.CreateJointsAttr(Vt.TokenArray(joints))
    skel.CreateJointNamesAttr(Vt.TokenArray(rec.body_names))
    bind = _matrix(rec.body_pos[0], rec.body_quat[0])  # (B, 4, 4)
    lp, lq = local_transforms(rec)
    rest = _matrix(lp[0], lq[0])
    skel.CreateBindTransformsAttr(Vt.Matrix4dArray([Gf.Matrix4d(*m.ravel().tolist()) for m in bind]))
    skel.CreateRestTransformsAttr(Vt.Matrix4dArray([Gf.Matrix4d(*m.ravel().tolist()) for m in rest]))
    anim = UsdSkel.Animation.Define(stage, "/World/Character/Skeleton/Anim")
    anim.CreateJointsAttr(Vt.TokenArray(joints))
    UsdSkel.BindingAPI.Apply(skel.GetPrim()).CreateAnimationSourceRel().SetTargets([anim.GetPath()])
    UsdSkel.BindingAPI.Apply(root.GetPrim()).CreateSkeletonRel().SetTargets([skel.GetPath()])
    tr, ro, sc = anim.CreateTranslationsAttr(), anim.CreateRotationsAttr(), anim.CreateScalesAttr()
    ones = Vt.Vec3hArray([Gf.Vec3h(1, 1, 1)] * len(joints))
    xyzw = np.concatenate([lq[..., 1:], lq[..., :1]], axis=-1).astype(np.float32)  # FromNumpy takes x, y, z, w
    with Sdf.ChangeBlock():
        for f in range(rec.num_frames):
            tr.Set(Vt.Vec3fArray.FromNumpy(lp[f].astype(np.float32)), f)
            ro.Set(Vt.QuatfArray.FromNumpy(xyzw[f]), f)
            sc.Set(ones, f)
    UsdGeom.Scope.Define(stage, "/World/Character/Geom")
    for i, name in enumerate(rec.body_names):
        for k, s in enumerate(rec.body_shapes[i]):
            mesh = _mesh(stage, f"/World/Character/Geom/{name}_geom_{k}", s)
            b = UsdSkel.BindingAPI.Apply(mesh.GetPrim())
            b.CreateSkeletonRel().SetTargets([skel.GetPath()])
            b.CreateJointIndicesPrimvar(constant=True, elementSize=1).Set(Vt.IntArray([i]))
            b.CreateJointWeightsPrimvar(constant=True, elementSize=1).Set(Vt.FloatArray([1.0]))
            b.CreateGeomBindTransformAttr(Gf.Matrix4d(*bind[i].ravel().tolist()))
    if rec.object_names:
        _animated_xforms(
            stage, "/World/Objects", rec.object_names, rec.object_pos, rec.object_quat, [[s] for s in rec.object_shapes]
        )
    _save(stage, path)


def read_animation(path: str, prefix: str = "/World/Character") -> tuple[list[str], np.ndarray, np.ndarray]:
    """Read back world poses of the animated Xforms under `prefix` (Xform files).

    Returns:
        names (B,), positions (T, B, 3), quaternions (T, B, 4) (w, x, y, z), at frames start..end.
    """
    from pxr import UsdGeom

    from usd.stage_file import open_stage

    stage = open_stage(path)
    start, end = int(stage.GetStartTimeCode()), int(stage.GetEndTimeCode())
    prims = [p for p in stage.GetPrimAtPath(prefix).GetChildren() if p.IsA(UsdGeom.Xform)]
    names = [p.GetName() for p in prims]
    pos = np.zeros((end - start + 1, len(prims), 3))
    quat = np.zeros((end - start + 1, len(prims), 4))
    for f in range(start, end + 1):
        cache = UsdGeom.XformCache(f)
        for i, p in enumerate(prims):
            m = np.array(cache.GetLocalToWorldTransform(p)).T  # column convention
            pos[f - start, i] = m[:3, 3]
            from usd.scene import _mat_to_quat

            quat[f - start, i] = _mat_to_quat(m[:3, :3])
    return names, pos, quat


def write_animation_files(rec: Recording, path: str, skel: bool = False, bvh: bool = False) -> list[str]:
    """`write_animation` to `path`, plus `<stem>.skel<ext>` (UsdSkel) and `<stem>.bvh` (Y-up cm) if asked.

    Returns:
        The files written, `path` first.
    """
    stem, ext = os.path.splitext(path)
    write_animation(rec, path)
    files = [path]
    if skel:
        write_skel_animation(rec, f"{stem}.skel{ext}")
        files.append(f"{stem}.skel{ext}")
    if bvh:
        from usd.bvh import write_recording_bvh

        write_recording_bvh(rec, f"{stem}.bvh")
        files.append(f"{stem}.bvh")
    return files


def main(argv: list[str] | None = None) -> int:
    """`python -m usd.animation REC.npz --out anim.usd [--skel] [--bvh]`; prints JSON on the last line."""
    from warp_boxloco.recording import Recording

    ap = argparse.ArgumentParser(prog="python -m usd.animation", description="export a recording (.npz) to USD/BVH")
    ap.add_argument("recording", help=".npz written by Recording.save")
    ap.add_argument("--out", required=True, help="anim.usd (crate) or anim.usda (text)")
    ap.add_argument("--skel", action="store_true", help="also write <stem>.skel.usd (UsdSkel)")
    ap.add_argument("--bvh", action="store_true", help="also write <stem>.bvh (Y-up cm)")
    args = ap.parse_args(argv)
    try:
        rec = Recording.load(args.recording)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    files = write_animation_files(rec, args.out, skel=args.skel, bvh=args.bvh)
    print(json.dumps({"frames": rec.num_frames, "fps": rec.fps, "files": files}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
