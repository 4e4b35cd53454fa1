"""Footstep planning and foot trajectories of the gait synthesizer (see `synth.py` for the pipeline).

Feet are described by their *flat* pose: the ankle position when the sole lies flat on the ground and
the foot's heading. Rolling on the heel (after landing) or the toe (before lift-off) pivots the foot
about that edge of its sole box, so the edge touching the ground stays put.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np


@dataclasses.dataclass
class Step:
    """One swing of one foot: lift-off at `t_lift`, landing at `t_land` [s], flat poses before and after."""

    side: int  # 0 left, 1 right
    t_lift: float
    t_land: float
    start: np.ndarray  # (3,) x, y, yaw of the flat pose before the swing
    end: np.ndarray  # (3,) after


@dataclasses.dataclass(frozen=True)
class FootGeometry:
    """Sole box of a foot relative to its ankle body (from the MJCF), and the nominal stance layout."""

    box_pos: np.ndarray  # (3,) centre of the sole box in the foot frame
    box_half: np.ndarray  # (3,) half extents
    ankle_x: float = -0.03  # nominal ankle x relative to the root in the heading frame [m]
    toe_out: float = math.radians(4.0)  # foot heading relative to the body heading (outwards) [rad]

    @property
    def ankle_height(self) -> float:
        """Ankle height when the sole is flat on the ground [m]."""
        return float(self.box_half[2] - self.box_pos[2])

    @property
    def heel(self) -> np.ndarray:
        """Bottom centre of the heel edge in the foot frame, (3,)."""
        return np.array([self.box_pos[0] - self.box_half[0], 0.0, self.box_pos[2] - self.box_half[2]])

    @property
    def toe(self) -> np.ndarray:
        """Bottom centre of the toe edge in the foot frame, (3,)."""
        return np.array([self.box_pos[0] + self.box_half[0], 0.0, self.box_pos[2] - self.box_half[2]])

    def corners(self) -> np.ndarray:
        """The 4 bottom corners of the sole in the foot frame, (4, 3)."""
        sx = np.array([1, 1, -1, -1])
        sy = np.array([1, -1, 1, -1])
        return np.stack([self.box_pos[0] + sx * self.box_half[0], self.box_pos[1] + sy * self.box_half[1],
                         np.full(4, self.box_pos[2] - self.box_half[2])], axis=1)


def rot_zy(yaw: np.ndarray, pitch: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rz(yaw) Ry(pitch) v for arrays yaw, pitch (N,) and v (N, 3) or (3,)."""
    v = np.broadcast_to(v, (len(yaw), 3))
    cp, sp = np.cos(pitch), np.sin(pitch)
    x = v[:, 0] * cp + v[:, 2] * sp
    z = -v[:, 0] * sp + v[:, 2] * cp
    cy, sy = np.cos(yaw), np.sin(yaw)
    return np.stack([cy * x - sy * v[:, 1], sy * x + cy * v[:, 1], z], axis=1)


def rolled_ankle(flat: np.ndarray, yaw: np.ndarray, pitch: np.ndarray, pivot: np.ndarray) -> np.ndarray:
    """Ankle positions (N, 3) of feet whose flat ankle is `flat` (N, 3), pitched about `pivot` (N, 3) local."""
    zero = np.zeros(len(yaw))
    return flat + rot_zy(yaw, zero, pivot) - rot_zy(yaw, pitch, pivot)


def _timing(cfg, speed: float, lateral: float = 0.0, turn: float = 0.0, backward: float = 0.0  # noqa: ANN001
            ) -> tuple[float, float]:
    ts = 1.0 / cfg.cadence(speed, lateral, turn, backward)
    return ts, cfg.swing_fraction * ts


