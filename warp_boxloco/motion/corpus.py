"""The procedural locomotion corpus: build, store, load, summarise.

On-disk format (version "warp_boxloco.motion.corpus/1"), one folder:

* `index.json`: {"format", "fps", "seed", "minutes", "joint_names", "contact_names", "modes",
  "clips": [{"file", "name", "frames", "seconds"[, "box_width"]}...], "stats", "config"} — written last,
  atomically. Entries with "box_width" are walk-and-carry copies (`--carry-widths`).
* `clip_XXXX.npz`, one per chunk (default 60 s): float32 `root_pos` (T, 3), `root_quat` (T, 4),
  `joint_quat` (T, J, 4) in the humanoid's joint order, bool `contacts` (T, 2) for [lankle, rankle],
  labels `mode` (T,) int8 (index into "modes"), `speed_cmd` (T,), `turn_cmd` (T,), scalar `fps`.

Load with `load_corpus(dir) -> list[MotionClip]` or `load_corpus_qpos(dir, fps=30)` for MuJoCo qpos
arrays. Chunk i is synthesized from `SeedSequence([seed, i])`, so any chunk can be rebuilt alone and a
build interrupted midway resumes from the chunks already on disk.
"""

from __future__ import annotations

import dataclasses
import json
import os
import pathlib
import time

import numpy as np

from .clip import MotionClip
from .io import load_numpy
from .metrics import feet_overlap_frames, foot_metrics, joint_limit_violations, root_rates
from .skeleton import humanoid_skeleton
from .synth import MODES, SYNTH_VERSION, GaitConfig, synthesize_clip

FORMAT = "warp_boxloco.motion.corpus/1"


class CorpusError(ValueError):
    """A corpus folder is missing or malformed; the message names the file."""


def _atomic_write_bytes(path: pathlib.Path, data: bytes) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def save_clip_npz(clip: MotionClip, path: str | pathlib.Path) -> None:
    """Write a clip as a corpus `.npz` (float32, atomically)."""
    import io

    path = pathlib.Path(path)
    buf = io.BytesIO()
    arrays = {"fps": np.float64(clip.fps), "root_pos": clip.root_pos.astype(np.float32),
              "root_quat": clip.root_quat.astype(np.float32), "joint_quat": clip.joint_quat.astype(np.float32),
              "joint_names": np.array(clip.skeleton.joint_names)}
    if clip.contacts is not None:
        arrays["contacts"] = clip.contacts
        arrays["contact_names"] = np.array(clip.contact_names)
    for k, v in clip.labels.items():
        arrays["label_" + k] = v
    np.savez_compressed(buf, **arrays)
    _atomic_write_bytes(path, buf.getvalue())


def load_clip_npz(path: str | pathlib.Path, name: str | None = None) -> MotionClip:
    """Read a clip written by `save_clip_npz` (humanoid skeleton), as float64."""
    path = pathlib.Path(path)
    try:
        z = load_numpy(path)
    except ValueError as exc:  # names the file
        raise CorpusError(str(exc)) from None
    missing = [k for k in ("fps", "root_pos", "root_quat", "joint_quat") if k not in z.files]
    if missing:
        raise CorpusError(f"{path}: not a clip file (missing {', '.join(missing)})")
    skel = humanoid_skeleton()
    names = [str(x) for x in z["joint_names"]] if "joint_names" in z else skel.joint_names
    if names != skel.joint_names:
        raise CorpusError(f"{path}: joint names {names} differ from the humanoid's {skel.joint_names}")
    labels = {k[len("label_"):]: z[k] for k in z.files if k.startswith("label_")}
    try:
        clip = MotionClip(fps=float(z["fps"]), root_pos=z["root_pos"], root_quat=z["root_quat"],
                          joint_quat=z["joint_quat"], skeleton=skel,
                          contacts=z["contacts"] if "contacts" in z else None,
                          contact_names=[str(x) for x in z["contact_names"]] if "contact_names" in z else [],
                          labels=labels, name=name or path.stem)
    except (ValueError, TypeError) as exc:  # inconsistent shapes
        raise CorpusError(f"{path}: {exc}") from None
    bad = clip.first_non_finite_frame()
    if bad is not None:
        raise CorpusError(f"{path}: frame {bad} of {clip.num_frames} is not finite (NaN or infinity)")
    return clip


