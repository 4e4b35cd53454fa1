"""Stages written the way other tools write them: instanced assets, Mesh colliders, bodies that are their own
collider, density instead of mass, time-sampled transforms, kinematic bodies. Sizes and centres are checked
against USD's own bounding-box computation."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pxr")

from usd.scene import UsdSceneError, read_scene  # noqa: E402

# a unit cube as Blender's USD export writes it: 8 points at +-1, 6 quads
CUBE_POINTS = [(x, y, z) for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]
CUBE_FACES = [0, 1, 3, 2, 4, 6, 7, 5, 0, 4, 5, 1, 2, 3, 7, 6, 0, 2, 6, 4, 1, 5, 7, 3]


def _stage(path):
    from pxr import Sdf, Usd, UsdGeom, UsdPhysics

    stage = Usd.Stage.CreateNew(path)
    UsdGeom.SetStageUpAxis(stage, "Z")
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    UsdPhysics.SetStageKilogramsPerUnit(stage, 1.0)
    world = UsdGeom.Xform.Define(stage, "/World")
    stage.SetDefaultPrim(world.GetPrim())
    ch = UsdGeom.Xform.Define(stage, "/World/Character")
    ch.AddTranslateOp().Set((-2.0, 0.0, 0.95))
    ch.GetPrim().CreateAttribute("boxloco:role", Sdf.ValueTypeNames.String).Set("character")
    return stage


def _cube_mesh(stage, path, translate, scale, yaw_deg=0.0):
    from pxr import UsdGeom

    mesh = UsdGeom.Mesh.Define(stage, path)
    mesh.CreatePointsAttr(CUBE_POINTS)
    mesh.CreateFaceVertexCountsAttr([4] * 6)
    mesh.CreateFaceVertexIndicesAttr(CUBE_FACES)
    mesh.AddTranslateOp().Set(translate)
    mesh.AddRotateXYZOp().Set((0.0, 0.0, yaw_deg))
    mesh.AddScaleOp().Set(scale)
    return mesh


def _world_box(stage, path):
    """Centre and extents of a prim's world bound as USD computes it (axis-aligned in the world)."""
    from pxr import Usd, UsdGeom

    rng = UsdGeom.BBoxCache(Usd.TimeCode.EarliestTime(), ["default"]).ComputeWorldBound(
        stage.GetPrimAtPath(path)).ComputeAlignedRange()
    lo, hi = np.array(rng.GetMin()), np.array(rng.GetMax())
    return (lo + hi) / 2, hi - lo


def test_mesh_colliders_body_on_its_own_collider_and_density(tmp_path):
    """A Blender-style cube Mesh as a rotated platform, and a dynamic cube Mesh that carries RigidBodyAPI,
    CollisionAPI and a density itself: boxes with USD's bounds, the yaw, and mass = density x volume."""
    from pxr import UsdPhysics

    path = str(tmp_path / "meshes.usda")
    stage = _stage(path)
    table = _cube_mesh(stage, "/World/Platforms/table", (1.0, 0.5, 0.3), (0.6, 0.4, 0.3), yaw_deg=90.0)
    UsdPhysics.CollisionAPI.Apply(table.GetPrim())
    box = _cube_mesh(stage, "/World/crate", (1.0, 0.5, 0.75), (0.15, 0.15, 0.15))
    for api in (UsdPhysics.RigidBodyAPI, UsdPhysics.CollisionAPI):
        api.Apply(box.GetPrim())
    UsdPhysics.MassAPI.Apply(box.GetPrim()).CreateDensityAttr(200.0)
    stage.GetRootLayer().Save()

    scene = read_scene(path)
    plat, crate = scene.platform("table"), scene.object("crate")
    centre, ext = _world_box(stage, "/World/Platforms/table")
    assert np.allclose(plat.center, centre) and np.allclose(plat.size, [1.2, 0.8, 0.6])
    assert np.allclose(ext, [0.8, 1.2, 0.6])  # USD's world bound: the 90-degree yaw swaps x and y
    assert plat.yaw == pytest.approx(np.pi / 2)
    centre, ext = _world_box(stage, "/World/crate")
    assert crate.shape == "box" and np.allclose(crate.position, centre) and np.allclose(crate.size, ext)
    assert crate.mass == pytest.approx(200.0 * 0.3**3) and crate.support == "table"


