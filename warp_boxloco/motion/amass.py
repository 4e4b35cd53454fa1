"""AMASS-style SMPL / SMPL-H / SMPL-X `.npz` motions with axis-angle poses, without a body-model file.

Keys read: `poses` (T, 3 * K) axis-angle per joint in SMPL order (K = 24 SMPL, 52 SMPL-H, 55 SMPL-X; only the
22 body joints are used) or `root_orient` (T, 3) + `pose_body` (T, 63); `trans` (T, 3) [m];
`mocap_framerate` or `mocap_frame_rate` [Hz]. Betas are ignored: the skeleton is `smpl_skeleton()`, a
fixed table of mean-shape joint offsets written for this project (rounded to millimetres, the
body's canonical frame: Y up, +Z forward, +X to the body's left). AMASS worlds are Z-up, and the
root orientation already maps the canonical body frame into that world, so no axis conversion is
applied; `retarget` aligns the root frames (it snaps the rest-frame difference to the nearest
90-degree rotation).

SMPL rotates the body about its pelvis joint J0 and then adds `trans`, so the pelvis sits at
`trans + J0` in the world; `SMPL_PELVIS` is our J0.
"""

from __future__ import annotations

import os
import pathlib

import numpy as np

from . import quat as Q
from .clip import MotionClip
from .skeleton import BALL, Skeleton

SMPL_JOINTS = [
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2", "left_ankle", "right_ankle",
    "spine3", "left_foot", "right_foot", "neck", "left_collar", "right_collar", "head", "left_shoulder",
    "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist",
]
SMPL_PARENTS = [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19]
# offsets from the parent joint [m], canonical frame (Y up, +Z forward, +X left)
SMPL_OFFSETS = np.array([
    [0.0, 0.0, 0.0], [0.059, -0.086, -0.012], [-0.059, -0.086, -0.012], [0.0, 0.112, -0.030],
    [0.040, -0.380, 0.005], [-0.040, -0.380, 0.005], [0.0, 0.135, 0.022], [-0.012, -0.420, -0.035],
    [0.012, -0.420, -0.035], [0.0, 0.055, 0.002], [0.035, -0.058, 0.120], [-0.035, -0.058, 0.120],
    [0.0, 0.212, -0.030], [0.075, 0.115, -0.020], [-0.075, 0.115, -0.020], [0.0, 0.090, 0.050],
    [0.120, 0.045, -0.015], [-0.120, 0.045, -0.015], [0.255, -0.015, -0.025], [-0.255, -0.015, -0.025],
    [0.265, 0.008, -0.006], [-0.265, 0.008, -0.006],
])
SMPL_PELVIS = np.array([0.0, -0.22, 0.03])  # J0 of the mean shape in the canonical frame [m]

AMASS_MAP_TEXT = """
# humanoid <- SMPL body joints (AMASS)
hips <- left_hip right_hip
pelvis <- pelvis
lowerback <- spine1
upperback <- spine2
chest <- spine3
lowerneck <- neck
upperneck <- head
lhip <- left_hip
lknee <- left_knee
lankle <- left_ankle
rhip <- right_hip
rknee <- right_knee
rankle <- right_ankle
lclavicle <- left_collar
lshoulder <- left_shoulder
lelbow <- left_elbow
lwrist <- left_wrist
rclavicle <- right_collar
rshoulder <- right_shoulder
relbow <- right_elbow
rwrist <- right_wrist
"""


class AmassError(ValueError):
    """A malformed AMASS-style npz; the message names the file and the key."""