def _chunk(args: tuple[int, int, float, GaitConfig]) -> MotionClip:
    seed, i, seconds, cfg = args
    return synthesize_clip(seconds, np.random.SeedSequence([seed, i]), cfg, name=f"clip_{i:04d}")


def clip_summary(clip: MotionClip) -> dict[str, object]:
    """Per-clip numbers that pool into the corpus summary."""
    fm = foot_metrics(clip)
    speed, turn = root_rates(clip)
    mode = clip.labels.get("mode", np.zeros(clip.num_frames, np.int8))
    moving = mode != 0
    return {
        "frames": clip.num_frames, "seconds": clip.duration,
        "skate_sum_m_s": fm["skate_sum_m_s"], "skate_count": fm["skate_count"], "penetration_m": fm["penetration_m"],
        "joint_limit_violations": joint_limit_violations(clip),
        "speed_min": float(speed.min()), "speed_max": float(speed.max()),
        "turn_min": float(turn.min()), "turn_max": float(turn.max()),
        "mode_frames": np.bincount(mode.astype(int), minlength=len(MODES)).tolist(),
        "starts": int(np.sum(~moving[:-1] & moving[1:])), "stops": int(np.sum(moving[:-1] & ~moving[1:])),
        "reach_error_max_m": float(np.max(clip.labels.get("reach_error", np.zeros(1)))),
        "feet_overlap_frames": feet_overlap_frames(clip),
        "root_height_min_m": float(clip.root_pos[:, 2].min()),
        "clamped_joint_frames": int(np.sum(clip.labels.get("clamped_joints", np.zeros(1)))),
    }


def pool_summaries(items: list[dict[str, object]]) -> dict[str, object]:
    """The corpus JSON (issue 4's keys plus mode fractions) from per-clip summaries."""
    frames = np.sum([it["mode_frames"] for it in items], axis=0)
    total = float(frames.sum())
    skate = sum(it["skate_sum_m_s"] for it in items) / max(sum(it["skate_count"] for it in items), 1)
    return {
        "minutes": round(sum(it["seconds"] for it in items) / 60.0, 3),
        "clips": len(items),
        "speed_range_m_s": [round(min(it["speed_min"] for it in items), 3),
                            round(max(it["speed_max"] for it in items), 3)],
        "turn_rate_range_deg_s": [round(float(np.degrees(min(it["turn_min"] for it in items))), 1),
                                  round(float(np.degrees(max(it["turn_max"] for it in items))), 1)],
        "foot_skate_cm_s": round(100.0 * skate, 4),
        "penetration_cm_max": round(100.0 * max(it["penetration_m"] for it in items), 4),
        "joint_limit_violations": int(sum(it["joint_limit_violations"] for it in items)),
        "mode_fraction": {m: round(float(frames[k] / total), 4) for k, m in enumerate(MODES)},
        "starts": int(sum(it["starts"] for it in items)),
        "stops": int(sum(it["stops"] for it in items)),
        "reach_error_max_cm": round(100.0 * max(it["reach_error_max_m"] for it in items), 4),
        "feet_overlap_frames": int(sum(it.get("feet_overlap_frames", 0) for it in items)),
        "root_height_min_m": round(min(it.get("root_height_min_m", np.inf) for it in items), 4),
        "clamped_joint_frames": int(sum(it.get("clamped_joint_frames", 0) for it in items)),
    }


