"""Quality metrics of motion clips: foot skate, ground penetration, joint limits, speed/turn coverage.

Definitions (used by `motion corpus` and `motion stats`):

* **foot skate** [cm/s]: mean horizontal speed of the sole-box corners of feet labelled in contact that
  are within 1 cm of the ground, each corner followed as a material point between consecutive frames.
  A foot rolling over its heel or toe edge keeps that edge still, so rolling does not count as skate.
* **penetration** [cm]: deepest sole corner below z = 0 over all frames (0 if none).
* **joint-limit violations**: number of (frame, joint) pairs whose ball rotation angle exceeds the MJCF
  range maximum, or whose hinge angle leaves its range, by more than 1e-6 rad.
* **feet overlap**: frames whose two foot boxes interpenetrate by more than 5 mm (top-view rectangles
  and height ranges).
* **speed / turn rate**: root ground velocity and yaw rate averaged over a 1 s window (a gait cycle),
  so that sway and pelvis twist within a step do not count as travel or turning.
"""

from __future__ import annotations

import numpy as np

from . import quat as Q
from .clip import MotionClip
from .skeleton import BALL


def _corners(half: np.ndarray, pos: np.ndarray) -> np.ndarray:
    sx = np.array([1, 1, -1, -1])
    sy = np.array([1, -1, 1, -1])
    return np.stack([pos[0] + sx * half[0], pos[1] + sy * half[1], np.full(4, pos[2] - half[2])], axis=1)


def foot_metrics(clip: MotionClip, feet: tuple[str, ...] = ("lankle", "rankle"), near: float = 0.01
                 ) -> dict[str, float]:
    """Skate (sum of corner speeds and count, for pooling) and penetration of the feet of a clip."""
    xpos, xquat = clip.fk()
    skel = clip.skeleton
    total, count, pen = 0.0, 0, 0.0
    for foot in feet:
        b = skel.index(foot) + 1
        if b not in skel.boxes:
            continue
        pos, half = skel.boxes[b]
        corners = _corners(half, pos)  # (4, 3)
        pts = xpos[:, b, None, :] + Q.rotate(xquat[:, b, None, :], corners[None])  # (T, 4, 3)
        pen = max(pen, float(-np.min(pts[..., 2])))
        if clip.contacts is None or foot not in clip.contact_names:
            continue
        c = clip.contacts[:, clip.contact_names.index(foot)]
        both = c[1:] & c[:-1]  # (T-1,) in contact at both ends of the interval
        low = (pts[1:, :, 2] < near) & (pts[:-1, :, 2] < near) & both[:, None]
        v = np.linalg.norm(pts[1:, :, :2] - pts[:-1, :, :2], axis=-1) * clip.fps  # (T-1, 4)
        total += float(np.sum(v[low]))
        count += int(np.sum(low))
    return {"skate_sum_m_s": total, "skate_count": count, "penetration_m": max(pen, 0.0)}


def feet_overlap_frames(clip: MotionClip, feet: tuple[str, str] = ("lankle", "rankle"), depth: float = 0.005) -> int:
    """Frames where the two foot boxes interpenetrate by more than `depth` [m].

    Separating-axis test of the two oriented rectangles (the sole boxes seen from above, each rotated by
    its foot's heading) combined with their height ranges; the overlap depth is the smallest projection
    overlap over the 4 ground-plane axes and z (exact for level feet, conservative for pitched ones).
    """
    skel = clip.skeleton
    b = [skel.index(f) + 1 for f in feet]
    if not all(x in skel.boxes for x in b):
        return 0
    xpos, xquat = clip.fk()
    rects = []
    zr = []
    for body in b:
        pos, half = skel.boxes[body]
        c = xpos[:, body] + Q.rotate(xquat[:, body], pos)  # (T, 3) box centre
        corners = pos + half * np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        z = (xpos[:, body, None] + Q.rotate(xquat[:, body, None], corners[None]))[..., 2]  # (T, 8)
        zr.append((z.min(axis=1), z.max(axis=1)))
        ax = Q.rotate(xquat[:, body], np.array([1.0, 0.0, 0.0]))[:, :2]
        ax /= np.maximum(np.linalg.norm(ax, axis=1, keepdims=True), 1e-9)
        ay = np.stack([-ax[:, 1], ax[:, 0]], axis=1)
        rects.append((c[:, :2], ax, ay, half[0], half[1]))
    (c0, x0, y0, a0, b0), (c1, x1, y1, a1, b1) = rects
    d = c1 - c0
    overlap = np.full(clip.num_frames, np.inf)
    for axis in (x0, y0, x1, y1):
        r0 = a0 * np.abs(np.sum(x0 * axis, 1)) + b0 * np.abs(np.sum(y0 * axis, 1))
        r1 = a1 * np.abs(np.sum(x1 * axis, 1)) + b1 * np.abs(np.sum(y1 * axis, 1))
        overlap = np.minimum(overlap, r0 + r1 - np.abs(np.sum(d * axis, 1)))
    # a foot swinging above the other one is no collision: the boxes' height ranges must overlap too
    overlap = np.minimum(overlap, np.minimum(zr[0][1], zr[1][1]) - np.maximum(zr[0][0], zr[1][0]))
    return int(np.sum(overlap > depth))


