"""Scenes as UsdPhysics stages: write and read `warp_boxloco.scene.Scene`; `python -m usd.scene new|check`.

Layout (see the project's USD notes, USD.md section 1.2)::

    /World                       Xform, defaultPrim; boxloco:task, boxloco:bounds
      PhysicsScene               gravity -Z 9.81
      Ground                     Plane (axis Z) + CollisionAPI
      Platforms/<name>           Cube size 1, translate + orient + scale + CollisionAPI
      Obstacles/<name>           the same
      Objects/<name>             Xform translate + orient + RigidBodyAPI + MassAPI; boxloco:shape, boxloco:support,
                                 boxloco:goalPosition, boxloco:goalOrientation, boxloco:goalSupport
          collision              Cube (size 1, scale = extents) or Cylinder (axis Z) + CollisionAPI
      Character                  Xform translate + orient (heading); boxloco:qpos (optional)

Reading finds bodies by schema (RigidBodyAPI, CollisionAPI), not by path, so stages written by other
tools load too: colliders may be Cubes, Cylinders or box-shaped Meshes (or any Mesh with
physics:approximation = "boundingCube"), a body may be its own collider, mass may come from
physics:density, instanceable references are read through their instance proxies, transforms at their
first time sample, and kinematic or disabled rigid bodies count as static geometry. Y-up or non-metre /
non-kilogram stages are converted (or rejected with convert=False).
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from warp_boxloco.scene import (
    CharacterStart,
    Scene,
    SceneError,
    SceneObject,
    StaticBox,
    check_scene,
    infer_supports,
    quat_yaw,
)

NS = "boxloco:"
_Y_TO_Z = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])  # (x, y, z)_Yup -> (x, -z, y)_Zup


class UsdSceneError(SceneError):
    """A USD scene that cannot be read or is invalid; the message names the file and the prim."""


def _pxr():
    try:
        from pxr import Gf, Sdf, Usd, UsdGeom, UsdPhysics, Vt  # noqa: F401
    except ImportError as e:  # pragma: no cover - usd-core is a dependency
        raise ImportError("usd-core is needed for USD I/O: pip install usd-core") from e
    import pxr

    return pxr


def _quat_to_mat(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _mat_to_quat(r: np.ndarray) -> np.ndarray:
    """(w, x, y, z) with w >= 0 of a rotation matrix (Shepperd's method)."""
    t = np.trace(r)
    if t > 0:
        s = 2.0 * np.sqrt(1.0 + t)
        q = np.array([0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s])
    else:
        i = int(np.argmax(np.diag(r)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + r[i, i] - r[j, j] - r[k, k])
        q = np.zeros(4)
        q[0] = (r[k, j] - r[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (r[j, i] + r[i, j]) / s
        q[1 + k] = (r[k, i] + r[i, k]) / s
    return q if q[0] >= 0 else -q


# ----------------------------------------------------------------------------------------------------- writing
def _xform_ops(prim_xf, pos: np.ndarray, quat: np.ndarray, scale: np.ndarray | None = None) -> None:
    from pxr import Gf, UsdGeom

    prim_xf.AddTranslateOp(UsdGeom.XformOp.PrecisionDouble).Set(Gf.Vec3d(*map(float, pos)))
    prim_xf.AddOrientOp(UsdGeom.XformOp.PrecisionDouble).Set(Gf.Quatd(float(quat[0]), *map(float, quat[1:])))
    if scale is not None:
        prim_xf.AddScaleOp(UsdGeom.XformOp.PrecisionDouble).Set(Gf.Vec3d(*map(float, scale)))


def _set_extent(gprim) -> None:
    from pxr import Usd, UsdGeom

    gprim.CreateExtentAttr(UsdGeom.Boundable.ComputeExtentFromPlugins(gprim, Usd.TimeCode.Default()))


def write_scene(scene: Scene, path: str) -> None:
    """Write a scene as a UsdPhysics stage (Z up, metres, kilograms; `.usda` text or `.usd`/`.usdc` crate).

    Args:
        scene: the scene (checked first).
        path: output file; written to a temporary file and moved into place.
    """
    import os

    _pxr()
    from pxr import Gf, Sdf, Usd, UsdGeom, UsdPhysics, Vt

    check_scene(scene)
    ext = os.path.splitext(path)[1]
    tmp = f"{path}.tmp{ext}"
    stage = Usd.Stage.CreateNew(tmp)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, UsdGeom.LinearUnits.meters)
    UsdPhysics.SetStageKilogramsPerUnit(stage, UsdPhysics.MassUnits.kilograms)
    stage.SetTimeCodesPerSecond(30)
    stage.SetFramesPerSecond(30)
    stage.SetStartTimeCode(0)
    stage.SetEndTimeCode(0)
    world = UsdGeom.Xform.Define(stage, "/World")
    stage.SetDefaultPrim(world.GetPrim())
    Usd.ModelAPI(world.GetPrim()).SetKind("assembly")
    wp = world.GetPrim()
    wp.CreateAttribute(NS + "sceneName", Sdf.ValueTypeNames.String).Set(scene.name)
    wp.CreateAttribute(NS + "task", Sdf.ValueTypeNames.String).Set(scene.task)
    wp.CreateAttribute(NS + "bounds", Sdf.ValueTypeNames.Double2Array).Set(
        Vt.Vec2dArray([Gf.Vec2d(*map(float, b)) for b in scene.bounds])
    )
    phys = UsdPhysics.Scene.Define(stage, "/World/PhysicsScene")
    phys.CreateGravityDirectionAttr(Gf.Vec3f(0, 0, -1))
    phys.CreateGravityMagnitudeAttr(9.81)
    ground = UsdGeom.Plane.Define(stage, "/World/Ground")
    ground.CreateAxisAttr("Z")
    ext_xy = float(np.max(np.abs(scene.bounds))) * 2.0
    ground.CreateWidthAttr(ext_xy)
    ground.CreateLengthAttr(ext_xy)
    _set_extent(ground)
    UsdPhysics.CollisionAPI.Apply(ground.GetPrim())
    for group, role, boxes in (("Platforms", "platform", scene.platforms), ("Obstacles", "obstacle", scene.obstacles)):
        UsdGeom.Scope.Define(stage, f"/World/{group}")
        for b in boxes:
            cube = UsdGeom.Cube.Define(stage, f"/World/{group}/{b.name}")
            cube.CreateSizeAttr(1.0)
            _set_extent(cube)
            _xform_ops(cube, b.center, np.array([np.cos(b.yaw / 2), 0, 0, np.sin(b.yaw / 2)]), b.size)
            UsdPhysics.CollisionAPI.Apply(cube.GetPrim())
            cube.GetPrim().CreateAttribute(NS + "role", Sdf.ValueTypeNames.String).Set(role)
            cube.GetPrim().CreateAttribute(NS + "name", Sdf.ValueTypeNames.String).Set(b.name)
    UsdGeom.Scope.Define(stage, "/World/Objects")
    for o in scene.objects:
        body = UsdGeom.Xform.Define(stage, f"/World/Objects/{o.name}")
        _xform_ops(body, o.position, o.quat)
        prim = body.GetPrim()
        UsdPhysics.RigidBodyAPI.Apply(prim)
        UsdPhysics.MassAPI.Apply(prim).CreateMassAttr(o.mass)
        prim.CreateAttribute(NS + "name", Sdf.ValueTypeNames.String).Set(o.name)
        prim.CreateAttribute(NS + "shape", Sdf.ValueTypeNames.String).Set(o.shape)
        prim.CreateAttribute(NS + "mass", Sdf.ValueTypeNames.Double).Set(o.mass)  # physics:mass is float32
        prim.CreateAttribute(NS + "support", Sdf.ValueTypeNames.String).Set(o.support)
        if o.has_goal:
            prim.CreateAttribute(NS + "goalPosition", Sdf.ValueTypeNames.Double3).Set(
                Gf.Vec3d(*map(float, o.goal_position))
            )
            q = o.goal_quat
            prim.CreateAttribute(NS + "goalOrientation", Sdf.ValueTypeNames.Quatd).Set(
                Gf.Quatd(float(q[0]), *map(float, q[1:]))
            )
            prim.CreateAttribute(NS + "goalSupport", Sdf.ValueTypeNames.String).Set(o.goal_support)
        if o.shape == "box":
            col = UsdGeom.Cube.Define(stage, f"/World/Objects/{o.name}/collision")
            col.CreateSizeAttr(1.0)
            col.AddScaleOp(UsdGeom.XformOp.PrecisionDouble).Set(Gf.Vec3d(*map(float, o.size)))
        else:
            col = UsdGeom.Cylinder.Define(stage, f"/World/Objects/{o.name}/collision")
            col.CreateAxisAttr("Z")
            col.CreateRadiusAttr(0.5 * float(o.size[0]))
            col.CreateHeightAttr(float(o.size[2]))
        _set_extent(col)
        UsdPhysics.CollisionAPI.Apply(col.GetPrim())
    ch = UsdGeom.Xform.Define(stage, "/World/Character")
    c = scene.character
    _xform_ops(ch, c.position, np.array([np.cos(c.heading / 2), 0, 0, np.sin(c.heading / 2)]))
    ch.GetPrim().CreateAttribute(NS + "role", Sdf.ValueTypeNames.String).Set("character")
    ch.GetPrim().CreateAttribute(NS + "heading", Sdf.ValueTypeNames.Double).Set(c.heading)
    if c.qpos is not None:
        ch.GetPrim().CreateAttribute(NS + "qpos", Sdf.ValueTypeNames.DoubleArray).Set(Vt.DoubleArray(c.qpos.tolist()))
    stage.GetRootLayer().Save()
    del stage
    os.replace(tmp, path)


# ----------------------------------------------------------------------------------------------------- reading
class _Frame:
    """Converts stage coordinates (up axis, metres per unit) to the project's Z-up metres."""

    def __init__(self, up: str, mpu: float, time=None):
        self.time = time
        """The time code read: the first time sample of animated attributes, else their default value."""
        self.rot = _Y_TO_Z if up == "Y" else np.eye(3)
        self.scale = mpu
        self.identity = up == "Z" and mpu == 1.0

    def matrix(self, m: np.ndarray) -> np.ndarray:
        """(4, 4) column-convention world matrix in stage units -> project frame (local axes re-expressed)."""
        a = np.eye(4)
        a[:3, :3] = self.scale * self.rot
        b = np.eye(4)
        b[:3, :3] = self.rot.T
        return a @ m @ b

    def point(self, p: np.ndarray) -> np.ndarray:
        return self.scale * (self.rot @ p)

    def quat(self, q: np.ndarray) -> np.ndarray:
        return _mat_to_quat(self.rot @ _quat_to_mat(q) @ self.rot.T)


def _world(cache, prim) -> np.ndarray:
    return np.array(cache.GetLocalToWorldTransform(prim), dtype=np.float64).T  # Gf is row-vector


def _canonical_ops(prim, time) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(translate, quat, scale) if the prim's ops are exactly translate [orient] [scale] (exact reading)."""
    from pxr import UsdGeom

    ops = UsdGeom.Xformable(prim).GetOrderedXformOps()
    kinds = [op.GetOpType() for op in ops]
    T = UsdGeom.XformOp
    allowed = (
        [T.TypeTranslate],
        [T.TypeTranslate, T.TypeOrient],
        [T.TypeTranslate, T.TypeOrient, T.TypeScale],
        [T.TypeScale],
        [],
    )
    if kinds not in allowed or any(op.GetOpName().count(":") > 1 for op in ops):
        return None
    pos, quat, scale = np.zeros(3), np.array([1.0, 0, 0, 0]), np.ones(3)
    for op in ops:
        v = op.Get(time)
        if op.GetOpType() == T.TypeTranslate:
            pos = np.array(v, dtype=np.float64)
        elif op.GetOpType() == T.TypeOrient:
            quat = np.array([v.GetReal(), *v.GetImaginary()], dtype=np.float64)
        else:
            scale = np.array(v, dtype=np.float64)
    return pos, quat, scale


def _pose(cache, prim, frame: _Frame) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World position (3,), quaternion (4,) and axis scales (3,) of a prim in the project frame."""
    parent = prim.GetParent()
    if frame.identity and np.allclose(_world(cache, parent), np.eye(4), atol=0, rtol=0):
        ops = _canonical_ops(prim, frame.time)
        if ops is not None:
            return ops
    m = frame.matrix(_world(cache, prim))
    lin = m[:3, :3]
    scale = np.linalg.norm(lin, axis=0)
    if np.any(scale <= 0):
        return m[:3, 3].copy(), np.array([1.0, 0, 0, 0]), scale
    rot = lin / scale
    if np.linalg.det(rot) < 0:
        raise UsdSceneError(f"{prim.GetStage().GetRootLayer().identifier}: {prim.GetPath()} has a mirroring transform")
    return m[:3, 3].copy(), _mat_to_quat(rot), scale


def _attr(prim, name: str, default=None):
    a = prim.GetAttribute(NS + name)
    return a.Get() if a and a.HasAuthoredValue() else default


def _value(attr, frame: _Frame, default=None):
    """An attribute's value at the frame's time (its fallback if unauthored), or `default` without one."""
    v = attr.Get(frame.time) if attr else None
    return default if v is None else v


def _name(prim) -> str:
    return str(_attr(prim, "name", prim.GetName()))


def read_scene(path: str, convert: bool = True, goals: str | None = None) -> Scene:
    """Read a UsdPhysics stage into a Scene (and check it).

    Args:
        path: .usda/.usd/.usdc file.
        convert: convert Y-up, non-metre and non-kilogram stages; with False such stages are rejected.
        goals: a second stage holding the goal arrangement (`read_goals`), e.g. the scene after an artist
            moved the boxes where they belong; its goals replace the ones authored in `path`.

    Returns:
        The scene, in Z-up metres and kilograms.

    Raises:
        UsdSceneError: naming the file and prim (unreadable file, unsupported units, missing mass,
            zero-size collider, goal inside an obstacle, ...).
    """
    scene, bounds_authored = _read_stage(path, convert)
    return scene if goals is None else read_goals(scene, goals, convert, grow_bounds=not bounds_authored)


def _read_stage(path: str, convert: bool, objects_only: bool = False) -> tuple[Scene, bool]:
    """The scene of one stage and whether its bounds were authored; `objects_only`: a goal stage (no
    character needed, no checks)."""
    _pxr()
    from pxr import Usd, UsdGeom, UsdPhysics

    from usd.stage_file import open_stage

    stage = open_stage(path, UsdSceneError)
    root = stage.GetRootLayer()
    up = str(UsdGeom.GetStageUpAxis(stage))  # unauthored: USD's fallback "Y"
    mpu = float(UsdGeom.GetStageMetersPerUnit(stage))  # unauthored: 0.01 (centimetres)
    kpu = float(UsdPhysics.GetStageKilogramsPerUnit(stage))
    problems = []
    if up != "Z":
        problems.append(f"upAxis is {up!r} (expected 'Z')")
    if mpu != 1.0:
        problems.append(f"metersPerUnit is {mpu:g} (expected 1, metres)")
    if kpu != 1.0:
        problems.append(f"kilogramsPerUnit is {kpu:g} (expected 1, kilograms)")
    if problems and not convert:
        raise UsdSceneError(f"{path}: " + "; ".join(problems) + " (pass convert=True to convert)")
    # transforms exported with time samples only (a DCC animation) have no default value: read the first sample
    frame = _Frame(up, mpu, Usd.TimeCode.EarliestTime())
    cache = UsdGeom.XformCache(frame.time)
    world = stage.GetDefaultPrim() or stage.GetPseudoRoot()
    objects, platforms, obstacles, character = [], [], [], None
    # instanceable references (one crate asset placed many times) hold their prims behind instance proxies
    for prim in Usd.PrimRange(world, Usd.TraverseInstanceProxies(Usd.PrimDefaultPredicate)):
        where = f"{path}: {prim.GetPath()}"
        if _dynamic_body(prim, frame):
            objects.append(_read_object(cache, prim, frame, kpu, where))
        elif _is_collider(prim, frame) and not _in_body(prim, frame):
            if prim.IsA(UsdGeom.Plane):
                continue
            shape, pos, quat, size = _collider(cache, prim, frame, where)
            if shape != "box":
                raise UsdSceneError(f"{where}: static colliders must be boxes (Cube or box Mesh), got {shape}")
            role = _attr(prim, "role") or ("platform" if "platform" in str(prim.GetPath()).lower() else "obstacle")
            box = StaticBox(_name(prim), pos, size, quat_yaw(quat))
            if abs(quat[1]) > 1e-9 or abs(quat[2]) > 1e-9:
                raise UsdSceneError(f"{where}: static colliders may only be rotated about the up axis")
            (platforms if role == "platform" else obstacles).append(box)
        elif _attr(prim, "role") == "character":
            pos, quat, _ = _pose(cache, prim, frame)
            qpos = _attr(prim, "qpos")
            heading = _attr(prim, "heading")
            character = CharacterStart(
                pos, quat_yaw(quat) if heading is None else float(heading), None if qpos is None else np.array(qpos)
            )
    if character is None and not objects_only:
        raise UsdSceneError(f"{path}: no character start (an Xform with boxloco:role = 'character')")
    wp = stage.GetDefaultPrim()
    bounds = _attr(wp, "bounds") if wp else None
    authored = bounds is not None and frame.identity
    if authored:
        bounds = np.array([list(b) for b in bounds], dtype=np.float64)
    else:  # bounds are authored in Z-up metres only; otherwise take the contents plus a 2 m margin
        pts = [o.position[:2] for o in objects] + [o.goal_position[:2] for o in objects if o.has_goal]
        pts += [b.center[:2] for b in platforms + obstacles] + ([character.position[:2]] if character else [])
        bounds = _grown(None, pts) if pts else np.zeros((2, 2))
    scene = Scene(
        str(_attr(wp, "sceneName", root.identifier)) if wp else path,
        objects,
        platforms,
        obstacles,
        character,
        bounds,
        str(_attr(wp, "task", "rearrange")) if wp else "rearrange",
    )
    if objects_only:
        return scene, authored
    try:
        infer_supports(scene)  # where boxloco:support / goalSupport are not authored
        check_scene(scene)
    except SceneError as e:
        raise UsdSceneError(f"{path}: {e}") from None
    return scene, authored


def _grown(bounds: np.ndarray | None, points: list[np.ndarray], margin: float = 2.0) -> np.ndarray:
    """(2, 2) xy bounds holding `bounds` and every point with `margin` [m] around it."""
    pts = np.array(points)
    lo, hi = pts.min(0) - margin, pts.max(0) + margin
    if bounds is not None:
        lo, hi = np.minimum(lo, bounds[0]), np.maximum(hi, bounds[1])
    return np.array([lo, hi])


def read_goals(scene: Scene, path: str, convert: bool = True, grow_bounds: bool = False) -> Scene:
    """Set the goals of `scene` from a stage of the goal arrangement, in place, and check the result.

    The goal stage holds the same movable objects (matched by name: `boxloco:name` or the prim name) at the
    poses where they should end up; platforms, obstacles and the character in it are ignored. Objects
    it does not hold keep their goals from the scene stage. Supports are inferred from the goal geometry.
    `grow_bounds`: widen the scene's planning bounds to the goals (plus 2 m) where they were not authored.

    Raises:
        UsdSceneError: naming the goal file: an object unknown to the scene, a different shape or size, or
            a goal arrangement that fails the scene's checks (floating, inside an obstacle, ...).
    """
    goal, _ = _read_stage(path, convert, objects_only=True)
    if not goal.objects:
        raise UsdSceneError(f"{path}: the goal stage holds no rigid bodies")
    names = {o.name for o in scene.objects}
    for g in goal.objects:
        if g.name not in names:
            raise UsdSceneError(f"{path}: object {g.name!r} of the goal stage is not in the scene ({sorted(names)})")
        o = scene.object(g.name)
        if g.shape != o.shape or np.abs(g.size - o.size).max() > 1e-3:
            raise UsdSceneError(f"{path}: object {g.name!r} is a {g.shape} of {np.round(g.size, 3).tolist()} m here "
                                f"but a {o.shape} of {np.round(o.size, 3).tolist()} m in the scene")
        o.goal_position, o.goal_quat, o.goal_support = g.position.copy(), g.quat.copy(), None
    if grow_bounds:
        scene.bounds = _grown(scene.bounds, [g.position[:2] for g in goal.objects])
    try:
        infer_supports(scene)
        check_scene(scene)
    except SceneError as e:
        raise UsdSceneError(f"{path}: goal arrangement: {e}") from None
    return scene


def _dynamic_body(prim, frame: _Frame) -> bool:
    """A rigid body that moves: RigidBodyAPI, enabled, not kinematic (those are static geometry here)."""
    from pxr import UsdPhysics

    if not prim.HasAPI(UsdPhysics.RigidBodyAPI):
        return False
    api = UsdPhysics.RigidBodyAPI(prim)
    return bool(_value(api.GetRigidBodyEnabledAttr(), frame, True)) and not bool(
        _value(api.GetKinematicEnabledAttr(), frame, False)
    )


def _is_collider(prim, frame: _Frame) -> bool:
    from pxr import UsdPhysics

    return prim.HasAPI(UsdPhysics.CollisionAPI) and bool(
        _value(UsdPhysics.CollisionAPI(prim).GetCollisionEnabledAttr(), frame, True)
    )


def _in_body(prim, frame: _Frame) -> bool:
    p = prim.GetParent()
    while p and not p.IsPseudoRoot():
        if _dynamic_body(p, frame):
            return True
        p = p.GetParent()
    return False


def _box_like(points: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> bool:
    """Whether mesh points are a box: every point on a face of their bounding box and all 8 corners present."""
    tol = 1e-5 * max(float(np.max(hi - lo)), 1e-12)
    on_face = np.minimum(np.abs(points - lo), np.abs(points - hi)).min(axis=1) <= tol
    corners = np.array([[(lo, hi)[(k >> a) & 1][a] for a in range(3)] for k in range(8)])
    found = (np.abs(points[None, :, :] - corners[:, None, :]).max(axis=2) <= tol).any(axis=1)
    return bool(on_face.all() and found.all())


def _collider(cache, prim, frame: _Frame, where: str) -> tuple[str, np.ndarray, np.ndarray, np.ndarray]:
    """(shape, centre (3,), quat (4,), full extents (3,)) of a collider prim in the project frame.

    Cube and Cylinder prims are exact. A Mesh counts as a box when its points are the corners (and face
    points) of their own bounding box, as a cube exported from Blender or Houdini is, or when it asks for
    `physics:approximation = "boundingCube"`; other meshes are an error naming the prim.
    """
    from pxr import UsdGeom, UsdPhysics

    pos, quat, scale = _pose(cache, prim, frame)
    offset = np.zeros(3)  # the shape's centre in the prim's own (scaled, project-axis) frame
    if prim.IsA(UsdGeom.Cube):
        shape, size = "box", scale * float(_value(UsdGeom.Cube(prim).GetSizeAttr(), frame, 2.0))
    elif prim.IsA(UsdGeom.Cylinder):
        cyl = UsdGeom.Cylinder(prim)
        axis = str(_value(cyl.GetAxisAttr(), frame, "Z"))
        up = "Y" if frame.rot is _Y_TO_Z else "Z"
        if axis != up:
            raise UsdSceneError(f"{where}: cylinder axis {axis} is not the up axis {up}")
        r, h = float(_value(cyl.GetRadiusAttr(), frame, 1.0)), float(_value(cyl.GetHeightAttr(), frame, 2.0))
        shape, size = "cylinder", np.array([2 * r, 2 * r, h]) * scale  # scale: project-frame axis scales
    elif prim.IsA(UsdGeom.Mesh):
        pts = _value(UsdGeom.Mesh(prim).GetPointsAttr(), frame)
        if pts is None or len(pts) < 8:
            raise UsdSceneError(f"{where}: mesh collider has {0 if pts is None else len(pts)} points (a box has 8)")
        pts = np.array(pts, dtype=np.float64) @ frame.rot.T  # local points, axes as in the project frame
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        approx = ""
        if prim.HasAPI(UsdPhysics.MeshCollisionAPI):
            approx = str(_value(UsdPhysics.MeshCollisionAPI(prim).GetApproximationAttr(), frame, ""))
        if approx != "boundingCube" and not _box_like(pts, lo, hi):
            raise UsdSceneError(
                f"{where}: mesh collider is not a box (use a Cube or Cylinder, or set "
                f'physics:approximation = "boundingCube" with UsdPhysics.MeshCollisionAPI)'
            )
        shape, size, offset = "box", scale * (hi - lo), scale * (lo + hi) / 2
    else:
        raise UsdSceneError(f"{where}: unsupported collider {prim.GetTypeName()} (use Cube, Cylinder or a box Mesh)")
    return shape, pos + _quat_to_mat(quat) @ offset, quat, size


def _read_object(cache, prim, frame: _Frame, kpu: float, where: str) -> SceneObject:
    pos, quat, _ = _pose(cache, prim, frame)
    from pxr import Usd

    kids = prim.GetFilteredChildren(Usd.TraverseInstanceProxies(Usd.PrimDefaultPredicate))  # instances too
    cols = [c for c in kids if _is_collider(c, frame)]
    if not cols and _is_collider(prim, frame):
        cols = [prim]  # body and collider on one prim (Omniverse, Isaac)
    if len(cols) != 1:
        raise UsdSceneError(f"{where}: a movable object needs exactly one collider (child or itself), found "
                            f"{len(cols)}")
    shape, cpos, cquat, size = _collider(cache, cols[0], frame, where)
    if np.linalg.norm(cpos - pos) > 1e-6 * max(1.0, float(np.max(size))) or abs(
        abs(float(np.dot(cquat, quat))) - 1.0
    ) > 1e-9:
        raise UsdSceneError(f"{where}: the collider must be centred and aligned with its body")
    mass = _mass(prim, cols[0], shape, size, frame, kpu, where)
    gpos, gquat = _attr(prim, "goalPosition"), _attr(prim, "goalOrientation")
    goal_pos = goal_quat = None
    if gpos is not None:
        goal_pos = np.array(gpos, dtype=np.float64)
        goal_quat = np.array([1.0, 0, 0, 0]) if gquat is None else np.array([gquat.GetReal(), *gquat.GetImaginary()])
        if not frame.identity:
            goal_pos, goal_quat = frame.point(goal_pos), frame.quat(goal_quat)
    return SceneObject(
        _name(prim),
        str(_attr(prim, "shape", shape)),
        size,
        mass,
        pos,
        quat,
        _attr(prim, "support"),
        goal_pos,
        goal_quat,
        _attr(prim, "goalSupport"),
    )


def _mass(body, col, shape: str, size: np.ndarray, frame: _Frame, kpu: float, where: str) -> float:
    """[kg] from physics:mass on the body, else physics:density (body, then collider) times the volume.

    UsdPhysics units: mass in kilogramsPerUnit, density in kilogramsPerUnit per stage unit cubed.
    """
    from pxr import UsdPhysics

    if body.HasAPI(UsdPhysics.MassAPI):
        attr = UsdPhysics.MassAPI(body).GetMassAttr()
        if attr.HasAuthoredValue() and float(_value(attr, frame, 0.0)) > 0:
            mass = float(_value(attr, frame))
            exact = _attr(body, "mass")  # double copy of the float32 physics:mass, for exact round trips
            if exact is not None and np.float32(exact) == np.float32(mass):
                mass = float(exact)
            return mass * kpu
    for p in (body, col):
        if p.HasAPI(UsdPhysics.MassAPI):
            attr = UsdPhysics.MassAPI(p).GetDensityAttr()
            if attr.HasAuthoredValue() and float(_value(attr, frame, 0.0)) > 0:
                density = float(_value(attr, frame)) * kpu / frame.scale**3  # kg/m^3
                volume = float(np.prod(size)) * (np.pi / 4 if shape == "cylinder" else 1.0)
                return density * volume
    raise UsdSceneError(
        f"{where}: rigid body has no mass (apply UsdPhysics.MassAPI and author physics:mass or physics:density)"
    )


# ----------------------------------------------------------------------------------------------------- command
def main(argv: list[str] | None = None) -> int:
    """`python -m usd.scene new --out PATH [--kind K]` | `check PATH` | `show PATH`."""
    from usd.examples import KINDS, example_scene

    ap = argparse.ArgumentParser(prog="python -m usd.scene", description="example scenes and scene checks")
    sub = ap.add_subparsers(dest="cmd", required=True)
    new = sub.add_parser("new", help="write an example scene")
    new.add_argument("--out", required=True, help="output .usda / .usd")
    new.add_argument("--kind", default="rearrange", choices=KINDS)
    chk = sub.add_parser("check", help="validate a scene (UsdValidation + project checks); prints JSON")
    chk.add_argument("path")
    show = sub.add_parser("show", help="print a scene as JSON")
    show.add_argument("path")
    args = ap.parse_args(argv)
    if args.cmd == "new":
        write_scene(example_scene(args.kind), args.out)
        print(json.dumps({"written": args.out, "kind": args.kind}))
        return 0
    if args.cmd == "check":
        from usd.validate import check_scene_file

        try:
            problems = check_scene_file(args.path)
        except SceneError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        print(json.dumps({"path": args.path, "valid": not problems, "problems": problems}))
        return 0 if not problems else 1
    try:
        scene = read_scene(args.path)
    except SceneError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(
        json.dumps(
            {
                "name": scene.name,
                "task": scene.task,
                "objects": [
                    {
                        "name": o.name,
                        "shape": o.shape,
                        "size": o.size.tolist(),
                        "mass": o.mass,
                        "position": o.position.tolist(),
                        "support": o.support,
                        "goal_position": None if o.goal_position is None else o.goal_position.tolist(),
                        "goal_support": o.goal_support,
                    }
                    for o in scene.objects
                ],
                "platforms": [b.name for b in scene.platforms],
                "obstacles": [b.name for b in scene.obstacles],
            }
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
