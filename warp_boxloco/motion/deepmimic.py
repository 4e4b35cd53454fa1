"""DeepMimic motion JSON (the clips in pybullet's `pybullet_data/data/motions/`) and its humanoid skeleton.

File layout: `{"Loop": "wrap"|"none", "Frames": [[dt, root xyz (3, Y-up), root quat (4, wxyz), chest q4,
neck q4, right hip q4, right knee angle, right ankle q4, right shoulder q4, right elbow angle, left hip q4,
left knee angle, left ankle q4, left shoulder q4, left elbow angle], ...]}` = 44 numbers per frame.
Joint quaternions are local (child frame), wxyz; knees and elbows are hinges about the local z axis.

`deepmimic_skeleton()` is the DeepMimic humanoid (`pybullet_data/humanoid/humanoid.urdf` loaded with
globalScaling 0.25, as DeepMimic does) converted to our Z-up frame: x forward, y left, z up. Its joint
offsets and foot boxes are a table of the URDF's numbers; a test checks the table against the URDF when
pybullet is installed. `read_deepmimic(path)` returns a clip of that skeleton (retarget it with
`retarget.retarget(clip, retarget.DEEPMIMIC_MAP)`); `write_deepmimic` writes one back.
"""

from __future__ import annotations

import json
import os
import pathlib

import numpy as np

from . import quat as Q
from .clip import MotionClip, snap_fps
from .skeleton import BALL, HINGE, Skeleton

_YUP_TO_ZUP = Q.from_axis_angle(np.array([1.0, 0.0, 0.0]), np.pi / 2)
URDF_SCALE = 0.25

# name, parent, offset in the URDF (Y-up, right = +z, unscaled), kind; in the file's frame order
_TABLE = [
    ("chest", "root", (0.0, 0.944604, 0.0), BALL),
    ("neck", "chest", (0.0, 0.895576, 0.0), BALL),
    ("right_hip", "root", (0.0, 0.0, 0.339548), BALL),
    ("right_knee", "right_hip", (0.0, -1.686184, 0.0), HINGE),
    ("right_ankle", "right_knee", (0.0, -1.639480, 0.0), BALL),
    ("right_shoulder", "chest", (-0.0962, 0.974, 0.73244), BALL),
    ("right_elbow", "right_shoulder", (0.0, -1.099152, 0.0), HINGE),
    ("left_hip", "root", (0.0, 0.0, -0.339548), BALL),
    ("left_knee", "left_hip", (0.0, -1.686184, 0.0), HINGE),
    ("left_ankle", "left_knee", (0.0, -1.639480, 0.0), BALL),
    ("left_shoulder", "chest", (-0.0962, 0.974, -0.73244), BALL),
    ("left_elbow", "left_shoulder", (0.0, -1.099152, 0.0), HINGE),
]
# fixed wrist links and the foot boxes (centre, full size), URDF units
_WRIST = (0.0, -1.035788, 0.0)
_FOOT_BOX = ((0.18, -0.09, 0.0), (0.708, 0.22, 0.36))
_HINGE_AXIS = (0.0, 0.0, 1.0)
FRAME_SIZE = 44


class DeepMimicError(ValueError):
    """A malformed DeepMimic motion file; the message names the file and frame."""


def _cv(v: np.ndarray) -> np.ndarray:
    return Q.rotate(_YUP_TO_ZUP, np.asarray(v, dtype=np.float64))


def _cq(q: np.ndarray) -> np.ndarray:
    return Q.mul(Q.mul(_YUP_TO_ZUP, q), Q.conj(_YUP_TO_ZUP))


def _cq_inv(q: np.ndarray) -> np.ndarray:
    return Q.mul(Q.mul(Q.conj(_YUP_TO_ZUP), q), _YUP_TO_ZUP)


def deepmimic_skeleton() -> Skeleton:
    """The DeepMimic humanoid in our Z-up frame (metres, URDF scaled by 0.25)."""
    names = [t[0] for t in _TABLE]
    body = {"root": 0, **{n: i + 1 for i, n in enumerate(names)}}
    s = URDF_SCALE
    skel = Skeleton(
        root_name="root", joint_names=names, joint_parent=np.array([body[t[1]] for t in _TABLE]),
        offsets=_cv(np.array([t[2] for t in _TABLE]) * s), rest_quat=Q.identity((len(names),)),
        joint_type=[t[3] for t in _TABLE], joint_axis=np.tile(_cv(np.array(_HINGE_AXIS)), (len(names), 1)),
        joint_range=np.array([[-np.inf, np.inf] if t[3] == HINGE else [0.0, np.inf] for t in _TABLE]),
        end_sites={}, root_rest_height=0.0)
    for side in ("right", "left"):
        skel.end_sites[body[f"{side}_elbow"]] = _cv(np.array(_WRIST) * s)
        skel.end_sites[body[f"{side}_ankle"]] = _cv(np.array([0.18, -0.2, 0.0]) * s)
        # the foot box axes stay axis-aligned after the +90 degree x rotation (y/z swap sign only)
        half = np.abs(_cv(np.array(_FOOT_BOX[1]))) * s / 2
        skel.boxes[body[f"{side}_ankle"]] = (_cv(np.array(_FOOT_BOX[0]) * s), half)
    skel.end_sites[body["neck"]] = _cv(np.array([0.0, 1.4, 0.0]) * s)
    # rest: soles on the ground
    ankle = sum(np.linalg.norm(skel.offsets[names.index(n)]) for n in ("right_knee", "right_ankle"))
    pos, half = skel.boxes[body["right_ankle"]]
    skel.root_rest_height = float(ankle - pos[2] + half[2])
    return skel


