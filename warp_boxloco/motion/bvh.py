"""BVH (Biovision hierarchy) reader and writer for `MotionClip`s of any skeleton.

**Stable public API** (the USD exporter and planner write BVH through it):

* `read_bvh(path, units="auto", up="auto") -> MotionClip`
* `write_bvh(clip, path, units="cm", up="y", order="ZXY", precision=6) -> pathlib.Path`

A simulator recording exports as `write_bvh(MotionClip.from_qpos(qpos, fps), path)` (qpos (T, 77)).

Conventions. A BVH rotation channel list such as `Zrotation Xrotation Yrotation` means the intrinsic
product R = Rz(a) Rx(b) Ry(c) (degrees); any order, and position channels anywhere in the list, are
accepted. Clips are always Z-up metres inside the library: a Y-up file is rotated by +90 degrees about
x on reading (every offset, position and rotation is conjugated by that rotation, so FK commutes with
it exactly), and back on writing. Frame times within 0.01 % of 1/n s read as n Hz. `units="auto"` reads
centimetres when the skeleton's rest span is over 10 units. Non-root joints with position channels take
their first frame's position as the fixed offset (a MotionClip has rigid bones). The humanoid's wrist
hinges are written as three rotation channels like every joint; reading a file of the humanoid's own
joint names gives back a clip whose skeleton has the same names but all ball joints: use
`retarget.to_humanoid` to re-attach the MJCF (`io.read_clip` does so automatically).

Errors raise `BvhError` (a ValueError) naming the file and line.
"""

from __future__ import annotations

import pathlib
import warnings

import numpy as np

from . import quat as Q
from .clip import MotionClip, snap_fps
from .skeleton import BALL, Skeleton

# +90 degrees about x maps a Y-up frame onto Z-up (y -> z, z -> -y)
_YUP_TO_ZUP = Q.from_axis_angle(np.array([1.0, 0.0, 0.0]), np.pi / 2)
_AX = {"X": 0, "Y": 1, "Z": 2}


class BvhError(ValueError):
    """A malformed BVH file; the message has the file name and line number."""


class _Tokens:
    """Whitespace tokens with their line numbers."""

    def __init__(self, text: str, path: str) -> None:
        self.items: list[tuple[str, int]] = []
        for ln, line in enumerate(text.splitlines(), start=1):
            self.items.extend((tok, ln) for tok in line.split())
        self.i = 0
        self.path = path

    def peek(self) -> str | None:
        return self.items[self.i][0] if self.i < len(self.items) else None

    def line(self) -> int:
        return self.items[min(self.i, len(self.items) - 1)][1] if self.items else 0

    def next(self, expect: str | None = None) -> str:
        if self.i >= len(self.items):
            raise BvhError(f"{self.path}: line {self.line()}: unexpected end of file"
                           + (f" (expected {expect!r})" if expect else ""))
        tok, ln = self.items[self.i]
        self.i += 1
        if expect is not None and tok.upper() != expect.upper():
            raise BvhError(f"{self.path}: line {ln}: expected {expect!r}, found {tok!r}")
        return tok

    def number(self) -> float:
        tok = self.next()
        try:
            v = float(tok)
        except ValueError:
            v = np.nan
        if not np.isfinite(v):
            raise BvhError(f"{self.path}: line {self.items[self.i - 1][1]}: expected a finite number, found {tok!r}")
        return v