def build_corpus(out: str | pathlib.Path, minutes: float = 30.0, seed: int = 0, clip_seconds: float = 60.0,
                 workers: int = 1, cfg: GaitConfig | None = None, progress: bool = True,
                 carry_widths: tuple[float, ...] = ()) -> dict[str, object]:
    """Synthesize a corpus into `out` (resuming from chunks already there) and return its summary.

    Args:
        out: output folder.
        minutes: total length; split into chunks of `clip_seconds`.
        seed: corpus seed.
        clip_seconds: chunk length [s].
        workers: processes (1 = in-process).
        cfg: gait configuration.
        progress: show a tqdm bar.
        carry_widths: box widths [m]; each chunk is also written with the arms in the carry pose for each
            (`clip_XXXX_carryWW.npz`, index entries with "box_width"), the walk-and-carry data.
    """
    from tqdm import tqdm

    from .carry import carry_augment

    cfg = cfg or GaitConfig()
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    n = max(1, int(np.ceil(minutes * 60.0 / clip_seconds - 1e-9)))
    lengths = [min(clip_seconds, minutes * 60.0 - i * clip_seconds) for i in range(n)]
    meta_path = out / "chunks.json"  # per-chunk summaries so far (resume state)
    done: dict[str, dict] = json.loads(meta_path.read_text()) if meta_path.exists() else {}
    widths = tuple(float(w) for w in carry_widths)
    key = json.dumps([SYNTH_VERSION, seed, clip_seconds, dataclasses.asdict(cfg), widths], sort_keys=True, default=str)
    if done.get("_key") != key:
        done = {"_key": key}
    todo = [i for i in range(n) if f"clip_{i:04d}" not in done or not (out / f"clip_{i:04d}.npz").exists()]
    t0 = time.time()
    bar = tqdm(total=n, initial=n - len(todo), desc="corpus", unit="clip", disable=not progress)
    args = [(seed, i, lengths[i], cfg) for i in todo]

    def store(clip: MotionClip) -> None:
        for w in widths:
            carry = carry_augment(clip, w)
            save_clip_npz(carry, out / f"{carry.name}.npz")
            done[carry.name] = {"carry_of": clip.name, "box_width": w,
                                "joint_limit_violations": joint_limit_violations(carry)}
        save_clip_npz(clip, out / f"{clip.name}.npz")
        done[clip.name] = clip_summary(clip)
        _atomic_write_bytes(meta_path, json.dumps(done).encode())
        bar.update(1)

    if workers > 1 and len(args) > 1:
        import multiprocessing as mp

        with mp.get_context("spawn" if os.name == "nt" else "fork").Pool(workers) as pool:
            for clip in pool.imap_unordered(_chunk, args):
                store(clip)
    else:
        for a in args:
            store(_chunk(a))
    bar.close()
    names = [f"clip_{i:04d}" for i in range(n)]
    summary = pool_summaries([done[k] for k in names])
    carry_entries = [(k, w, f"{k}_carry{int(round(w * 100))}") for k in names for w in widths]
    if widths:
        summary["carry_widths_m"] = list(widths)
        summary["carry_clips"] = len(carry_entries)
        summary["joint_limit_violations"] += int(sum(done[c]["joint_limit_violations"] for _, _, c in carry_entries))
    skel = humanoid_skeleton()
    index = {
        "format": FORMAT, "fps": cfg.fps, "seed": seed, "minutes": summary["minutes"],
        "joint_names": skel.joint_names, "contact_names": ["lankle", "rankle"], "modes": list(MODES),
        "clips": [{"file": f"{k}.npz", "name": k, "frames": done[k]["frames"], "seconds": done[k]["seconds"]}
                  for k in names]
        + [{"file": f"{c}.npz", "name": c, "frames": done[k]["frames"], "seconds": done[k]["seconds"], "box_width": w}
           for k, w, c in carry_entries],
        "stats": summary, "config": dataclasses.asdict(cfg),
    }
    _atomic_write_bytes(out / "index.json", json.dumps(index, indent=1, default=str).encode())
    summary["build_seconds"] = round(time.time() - t0, 2)
    return summary


def _index(path: pathlib.Path) -> dict:
    f = path / "index.json"
    if not f.exists():
        raise CorpusError(f"{f}: no corpus index (build one with `python -m warp_boxloco.motion corpus`)")
    try:
        index = json.loads(f.read_text())
    except json.JSONDecodeError as exc:
        raise CorpusError(f"{f}: invalid JSON at line {exc.lineno}: {exc.msg}") from exc
    if index.get("format") != FORMAT:
        raise CorpusError(f"{f}: format {index.get('format')!r} is not {FORMAT!r}")
    return index


def _select(entry: dict, box_width: float | str | None) -> bool:
    w = entry.get("box_width")
    if box_width == "all":
        return True
    if box_width is None:
        return w is None
    return w is not None and abs(float(w) - float(box_width)) < 1e-9


