"""`python -m warp_boxloco plan SCENE.usda --json`: the last line is the primitive path as JSON."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))


def _run(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": ROOT + os.pathsep + os.environ.get("PYTHONPATH", "")}
    return subprocess.run([sys.executable, "-m", *args], capture_output=True, text=True, cwd=ROOT, env=env, timeout=300)


def test_plan_command_prints_primitive_path_json(tmp_path):
    """A written example stack scene plans to walk/pick/carry/put primitives with [x, y, heading] waypoints."""
    pytest.importorskip("pxr")
    scene = str(tmp_path / "stack.usda")
    assert _run("usd.scene", "new", "--out", scene, "--kind", "stack").returncode == 0
    res = _run("warp_boxloco", "plan", scene, "--json")
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout.strip().splitlines()[-1])
    prims = out["primitives"]
    assert [p["type"] for p in prims] == ["walk", "pick", "carry", "put"] * 3
    assert [p["object"] for p in prims[::4]] == ["box_0", "box_1", "box_2"]  # the goal stack, bottom first
    assert all(len(w) == 3 for p in prims for w in p["waypoints"])


def test_plan_command_rejects_a_bad_file(tmp_path):
    """A file that is not a stage exits with status 2 and a message naming the file."""
    bad = tmp_path / "broken.usda"
    bad.write_text("#usda 1.0\n(\n  this is not usda\n")
    res = _run("warp_boxloco", "plan", str(bad))
    assert res.returncode == 2 and "broken.usda" in res.stderr and "Traceback" not in res.stderr
