"""Motion data: clips, skeleton kinematics, importers/exporters, retargeting, the procedural gait corpus.

Canonical import paths (see each module's docstring for its contract):

* `warp_boxloco.motion.MotionClip`, `concatenate` (clip.py); `Skeleton`, `humanoid_skeleton`, `fk`,
  `fk_torch` (skeleton.py); quaternion maths in `warp_boxloco.motion.quat`.
* `warp_boxloco.motion.bvh.read_bvh` / `write_bvh` (stable public API, used by the USD exporter).
* `warp_boxloco.motion.corpus.load_corpus`, `load_corpus_qpos`, `synthesize_corpus`.
"""

from __future__ import annotations

from .clip import MotionClip, concatenate, qvel_from_qpos
from .skeleton import BALL, HINGE, Skeleton, SkeletonError, fk, fk_torch, humanoid_skeleton

__all__ = [
    "BALL",
    "HINGE",
    "MotionClip",
    "Skeleton",
    "SkeletonError",
    "concatenate",
    "fk",
    "fk_torch",
    "humanoid_skeleton",
    "qvel_from_qpos",
]
