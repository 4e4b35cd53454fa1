"""USD scenes: exact round trips, UsdValidation, unit/axis conversion, and clear errors on bad input."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("pxr")

from usd.examples import KINDS, example_scene  # noqa: E402
from usd.scene import UsdSceneError, read_scene, write_scene  # noqa: E402
from warp_boxloco.scene import SceneError  # noqa: E402


def _equal(a, b) -> bool:
    if dataclasses.is_dataclass(a):
        return type(a) is type(b) and all(_equal(getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(a))
    if isinstance(a, list):
        return len(a) == len(b) and all(_equal(x, y) for x, y in zip(a, b, strict=False))
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return a is not None and b is not None and np.shape(a) == np.shape(b) and np.array_equal(a, b)
    return a == b


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("ext", [".usda", ".usd"])
def test_scene_round_trip_is_exact(kind, ext, tmp_path):
    """Writing then reading gives back the identical scene (every float bit-equal), text and crate files."""
    scene = example_scene(kind)
    scene.character.qpos = np.linspace(-1.0, 1.0, 77) / 3.0  # an arbitrary start pose survives too
    path = str(tmp_path / f"s{ext}")
    write_scene(scene, path)
    assert _equal(read_scene(path), scene)


def test_written_scene_passes_validation(tmp_path):
    """UsdValidation reports nothing on a written scene, and catches a stage with its metadata removed."""
    from pxr import Usd

    from usd.validate import check_scene_file, usd_validation_errors

    path = str(tmp_path / "s.usda")
    write_scene(example_scene(), path)
    assert check_scene_file(path) == []
    stage = Usd.Stage.Open(path)
    layer = stage.GetRootLayer()
    layer.ClearDefaultPrim()
    layer.pseudoRoot.ClearInfo("metersPerUnit")
    msgs = " ".join(usd_validation_errors(stage))
    assert "StageMetadataChecker" in msgs


def test_rigid_bodies_masses_and_colliders_as_usdphysics_sees_them(tmp_path):
    """Objects are RigidBody+Mass prims with their masses; platforms and obstacles are static colliders."""
    from pxr import Usd, UsdGeom, UsdPhysics

    scene = example_scene("rearrange")
    path = str(tmp_path / "s.usda")
    write_scene(scene, path)
    stage = Usd.Stage.Open(path)
    bodies = [p for p in stage.Traverse() if p.HasAPI(UsdPhysics.RigidBodyAPI)]
    assert sorted(p.GetName() for p in bodies) == sorted(o.name for o in scene.objects)
    for p in bodies:
        m = UsdPhysics.MassAPI(p).GetMassAttr().Get()
        assert m == pytest.approx(scene.object(p.GetName()).mass, rel=1e-7)
    statics = [
        p
        for p in stage.Traverse()
        if p.HasAPI(UsdPhysics.CollisionAPI)
        and p.IsA(UsdGeom.Cube)
        and not p.GetParent().HasAPI(UsdPhysics.RigidBodyAPI)
    ]
    assert len(statics) == len(scene.platforms) + len(scene.obstacles)
    # World-space size of a platform from USD's own bounding-box computation.
    plat = scene.platforms[0]
    bbox = UsdGeom.BBoxCache(Usd.TimeCode.Default(), ["default"]).ComputeWorldBound(
        stage.GetPrimAtPath(f"/World/Platforms/{plat.name}")
    )
    rng = bbox.ComputeAlignedRange()
    assert np.allclose(np.array(rng.GetMax()) - np.array(rng.GetMin()), plat.size)
    assert float(UsdPhysics.GetStageKilogramsPerUnit(stage)) == 1.0


def _foreign_stage(
    path: str, up: str, mpu: float, mass: float | None = 2.0, size: float = 40.0, support: str | None = "table"
) -> None:
    """A hand-made stage in another tool's convention: one box on a platform, centimetres, given up axis."""
    from pxr import Gf, Usd, UsdGeom, UsdPhysics

    stage = Usd.Stage.CreateNew(path)
    UsdGeom.SetStageUpAxis(stage, up)
    UsdGeom.SetStageMetersPerUnit(stage, mpu)
    world = UsdGeom.Xform.Define(stage, "/World")
    stage.SetDefaultPrim(world.GetPrim())
    k = 0.01 / mpu  # stage units per centimetre

    def place(xf, x_cm, y_cm, z_cm):  # Z-up centimetre coordinates -> stage coordinates
        v = (x_cm, y_cm, z_cm) if up == "Z" else (x_cm, z_cm, -y_cm)
        xf.AddTranslateOp().Set(Gf.Vec3d(*[c * k for c in v]))

    plat = UsdGeom.Cube.Define(stage, "/World/Platforms/table")
    place(plat, 100, 200, 25)
    plat.CreateSizeAttr(1.0)  # the Cube fallback size is 2
    # 80 x 60 x 50 cm (height 50): the scale follows the stage's axes (Y-up: height along y, depth along z).
    plat.AddScaleOp().Set(Gf.Vec3f(*[c * k for c in ((80, 60, 50) if up == "Z" else (80, 50, 60))]))
    UsdPhysics.CollisionAPI.Apply(plat.GetPrim())
    box = UsdGeom.Xform.Define(stage, "/World/Boxes/crate")
    place(box, 100, 200, 50 + size / 2)
    UsdPhysics.RigidBodyAPI.Apply(box.GetPrim())
    if mass is not None:
        UsdPhysics.MassAPI.Apply(box.GetPrim()).CreateMassAttr(mass)
    col = UsdGeom.Cube.Define(stage, "/World/Boxes/crate/collision")
    col.CreateSizeAttr(size * k)
    UsdPhysics.CollisionAPI.Apply(col.GetPrim())
    ch = UsdGeom.Xform.Define(stage, "/World/Character")
    place(ch, -100, 0, 95)
    ch.GetPrim().CreateAttribute("boxloco:role", __import__("pxr").Sdf.ValueTypeNames.String).Set("character")
    if support is not None:
        box.GetPrim().CreateAttribute("boxloco:support", __import__("pxr").Sdf.ValueTypeNames.String).Set(support)
    stage.GetRootLayer().Save()