def plan_footsteps(cfg, path: np.ndarray, heading: np.ndarray, cmd: dict[str, np.ndarray],  # noqa: ANN001
                   geom: FootGeometry, rng: np.random.Generator) -> tuple[list[Step], np.ndarray]:
    """Schedule the steps of a clip.

    Args:
        cfg: the `GaitConfig`.
        path: (T, 2) root ground path; heading: (T,) body heading [rad]; cmd: the commands.
        geom: foot geometry.
        rng: random generator (only breaks ties of which foot starts).

    Returns:
        (steps in time order, initial flat poses (2, 3) of the left and right foot as x, y, yaw).
    """
    fps = cfg.fps
    n = len(path)
    dur = (n - 1) / fps
    frames = np.arange(n) / fps
    speed = np.linalg.norm(cmd["vel_local"], axis=1)
    active = (speed > 0.03) | (np.abs(cmd["omega"]) > 0.1)
    uw = np.unwrap(heading)

    def at(arr: np.ndarray, t: float) -> np.ndarray:
        t = min(max(t, 0.0), dur)
        if arr.ndim == 1:
            return np.interp(t, frames, arr)
        return np.array([np.interp(t, frames, arr[:, k]) for k in range(arr.shape[1])])

    def nominal(side: int, t: float) -> np.ndarray:
        s = 1.0 if side == 0 else -1.0
        h = float(at(uw, t))
        p = at(path, t)
        off = np.array([geom.ankle_x, s * 0.5 * cfg.step_width])
        c, si = math.cos(h), math.sin(h)
        return np.array([p[0] + c * off[0] - si * off[1], p[1] + si * off[0] + c * off[1], h + s * geom.toe_out])

    planted = [nominal(0, 0.0), nominal(1, 0.0)]
    initial = np.stack(planted)
    steps: list[Step] = []
    t = 0.0
    last: int | None = None
    dt = 1.0 / fps
    while t < dur:
        i = int(round(t * fps))
        k = min(i, n - 1)
        ts, tsw = _timing(cfg, float(speed[k]), float(cmd["vel_local"][k, 1]), float(cmd["omega"][k]))
        # time the step for the fastest command during it (a step from rest into a fast walk must be short)
        for _ in range(2):
            w = slice(k, min(n, k + int(round(ts * fps)) + 1))
            ts, tsw = _timing(cfg, float(speed[w].max()), float(np.abs(cmd["vel_local"][w, 1]).max()),
                              float(np.abs(cmd["omega"][w]).max()), float(np.max(-cmd["vel_local"][w, 0])))
        j = min(n, int(round((t + ts) * fps)) + 1)
        moving = bool(np.any(active[i:j]))
        look = t + ts
        off = []  # how far each foot is from its nominal spot (m, plus 0.1 m per radian of heading)
        for s_ in (0, 1):
            nom = nominal(s_, look)
            off.append(np.hypot(*(planted[s_][:2] - nom[:2])) + 0.1 * abs(_wrap(planted[s_][2] - nom[2])))
        if not moving and max(off) < 0.02:
            last = None
            t += dt
            continue
        if t + tsw > dur:
            break
        if last is None:
            vy = float(np.mean(cmd["vel_local"][i:j, 1]))
            om = float(np.mean(cmd["omega"][i:j]))
            if abs(vy) > 0.05:
                side = 0 if vy > 0 else 1  # lead with the foot on the side of travel
            elif abs(om) > 0.1:
                side = 0 if om > 0 else 1  # a left turn opens with the left foot
            elif abs(off[0] - off[1]) > 1e-3:
                side = int(np.argmax(off))
            else:
                side = int(rng.integers(2))
        else:
            side = 1 - last
        t_land = t + tsw
        # the foot lands on its nominal spot relative to the root at a fraction alpha of its coming stance:
        # mid-stance when walking straight; later for the leading foot of a side step and earlier for the
        # trailing one, so that side-stepping feet neither cross nor splay (see the module docstring)
        vlat = float(np.mean(cmd["vel_local"][i:j, 1]))
        lead = (1.0 if side == 0 else -1.0) * math.copysign(min(abs(vlat) / 0.3, 1.0), vlat)
        t_st = tsw + 2.0 * (ts - tsw)
        # the fitted stance centre is for straight walking; turning steps go back to mid-stance, which
        # keeps the outer foot from trailing far behind and outside the turn
        om = float(np.max(np.abs(cmd["omega"][i:j])))
        centre = cfg.stance_centre + (0.5 - cfg.stance_centre) * min(om / cfg.max_turn_rate, 1.0)
        target = nominal(side, t_land + centre * t_st)
        h_mid = float(at(uw, t_land + centre * t_st))
        shift = 0.25 * lead * t_st * vlat  # only the lateral part of the motion is led / trailed
        target[:2] += shift * np.array([-math.sin(h_mid), math.cos(h_mid)])
        target = _constrain(cfg, target, planted[1 - side], side, float(at(uw, t_land)), geom)
        steps.append(Step(side, t, t_land, planted[side].copy(), target))
        planted[side] = target
        last = side
        t = t_land + (ts - tsw)
    return steps, initial


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def footprint_overlap(geom: FootGeometry, a: np.ndarray, b: np.ndarray, margin: float = 0.01) -> np.ndarray:
    """Overlap depth [m] of two flat sole rectangles grown by `margin`, poses a, b (..., 3) = x, y, yaw.

    Separating-axis test over the 4 edge normals; positive means the footprints intersect.
    """
    out = np.full(np.broadcast_shapes(a.shape, b.shape)[:-1], np.inf)
    ca, sa, cb, sb = np.cos(a[..., 2]), np.sin(a[..., 2]), np.cos(b[..., 2]), np.sin(b[..., 2])
    # box centres: the sole box sits box_pos[0] ahead of the ankle
    pa = a[..., :2] + geom.box_pos[0] * np.stack([ca, sa], -1)
    pb = b[..., :2] + geom.box_pos[0] * np.stack([cb, sb], -1)
    hx, hy = geom.box_half[0] + margin, geom.box_half[1] + margin
    axes_a = (np.stack([ca, sa], -1), np.stack([-sa, ca], -1))
    axes_b = (np.stack([cb, sb], -1), np.stack([-sb, cb], -1))
    d = pb - pa
    for ax in (*axes_a, *axes_b):
        ra = hx * np.abs(np.sum(axes_a[0] * ax, -1)) + hy * np.abs(np.sum(axes_a[1] * ax, -1))
        rb = hx * np.abs(np.sum(axes_b[0] * ax, -1)) + hy * np.abs(np.sum(axes_b[1] * ax, -1))
        out = np.minimum(out, ra + rb - np.abs(np.sum(d * ax, -1)))
    return out


