"""Off-screen previews of animation files with pyvista: `python -m usd.preview ANIM.usd --out x.mp4|.gif|.png`.

Renders every Mesh of an Xform-animation stage (as written by `usd.animation.write_animation`) with
its per-frame world transform, a ground grid, light-kit shading, the planned paths (BasisCurves) as
tubes, and a camera that follows the character's root. Headless: VTK picks EGL (no X server needed);
set VTK_DEFAULT_OPENGL_WINDOW=vtkOSOpenGLRenderWindow to use OSMesa instead.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

BACKGROUND = (1.0, 1.0, 1.0)
CAMERA_OFFSET = np.array([-3.2, -3.6, 2.4])  # [m] from the followed root


def _headless_env() -> None:
    """Pick an off-screen OpenGL window before VTK loads (EGL unless the user chose one or X exists)."""
    if not os.environ.get("DISPLAY"):
        os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    os.environ.setdefault("PYVISTA_OFF_SCREEN", "true")


class PreviewError(ValueError):
    """A stage that cannot be previewed (missing, not an Xform animation); names the file."""


def _load(path: str):
    """Meshes (PolyData, colour, prim, animated?) and curves of an animation stage."""
    from pxr import UsdGeom, UsdSkel

    from usd.stage_file import open_stage

    stage = open_stage(path, PreviewError)
    import pyvista as pv

    meshes, curves, root = [], [], None
    for prim in stage.Traverse():
        if prim.IsA(UsdSkel.Root):
            raise PreviewError(f"{path}: UsdSkel stages are not previewed; render the Xform animation file")
        if prim.IsA(UsdGeom.Mesh):
            m = UsdGeom.Mesh(prim)
            pts = np.array(m.GetPointsAttr().Get(), dtype=np.float64)
            counts = np.array(m.GetFaceVertexCountsAttr().Get())
            idx = np.array(m.GetFaceVertexIndicesAttr().Get())
            faces = np.concatenate(
                [
                    np.concatenate([[c], idx[o : o + c]])
                    for c, o in zip(counts, np.cumsum(counts) - counts, strict=False)
                ]
            )
            color = m.GetDisplayColorAttr().Get()
            rgb = tuple(map(float, color[0])) if color else (0.7, 0.7, 0.7)
            animated = any(
                UsdGeom.Xformable(p).TransformMightBeTimeVarying() for p in _ancestors(prim) if p.IsA(UsdGeom.Xformable)
            )
            meshes.append((pv.PolyData(pts, faces.astype(np.int64)), rgb, prim, animated))
        elif prim.IsA(UsdGeom.BasisCurves):
            pts = np.array(UsdGeom.BasisCurves(prim).GetPointsAttr().Get(), dtype=np.float64)
            curves.append(pts)
    char = stage.GetPrimAtPath("/World/Character")
    if char and char.GetChildren():
        root = char.GetChildren()[0]
    return stage, meshes, curves, root


def _ancestors(prim):
    while prim and not prim.IsPseudoRoot():
        yield prim
        prim = prim.GetParent()


def _grid_lines(half: float, step: float = 1.0):
    import pyvista as pv

    ticks = np.arange(-half, half + 1e-9, step)
    pts, lines = [], []
    for t in ticks:
        for a, b in (((t, -half), (t, half)), ((-half, t), (half, t))):
            lines.append([2, len(pts), len(pts) + 1])
            pts += [(*a, 0.002), (*b, 0.002)]
    return pv.PolyData(np.array(pts, float), lines=np.concatenate(lines))


class Previewer:
    """Keeps a pyvista Plotter with one actor per mesh; `show(frame)` poses them and moves the camera."""

    def __init__(self, path: str, size: tuple[int, int] = (800, 608), shadows: bool = False) -> None:
        _headless_env()
        import pyvista as pv
        from pxr import UsdGeom

        self.stage, meshes, curves, self.root = _load(path)
        self.start = int(self.stage.GetStartTimeCode())
        self.end = int(self.stage.GetEndTimeCode())
        self.fps = float(self.stage.GetFramesPerSecond())
        # No anti-aliasing: 8x MSAA (pyvista default) costs ~3x and FXAA ~7x per frame on software OpenGL.
        import copy

        theme = copy.deepcopy(pv.global_theme)
        theme.multi_samples = 1
        self.pl = pv.Plotter(off_screen=True, window_size=list(size), theme=theme)
        self.pl.set_background(BACKGROUND)
        self.actors = []
        for poly, rgb, prim, animated in meshes:
            actor = self.pl.add_mesh(poly, color=rgb, smooth_shading=False, specular=0.2)
            self.actors.append((actor, prim, animated))
        self.pl.add_mesh(_grid_lines(10.0), color=(0.55, 0.55, 0.55), line_width=1)
        for pts in curves:
            if len(pts) >= 2:
                self.pl.add_mesh(pv.lines_from_points(pts).tube(radius=0.02), color=(0.1, 0.7, 0.2))
        if shadows:
            self.pl.enable_shadows()
        self._xf = UsdGeom.XformCache
        self._focus = None
        self._static_done = False

    def show(self, frame: int) -> None:
        """Pose every actor at `frame`, move the camera after the root, and render."""
        cache = self._xf(frame)
        for actor, prim, animated in self.actors:
            if animated or not self._static_done:
                actor.user_matrix = np.array(cache.GetLocalToWorldTransform(prim)).T
        self._static_done = True
        if self.root is not None:
            target = np.array(cache.GetLocalToWorldTransform(self.root)).T[:3, 3]
            target[2] = 0.8
            # Follow with a little lag so the camera does not shake with every step.
            self._focus = target if self._focus is None else 0.85 * self._focus + 0.15 * target
            self.pl.camera.focal_point = tuple(self._focus)
            self.pl.camera.position = tuple(self._focus + CAMERA_OFFSET)
            self.pl.camera.up = (0.0, 0.0, 1.0)
        self.pl.render()

    def image(self) -> np.ndarray:
        """The last rendered frame, (H, W, 3) uint8."""
        return np.asarray(self.pl.screenshot(return_img=True))

    def project(self, points: np.ndarray) -> np.ndarray:
        """Pixel (column, row) of world points (N, 3) in the last rendered image (row 0 at the top)."""
        ren = self.pl.renderer
        h = self.pl.window_size[1]
        out = []
        for p in np.asarray(points, np.float64):
            ren.SetWorldPoint(*p, 1.0)
            ren.WorldToDisplay()
            x, y, _ = ren.GetDisplayPoint()
            out.append((x, h - 1 - y))
        return np.array(out)

    def close(self) -> None:
        """Release the render window."""
        self.pl.close()


def render(
    path: str,
    out: str,
    frame: int | None = None,
    every: int = 1,
    size: tuple[int, int] = (800, 608),
    shadows: bool = False,
    progress: bool = True,
    max_frames: int | None = None,
) -> dict:
    """Render a preview of an animation stage.

    Args:
        path: Xform animation stage (.usd/.usda).
        out: .png (one frame), .gif or .mp4.
        frame: the frame of a .png (default: the middle one).
        every: render every k-th frame into a movie.
        size: window (width, height); keep multiples of 16 for H.264.
        shadows: VTK shadow maps (slow on software OpenGL).
        progress: show a tqdm bar.
        max_frames: render at most this many frames of a movie (from the start).

    Returns:
        {"out", "frames", "seconds", "ms_per_frame"}.
    """
    ext = os.path.splitext(out)[1].lower()
    if ext not in (".png", ".gif", ".mp4"):
        raise PreviewError(f"{out}: output must be .png, .gif or .mp4")
    t0 = time.perf_counter()
    pv_ = Previewer(path, size, shadows)
    try:
        if ext == ".png":
            import imageio.v3 as iio

            f = (pv_.start + pv_.end) // 2 if frame is None else frame
            pv_.show(f)
            img = pv_.image()
            tmp = f"{out}.tmp.png"
            iio.imwrite(tmp, img)
            os.replace(tmp, out)
            frames = [f]
        else:
            from tqdm import tqdm

            frames = list(range(pv_.start, pv_.end + 1, every))[:max_frames]
            tmp = f"{out}.tmp{ext}"
            fps = max(1, round(pv_.fps / every))
            if ext == ".gif":
                pv_.pl.open_gif(tmp, fps=fps)
                writer = None
            else:  # our own ffmpeg writer: pyvista's write_frame renders and grabs the frame a second time
                import imageio

                writer = imageio.get_writer(tmp, fps=fps, quality=7, macro_block_size=16)
            for f in tqdm(frames, desc=f"render {os.path.basename(out)}", disable=not progress, unit="frame"):
                pv_.show(f)
                if writer is None:
                    pv_.pl.write_frame()
                else:
                    writer.append_data(pv_.image())
            (pv_.pl.mwriter if writer is None else writer).close()
            os.replace(tmp, out)
    finally:
        pv_.close()
    sec = time.perf_counter() - t0
    return {
        "out": out,
        "frames": len(frames),
        "seconds": round(sec, 3),
        "ms_per_frame": round(1e3 * sec / len(frames), 1),
    }


def main(argv: list[str] | None = None) -> int:
    """Command line; prints one JSON object on the last line."""
    ap = argparse.ArgumentParser(prog="python -m usd.preview", description=__doc__.splitlines()[0])
    ap.add_argument("anim", help="Xform animation stage (.usd/.usda)")
    ap.add_argument("--out", required=True, help="preview.mp4 | preview.gif | preview.png")
    ap.add_argument("--frame", type=int, default=None, help="frame of a .png (default: middle)")
    ap.add_argument("--every", type=int, default=1, help="render every k-th frame")
    ap.add_argument("--size", type=int, nargs=2, default=[800, 608], metavar=("W", "H"))
    ap.add_argument("--shadows", action="store_true", help="shadow maps (slow without a GPU)")
    ap.add_argument("--frames", type=int, default=None, help="render at most this many frames (movies)")
    args = ap.parse_args(argv)
    try:
        info = render(
            args.anim, args.out, args.frame, args.every, tuple(args.size), args.shadows, max_frames=args.frames
        )
    except PreviewError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(json.dumps(info))
    return 0


if __name__ == "__main__":
    sys.exit(main())
