"""`python -m usd.demo`: plan -> USD / UsdSkel / BVH files that their readers open; clear errors on bad input."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("pxr")

from usd.demo import main  # noqa: E402


def test_demo_writes_files_that_open(tmp_path, capsys):
    """The stack example: the Xform animation and the UsdSkel stage are time-sampled over all frames, the BVH
    reads back with as many frames, and plan.json holds the planned primitives."""
    from pxr import Usd

    from warp_boxloco.motion.bvh import read_bvh

    out = tmp_path / "out"
    assert main(["--kind", "stack", "--out", str(out), "--no-video"]) == 0
    info = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    frames = info["frames"]
    assert info["moves"] == 3 and frames > 30
    for name in ("anim.usd", "anim.skel.usd"):
        stage = Usd.Stage.Open(str(out / name))
        assert stage.GetEndTimeCode() - stage.GetStartTimeCode() + 1 == frames
    assert read_bvh(out / "anim.bvh").num_frames == frames
    plan = json.loads((out / "plan.json").read_text())["primitives"]
    assert [p["type"] for p in plan] == ["walk", "pick", "carry", "put"] * 3


def test_demo_bad_scene_and_goals(tmp_path, capsys):
    """A broken stage exits 2 naming it (no traceback, nothing written); --goals without --scene is refused."""
    bad = tmp_path / "broken.usda"
    bad.write_text("#usda 1.0\n(\n  nonsense\n")
    out = tmp_path / "out"
    assert main(["--scene", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "broken.usda" in err and "Traceback" not in err and not out.exists()
    with pytest.raises(SystemExit):
        main(["--goals", str(bad), "--out", str(out)])


def test_demo_unreachable_goal_names_the_stage_and_the_object(tmp_path, capsys):
    """A goal caged in by walls is a planning error: exit 2 naming the stage file and the box, nothing written."""
    import dataclasses

    from usd.examples import example_scene
    from usd.scene import write_scene
    from warp_boxloco.scene import StaticBox

    scene = example_scene("rearrange")
    x, y = scene.object("box_0").goal_position[:2]
    walls = [StaticBox(f"cage_{i}", [x + dx, y + dy, 1.0], [sx, sy, 2.0]) for i, (dx, dy, sx, sy) in
             enumerate([(0.4, 0, 0.05, 0.85), (-0.4, 0, 0.05, 0.85), (0, 0.4, 0.85, 0.05), (0, -0.4, 0.85, 0.05)])]
    path = tmp_path / "caged.usda"
    write_scene(dataclasses.replace(scene, obstacles=scene.obstacles + walls), str(path))
    out = tmp_path / "out"
    assert main(["--scene", str(path), "--out", str(out), "--no-video"]) == 2
    err = capsys.readouterr().err
    assert f"error: {path}: " in err and "'box_0'" in err and "unreachable" in err and not out.exists()
