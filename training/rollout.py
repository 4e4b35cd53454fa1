"""Animate a trained walk policy: ``python -m training.rollout --checkpoint policies/walk/policy.pt --out walk.usd``.

The policy (its mean action, as `training.eval` tracks) drives the simulated humanoid along a reference for up
to ``--seconds``, and the simulated motion is written as a USD stage (`usd.animation.write_animation`: one
animated prim per body, opens in usdview, Blender, Houdini, Omniverse), with the `Recording` beside it as
``.npz`` (``python -m usd.animation`` converts it again) and, on request, a UsdSkel stage, a BVH file and a
pyvista preview (``--preview walk.mp4`` or ``.png``).

The reference is a clip of the checkpoint's corpus (default: its first held-out clip, one it never trained on),
from ``--start`` seconds in, or with ``--straight`` the motion-matching straight walk of paper 7.4 (1 s standing,
then 0.8 m/s along +x), or with ``--diffusion-walk SEED:INDEX`` one of the diffusion straight walks the report
tracks (`training.eval.straight_walk_clips`: the 32 walks of ``training.eval --seed SEED``), to watch a walk the
evaluation counts as a fall. The rollout stops early where the character falls (as in training: root height, tilt
or heading); the printed summary says so. The last printed line is that summary as JSON.
"""

from __future__ import annotations

import dataclasses
import os
import pathlib
import sys
from typing import Any

import numpy as np
import torch


@dataclasses.dataclass(frozen=True)
class RolloutConfig:
    """Rollout settings."""

    checkpoint: str
    """policy.pt, policy_best.pt or checkpoint.pt of a walk run."""
    out: str = "runs/walk/policy_rollout.usd"
    """USD stage to write (.usd crate or .usda text); the recording goes beside it as .npz."""
    clip: str | None = None
    """Reference clip by name (a clip of the checkpoint's corpus); None: the first held-out clip."""
    start: float = 0.0
    """Seconds into the clip where the rollout starts."""
    seconds: float = 10.0
    """Longest rollout [s]."""
    straight: bool = False
    """Track the motion-matching straight walk at 0.8 m/s (paper 7.4) instead of a corpus clip."""
    diffusion_walk: str | None = None
    """SEED:INDEX: track walk INDEX (0-31) of the evaluation's diffusion straight walks at 0.8 m/s with sampler
    seed SEED (training.eval --seed SEED, 32 walks of 10 s) instead of a corpus clip."""
    diffusion_checkpoint: str | None = None
    """Motion-diffusion checkpoint of --diffusion-walk (None: training/diffusion/checkpoints/diffusion.pt)."""
    skel: bool = False
    """Also write <stem>.skel<ext> (UsdSkel)."""
    bvh: bool = False
    """Also write <stem>.bvh."""
    preview: str | None = None
    """Also render a pyvista preview of the stage: a .png (middle frame), .gif or .mp4 path."""
    device: str = "cpu"
    """cpu, cuda or cuda:N."""
    json: bool = False
    """Print only the JSON line."""


def _diffusion_walk(r: RolloutConfig) -> tuple[Any, str]:
    """The --diffusion-walk reference clip and its description (ValueError naming the problem; a missing
    diffusion checkpoint is `MotionGenerator.load`'s FileNotFoundError, naming the file)."""
    from training.diffusion.longform import MotionGenerator
    from training.eval import EvalConfig, straight_walk_clips

    n, seconds = EvalConfig.nworld, EvalConfig.seconds  # the set the evaluation's report tracks by default
    try:
        seed, index = (int(v) for v in str(r.diffusion_walk).split(":"))
    except ValueError:
        raise ValueError(f"--diffusion-walk {r.diffusion_walk!r}: expected SEED:INDEX, say 0:11") from None
    if not 0 <= index < n:
        raise ValueError(f"--diffusion-walk {r.diffusion_walk}: INDEX must be in 0..{n - 1}")
    gen = MotionGenerator.load(r.diffusion_checkpoint, device="cpu")
    # the whole set, as the evaluation draws it: a walk's sampler noise depends on the batch it was drawn in
    clip = straight_walk_clips(gen, n, seconds, seed)[index]
    return clip, f"diffusion straight walk {index} of seed {seed}, 0.8 m/s"


