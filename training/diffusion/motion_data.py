"""Access to `warp_boxloco.motion` (numpy motion clips) on machines without Warp.

`warp_boxloco/__init__.py` imports the Warp simulator, but the motion subpackage is pure numpy. The GPU
training machine has torch and no warp-lang, so when importing the package fails only because `warp`
is missing, the package is registered without running its `__init__` and the motion subpackage is
imported from its folder directly. Everything else behaves as a normal import.
"""

from __future__ import annotations

import importlib
import pathlib
import sys
import types


def motion(submodule: str = "") -> types.ModuleType:
    """`warp_boxloco.motion` or one of its submodules (e.g. "corpus", "metrics", "quat").

    Args:
        submodule: dotted name under `warp_boxloco.motion`, or "" for the package itself.
    """
    name = "warp_boxloco.motion" + (f".{submodule}" if submodule else "")
    try:
        return importlib.import_module(name)
    except ModuleNotFoundError as exc:
        if exc.name != "warp" and not (exc.name or "").startswith("warp."):
            raise
    root = pathlib.Path(__file__).resolve().parents[2] / "warp_boxloco"
    pkg = types.ModuleType("warp_boxloco")
    pkg.__path__ = [str(root)]  # a bare package: submodules resolve, __init__ (and warp) is skipped
    pkg.__file__ = str(root / "__init__.py")
    sys.modules["warp_boxloco"] = pkg
    return importlib.import_module(name)
