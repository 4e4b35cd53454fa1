"""Matplotlib previews of motion clips: a strip of stick-figure frames plus a top view of the path.

`render_strip(clip, path)` writes a PNG so a person can look at a gait without a 3D viewer (the pyvista
preview of the USD package can replace it where installed).
"""

from __future__ import annotations

import pathlib

import numpy as np

from . import quat as Q
from .clip import MotionClip


def _project(p: np.ndarray, azim: float, elev: float) -> np.ndarray:
    """Orthographic projection of world points (..., 3) to (..., 2) for a camera at azimuth/elevation [rad]."""
    right = np.array([-np.sin(azim), np.cos(azim), 0.0])
    fwd = np.array([np.cos(azim) * np.cos(elev), np.sin(azim) * np.cos(elev), np.sin(elev)])
    up = np.cross(fwd, right)
    return np.stack([p @ right, p @ up], axis=-1)


def render_strip(clip: MotionClip, path: str | pathlib.Path, frames: int = 8, title: str = "",
                 azim_deg: float = -60.0, elev_deg: float = 12.0) -> pathlib.Path:
    """Render `frames` evenly spaced frames of `clip` side by side, plus the top view, to a PNG.

    Args:
        clip: the clip.
        path: output PNG path (parent folders are created).
        frames: number of panels.
        title: figure title.
        azim_deg, elev_deg: camera direction relative to the clip's mean heading.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xpos, xquat = clip.fk()  # (T, B, 3), (T, B, 4)
    skel = clip.skeleton
    heading = float(np.angle(np.mean(np.exp(1j * Q.yaw(clip.root_quat)))))
    azim = heading + np.radians(azim_deg) + np.pi
    elev = np.radians(elev_deg)
    idx = np.linspace(0, clip.num_frames - 1, frames).round().astype(int)
    fig = plt.figure(figsize=(2.0 * frames + 3.5, 4.2))
    gs = fig.add_gridspec(1, frames + 2)
    pts2 = _project(xpos, azim, elev)  # (T, B, 2)
    zmax = float(pts2[..., 1].max() - pts2[..., 1].min())
    feet = [skel.index(n) + 1 for n in ("lankle", "rankle") if n in skel.joint_names]
    for k, i in enumerate(idx):
        ax = fig.add_subplot(gs[0, k])
        centre = pts2[i, 0]
        for j in range(skel.njoint):
            p = int(skel.joint_parent[j])
            left = skel.joint_names[j].startswith("l") and skel.mirror_map()[j] != j
            col = "tab:blue" if left else ("tab:red" if skel.mirror_map()[j] != j else "k")
            seg = pts2[i, [p, j + 1]] - centre
            ax.plot(seg[:, 0], seg[:, 1], "-o", color=col, ms=2.5, lw=2)
        # foot soles
        for b in feet:
            if b in skel.boxes:
                pos, half = skel.boxes[b]
                sx = np.array([1, 1, -1, -1, 1])
                c3 = np.stack([pos[0] + sx * half[0], np.zeros(5), np.full(5, pos[2] - half[2])], 1)
                w = xpos[i, b] + Q.rotate(xquat[i, b], c3)
                s2 = _project(w, azim, elev) - centre
                ax.plot(s2[:, 0], s2[:, 1], "-", color="0.3", lw=1)
        ground = _project(np.array([[*clip.root_pos[i, :2], 0.0]]), azim, elev)[0] - centre
        ax.axhline(ground[1], color="0.6", lw=0.8)
        if clip.contacts is not None:
            on = [n[0].upper() for n, c in zip(clip.contact_names, clip.contacts[i], strict=True) if c]
            ax.set_title(f"t={i / clip.fps:.2f}s {'+'.join(on) or 'flight'}", fontsize=8)
        ax.set_xlim(-0.6, 0.6)
        ax.set_ylim(ground[1] - 0.05, ground[1] + zmax * 0.0 + 1.9)
        ax.set_aspect("equal")
        ax.axis("off")
    ax = fig.add_subplot(gs[0, frames:])
    ax.plot(clip.root_pos[:, 0], clip.root_pos[:, 1], "k-", lw=1, label="pelvis")
    for b, col in zip(feet, ("tab:blue", "tab:red"), strict=False):
        name = skel.joint_names[b - 1]
        if clip.contacts is not None and name in clip.contact_names:
            c = clip.contacts[:, clip.contact_names.index(name)]
            ax.plot(xpos[c, b, 0], xpos[c, b, 1], ".", color=col, ms=3, label=f"{name} stance")
    fwd = Q.rotate(clip.root_quat[idx], np.array([0.15, 0.0, 0.0]))  # (frames, 3) facing, 15 cm long
    ax.quiver(clip.root_pos[idx, 0], clip.root_pos[idx, 1], fwd[:, 0], fwd[:, 1], angles="xy", scale_units="xy",
              scale=1.0, width=0.006, color="0.4")
    span = np.ptp(np.concatenate([clip.root_pos[:, :2], clip.root_pos[idx, :2] + fwd[:, :2]]), axis=0).max()
    c = clip.root_pos[:, :2].mean(axis=0)
    half = 0.5 * max(span, 0.5) + 0.2
    ax.set_xlim(c[0] - half, c[0] + half)
    ax.set_ylim(c[1] - half, c[1] + half)
    ax.set_aspect("equal")
    ax.set_title("top view (arrows: facing)", fontsize=9)
    ax.legend(fontsize=7, loc="best")
    if title:
        fig.suptitle(title)
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
