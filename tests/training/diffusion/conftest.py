"""Fixtures for the diffusion tests: a small slice of the procedural gait corpus."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def corpus() -> list:
    """One minute of synthesized walking (two 30 s MotionClips at 30 fps)."""
    from warp_boxloco.motion.corpus import synthesize_corpus

    return synthesize_corpus(1.0, seed=3)


@pytest.fixture(autouse=True)
def one_torch_thread():
    """Tiny models run faster on one thread, and far faster when other processes share the 2 cores."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
