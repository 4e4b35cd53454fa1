"""Shared pytest options: --device (default cpu); CUDA tests skip cleanly without a GPU."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("WARP_CACHE_PATH", os.path.join(os.path.dirname(os.path.dirname(__file__)), ".warp_cache"))


def pytest_addoption(parser):
    parser.addoption("--device", action="store", default="cpu", help="warp device for simulator tests: cpu or cuda")


@pytest.fixture(scope="session")
def device(request) -> str:
    dev = request.config.getoption("--device")
    if dev.startswith("cuda"):
        import warp as wp

        wp.init()
        if not wp.is_cuda_available():
            pytest.skip("CUDA not available")
    return dev


def pytest_collection_modifyitems(config, items):
    import importlib.util

    has_cuda = False
    if importlib.util.find_spec("warp") is not None:
        try:
            import warp as wp

            wp.config.quiet = True
            wp.init()
            has_cuda = wp.is_cuda_available()
        except Exception:  # noqa: BLE001
            has_cuda = False
    skip = pytest.mark.skip(reason="needs CUDA")
    for item in items:
        if "cuda" in item.keywords and not has_cuda:
            item.add_marker(skip)
