"""Waypoint-conditioned motion diffusion (paper section 4.1): representation, denoiser, sampler, long-form generation.

Canonical import paths: `training.diffusion.MotionGenerator` (load a checkpoint, `generate(start, waypoints)`),
`DiffusionConfig` / `MotionDenoiser` (model.py), `CosineSchedule` (schedule.py), `WaypointLimits`,
`WaypointError`, `WaypointWarning` (longform.py). Training: `training.diffusion.train:main`, evaluation:
`training.diffusion.evaluate:main`. Pure torch + numpy; `warp_boxloco.motion` (numpy) supplies clips.
"""

from __future__ import annotations

from .longform import Generated, MotionGenerator, WaypointError, WaypointLimits, WaypointWarning
from .model import DiffusionConfig, MotionDenoiser
from .schedule import CosineSchedule

__all__ = [
    "CosineSchedule",
    "DiffusionConfig",
    "Generated",
    "MotionDenoiser",
    "MotionGenerator",
    "WaypointError",
    "WaypointLimits",
    "WaypointWarning",
]
