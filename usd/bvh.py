"""BVH export of a recording's character, through the motion library's writer (`warp_boxloco.motion.bvh`)."""

from __future__ import annotations

import numpy as np

from warp_boxloco.motion.clip import MotionClip
from warp_boxloco.motion.skeleton import BALL, Skeleton
from warp_boxloco.recording import Recording


def recording_skeleton(rec: Recording) -> Skeleton:
    """A skeleton whose rest pose is the recording's first frame with world-aligned joint frames.

    Offsets are the parent-relative body positions of frame 0 (rigid bodies keep them in every frame);
    leaf bodies get an end site at twice the centre of their first shape.
    """
    from usd.animation import local_transforms

    lp, _ = local_transforms(rec)
    n = len(rec.body_names) - 1
    ends = {}
    for b in range(len(rec.body_names)):
        if b not in set(rec.body_parent.tolist()) and rec.body_shapes[b]:
            ends[b] = 2.0 * rec.body_shapes[b][0].pos
    return Skeleton(
        root_name=rec.body_names[0],
        joint_names=list(rec.body_names[1:]),
        joint_parent=rec.body_parent[1:].copy(),  # body index of the parent: 0 = root, j + 1 = joint j
        offsets=lp[0, 1:].copy(),
        rest_quat=np.tile(np.array([1.0, 0, 0, 0]), (n, 1)),
        joint_type=[BALL] * n,
        joint_axis=np.tile(np.array([0.0, 0, 1]), (n, 1)),
        joint_range=np.tile(np.array([0.0, np.inf]), (n, 1)),
        end_sites=ends,
        root_rest_height=float(rec.body_pos[0, 0, 2]),
    )


def recording_to_clip(rec: Recording) -> MotionClip:
    """The character of a recording as a MotionClip (root pose + parent-relative joint rotations)."""
    from usd.animation import local_transforms

    _, lq = local_transforms(rec)
    return MotionClip(
        rec.fps, rec.body_pos[:, 0], rec.body_quat[:, 0], lq[:, 1:], recording_skeleton(rec), name=rec.name
    )


def write_recording_bvh(rec: Recording, path: str, units: str = "cm", up: str = "y") -> None:
    """Write the recording's character as BVH (default Y-up centimetres, ZXY channels).

    Args:
        rec: the recording (body 0 is the root).
        path: output .bvh file.
        units: "cm" or "m".
        up: "y" or "z".
    """
    from warp_boxloco.motion.bvh import write_bvh

    write_bvh(recording_to_clip(rec), path, units=units, up=up, order="ZXY", precision=6)