@pytest.mark.parametrize("up,mpu", [("Y", 0.01), ("Z", 0.01), ("Y", 1.0)])
def test_y_up_and_centimetre_stages_are_converted_or_rejected(up, mpu, tmp_path):
    """A Y-up and/or centimetre stage is converted to Z-up metres, or rejected with convert=False."""
    path = str(tmp_path / "foreign.usda")
    _foreign_stage(path, up, mpu)
    scene = read_scene(path)
    crate, table = scene.object("crate"), scene.platform("table")
    assert np.allclose(crate.position, [1.0, 2.0, 0.7]) and np.allclose(crate.size, 0.4)
    assert np.allclose(table.center, [1.0, 2.0, 0.25]) and np.allclose(table.size, [0.8, 0.6, 0.5])
    assert np.allclose(scene.character.position, [-1.0, 0.0, 0.95]) and crate.support == "table"
    with pytest.raises(UsdSceneError, match="foreign.usda") as err:
        read_scene(path, convert=False)
    assert ("upAxis is 'Y'" in str(err.value)) == (up == "Y") and ("metersPerUnit" in str(err.value)) == (mpu != 1.0)


def test_unauthored_support_is_inferred_from_geometry(tmp_path):
    """Without boxloco:support the reader finds the platform under the box (and rejects a floating box)."""
    path = str(tmp_path / "nosupport.usda")
    _foreign_stage(path, "Y", 0.01, support=None)
    assert read_scene(path).object("crate").support == "table"
    from pxr import Gf, Usd, UsdGeom

    stage = Usd.Stage.Open(path)
    op = UsdGeom.Xformable(stage.GetPrimAtPath("/World/Boxes/crate")).GetOrderedXformOps()[0]
    op.Set(op.Get() + Gf.Vec3d(0, 30, 0))  # 30 cm up (Y is up): floating
    stage.GetRootLayer().Save()
    with pytest.raises(UsdSceneError, match="'crate' start rests on nothing"):
        read_scene(path)


def test_missing_mass_is_a_clear_error(tmp_path):
    """A rigid body without physics:mass is rejected naming the file and the prim."""
    path = str(tmp_path / "nomass.usda")
    _foreign_stage(path, "Z", 1.0, mass=None)
    with pytest.raises(UsdSceneError, match=r"nomass.usda: /World/Boxes/crate: rigid body has no mass"):
        read_scene(path)


def test_zero_size_box_is_a_clear_error(tmp_path):
    """A box collider of size 0 is rejected naming the object."""
    path = str(tmp_path / "flat.usda")
    _foreign_stage(path, "Z", 1.0, size=0.0)
    with pytest.raises(UsdSceneError, match=r"flat.usda: .*'crate' has non-positive size"):
        read_scene(path)


