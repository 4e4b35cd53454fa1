"""The simulator launches every pipeline and tree kernel in the blocks its step uses (static check of the source).

On a GPU, Warp compiles a module once per block size: a single launch at Warp's default 256 threads of a module
that `step` runs at 64 builds a second copy of it (minutes of NVRTC for `kernels.pipeline`) that the ahead-of-time
cache (tools/gpu_aot.sh) does not hold. Session 26's CUDA tests stood for minutes on the first diagnostic call
(`mass_matrix` on the per-world path) for this reason; the CPU cannot show it, so the source is checked.
"""

from __future__ import annotations

import ast
import pathlib

import warp_boxloco.physics as physics


def test_every_launch_of_the_physics_module_goes_through_launch_stage():
    tree = ast.parse(pathlib.Path(physics.__file__).read_text())
    raw = []  # (function, line) of each wp.launch call
    for fn in ast.walk(tree):
        if isinstance(fn, ast.FunctionDef):
            for node in ast.walk(fn):
                if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "launch"
                        and isinstance(node.func.value, ast.Name) and node.func.value.id == "wp"):
                    raw.append((fn.name, node.lineno))
    assert raw and all(name == "launch_stage" for name, _ in raw), raw