def test_instanced_assets_are_read_through_instance_proxies(tmp_path):
    """One crate asset referenced twice as instanceable: two objects where USD puts them."""
    from pxr import Usd, UsdGeom, UsdPhysics

    asset = str(tmp_path / "crate.usda")
    a = Usd.Stage.CreateNew(asset)
    root = UsdGeom.Xform.Define(a, "/Crate")
    a.SetDefaultPrim(root.GetPrim())
    UsdPhysics.RigidBodyAPI.Apply(root.GetPrim())
    UsdPhysics.MassAPI.Apply(root.GetPrim()).CreateMassAttr(3.0)
    col = UsdGeom.Cube.Define(a, "/Crate/collision")
    col.CreateSizeAttr(0.4)
    UsdPhysics.CollisionAPI.Apply(col.GetPrim())
    a.GetRootLayer().Save()

    path = str(tmp_path / "instances.usda")
    stage = _stage(path)
    for i, x in enumerate((0.5, 1.5)):
        p = UsdGeom.Xform.Define(stage, f"/World/crate_{i}")
        p.AddTranslateOp().Set((x, 1.0, 0.2))
        p.GetPrim().GetReferences().AddReference(asset)
        p.GetPrim().SetInstanceable(True)
    stage.GetRootLayer().Save()
    assert stage.GetPrimAtPath("/World/crate_0").IsInstance()
    scene = read_scene(path)
    assert sorted(o.name for o in scene.objects) == ["crate_0", "crate_1"]
    for i in range(2):
        o = scene.object(f"crate_{i}")
        centre, ext = _world_box(stage, f"/World/crate_{i}")
        assert np.allclose(o.position, centre) and np.allclose(o.size, ext) and o.mass == 3.0


def test_time_sampled_kinematic_disabled_and_non_colliding_prims(tmp_path):
    """A body animated by time samples only is read at its first sample; a kinematic body and a disabled
    rigid body are static obstacles; a prim with collisions disabled is no collider."""
    from pxr import UsdGeom, UsdPhysics

    path = str(tmp_path / "flags.usda")
    stage = _stage(path)
    body = UsdGeom.Xform.Define(stage, "/World/crate")
    op = body.AddTranslateOp()
    op.Set((1.0, 0.0, 0.25), 1.0)
    op.Set((3.0, 0.0, 0.25), 48.0)
    UsdPhysics.RigidBodyAPI.Apply(body.GetPrim())
    UsdPhysics.MassAPI.Apply(body.GetPrim()).CreateMassAttr(2.0)
    col = UsdGeom.Cube.Define(stage, "/World/crate/collision")
    col.CreateSizeAttr(0.5)
    UsdPhysics.CollisionAPI.Apply(col.GetPrim())
    for name, x, flag in (("cart", -1.0, "kinematic"), ("crate_off", 0.0, "disabled"), ("ghost", 2.0, "nocollide")):
        c = UsdGeom.Cube.Define(stage, f"/World/{name}")
        c.CreateSizeAttr(0.5)
        c.AddTranslateOp().Set((x, 2.0, 0.25))
        UsdPhysics.CollisionAPI.Apply(c.GetPrim())
        if flag == "nocollide":
            UsdPhysics.CollisionAPI(c.GetPrim()).CreateCollisionEnabledAttr(False)
        else:
            rb = UsdPhysics.RigidBodyAPI.Apply(c.GetPrim())
            UsdPhysics.MassAPI.Apply(c.GetPrim()).CreateMassAttr(1.0)
            (rb.CreateKinematicEnabledAttr(True) if flag == "kinematic" else rb.CreateRigidBodyEnabledAttr(False))
    stage.GetRootLayer().Save()
    scene = read_scene(path)
    assert [o.name for o in scene.objects] == ["crate"]
    assert np.allclose(scene.object("crate").position, [1.0, 0.0, 0.25])
    assert sorted(b.name for b in scene.obstacles) == ["cart", "crate_off"]


