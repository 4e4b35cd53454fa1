"""Reading and writing clips by file extension (the `motion stats` / `motion convert` commands).

| extension | read | write |
|---|---|---|
| `.bvh` | any skeleton (`bvh.read_bvh`) | any skeleton |
| `.txt`, `.json` | DeepMimic motion JSON | DeepMimic skeleton only |
| `.amass.npz`, or an `.npz` with `poses`/`root_orient` | AMASS-style SMPL | SMPL skeleton only |
| `.npz` with `joint_quat` | our corpus clip format | humanoid |
| `.npy` | humanoid MuJoCo qpos (T, 77) at `fps` (default 30) | humanoid qpos |

A BVH with exactly the humanoid's joint names (our own export) always comes back on the MJCF skeleton.
`read_clip(..., retarget=True)` brings a foreign skeleton onto the humanoid: DeepMimic and SMPL with
their built-in maps, any other BVH with `map_file`
(the editable table format of `retarget.RetargetMap.parse`) or else the built-in Mixamo-style `BVH_MAP`.
"""

from __future__ import annotations

import pathlib
import zipfile

import numpy as np

from .clip import MotionClip


def load_numpy(path: pathlib.Path):
    """`np.load` of a user's .npz/.npy, or a ValueError naming the file (never unpickles); corpus clips too."""
    try:
        with open(path, "rb") as f:
            magic = f.read(6)
    except OSError as e:
        raise ValueError(f"{path}: cannot read ({e.strerror})") from None
    if not magic.startswith((b"PK", b"\x93NUMPY")):  # numpy would try pickle and blame "pickled data"
        raise ValueError(f"{path}: not a NumPy .npz/.npy file (neither a zip archive nor .npy data)")
    try:
        return np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError, zipfile.BadZipFile) as e:
        raise ValueError(f"{path}: not a NumPy .npz/.npy file ({e})") from None


def read_clip(path: str | pathlib.Path, fps: float | None = None, retarget: bool = False,
              map_file: str | pathlib.Path | None = None) -> MotionClip:
    """Read any supported clip file; optionally retarget to the humanoid and resample to `fps`."""
    from . import retarget as rt

    path = pathlib.Path(path)
    name = path.name.lower()
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such file")
    rmap = None
    if name.endswith(".bvh"):
        from .bvh import read_bvh
        from .skeleton import humanoid_skeleton

        clip = read_bvh(path)
        if set(clip.skeleton.joint_names) == set(humanoid_skeleton().joint_names):
            clip = rt.to_humanoid(clip)  # our own export: back onto the MJCF skeleton (hinges, feet)
        elif retarget:
            rmap = rt.RetargetMap.parse(pathlib.Path(map_file).read_text(), str(map_file)) if map_file else rt.BVH_MAP
    elif name.endswith((".txt", ".json")):
        from .deepmimic import read_deepmimic

        clip = read_deepmimic(path)
        rmap = rt.DEEPMIMIC_MAP
    elif name.endswith(".npz"):
        with load_numpy(path) as z:
            keys = set(z.files)
        if "joint_quat" in keys:
            from .corpus import load_clip_npz

            clip = load_clip_npz(path)
        else:
            from .amass import AMASS_MAP_TEXT, read_amass

            clip = read_amass(path)
            rmap = rt.RetargetMap.parse(AMASS_MAP_TEXT, "AMASS_MAP")
    elif name.endswith(".npy"):
        qpos = load_numpy(path)
        try:
            clip = MotionClip.from_qpos(qpos, fps or 30.0, name=path.stem)
        except ValueError as e:  # the wrong shape for the humanoid
            raise ValueError(f"{path}: {e}") from None
    else:
        raise ValueError(f"{path}: unknown motion format (use .bvh, .txt/.json, .npz, .npy)")
    bad = clip.first_non_finite_frame()
    if bad is not None:
        raise ValueError(f"{path}: frame {bad} of {clip.num_frames} is not finite (NaN or infinity)")
    if retarget and rmap is not None:
        if map_file and not name.endswith(".bvh"):
            rmap = rt.RetargetMap.parse(pathlib.Path(map_file).read_text(), str(map_file))
        try:
            clip = rt.retarget(clip, rmap)
        except rt.RetargetError as e:
            hint = "" if map_file else "; a skeleton with other joint names needs a map: --map FILE, lines of " \
                "'target ... <- source'"
            raise rt.RetargetError(f"{path}: {e}{hint}") from None
    if fps is not None and abs(clip.fps - fps) > 1e-9:
        clip = clip.resample(fps)
    return clip


def write_clip(clip: MotionClip, path: str | pathlib.Path) -> pathlib.Path:
    """Write a clip in the format given by the extension (see the module table); returns the path."""
    path = pathlib.Path(path)
    name = path.name.lower()
    path.parent.mkdir(parents=True, exist_ok=True)
    if name.endswith(".bvh"):
        from .bvh import write_bvh

        return write_bvh(clip, path)
    if name.endswith((".txt", ".json")):
        from .deepmimic import write_deepmimic

        return write_deepmimic(clip, path)
    if name.endswith(".amass.npz"):
        from .amass import write_amass

        return write_amass(clip, path)
    if name.endswith(".npz"):
        from .corpus import save_clip_npz

        save_clip_npz(clip, path)
        return path
    if name.endswith(".npy"):
        import os

        tmp = path.with_name(path.stem + ".tmp.npy")
        np.save(tmp, clip.to_qpos())
        os.replace(tmp, path)
        return path
    raise ValueError(f"{path}: unknown output format (use .bvh, .txt/.json, .amass.npz, .npz, .npy)")
