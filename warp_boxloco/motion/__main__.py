"""`python -m warp_boxloco.motion {corpus,stats,convert,fit-style}`: gait corpus, clip summaries, conversion.

Each command prints a JSON object as its last line.
"""

from __future__ import annotations

import argparse
import json
import sys


def _corpus(args: argparse.Namespace) -> int:
    from .corpus import build_corpus

    widths = tuple(float(w) for w in args.carry_widths.split(",") if w.strip()) if args.carry_widths else ()
    summary = build_corpus(args.out, minutes=args.minutes, seed=args.seed, clip_seconds=args.clip_seconds,
                           workers=args.workers, progress=not args.quiet, carry_widths=widths)
    print(json.dumps(summary))
    return 0


def _stats(args: argparse.Namespace) -> int:
    from .io import read_clip
    from .metrics import clip_stats

    clip = read_clip(args.file, fps=args.fps)
    print(json.dumps(clip_stats(clip)))
    return 0


def _convert(args: argparse.Namespace) -> int:
    from .io import read_clip, write_clip

    clip = read_clip(args.input, fps=args.fps, retarget=args.retarget, map_file=args.map)
    out = write_clip(clip, args.output)
    print(json.dumps({"input": args.input, "output": str(out), "frames": clip.num_frames, "fps": clip.fps,
                      "joints": clip.skeleton.njoint}))
    return 0


def _fit_style(args: argparse.Namespace) -> int:
    from .deepmimic import pybullet_motion_dir
    from .style import fit_style, write_style
    from .synth import STYLE_JSON

    folder = args.motions or pybullet_motion_dir()
    if folder is None:
        print("error: pybullet is not installed and no --motions folder was given", file=sys.stderr)
        return 2
    doc = fit_style(folder)
    out = write_style(doc, args.out or STYLE_JSON)
    print(json.dumps({"output": str(out), **doc["fitted"]}))
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the process exit code."""
    p = argparse.ArgumentParser(prog="python -m warp_boxloco.motion", description=__doc__)
    sub = p.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("corpus", help="synthesize the procedural locomotion corpus")
    c.add_argument("--minutes", type=float, default=30.0)
    c.add_argument("--seed", type=int, default=0)
    c.add_argument("--out", required=True)
    c.add_argument("--clip-seconds", type=float, default=60.0)
    c.add_argument("--workers", type=int, default=1, help="processes (1 is fastest for <= 1 h: a chunk takes ~0.3 s)")
    c.add_argument("--quiet", action="store_true", help="no progress bar")
    c.add_argument("--carry-widths", default="", help="also write walk-and-carry copies, e.g. 0.3,0.4,0.5 [m]")
    s = sub.add_parser("stats", help="summary statistics of a clip (.bvh, .json DeepMimic, .npz corpus/AMASS, .qpos.npy)")
    s.add_argument("file")
    s.add_argument("--fps", type=float, default=None, help="resample to this rate first")
    v = sub.add_parser("convert", help="convert a clip between formats (by extension)")
    v.add_argument("input")
    v.add_argument("output")
    v.add_argument("--fps", type=float, default=None)
    v.add_argument("--retarget", action="store_true", help="retarget a foreign skeleton to the humanoid")
    v.add_argument("--map", default=None, help="retarget map file ('target ... <- source' lines)")
    f = sub.add_parser("fit-style", help="fit the synthesizer's style to the DeepMimic walk/turn clips")
    f.add_argument("--motions", default=None, help="DeepMimic motions folder (default: pybullet_data's)")
    f.add_argument("--out", default=None, help="output JSON (default: the shipped assets/motion/gait_style.json)")
    args = p.parse_args(argv)
    try:
        return {"corpus": _corpus, "stats": _stats, "convert": _convert, "fit-style": _fit_style}[args.cmd](args)
    except (ValueError, FileNotFoundError) as exc:  # our readers raise ValueError subclasses with file and line
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