def _start_frame(lib: Any, r: RolloutConfig) -> tuple[int, int]:
    """Library frame to start from and the clip's index (ValueError naming the choices for a bad clip/start)."""
    names = list(lib.names)
    if r.clip is None:
        held = np.nonzero(lib.heldout)[0]
        c = int(held[0]) if len(held) else 0
    elif r.clip in names:
        c = names.index(r.clip)
    else:
        shown = ", ".join(names[:12]) + (" ..." if len(names) > 12 else "")
        raise ValueError(f"{r.checkpoint}: no clip {r.clip!r} in its corpus ({len(names)} clips: {shown})")
    first, last = int(lib.clip_start[c]), int(lib.clip_end[c])
    frame = first + int(round(r.start * lib.fps))
    if r.start < 0 or frame >= last:
        raise ValueError(
            f"--start {r.start} s is outside clip {names[c]} ({(last - first + 1) / lib.fps:.1f} s long)"
        )
    return frame, c


@torch.no_grad()
def rollout(r: RolloutConfig) -> dict[str, Any]:
    """Record the rollout of `r.checkpoint` and write its files; returns the summary."""
    from training.envs.record import record_rollout
    from training.eval import _library_from_clips, _make_env, load_policy, motion_matching_straight_walk
    from training.runner import make_library, resolve_device

    if not r.seconds > 0:
        raise ValueError(f"--seconds must be positive, got {r.seconds}")
    chosen = [flag for flag, on in (("--straight", r.straight), ("--diffusion-walk", r.diffusion_walk is not None),
                                    ("--clip", r.clip is not None)) if on]
    if len(chosen) > 1:
        raise ValueError(f"{' and '.join(chosen)} each choose the reference: pass one of them")
    device = resolve_device(r.device)
    cfg, policy, norm, _ = load_policy(r.checkpoint, device)
    if r.straight or r.diffusion_walk is not None:  # a generated walk: no reference library of the corpus
        from training.envs.reference import Topology
        from warp_boxloco.mjcf import load_spec

        if r.straight:
            clip, source = motion_matching_straight_walk(cfg, r.seconds), "motion-matching straight walk, 0.8 m/s"
        else:
            clip, source = _diffusion_walk(r)
        lib = _library_from_clips([clip], Topology.from_spec(load_spec()))
        frame = int(lib.clip_start[0])
    else:
        _, lib = make_library(cfg, generated=False)  # corpus clips (--clip names one of them)
        frame, c = _start_frame(lib, r)
        held = " (held out)" if lib.heldout[c] else ""
        source = f"corpus clip {lib.names[c]} from {r.start:g} s{held}"
    env = _make_env(cfg, lib, 1, device)
    rec, info = record_rollout(env, policy, norm, r.seconds, start_frames=torch.tensor([frame], device=env.obs.device))
    out = pathlib.Path(r.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    from usd.animation import write_animation_files

    files = [os.fspath(out.with_suffix(".npz"))]
    rec.save(files[0])
    files += write_animation_files(rec, os.fspath(out), skel=r.skel, bvh=r.bvh)
    if r.preview:
        from usd.preview import render

        render(os.fspath(out), r.preview, progress=not r.json)
        files.append(r.preview)
    return {"checkpoint": r.checkpoint, "reference": source, **info, "frames": rec.num_frames, "files": files}


def main(argv: list[str] | None = None) -> int:
    """Entry point; the last printed line is the summary as JSON."""
    from training import checkpoint as ckpt
    from training.config import parse_cli, report_cli

    argv = list(sys.argv[1:] if argv is None else argv)
    r = parse_cli(RolloutConfig, argv, "python -m training.rollout", "Animate a trained walk policy as USD.")
    return report_cli(lambda: rollout(r), r.json, (ValueError, ckpt.CheckpointError, OSError))


if __name__ == "__main__":
    sys.exit(main())