def test_goal_inside_obstacle_is_a_clear_error(tmp_path):
    """A goal placed inside an obstacle is rejected by write_scene and by read_scene."""
    from pxr import Gf, Usd

    scene = example_scene("rearrange")
    bad = dataclasses.replace(scene, objects=[dataclasses.replace(o) for o in scene.objects])
    obs = bad.obstacles[0]
    bad.objects[0].goal_position = np.array([obs.center[0], obs.center[1], 0.2])
    bad.objects[0].goal_support = "ground"
    with pytest.raises(SceneError, match="goal of object 'box_0' lies inside obstacle 'shelf_0'"):
        write_scene(bad, str(tmp_path / "x.usda"))
    path = str(tmp_path / "s.usda")
    write_scene(scene, path)
    stage = Usd.Stage.Open(path)
    prim = stage.GetPrimAtPath("/World/Objects/box_0")
    prim.GetAttribute("boxloco:goalPosition").Set(Gf.Vec3d(float(obs.center[0]), float(obs.center[1]), 0.2))
    prim.GetAttribute("boxloco:goalSupport").Set("ground")
    stage.GetRootLayer().Save()
    with pytest.raises(UsdSceneError, match="s.usda: .*inside obstacle 'shelf_0'"):
        read_scene(path)


def test_non_finite_numbers_are_a_clear_error(tmp_path):
    """A NaN goal height (every geometric check is false on it, so it used to reach the planner) or an infinite
    obstacle is refused by read_scene naming the file and the object."""
    from pxr import Gf, Usd

    path = str(tmp_path / "s.usda")
    write_scene(example_scene("rearrange"), path)
    stage = Usd.Stage.Open(path)
    goal = stage.GetPrimAtPath("/World/Objects/box_0").GetAttribute("boxloco:goalPosition")
    x, y, _ = goal.Get()
    goal.Set(Gf.Vec3d(x, y, float("nan")))
    stage.GetRootLayer().Save()
    with pytest.raises(UsdSceneError, match=r"s\.usda: .*object 'box_0' goal position \[.*nan\] is not finite"):
        read_scene(path)
    scene = example_scene("rearrange")
    scene.obstacles[0].center = np.array([np.inf, 0.0, 0.5])
    with pytest.raises(SceneError, match="collider 'shelf_0' has a non-finite centre"):
        write_scene(scene, str(tmp_path / "x.usda"))


def test_unreadable_file_is_a_clear_error(tmp_path):
    """A file that is not USD raises UsdSceneError naming it, not a pxr traceback."""
    bad = tmp_path / "junk.usda"
    bad.write_text("#usda 1.0\n(\n  nonsense = \n")
    with pytest.raises(UsdSceneError, match="junk.usda: cannot open"):
        read_scene(str(bad))


def test_new_command_writes_each_kind(tmp_path):
    """`python -m usd.scene new --kind K` writes a scene that `check` validates."""
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    env = {**os.environ, "PYTHONPATH": root}
    out = str(tmp_path / "h.usda")
    res = subprocess.run(
        [sys.executable, "-m", "usd.scene", "new", "--out", out, "--kind", "hanoi"],
        cwd=root,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 0, res.stderr
    res = subprocess.run(
        [sys.executable, "-m", "usd.scene", "check", out],
        cwd=root,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert json.loads(res.stdout.splitlines()[-1])["valid"] is True
    assert read_scene(out).task == "hanoi" and len(read_scene(out).objects) == 3


def test_goal_without_a_free_stance_is_reported(tmp_path):
    """A goal platform boxed in by tall walls fails the project check, naming the object."""
    from usd.validate import check_scene_file
    from warp_boxloco.scene import StaticBox

    scene = example_scene("rearrange")
    goal = scene.object("box_0").goal_position
    x, y = goal[:2]
    walls = [
        StaticBox(f"cage_{i}", [x + dx, y + dy, 1.0], [sx, sy, 2.0])
        for i, (dx, dy, sx, sy) in enumerate(
            [(0.4, 0, 0.05, 0.85), (-0.4, 0, 0.05, 0.85), (0, 0.4, 0.85, 0.05), (0, -0.4, 0.85, 0.05)]
        )
    ]
    caged = dataclasses.replace(scene, obstacles=scene.obstacles + walls)
    path = str(tmp_path / "caged.usda")
    write_scene(caged, path)
    problems = check_scene_file(path)
    assert problems == ["planner: goal of object 'box_0' at " + str(np.round(goal, 3).tolist()) + " has no free stance"]