def _constrain(cfg, target: np.ndarray, other: np.ndarray, side: int, h: float,  # noqa: ANN001
               geom: FootGeometry | None = None) -> np.ndarray:
    """Keep the landing foot on its own side of the other foot, within a step length, footprints apart."""
    c, s = math.cos(h), math.sin(h)
    d = target[:2] - other[:2]
    fwd, lat = c * d[0] + s * d[1], -s * d[0] + c * d[1]
    if side == 0:
        lat = max(lat, cfg.min_foot_gap)
    else:
        lat = min(lat, -cfg.min_foot_gap)
    norm = math.hypot(fwd, lat)
    if norm > cfg.max_step:
        k = cfg.max_step / norm
        fwd, lat = fwd * k, lat * k
        lat = max(lat, cfg.min_foot_gap) if side == 0 else min(lat, -cfg.min_foot_gap)
    out = target.copy()
    out[:2] = other[:2] + np.array([c * fwd - s * lat, s * fwd + c * lat])
    if geom is not None:
        # turning steps can yaw the feet into each other although the ankles are apart: step outwards
        # (in the standing foot's frame) until the footprints clear each other
        co, so = math.cos(other[2]), math.sin(other[2])
        out_dir = np.array([-so, co]) * (1.0 if side == 0 else -1.0)
        for _ in range(30):
            if footprint_overlap(geom, out, other) <= 0.0:
                break
            out[:2] += 0.01 * out_dir
    return out


def _minjerk(s: np.ndarray) -> np.ndarray:
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))