def joint_limit_violations(clip: MotionClip, tol: float = 1e-6) -> int:
    """Number of (frame, joint) pairs outside the skeleton's joint ranges."""
    skel = clip.skeleton
    bad = 0
    qpos = clip.to_qpos()
    a = 7
    for j, kind in enumerate(skel.joint_type):
        lo, hi = skel.joint_range[j]
        if kind == BALL:
            ang = Q.angle(clip.joint_quat[:, j])
            bad += int(np.sum(ang > hi + tol))
            a += 4
        else:
            x = qpos[:, a]
            bad += int(np.sum((x > hi + tol) | (x < lo - tol)))
            a += 1
    return bad


def _ball_angles_ok(skel, jq: np.ndarray, frac: float = 1.0) -> np.ndarray:  # noqa: ANN001
    """(N,) True where every joint of poses jq (N, J, 4) is within `frac` of its range (hinges: twist in range)."""
    ok = np.ones(jq.shape[0], dtype=bool)
    for j, kind in enumerate(skel.joint_type):
        lo, hi = skel.joint_range[j]
        if kind == BALL:
            ok &= Q.angle(jq[:, j]) <= frac * hi
        else:
            tw = Q.swing_twist(jq[:, j], skel.joint_axis[j])[1]
            ok &= (tw <= frac * hi) & (tw >= frac * lo)
    return ok


def root_rates(clip: MotionClip, window_s: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Root ground speed (T',) [m/s] and yaw rate (T',) [rad/s] averaged over `window_s`."""
    w = max(1, int(round(window_s * clip.fps)))
    if clip.num_frames <= w:
        w = clip.num_frames - 1
    if w < 1:
        return np.zeros(0), np.zeros(0)
    xy = clip.root_pos[:, :2]
    yaw = np.unwrap(Q.yaw(clip.root_quat))
    dt = w / clip.fps
    speed = np.linalg.norm(xy[w:] - xy[:-w], axis=1) / dt
    turn = (yaw[w:] - yaw[:-w]) / dt
    return speed, turn


def height_contacts(clip: MotionClip, feet: tuple[str, ...] = ("lankle", "rankle"), near: float = 0.01) -> np.ndarray:
    """Contact labels (T, len(feet)) from geometry alone: some sole corner within `near` of the ground."""
    xpos, xquat = clip.fk()
    out = np.zeros((clip.num_frames, len(feet)), dtype=bool)
    for k, foot in enumerate(feet):
        b = clip.skeleton.index(foot) + 1
        if b in clip.skeleton.boxes:
            pos, half = clip.skeleton.boxes[b]
            pts = xpos[:, b, None, :] + Q.rotate(xquat[:, b, None, :], _corners(half, pos)[None])
            out[:, k] = pts[..., 2].min(axis=1) < near
    return out


def clip_stats(clip: MotionClip) -> dict[str, object]:
    """Summary statistics of one clip (the `motion stats` output).

    Clips without contact labels get labels from `height_contacts` (flagged by "contacts": "height").
    """
    source = "labels"
    feet = tuple(n for n in ("lankle", "rankle") if n in clip.skeleton.joint_names)
    if clip.contacts is None and feet:
        clip = clip.copy()
        clip.contacts = height_contacts(clip, feet)
        clip.contact_names = list(feet)
        source = "height"
    fm = foot_metrics(clip, feet=feet)
    speed, turn = root_rates(clip)
    out: dict[str, object] = {
        "name": clip.name,
        "frames": clip.num_frames,
        "fps": clip.fps,
        "seconds": round(clip.duration, 3),
        "joints": clip.skeleton.njoint,
        "root_height_range_m": [round(float(clip.root_pos[:, 2].min()), 4), round(float(clip.root_pos[:, 2].max()), 4)],
        "speed_range_m_s": [round(float(speed.min()), 3), round(float(speed.max()), 3)] if len(speed) else [0, 0],
        "turn_rate_range_deg_s": ([round(float(np.degrees(turn.min())), 1), round(float(np.degrees(turn.max())), 1)]
                                  if len(turn) else [0, 0]),
        "foot_skate_cm_s": round(100 * fm["skate_sum_m_s"] / max(fm["skate_count"], 1), 3),
        "penetration_cm_max": round(100 * fm["penetration_m"], 3),
        "joint_limit_violations": joint_limit_violations(clip),
        "contacts": source if feet else "none",
    }
    return out