def read_deepmimic(path: str | pathlib.Path) -> MotionClip:
    """Read a DeepMimic motion JSON file as a clip of `deepmimic_skeleton()` (Z-up, metres)."""
    path = pathlib.Path(path)
    try:
        doc = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise DeepMimicError(f"{path}: cannot read DeepMimic JSON: {exc}") from exc
    frames = doc.get("Frames") if isinstance(doc, dict) else None
    if not isinstance(frames, list) or not frames:
        raise DeepMimicError(f"{path}: no 'Frames' list")
    for i, f in enumerate(frames):
        if not isinstance(f, list) or len(f) != FRAME_SIZE:
            raise DeepMimicError(f"{path}: frame {i} has {len(f) if isinstance(f, list) else type(f).__name__} "
                                 f"values, expected {FRAME_SIZE} (humanoid3d layout)")
    try:
        a = np.asarray(frames, dtype=np.float64)  # (T, 44)
    except (TypeError, ValueError):
        raise DeepMimicError(f"{path}: 'Frames' holds non-numeric values") from None
    if not np.isfinite(a).all():
        i, k = np.argwhere(~np.isfinite(a))[0]
        raise DeepMimicError(f"{path}: frame {i} value {k} is {a[i, k]} (not finite)")
    dt = float(a[0, 0])
    if not dt > 0:
        raise DeepMimicError(f"{path}: frame 0 duration must be positive, got {dt}")
    skel = deepmimic_skeleton()
    jq = np.empty((len(a), skel.njoint, 4))
    col = 8
    for j, (_, _, _, kind) in enumerate(_TABLE):
        if kind == BALL:
            jq[:, j] = _cq(Q.normalize(a[:, col:col + 4]))
            col += 4
        else:
            jq[:, j] = Q.from_axis_angle(skel.joint_axis[j], a[:, col])
            col += 1
    return MotionClip(fps=snap_fps(1.0 / dt), root_pos=_cv(a[:, 1:4]), root_quat=_cq(Q.normalize(a[:, 4:8])),
                      joint_quat=jq, skeleton=skel, name=path.stem)


def write_deepmimic(clip: MotionClip, path: str | pathlib.Path, loop: str = "wrap") -> pathlib.Path:
    """Write a clip of `deepmimic_skeleton()` (same joint names) as DeepMimic JSON."""
    names = [t[0] for t in _TABLE]
    if clip.skeleton.joint_names != names:
        raise DeepMimicError(f"{path}: clip skeleton is not the DeepMimic humanoid "
                             f"(joints {clip.skeleton.joint_names})")
    cols = [np.full((clip.num_frames, 1), 1.0 / clip.fps), Q.rotate(Q.conj(_YUP_TO_ZUP), clip.root_pos),
            _cq_inv(clip.root_quat)]
    for j, (_, _, _, kind) in enumerate(_TABLE):
        if kind == BALL:
            cols.append(_cq_inv(clip.joint_quat[:, j]))
        else:
            cols.append(Q.swing_twist(clip.joint_quat[:, j], clip.skeleton.joint_axis[j])[1][:, None])
    frames = np.concatenate(cols, axis=1)
    path = pathlib.Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps({"Loop": loop, "Frames": frames.round(9).tolist()}))
    os.replace(tmp, path)
    return path


def pybullet_motion_dir() -> pathlib.Path | None:
    """`pybullet_data/data/motions` when pybullet is installed, else None."""
    try:
        import pybullet_data
    except ImportError:
        return None
    p = pathlib.Path(pybullet_data.getDataPath()) / "data" / "motions"
    return p if p.is_dir() else None


LOCOMOTION_CLIPS = ("humanoid3d_walk.txt", "walker/0walk_forward.txt", "walker/turn_left0.txt",
                    "walker/turn_left1.txt", "walker/turn_right0.txt", "walker/turn_right1.txt")


def deepmimic_locomotion(mirror: bool = True, fps: float | None = 30.0, cycles: int = 1) -> list[MotionClip]:
    """The DeepMimic walk and turn cycles retargeted onto the humanoid: a small real-motion evaluation set.

    Args:
        mirror: also return each clip's mirror image (turn left <-> right), 12 clips instead of 6.
        fps: resample to this rate (None keeps the files' 30 Hz).
        cycles: loop each cycle this many times (the clips are loops; later cycles continue the root).

    Returns:
        Humanoid clips (empty when pybullet is not installed), named after the files.
    """
    from .clip import concatenate
    from .retarget import DEEPMIMIC_MAP, retarget

    folder = pybullet_motion_dir()
    if folder is None:
        return []
    out = []
    for name in LOCOMOTION_CLIPS:
        clip = retarget(read_deepmimic(folder / name), DEEPMIMIC_MAP)
        clip.name = pathlib.Path(name).stem
        if cycles > 1:
            # a loop's last frame is the next cycle's first: overlap the cycles by that one frame
            clip = concatenate([clip] * cycles, blend_frames=1, align=True)
            clip.name = pathlib.Path(name).stem
        if fps is not None and abs(fps - clip.fps) > 1e-9:
            clip = clip.resample(fps)
        out.append(clip)
        if mirror:
            out.append(clip.mirror())
    return out
