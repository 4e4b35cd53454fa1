"""`python -m warp_boxloco.motion {corpus,stats,convert,render,fit-style}`: corpus, summaries, conversion, previews.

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
    from .style import fit_style, validate_style, write_style
    from .synth import STYLE_JSON

    folder = args.motions or pybullet_motion_dir()
    if folder is None:
        print("error: pybullet is not installed and no --motions folder was given", file=sys.stderr)
        return 2
    from .synth import _style_file

    doc = fit_style(folder)
    out = write_style(doc, args.out or STYLE_JSON)
    _style_file.cache_clear()  # validate the synthesizer with the style just written
    doc["validation_rms"] = validate_style(folder)
    write_style(doc, out)
    print(json.dumps({"output": str(out), **doc["fitted"]}))
    return 0


def pyvista_strip(clip, out: str, frames: int = 6, size: tuple[int, int] = (480, 560)) -> dict:  # noqa: ANN001
    """Render `frames` evenly spaced frames of a humanoid clip with the USD package's pyvista preview.

    The clip becomes a `Recording` (FK poses of the MJCF bodies and their shapes; a "box_pos" label adds
    the box), is written as a USD Xform animation and rendered off-screen; the frames are placed side by
    side in one PNG. Returns {"out", "frames", "seconds"}.
    """
    import os
    import tempfile
    import time

    import imageio.v3 as iio
    import numpy as np

    from usd.animation import write_animation
    from usd.preview import Previewer

    from ..mjcf import load_spec
    from ..recording import Recording, Shape, shapes_from_spec

    t0 = time.perf_counter()
    names, parents, shapes = shapes_from_spec(load_spec())
    if names != clip.skeleton.body_names:
        raise ValueError(f"{clip.name}: pyvista strips need a humanoid clip (bodies {clip.skeleton.body_names[:3]}...)")
    xpos, xquat = clip.fk()
    objects = {}
    if "box_pos" in clip.labels:  # the pick-up / put-down reference: its box and platform
        box_size = clip.labels["box_size"][0]
        objects = dict(object_names=["box"], object_pos=clip.labels["box_pos"][:, None],
                       object_quat=clip.labels["box_quat"][:, None],
                       object_shapes=[Shape("box", 0.5 * box_size, rgba=[0.85, 0.65, 0.35, 1])])
        h = float(clip.labels["platform_height"][0])
        start = clip.labels["box_pos"][0] if clip.labels["phase"][0] == 0 else clip.labels["box_pos"][-1]
        if h > 1e-3:
            objects["static_shapes"] = [("platform", Shape("box", [0.25, 0.35, 0.5 * h], [start[0], start[1], 0.5 * h],
                                                           rgba=[0.55, 0.55, 0.6, 1]))]
    rec = Recording(clip.fps, names, parents, xpos, xquat, shapes, name=clip.name or "clip", **objects)
    idx = np.linspace(0, clip.num_frames - 1, frames).round().astype(int)
    with tempfile.TemporaryDirectory() as tmp:
        usd_path = os.path.join(tmp, "clip.usd")
        write_animation(rec, usd_path)
        pv_ = Previewer(usd_path, size, False)
        try:
            images = []
            for f in idx:
                pv_.show(int(pv_.start + f))
                images.append(pv_.image())
        finally:
            pv_.close()
    strip = np.concatenate(images, axis=1)
    tmp_png = out + ".tmp.png"
    iio.imwrite(tmp_png, strip)
    os.replace(tmp_png, out)
    return {"out": out, "frames": [int(i) for i in idx], "seconds": round(time.perf_counter() - t0, 2)}


def _render(args: argparse.Namespace) -> int:
    import pathlib

    if args.gallery:
        from .gallery import gallery_clips

        out = pathlib.Path(args.gallery)
        out.mkdir(parents=True, exist_ok=True)
        res = [pyvista_strip(c, str(out / f"{name}_pyvista.png"), frames=args.frames)
               for name, (c, _, _) in gallery_clips().items()]
        print(json.dumps({"outputs": [r["out"] for r in res], "seconds": sum(r["seconds"] for r in res)}))
        return 0
    if not args.file or not args.out:
        print("error: render needs FILE and --out (or --gallery DIR)", file=sys.stderr)
        return 2
    from .io import read_clip

    clip = read_clip(args.file, retarget=True)
    print(json.dumps(pyvista_strip(clip, args.out, frames=args.frames)))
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
    s = sub.add_parser("stats", help="summary statistics of a clip (.bvh, .txt/.json DeepMimic, .npz corpus or AMASS, "
                                     ".npy qpos)")
    s.add_argument("file")
    s.add_argument("--fps", type=float, default=None, help="resample to this rate first")
    v = sub.add_parser("convert", help="convert a clip between formats (by extension)")
    v.add_argument("input")
    v.add_argument("output")
    v.add_argument("--fps", type=float, default=None)
    v.add_argument("--retarget", action="store_true", help="retarget a foreign skeleton to the humanoid")
    v.add_argument("--map", default=None, help="retarget map file ('target ... <- source' lines)")
    r = sub.add_parser("render", help="pyvista strip of a clip's frames (needs usd-core and pyvista)")
    r.add_argument("file", nargs="?", default=None)
    r.add_argument("--out", default=None, help="output .png")
    r.add_argument("--frames", type=int, default=6)
    r.add_argument("--gallery", default=None, help="render the docs gallery clips into this folder instead")
    f = sub.add_parser("fit-style", help="fit the synthesizer's style to the DeepMimic walk/turn clips")
    f.add_argument("--motions", default=None, help="DeepMimic motions folder (default: pybullet_data's)")
    f.add_argument("--out", default=None, help="output JSON (default: the shipped assets/motion/gait_style.json)")
    args = p.parse_args(argv)
    try:
        commands = {"corpus": _corpus, "stats": _stats, "convert": _convert, "fit-style": _fit_style, "render": _render}
        return commands[args.cmd](args)
    except (ValueError, FileNotFoundError) as exc:  # our readers raise ValueError subclasses with file and line
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