def test_non_box_mesh_collider_is_a_clear_error_unless_approximated(tmp_path):
    """A wedge mesh is rejected naming the prim; with physics:approximation = boundingCube it is its bound."""
    from pxr import UsdGeom, UsdPhysics

    path = str(tmp_path / "wedge.usda")
    stage = _stage(path)
    mesh = UsdGeom.Mesh.Define(stage, "/World/Obstacles/ramp")
    pts = [(0, 0, 0), (2, 0, 0), (2, 1, 0), (0, 1, 0), (0, 0, 0.5), (0, 1, 0.5), (0.0, 0.5, 0.5), (1, 0.5, 0)]
    mesh.CreatePointsAttr(pts)
    mesh.CreateFaceVertexCountsAttr([3, 3])
    mesh.CreateFaceVertexIndicesAttr([0, 1, 4, 2, 3, 5])
    UsdPhysics.CollisionAPI.Apply(mesh.GetPrim())
    stage.GetRootLayer().Save()
    with pytest.raises(UsdSceneError, match=r"wedge.usda: /World/Obstacles/ramp: mesh collider is not a box"):
        read_scene(path)
    UsdPhysics.MeshCollisionAPI.Apply(mesh.GetPrim()).CreateApproximationAttr("boundingCube")
    stage.GetRootLayer().Save()
    (ramp,) = read_scene(path).obstacles
    assert np.allclose(ramp.center, [1.0, 0.5, 0.25]) and np.allclose(ramp.size, [2.0, 1.0, 0.5])


def _goal_stage_pair(tmp_path, kind="rearrange"):
    """The example scene written twice: without its goals, and as the goal arrangement (boxes moved)."""
    import dataclasses

    from usd.examples import example_scene
    from usd.scene import write_scene
    from warp_boxloco.scene import infer_supports

    scene = example_scene(kind)
    bare = dataclasses.replace(scene, objects=[dataclasses.replace(o, goal_position=None, goal_quat=None,
                                                                   goal_support=None) for o in scene.objects])
    moved = dataclasses.replace(scene, objects=[
        dataclasses.replace(o, position=o.goal_position if o.has_goal else o.position,
                            quat=o.goal_quat if o.has_goal else o.quat, support=None, goal_position=None,
                            goal_quat=None, goal_support=None) for o in scene.objects])
    infer_supports(moved)
    start, goals = str(tmp_path / "start.usda"), str(tmp_path / "goals.usda")
    write_scene(bare, start)
    write_scene(moved, goals)
    return scene, start, goals


@pytest.mark.parametrize("kind", ["rearrange", "stack"])
def test_goal_arrangement_from_a_second_stage_plans_like_authored_goals(kind, tmp_path):
    """Goals read from a stage of the moved boxes equal the authored ones, supports included, and plan the
    same primitive path (`plan --goals` as well)."""
    from usd.scene import read_scene
    from warp_boxloco.planner import PlannerConfig, plan_task
    from warp_boxloco.planner.cli import main as plan_main

    scene, start, goals = _goal_stage_pair(tmp_path, kind)
    got = read_scene(start, goals=goals)
    for o in scene.objects:
        g = got.object(o.name)
        assert g.has_goal == o.has_goal
        if o.has_goal:
            assert np.allclose(g.goal_position, o.goal_position) and g.goal_support == o.goal_support
    cfg = PlannerConfig()
    want = [(s.type, s.objects, s.site) for s in plan_task(scene, cfg)]
    assert [(s.type, s.objects, s.site) for s in plan_task(got, cfg)] == want
    assert plan_main([start, "--goals", goals, "--json"]) == 0


def test_goal_stage_errors_name_the_goal_file(tmp_path):
    """An unknown box, a box of another size and a floating goal are errors naming the goal stage."""
    from pxr import Gf, Usd, UsdGeom

    from usd.scene import read_scene

    scene, start, goals = _goal_stage_pair(tmp_path)
    name = scene.objects[0].name
    stage = Usd.Stage.Open(goals)
    prim = stage.GetPrimAtPath(f"/World/Objects/{name}")
    prim.GetAttribute("boxloco:name").Set("stranger")
    stage.GetRootLayer().Save()
    with pytest.raises(UsdSceneError, match=r"goals\.usda: object 'stranger' of the goal stage is not in the scene"):
        read_scene(start, goals=goals)
    prim.GetAttribute("boxloco:name").Set(name)
    op = UsdGeom.Xformable(prim.GetChildren()[0]).GetOrderedXformOps()[-1]  # the collider's scale = extents
    op.Set(op.Get() * 1.5)
    stage.GetRootLayer().Save()
    with pytest.raises(UsdSceneError, match=rf"goals\.usda: object '{name}' is a box of .* here but a box of"):
        read_scene(start, goals=goals)
    op.Set(op.Get() / 1.5)
    top = UsdGeom.Xformable(prim).GetOrderedXformOps()[0]
    top.Set(top.Get() + Gf.Vec3d(0, 0, 0.3))
    stage.GetRootLayer().Save()
    with pytest.raises(UsdSceneError, match=rf"goals\.usda: goal arrangement: .*'{name}' goal rests on nothing"):
        read_scene(start, goals=goals)
