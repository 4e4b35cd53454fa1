"""Tracking environments on the batched Warp simulator (walk-only for now) and their reference motions."""

from __future__ import annotations

__all__ = ["WalkEnv", "WalkEnvConfig", "ReferenceLibrary", "Topology"]


def __getattr__(name: str) -> object:
    # lazy: importing the package must not load Warp kernels
    if name in ("WalkEnv", "WalkEnvConfig"):
        from training.envs import walk

        return getattr(walk, name)
    if name in ("ReferenceLibrary", "Topology"):
        from training.envs import reference

        return getattr(reference, name)
    raise AttributeError(name)
