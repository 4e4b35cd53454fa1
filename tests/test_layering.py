"""Import-direction rule: kernels <- warp_boxloco <- usd <- training (library modules only)."""

from __future__ import annotations

import ast
import pathlib

ROOT = pathlib.Path(__file__).resolve().parents[1]
# package -> top-level project packages it must never import at module level
FORBIDDEN = {
    "kernels": {"warp_boxloco", "usd", "training", "torch", "pxr", "pyvista", "mujoco"},
    "warp_boxloco": {"usd", "training"},
    "usd": {"training"},
}
HEAVY = {"torch", "pxr", "pyvista", "mujoco"}
ENTRY_POINTS = {"__main__.py", "run.py", "eval.py", "bench.py", "cli.py", "demo.py"}


def _module_level_imports(tree: ast.Module) -> list[str]:
    names = []
    for node in tree.body:
        if isinstance(node, ast.Import):
            names += [a.name.split(".")[0] for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.append(node.module.split(".")[0])
    return names


def _all_imports(tree: ast.Module) -> list[str]:
    names = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [a.name.split(".")[0] for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.append(node.module.split(".")[0])
    return names


def test_dependencies_point_one_way():
    """No library module imports a package above it; heavy imports stay out of kernels/ and warp_boxloco/."""
    bad = []
    for pkg, forbidden in FORBIDDEN.items():
        for path in (ROOT / pkg).rglob("*.py"):
            if path.name in ENTRY_POINTS:
                continue
            tree = ast.parse(path.read_text(), filename=str(path))
            anywhere = set(_all_imports(tree)) & (forbidden - HEAVY)
            top = set(_module_level_imports(tree)) & (forbidden | (HEAVY if pkg == "warp_boxloco" else set()))
            for name in sorted(anywhere | top):
                bad.append(f"{path.relative_to(ROOT)} imports {name}")
    assert not bad, "\n".join(bad)


def test_kernels_package_is_ours():
    """The top-level `kernels` package resolves to this repository, not the PyPI package of that name."""
    import kernels

    assert pathlib.Path(kernels.__file__).resolve().is_relative_to(ROOT)