def load_corpus(path: str | pathlib.Path, box_width: float | str | None = None) -> list[MotionClip]:
    """Clips of a corpus folder, in index order (float64 humanoid clips with contacts and labels).

    Args:
        path: corpus folder (`python -m warp_boxloco.motion corpus`), a folder of the user's own motion
            files without index.json (`MOTION_SUFFIXES`: retargeted onto the humanoid, `_load_motion_files`),
            or one such file.
        box_width: None = the walking clips; a width [m] = the walk-and-carry clips of that box width;
            "all" = every clip.
    """
    path = pathlib.Path(path)
    if path.is_file():
        if path.name.lower().endswith(MOTION_SUFFIXES):
            return _load_motion_files(path.parent, [path], box_width)
        raise CorpusError(f"{path}: not a corpus folder or a motion file (a folder, or one of "
                          f"{', '.join(MOTION_SUFFIXES)})")
    if not path.is_dir():
        raise CorpusError(f"{path / 'index.json'}: no corpus folder here (build one with `python -m "
                          "warp_boxloco.motion corpus`, or give a folder of motion files)")
    if not (path / "index.json").exists():
        files = sorted(p for p in path.iterdir() if p.is_file() and p.name.lower().endswith(MOTION_SUFFIXES))
        if files:
            return _load_motion_files(path, files, box_width)
    index = _index(path)
    return [load_clip_npz(path / c["file"], c["name"]) for c in index["clips"] if _select(c, box_width)]


MOTION_SUFFIXES = (".bvh", ".txt", ".json", ".npz", ".npy")
"""Files a plain corpus folder (one without index.json) may hold: anything `io.read_clip` reads."""


def _load_motion_files(folder: pathlib.Path, files: list[pathlib.Path], box_width: float | str | None
                       ) -> list[MotionClip]:
    """A folder of the user's own clips (BVH, DeepMimic, AMASS, our npz, qpos npy) as walking clips on the
    humanoid: retargeted (a `retarget.map` in the folder overrides the built-in BVH map), resampled to 30 fps,
    foot contacts from geometry (`metrics.height_contacts`) where the file has none. Such clips carry no
    box labels, so a carry selection (`box_width` a width) is empty."""
    from .io import read_clip
    from .metrics import height_contacts

    if box_width not in (None, "all"):
        return []
    map_file = folder / "retarget.map" if (folder / "retarget.map").exists() else None
    names = humanoid_skeleton().joint_names
    clips = []
    for f in files:
        try:
            clip = read_clip(f, fps=30.0, retarget=True, map_file=map_file)
        except (ValueError, OSError, KeyError) as exc:
            msg = str(exc)
            raise CorpusError(msg if str(f) in msg else f"{f}: {msg}") from None
        if clip.skeleton.joint_names != names:
            raise CorpusError(f"{f}: its skeleton ({len(clip.skeleton.joint_names)} joints) did not retarget onto "
                              f"the humanoid: give a {folder / 'retarget.map'} (see retarget.RetargetMap.parse)")
        if clip.num_frames < 2:
            raise CorpusError(f"{f}: {clip.num_frames} frame(s): a clip needs at least 2")
        if clip.contacts is None:
            clip.contacts = height_contacts(clip)
            clip.contact_names = ["lankle", "rankle"]
        clip.name = clip.name or f.stem
        clips.append(clip)
    return clips


def load_corpus_qpos(path: str | pathlib.Path, fps: float = 30.0, box_width: float | str | None = None
                     ) -> list[np.ndarray]:
    """MuJoCo qpos arrays (T, 77) of the selected corpus clips (see `load_corpus`), resampled to `fps`."""
    out = []
    for clip in load_corpus(path, box_width):
        if abs(clip.fps - fps) > 1e-9:
            clip = clip.resample(fps)
        out.append(clip.to_qpos())
    return out


def synthesize_corpus(minutes: float = 1.0, seed: int = 0, clip_seconds: float = 30.0,
                      cfg: GaitConfig | None = None) -> list[MotionClip]:
    """A small in-memory corpus (no files) for tests of other packages: 1 minute takes well under a second."""
    cfg = cfg or GaitConfig()
    n = max(1, int(np.ceil(minutes * 60.0 / clip_seconds - 1e-9)))
    return [_chunk((seed, i, min(clip_seconds, minutes * 60.0 - i * clip_seconds), cfg)) for i in range(n)]