def read_bvh(path: str | pathlib.Path, units: str = "auto", up: str = "auto") -> MotionClip:
    """Read a BVH file into a Z-up, metre `MotionClip` whose skeleton mirrors the file's hierarchy.

    Args:
        path: the .bvh file.
        units: "cm", "m" or "auto" (cm if the rest skeleton spans more than 10 units).
        up: "y", "z" or "auto" (z if the rest skeleton is taller along z than along y).

    Returns:
        The clip; `clip.skeleton` has one ball joint per non-root BVH joint (file order), root offset
        ignored (the root position channels place it), End Sites in `skeleton.end_sites`.
    """
    path = pathlib.Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise BvhError(f"{path}: cannot read: {exc}") from exc
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:  # older exporters write joint names in Latin-1 / cp1252
        text = raw.decode("latin-1")
    tk = _Tokens(text, str(path))
    tk.next("HIERARCHY")
    names: list[str] = []
    parents: list[int] = []
    offsets: list[np.ndarray] = []
    channels: list[list[str]] = []
    end_sites: dict[int, np.ndarray] = {}

    def parse_joint(parent: int) -> None:
        name = tk.next()
        me = len(names)
        if name in names:
            raise BvhError(f"{path}: line {tk.line()}: duplicate joint name {name!r}")
        names.append(name)
        parents.append(parent)
        tk.next("{")
        tk.next("OFFSET")
        offsets.append(np.array([tk.number(), tk.number(), tk.number()]))
        ch: list[str] = []
        if (tk.peek() or "").upper() == "CHANNELS":
            tk.next()
            ln = tk.line()
            tok = tk.next()
            try:
                n = int(tok)
            except ValueError:
                raise BvhError(f"{path}: line {ln}: channel count must be an integer, found {tok!r}") from None
            for _ in range(n):
                c = tk.next()
                if c[1:].lower() not in ("position", "rotation") or c[0].upper() not in _AX:
                    raise BvhError(f"{path}: line {tk.line()}: joint {name!r}: unknown channel {c!r} "
                                   f"(declared {n} channels)")
                ch.append(c[0].upper() + c[1:].lower())
        channels.append(ch)
        while True:
            tok = tk.next()
            up_tok = tok.upper()
            if up_tok == "JOINT":
                parse_joint(me)
            elif up_tok == "END":
                tk.next("Site")
                tk.next("{")
                tk.next("OFFSET")
                end_sites[me] = np.array([tk.number(), tk.number(), tk.number()])
                tk.next("}")
            elif tok == "}":
                return
            else:
                raise BvhError(f"{path}: line {tk.items[tk.i - 1][1]}: unexpected {tok!r} in joint {name!r}")

    tk.next("ROOT")
    parse_joint(-1)
    tk.next("MOTION")
    tk.next("Frames:")
    ln = tk.line()
    try:
        nframes = int(tk.next())
    except ValueError:
        raise BvhError(f"{path}: line {ln}: frame count must be an integer") from None
    tk.next("Frame")
    tk.next("Time:")
    frame_time = tk.number()
    if not frame_time > 0:
        raise BvhError(f"{path}: line {tk.line()}: Frame Time must be positive")
    nch = sum(len(c) for c in channels)
    # motion lines: exactly nch numbers per line
    lines = text.splitlines()
    first_line = tk.items[tk.i - 1][1]  # the Frame Time line
    data = []
    for ln_i in range(first_line, len(lines)):
        s = lines[ln_i].split()
        if not s:
            continue
        if len(s) != nch:
            raise BvhError(f"{path}: line {ln_i + 1}: {len(s)} values, but the hierarchy declares {nch} channels")
        try:
            row = [float(x) for x in s]
        except ValueError:
            raise BvhError(f"{path}: line {ln_i + 1}: non-numeric value in motion data") from None
        if not np.isfinite(row).all():
            bad = int(np.flatnonzero(~np.isfinite(row))[0])
            raise BvhError(f"{path}: line {ln_i + 1}: value {s[bad]!r} of channel {bad + 1} is not finite")
        data.append(row)
    if len(data) < nframes:
        raise BvhError(f"{path}: line {len(lines)}: truncated: {len(data)} of {nframes} frames present")
    if len(data) > nframes:
        raise BvhError(f"{path}: line {first_line + nframes + 1}: more frame lines than 'Frames: {nframes}'")
    if nframes < 1:
        raise BvhError(f"{path}: line {first_line}: no frames")
    motion = np.array(data)  # (T, nch)
    off = np.array(offsets)
    # units and up axis from the rest skeleton
    rest_world = np.zeros_like(off)
    for j in range(1, len(names)):
        rest_world[j] = rest_world[parents[j]] + off[j]
    # End Sites count too: they carry a short chain's (a spine and its head) whole length
    tips = [rest_world[j] + o for j, o in end_sites.items()]
    rest_points = np.vstack([rest_world, *tips]) if tips else rest_world
    span = np.ptp(rest_points, axis=0) if len(rest_points) > 1 else np.ones(3)
    if units == "auto":
        units = "cm" if span.max() > 10.0 else "m"
    if up == "auto":
        up = "z" if span[2] > span[1] else "y"
    if units not in ("cm", "m") or up not in ("y", "z"):
        raise BvhError(f"{path}: units must be cm/m and up y/z, got {units!r}, {up!r}")
    scale = 0.01 if units == "cm" else 1.0
    t = motion.shape[0]
    pos = np.zeros((len(names), t, 3))
    rot = Q.identity((len(names), t))
    col = 0
    for j, ch in enumerate(channels):
        p = np.tile(off[j], (t, 1))
        have_pos = False
        for c in ch:
            v = motion[:, col]
            col += 1
            if c.endswith("position"):
                if not have_pos:
                    p = np.zeros((t, 3)) if j == 0 else np.tile(off[j], (t, 1))
                    have_pos = True
                p[:, _AX[c[0]]] = v
            else:
                axis = np.zeros(3)
                axis[_AX[c[0]]] = 1.0
                rot[j] = Q.mul(rot[j], Q.from_axis_angle(axis, np.radians(v)))
        pos[j] = p
        if j > 0 and have_pos and np.abs(p - p[0]).max() > 1e-3 / scale:  # more than 1 mm
            warnings.warn(f"{path}: joint {names[j]!r}: animated position channels are read as the fixed offset "
                          f"of frame 0 (they move by up to {np.abs(p - p[0]).max() * scale * 1000:.0f} mm)",
                          stacklevel=2)
    conv = _YUP_TO_ZUP if up == "y" else Q.identity()

    def cv(v: np.ndarray) -> np.ndarray:
        return Q.rotate(conv, v) * scale

    def cq(q: np.ndarray) -> np.ndarray:
        return Q.mul(Q.mul(conv, q), Q.conj(conv))

    joint_offsets = np.array([pos[j, 0] for j in range(1, len(names))]).reshape(-1, 3)
    skel = Skeleton(
        root_name=names[0], joint_names=names[1:], joint_parent=np.array(parents[1:], dtype=int),
        offsets=cv(joint_offsets), rest_quat=Q.identity((len(names) - 1,)), joint_type=[BALL] * (len(names) - 1),
        joint_axis=np.tile([0.0, 0.0, 1.0], (len(names) - 1, 1)),
        joint_range=np.tile([0.0, np.inf], (len(names) - 1, 1)),
        end_sites={b: cv(e) for b, e in end_sites.items()},
        root_rest_height=float(cv(pos[0, 0])[2]))
    return MotionClip(fps=snap_fps(1.0 / frame_time), root_pos=cv(pos[0]), root_quat=cq(rot[0]),
                      joint_quat=np.stack([cq(rot[j]) for j in range(1, len(names))], axis=1).reshape(t, -1, 4),
                      skeleton=skel, name=path.stem)


