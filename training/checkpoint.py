"""Atomic, validated checkpoints of training runs.

A checkpoint is one `torch.save` file written to ``NAME.tmp`` in the target folder and moved over the
old one with `os.replace`, so a crash never leaves a half-written checkpoint and never loses the
previous one. Loading checks the format, the task and the config and raises `CheckpointError`
(a ValueError) naming the file and the problem.
"""

from __future__ import annotations

import dataclasses
import json
import os
import pathlib
from typing import Any

import torch

FORMAT = "warp_boxloco-checkpoint-1"


class CheckpointError(ValueError):
    """A checkpoint that cannot be read or does not fit the requested run."""


def set_aside_earlier_run(out: str | os.PathLike, markers: tuple[str, ...]) -> pathlib.Path | None:
    """Rename a folder holding an earlier run (any of the files `markers`) to the first free `<out>.<k>`, so a
    new run (not a resume) into it neither overwrites that run's checkpoint nor appends to its log; returns the
    new name (None: nothing there).

    Raises:
        CheckpointError: `out` is the working directory (which cannot be renamed from inside).
    """
    out = pathlib.Path(out)
    if not any((out / m).exists() for m in markers):
        return None
    if out.resolve() == pathlib.Path.cwd().resolve():
        raise CheckpointError(f"{out}: holds an earlier run ({', '.join(markers)}); resume it or give another --out")
    k = 1
    while out.with_name(f"{out.name}.{k}").exists():
        k += 1
    moved = out.with_name(f"{out.name}.{k}")
    os.replace(out, moved)
    return moved


def save_atomic(obj: dict[str, Any], path: str | os.PathLike) -> int:
    """Write `obj` with torch.save to `path` atomically; returns the file size in bytes."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        torch.save({"format": FORMAT, **obj}, f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    return path.stat().st_size


def write_json_atomic(obj: object, path: str | os.PathLike) -> None:
    """Write JSON to `path` atomically (tmp + os.replace)."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(obj, indent=2, default=str) + "\n")
    os.replace(tmp, path)


def load(path: str | os.PathLike, task: str, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Read and check a checkpoint.

    Args:
        path: checkpoint file.
        task: the task the caller trains or evaluates ("walk", ...).
        map_location: torch device for the loaded tensors.

    Raises:
        CheckpointError: missing file, unreadable/corrupt file, foreign format, other task.
    """
    path = pathlib.Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint file")
    try:
        obj = torch.load(path, map_location=map_location, weights_only=False)
    except Exception as exc:  # noqa: BLE001 - any unpickling/zip failure means a corrupt file
        raise CheckpointError(f"{path}: not a readable checkpoint ({type(exc).__name__}: {exc})") from None
    if not isinstance(obj, dict) or obj.get("format") != FORMAT:
        raise CheckpointError(
            f"{path}: not a warp_boxloco checkpoint (format "
            f"{obj.get('format') if isinstance(obj, dict) else type(obj).__name__!r})"
        )
    if obj.get("task") != task:
        raise CheckpointError(f"{path}: checkpoint of task {obj.get('task')!r}, expected {task!r}")
    return obj


def config_dict(cfg: object) -> dict[str, Any]:
    """Plain-dict form of a (nested) dataclass config."""
    return dataclasses.asdict(cfg)


def check_config(
    path: str | os.PathLike,
    saved: dict[str, Any],
    current: dict[str, Any],
    defaults: dict[str, Any],
    free: frozenset[str],
) -> dict[str, Any]:
    """Merge a saved config with the command line of a resumed run.

    Fields in `free` come from `current`. Every other field takes the saved value; a field the user
    set to something other than both the default and the saved value is a conflict.

    Returns:
        The merged config dict.

    Raises:
        CheckpointError: listing the conflicting fields.
    """
    merged, conflicts = {}, []

    def walk(s: Any, c: Any, d: Any, prefix: str) -> Any:
        if isinstance(s, dict) and isinstance(c, dict):
            # a field the checkpoint predates takes the command line's value
            return {
                k: walk(s[k], c[k], d.get(k) if isinstance(d, dict) else None, f"{prefix}{k}.") if k in s else c[k]
                for k in c
            }
        if c != s and c != d:
            conflicts.append(f"{prefix[:-1]}: checkpoint {s!r}, command line {c!r}")
        return s

    for k, c in current.items():
        if k in free:
            merged[k] = c
        elif k not in saved:
            merged[k] = c
        else:
            merged[k] = walk(saved[k], c, defaults.get(k), f"{k}.")
    if conflicts:
        raise CheckpointError(f"{path}: the checkpoint does not match this run's config:\n  " + "\n  ".join(conflicts))
    return merged