def smpl_skeleton() -> Skeleton:
    """The 22-joint SMPL body skeleton (root = pelvis) with our mean-shape offsets."""
    names = SMPL_JOINTS[1:]
    n = len(names)
    skel = Skeleton(root_name="pelvis", joint_names=names, joint_parent=np.array(SMPL_PARENTS[1:]),
                    offsets=SMPL_OFFSETS[1:].copy(), rest_quat=Q.identity((n,)), joint_type=[BALL] * n,
                    joint_axis=np.tile([0.0, 0.0, 1.0], (n, 1)), joint_range=np.tile([0.0, np.inf], (n, 1)))
    for leaf in ("left_foot", "right_foot"):
        skel.end_sites[names.index(leaf) + 1] = np.array([0.0, -0.02, 0.05])
    for leaf in ("left_wrist", "right_wrist"):
        b = names.index(leaf) + 1
        skel.end_sites[b] = np.array([np.sign(SMPL_OFFSETS[b, 0]) * 0.09, 0.0, 0.0])
    skel.end_sites[names.index("head") + 1] = np.array([0.0, 0.12, 0.0])
    # rest pelvis height above the lowest point (the foot end site)
    return skel


def read_amass(path: str | pathlib.Path, fps: float | None = None) -> MotionClip:
    """Read an AMASS-style npz as a clip of `smpl_skeleton()` (world Z-up as stored)."""
    path = pathlib.Path(path)
    try:
        z = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise AmassError(f"{path}: cannot read npz: {exc}") from exc
    if "poses" in z.files:
        poses = np.asarray(z["poses"], dtype=np.float64)
        if poses.ndim != 2 or poses.shape[1] % 3 or poses.shape[1] < 66:
            raise AmassError(f"{path}: 'poses' must be (T, 3K) with K >= 22 joints, got {poses.shape}")
        body = poses[:, :66]
    elif "root_orient" in z.files and "pose_body" in z.files:
        body = np.concatenate([z["root_orient"], z["pose_body"][:, :63]], axis=1).astype(np.float64)
    else:
        raise AmassError(f"{path}: needs 'poses' or 'root_orient' + 'pose_body' (keys: {z.files})")
    if "trans" not in z.files:
        raise AmassError(f"{path}: missing 'trans'")
    trans = np.asarray(z["trans"], dtype=np.float64)
    if trans.shape != (body.shape[0], 3):
        raise AmassError(f"{path}: 'trans' has shape {trans.shape}, expected ({body.shape[0]}, 3)")
    for key, arr in (("poses", body), ("trans", trans)):
        if not np.isfinite(arr).all():
            t = int(np.argwhere(~np.isfinite(arr))[0][0])
            raise AmassError(f"{path}: '{key}' is not finite at frame {t}")
    if fps is None:
        for key in ("mocap_framerate", "mocap_frame_rate"):
            if key in z.files:
                fps = float(z[key])
                if not (np.isfinite(fps) and fps > 0):
                    raise AmassError(f"{path}: '{key}' must be a positive frame rate, got {fps}")
                break
        else:
            raise AmassError(f"{path}: no 'mocap_framerate' key; pass fps=")
    rot = Q.from_rotvec(body.reshape(-1, 22, 3))  # (T, 22, 4)
    skel = smpl_skeleton()
    return MotionClip(fps=fps, root_pos=trans + SMPL_PELVIS, root_quat=rot[:, 0], joint_quat=rot[:, 1:], skeleton=skel,
                      name=path.stem)


def write_amass(clip: MotionClip, path: str | pathlib.Path) -> pathlib.Path:
    """Write a clip of `smpl_skeleton()` as an AMASS-style npz (`poses` (T, 66), `trans`, `mocap_framerate`)."""
    if clip.skeleton.joint_names != SMPL_JOINTS[1:]:
        raise AmassError(f"{path}: clip skeleton is not the SMPL body skeleton")
    poses = np.concatenate([Q.to_rotvec(clip.root_quat)[:, None], Q.to_rotvec(clip.joint_quat)], axis=1)
    path = pathlib.Path(path)
    tmp = path.with_name(path.stem + ".tmp.npz")
    np.savez(tmp, poses=poses.reshape(clip.num_frames, -1), trans=clip.root_pos - SMPL_PELVIS,
             mocap_framerate=np.float64(clip.fps), betas=np.zeros(16))
    os.replace(tmp, path)
    return path