def write_bvh(clip: MotionClip, path: str | pathlib.Path, units: str = "cm", up: str = "y", order: str = "ZXY",
              precision: int = 6) -> pathlib.Path:
    """Write a clip (Z-up metres, any skeleton) as BVH; returns the path.

    Args:
        clip: the clip; joints with non-identity rest rotations are baked (rest * local).
        path: output file; written to a temporary file first, then renamed.
        units: "cm" or "m" in the file.
        up: "y" (most DCC tools) or "z".
        order: rotation channel order, e.g. "ZXY" (any permutation of XYZ).
        precision: decimals of every number.
    """
    import os

    order = order.upper()
    if sorted(order) != ["X", "Y", "Z"]:
        raise ValueError(f"order must be a permutation of XYZ, got {order!r}")
    if units not in ("cm", "m") or up not in ("y", "z"):
        raise ValueError(f"units must be cm/m and up y/z, got {units!r}, {up!r}")
    skel = clip.skeleton
    scale = 100.0 if units == "cm" else 1.0
    conv = Q.conj(_YUP_TO_ZUP) if up == "y" else Q.identity()

    def cv(v: np.ndarray) -> np.ndarray:
        return Q.rotate(conv, v) * scale

    def cq(q: np.ndarray) -> np.ndarray:
        return Q.mul(Q.mul(conv, q), Q.conj(conv))

    fmt = f"{{:.{precision}f}}"
    rot_ch = " ".join(f"{a}rotation" for a in order)
    out: list[str] = ["HIERARCHY"]

    def emit(body: int, depth: int) -> None:
        ind = "\t" * depth
        if body == 0:
            out.append(f"ROOT {skel.root_name}")
            off = np.zeros(3)
        else:
            out.append(f"{ind}JOINT {skel.joint_names[body - 1]}")
            off = cv(skel.offsets[body - 1])
        out.append(f"{ind}{{")
        out.append(f"{ind}\tOFFSET " + " ".join(fmt.format(x) for x in off))
        if body == 0:
            out.append(f"{ind}\tCHANNELS 6 Xposition Yposition Zposition {rot_ch}")
        else:
            out.append(f"{ind}\tCHANNELS 3 {rot_ch}")
        kids = skel.children(body)
        for j in kids:
            emit(j + 1, depth + 1)
        if not kids:
            tip = skel.end_sites.get(body, np.array([0.0, 0.0, 0.05]))
            out.append(f"{ind}\tEnd Site")
            out.append(f"{ind}\t{{")
            out.append(f"{ind}\t\tOFFSET " + " ".join(fmt.format(x) for x in cv(tip)))
            out.append(f"{ind}\t}}")
        out.append(f"{ind}}}")

    emit(0, 0)
    t = clip.num_frames
    cols = [cv(clip.root_pos), np.degrees(Q.to_euler(cq(clip.root_quat), order))]
    order_bodies = _dfs_order(skel)
    for j in order_bodies:
        local = Q.mul(skel.rest_quat[j], clip.joint_quat[:, j])
        cols.append(np.degrees(Q.to_euler(cq(local), order)))
    motion = np.concatenate(cols, axis=1)  # (T, 6 + 3J)
    out += ["MOTION", f"Frames: {t}", f"Frame Time: {1.0 / clip.fps:.10f}"]
    out += [" ".join(fmt.format(x) for x in row) for row in motion]
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text("\n".join(out) + "\n")
    os.replace(tmp, path)
    return path


def _dfs_order(skel: Skeleton) -> list[int]:
    """Joint indices in the depth-first order the writer emits them."""
    order: list[int] = []

    def visit(body: int) -> None:
        for j in skel.children(body):
            order.append(j)
            visit(j + 1)

    visit(0)
    return order