def foot_trajectories(cfg, steps: list[Step], initial: np.ndarray, n: int, geom: FootGeometry  # noqa: ANN001
                      ) -> dict[str, np.ndarray]:
    """Per-frame foot poses of both feet.

    Returns:
        dict with "ankle" (2, T, 3) ankle positions, "yaw" (2, T), "pitch" (2, T) [rad] (positive = toe
        down), "stance" (2, T) bool.
    """
    fps = cfg.fps
    frames = np.arange(n) / fps
    ankle = np.zeros((2, n, 3))
    yaw = np.zeros((2, n))
    pitch = np.zeros((2, n))
    stance = np.zeros((2, n), dtype=bool)
    h0 = geom.ankle_height
    corners = geom.corners()
    heel_max = math.radians(15.0)
    toe_max = math.radians(40.0)
    for side in (0, 1):
        mine = [s for s in steps if s.side == side]
        # stance intervals: (t_start, t_end, flat pose, heel angle at start, toe angle at end)
        bounds = [0.0] + [s.t_land for s in mine]
        ends = [s.t_lift for s in mine] + [frames[-1] + 1.0]
        poses = [initial[side]] + [s.end for s in mine]
        lengths = [np.hypot(*(s.end[:2] - s.start[:2])) for s in mine]
        for k, (ta, tb, pose) in enumerate(zip(bounds, ends, poses, strict=True)):
            sel = (frames >= ta - 1e-9) & (frames <= tb + 1e-9)
            if k < len(mine):  # strictly before lift-off of the next swing
                sel &= frames < tb - 1e-9
            if not np.any(sel):
                continue
            tt = frames[sel]
            heel_a = heel_max * min(lengths[k - 1] / 0.6, 1.0) if k > 0 else 0.0
            toe_a = toe_max * min(lengths[k] / 0.6, 1.0) if k < len(mine) else 0.0
            ts = 1.0 / cfg.cadence(1.0)
            th_heel = -heel_a * (1.0 - _minjerk(np.clip((tt - ta) / (0.3 * ts), 0.0, 1.0)))
            th_toe = toe_a * _minjerk(np.clip(1.0 - (tb - tt) / (0.4 * ts), 0.0, 1.0))
            use_toe = th_toe > 0.0
            th = np.where(use_toe, th_toe, th_heel)
            piv = np.where(use_toe[:, None], geom.toe, geom.heel)
            flat = np.broadcast_to(np.array([pose[0], pose[1], h0]), (len(tt), 3))
            yw = np.full(len(tt), pose[2])
            ankle[side, sel] = rolled_ankle(flat, yw, th, piv)
            yaw[side, sel] = yw
            pitch[side, sel] = th
            stance[side, sel] = True
        for k, s in enumerate(mine):
            sel = (frames >= s.t_lift - 1e-9) & (frames < s.t_land - 1e-9)
            if not np.any(sel):
                continue
            tt = frames[sel]
            u = np.clip((tt - s.t_lift) / (s.t_land - s.t_lift), 0.0, 1.0)
            m = _minjerk(u)
            toe_a = toe_max * min(lengths[k] / 0.6, 1.0)
            heel_a = heel_max * min(lengths[k] / 0.6, 1.0)
            a0 = rolled_ankle(np.array([[s.start[0], s.start[1], h0]]), np.array([s.start[2]]), np.array([toe_a]),
                              geom.toe[None])[0]
            a1 = rolled_ankle(np.array([[s.end[0], s.end[1], h0]]), np.array([s.end[2]]), np.array([-heel_a]),
                              geom.heel[None])[0]
            pos = a0 + (a1 - a0) * m[:, None]
            lift = cfg.swing_height * min(0.4 + lengths[k] / 0.5, 1.0)
            # clearance bump u^2 (1 - u)^6, peaking at a quarter of the swing: the foot clears early (the
            # knee flexes most just after toe-off) and comes down slowly, leaving and landing with zero
            # vertical velocity
            pos[:, 2] += lift * (u * u * (1.0 - u) ** 6) / (0.25**2 * 0.75**6)
            yw = s.start[2] + _wrap(s.end[2] - s.start[2]) * m
            th = toe_a + (-heel_a - toe_a) * m
            # never let a sole corner dip below the ground while swinging
            low = np.min(pos[:, None, 2] + rot_zy(np.repeat(yw, 4), np.repeat(th, 4), np.tile(corners, (len(u), 1)))
                         .reshape(len(u), 4, 3)[:, :, 2], axis=1)
            pos[:, 2] += np.maximum(0.0, -low)
            ankle[side, sel] = pos
            yaw[side, sel] = yw
            pitch[side, sel] = th
    _keep_feet_apart(cfg, ankle, yaw, stance, geom, pitch)
    return {"ankle": ankle, "yaw": yaw, "pitch": pitch, "stance": stance}


def _keep_feet_apart(cfg, ankle: np.ndarray, yaw: np.ndarray, stance: np.ndarray,  # noqa: ANN001
                     geom: FootGeometry | None = None, pitch: np.ndarray | None = None) -> None:
    """Push a swinging foot sideways, in place, so it passes the standing foot on its own side.

    Landing spots never cross (`_constrain`), but the straight swing path between two spots can cut
    through the standing foot when turning; the lateral deficit (in the standing foot's heading frame,
    where the feet overlap lengthwise) is added outwards, scaled down smoothly as they separate lengthwise.
    """
    gap = cfg.min_foot_gap
    for side in (0, 1):
        other = 1 - side
        sel = ~stance[side] & stance[other]
        if not np.any(sel):
            continue
        h = yaw[other, sel]
        c, s = np.cos(h), np.sin(h)
        d = ankle[side, sel, :2] - ankle[other, sel, :2]
        fwd = c * d[:, 0] + s * d[:, 1]
        lat = -s * d[:, 0] + c * d[:, 1]
        sign = 1.0 if side == 0 else -1.0
        deficit = np.maximum(0.0, gap - sign * lat) * np.clip(1.0 - (np.abs(fwd) - 0.2) / 0.1, 0.0, 1.0)
        if geom is not None:
            # low over the ground the yawed footprints must clear too (the foot may pass above the other)
            # the swinging sole's lowest corner below the top of the standing foot's box
            corners = geom.corners()
            m = int(np.sum(sel))
            cz = rot_zy(np.repeat(yaw[side, sel], 4), np.repeat(pitch[side, sel], 4), np.tile(corners, (m, 1)))
            low_z = ankle[side, sel, 2] + cz[:, 2].reshape(m, 4).min(axis=1)
            low = low_z < ankle[other, sel, 2] + geom.box_pos[2] + geom.box_half[2] + 0.01
            ov = footprint_overlap(geom, np.concatenate([ankle[side, sel, :2], yaw[side, sel, None]], 1),
                                   np.concatenate([ankle[other, sel, :2], yaw[other, sel, None]], 1))
            deficit = np.maximum(deficit, np.where(low, np.maximum(ov, 0.0), 0.0))
        ankle[side, sel, 0] += -s * sign * deficit
        ankle[side, sel, 1] += c * sign * deficit
