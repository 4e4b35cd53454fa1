"""Foot-contact cleanup of generated motion: stance detection, foot locking, analytic leg IK.

The diffusion model's planted feet slide (docs/diffusion.md). Production motion pipelines remove that
after generation; this module does the same on batches of generated clips, in torch (float64 inside,
one CPU thread: the tensors are small):

1. **Contact detection** per foot and frame from the generated clip alone, from the lowest sole-box
   corner: its height, horizontal speed and vertical speed (the corner is a material point, so heel and
   toe roll are no motion). A foot enters stance below `enter_height` and `enter_speed`, moving
   vertically slower than `exit_rise`, and stays in it while below `exit_height` and `exit_speed` and
   rising slower than `exit_rise` (hysteresis); gaps shorter than `min_gap` frames are closed and stances
   shorter than `min_stance` frames dropped, so flickers neither lock nor unlock a foot.
2. **Foot locking**: during a stance the foot keeps one heading (the stance's circular mean) and its
   generated tilt, levelled exactly flat where it was nearly flat (`level_tilt`). Its position follows a
   no-slip rule: the sole's contact point (the corners weighted towards the lowest, `pivot_softness`)
   keeps its place from one frame to the next, so a flat foot stands still and a rolling foot rolls over
   its heel or toe edge. The lowest corner stays at its generated height, lifted out of the ground (on
   every frame: swinging feet that dip into the ground are lifted out too). The
   stance's anchor is the least-squares fit to the generated contact points, moved to where the leg
   reaches the foot on all the stance's frames (`_reachable_anchor`); where no place is, the foot is
   dragged along the edge of the leg's reach (it slides rather than overstretching the leg).
3. **Blending** (`correction_schedule`): the lock is a correction (position, rotation) of the generated
   foot. Over a swing between two stances the correction follows a cubic Hermite curve from the first
   stance's last correction to the next stance's first, the corrections' rates there as tangents: the
   foot leaves and reaches its locks with the locked foot's velocity (no pop) and the extra distance it
   must travel, because it no longer slides, is spread over the whole swing. Before the first and after
   the last stance (and around very long swings) the correction fades over `blend` frames.
4. **Leg IK** (`two_bone_ik`): the knee (a ball joint) turns about the normal of its own bend plane until
   the hip-ankle distance matches the target's, the hip swings along the shortest arc onto the target,
   and the ankle takes the target orientation. Targets within `pivot_reach` of full extension first
   raise the heel over the toe edge (`pivot_into_reach`); the rest of the reach is soft (`soft_reach`);
   targets out of reach leave the leg straight, pointing at them. Every joint stays within its MJCF range.

The root trajectory is never changed (waypoint accuracy is untouched), nor any joint above the hips;
hips, knees and ankles change only on frames with a lock correction.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import torch

from .motion_data import motion
from .representation import FPS, matrix_to_quat, quat_to_matrix

FEET = ("lankle", "rankle")


@dataclasses.dataclass(frozen=True)
class FootLockConfig:
    """Settings of the contact detection, the locking, the blending and the IK (metres, m/s, frames)."""

    # detection
    enter_height: float = 0.015
    """A foot enters stance when its lowest sole corner is below this height ..."""
    enter_speed: float = 0.7
    """... and that corner moves slower than this horizontally."""
    exit_height: float = 0.025
    """A foot in stance leaves it when its lowest corner rises above this height ..."""
    exit_speed: float = 1.2
    """... or that corner moves faster than this ..."""
    exit_rise: float = 0.15
    """... or rises faster than this (lift-off); a foot moving up or down faster than this does not enter."""
    min_stance: int = 4
    """Stances shorter than this many frames are dropped (after closing gaps)."""
    min_gap: int = 3
    """Gaps between stances shorter than this many frames are closed (one stance)."""
    # locking
    level_deg: float = 2.0
    """A stance foot tilted less than this is levelled exactly flat (see `level_tilt`)."""
    level_band_deg: float = 2.0
    """Above `level_deg` the levelling grows over this band to a constant: larger tilts (heel and toe roll)
    are reduced by `level_deg + level_band_deg / 2` and otherwise kept."""
    pivot_softness: float = 0.005
    """Corners higher than the lowest one by a few times this weigh little in the contact point [m]."""
    ground: float = 0.0
    """Ground height: a locked foot's lowest corner never goes below it."""
    anchor_iters: int = 20
    """Iterations that move a stance's anchor to where the leg reaches it on all its frames (0: plain fit)."""
    push_off_reach: float = 0.01
    """How much farther than the leg's length a locked foot behind the hip may be [m] (it raises its heel to
    get there); beyond, and beyond the leg's length in front, a locked foot is dragged along (it slides)."""
    # blending
    bridge: int = 45
    """Swings of at most this many frames carry one stance's correction smoothly into the next one's."""
    blend: int = 10
    """Frames over which corrections fade out (in) after (before) a stance that is not bridged to another
    (the clip's first and last, and around swings longer than `bridge`)."""
    max_rate: float = 0.02
    """Bound on the corrections' rates at stance ends used as Hermite tangents [m per frame; rotations:
    this / 0.1 m, in rad per frame]."""
    # IK
    pivot_reach: float = 0.005
    """Targets closer than this to full leg extension [m] are brought into reach by raising the heel, the
    foot rolling over its toe edge (`pivot_into_reach`; 0: off)."""
    soft_reach: float = 0.01
    """Soft reach of the leg IK [m] (`two_bone_ik`): the knee straightens smoothly near full extension."""
    limit_margin_deg: float = 0.5
    """IK results stay this far inside the ball-joint ranges."""


# ------------------------------------------------------------------------------ rotation helpers


def _skew(v: torch.Tensor) -> torch.Tensor:
    z = torch.zeros_like(v[..., 0])
    x, y, w = v.unbind(-1)
    return torch.stack([z, -w, y, w, z, -x, -y, x, z], -1).reshape(v.shape + (3,))


def rotvec_to_matrix(r: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (..., 3, 3) of rotation vectors (..., 3) (Rodrigues, exact near zero)."""
    th = r.norm(dim=-1)[..., None, None]
    small = th < 1e-6
    ts = torch.where(small, torch.ones_like(th), th)
    a = torch.where(small, 1 - th * th / 6, torch.sin(ts) / ts)
    b = torch.where(small, 0.5 - th * th / 24, (1 - torch.cos(ts)) / (ts * ts))
    k = _skew(r)
    eye = torch.eye(3, dtype=r.dtype, device=r.device).expand(k.shape)
    return eye + a * k + b * (k @ k)


def matrix_to_rotvec(m: torch.Tensor) -> torch.Tensor:
    """Rotation vectors (..., 3), angle in [0, pi], of rotation matrices (..., 3, 3)."""
    q = matrix_to_quat(m)  # w >= 0
    s = q[..., 1:].norm(dim=-1, keepdim=True)
    ang = 2 * torch.atan2(s, q[..., :1])
    k = torch.where(s > 1e-9, ang / s.clamp_min(1e-12), 2.0 / q[..., :1].clamp_min(1e-12))
    return k * q[..., 1:]


def _shortest_arc(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Rotation (..., 3, 3) taking unit vectors a onto b about a x b (a, b not opposite)."""
    k = _skew(torch.cross(a, b, dim=-1))
    c = (a * b).sum(-1)[..., None, None]
    eye = torch.eye(3, dtype=a.dtype, device=a.device).expand(k.shape)
    return eye + k + (k @ k) / (1 + c).clamp_min(1e-9)


def _axis_rotation(axis: torch.Tensor, angle: torch.Tensor) -> torch.Tensor:
    return rotvec_to_matrix(axis * angle[..., None])


def _yaw_matrix(yaw: torch.Tensor) -> torch.Tensor:
    c, s = torch.cos(yaw), torch.sin(yaw)
    o, z = torch.ones_like(yaw), torch.zeros_like(yaw)
    return torch.stack([c, -s, z, s, c, z, z, z, o], -1).reshape(yaw.shape + (3, 3))


def _clamp_angle(m: torch.Tensor, max_angle: float) -> torch.Tensor:
    """Rotations scaled down (about their own axis) to at most `max_angle` [rad]."""
    if not math.isfinite(max_angle):
        return m
    r = matrix_to_rotvec(m)
    ang = r.norm(dim=-1, keepdim=True)
    over = ang > max_angle
    if not bool(over.any()):
        return m
    r = torch.where(over, r * (max_angle / ang.clamp_min(1e-12)), r)
    return torch.where(over[..., None], rotvec_to_matrix(r), m)


def level_tilt(theta: torch.Tensor, level: float, band: float) -> torch.Tensor:
    """Levelled tilt angle of a stance foot tilted by `theta` [rad]: 0 below `level`, `theta - level - band/2`
    above `level + band`, and in between the quadratic that joins them with a continuous slope.

    The slope never exceeds 1, so levelling never makes the foot's tilt change faster than generated.
    """
    x = (theta - level).clamp(0.0, band)
    return torch.where(theta >= level + band, theta - level - 0.5 * band, x * x / (2 * max(band, 1e-12)))


def _smoothstep(u: torch.Tensor) -> torch.Tensor:
    u = u.clamp(0.0, 1.0)
    return u * u * (3 - 2 * u)


# ------------------------------------------------------------------------------------------ IK


@dataclasses.dataclass(frozen=True)
class Leg:
    """One leg of a skeleton: hip, knee and ankle joint indices and the fixed geometry the IK needs."""

    hip: int
    knee: int
    ankle: int
    knee_offset: np.ndarray  # (3,) knee body origin in the hip body frame
    ankle_offset: np.ndarray  # (3,) ankle body origin in the knee body frame
    flex_axis: np.ndarray  # (3,) hip-frame axis the knee flexes about (used when the leg is straight)
    max_angle: tuple[float, float, float]  # ball-joint ranges of hip, knee, ankle [rad] (inf: unlimited)
    rest: np.ndarray  # (3, 4) rest quaternions of hip, knee, ankle

    @property
    def length(self) -> float:
        """Thigh plus shin length [m]: the largest hip-ankle distance."""
        return float(np.linalg.norm(self.knee_offset) + np.linalg.norm(self.ankle_offset))

    @staticmethod
    def of(skel: object, ankle_name: str, margin: float = 0.0) -> Leg:
        """The leg ending in joint `ankle_name` (its parent is the knee, the knee's parent the hip)."""
        a = skel.index(ankle_name)
        k = int(skel.joint_parent[a]) - 1
        h = int(skel.joint_parent[k]) - 1
        if k < 0 or h < 0:
            raise ValueError(f"{ankle_name}: needs two parent joints (knee, hip)")
        for j in (h, k, a):
            if skel.joint_type[j] != "ball":
                raise ValueError(f"{skel.joint_names[j]}: leg IK needs ball joints")
        lim = tuple(float(skel.joint_range[j][1]) - margin for j in (h, k, a))
        ko, ao = np.asarray(skel.offsets[k], float), np.asarray(skel.offsets[a], float)
        # the knee flexes so that the ankle moves backwards (-x), about the axis normal to thigh and -x
        axis = np.cross(ko, np.array([-1.0, 0.0, 0.0]))
        axis = axis / max(np.linalg.norm(axis), 1e-12)
        return Leg(h, k, a, ko, ao, axis, lim, np.asarray(skel.rest_quat[[h, k, a]], float))


def two_bone_ik(
    leg: Leg,
    parent_rot: torch.Tensor,
    hip_pos: torch.Tensor,
    hip_local: torch.Tensor,
    knee_local: torch.Tensor,
    target_pos: torch.Tensor,
    target_rot: torch.Tensor,
    soft: float = 0.0,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Analytic leg IK for ball-jointed hip, knee and ankle, keeping the knee's bend plane.

    The knee turns about the normal of its current bend plane (thigh x shin; the hip frame's flexion axis
    when the leg is straight) to the flexion whose hip-ankle distance is the target's (law of cosines),
    then the hip turns along the shortest arc so the hip-ankle line points at the target, and the ankle
    takes the target orientation. Targets beyond reach give a straight leg pointing at them; too close
    ones the deepest flexion the knee's range allows. All three joints are clamped into their ranges.

    Args:
        leg: the leg's geometry.
        parent_rot: (..., 3, 3) world rotation of the hip's parent body (the pelvis).
        hip_pos: (..., 3) world position of the hip joint.
        hip_local, knee_local: (..., 3, 3) current local joint rotations (after the rest rotation).
        target_pos: (..., 3) wanted world position of the ankle body origin.
        target_rot: (..., 3, 3) wanted world rotation of the ankle body.
        soft: soft reach [m] (0: exact). Hip-ankle distances beyond `l1 + l2 - soft` are compressed
            smoothly, d -> l1 + l2 - soft * exp(-(d - l1 - l2 + soft) / soft), so the knee approaches full
            extension gradually instead of snapping straight (the ankle then stops short of the target,
            by less than `soft` at full reach); closer targets are reached exactly.

    Returns:
        New local rotations of hip, knee and ankle, (..., 3, 3) each.
    """
    dt, dev = parent_rot.dtype, parent_rot.device

    def t(x: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(x, dtype=dt, device=dev)

    rest = quat_to_matrix(t(leg.rest))  # (3, 3, 3)
    ko, ao, fx = t(leg.knee_offset), t(leg.ankle_offset), t(leg.flex_axis)
    l1, l2 = float(np.linalg.norm(leg.knee_offset)), float(np.linalg.norm(leg.ankle_offset))
    hip_w = parent_rot @ rest[0] @ hip_local  # hip body world rotation
    thigh = (hip_w @ ko[:, None])[..., 0]  # hip -> knee, world
    knee_w = hip_w @ rest[1] @ knee_local
    shin = (knee_w @ ao[:, None])[..., 0]  # knee -> ankle, world
    # bend-plane normal, oriented as anatomical flexion; the hip's flexion axis where the leg is straight
    flex_w = (hip_w @ fx[:, None])[..., 0]
    n_raw = torch.cross(thigh, shin, dim=-1)
    sign = torch.where((n_raw * flex_w).sum(-1, keepdim=True) < 0, -1.0, 1.0).to(dt)
    n = sign * n_raw + 1e-5 * l1 * l2 * flex_w  # (the flexion axis decides only for an exactly straight knee)
    n = n / n.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    phi = torch.atan2((torch.cross(thigh, shin, dim=-1) * n).sum(-1), (thigh * shin).sum(-1))  # signed flexion
    d = (target_pos - hip_pos).norm(dim=-1)
    if soft > 0:
        da = l1 + l2 - soft
        d = torch.where(d > da, da + soft * (1 - torch.exp(-(d - da).clamp_min(0) / soft)), d)
    cos_t = ((d * d - l1 * l1 - l2 * l2) / (2 * l1 * l2)).clamp(-1.0, 1.0)
    phi_t = torch.acos(cos_t)  # 0 (straight, also beyond reach) .. pi
    knee_max = leg.max_angle[1]
    if math.isfinite(knee_max):
        phi_t = phi_t.clamp(max=knee_max)
    # knee: rotate the shin about n (world) by the flexion change; in the hip frame about hip_w^T n
    n_hip = (hip_w.transpose(-1, -2) @ n[..., None])[..., 0]
    dq = _axis_rotation(n_hip, phi_t - phi)
    # knee_w = hip_w rest1 knee_local -> hip_w dq rest1 knee_local, so knee_local' = rest1^T dq rest1 knee_local
    knee_new = _clamp_angle(rest[1].transpose(-1, -2) @ dq @ rest[1] @ knee_local, knee_max)
    # hip: shortest arc from the current hip->ankle direction onto the target direction
    shin_new = (hip_w @ rest[1] @ knee_new @ ao[:, None])[..., 0]
    v = thigh + shin_new
    to = target_pos - hip_pos
    at_hip = to.norm(dim=-1, keepdim=True) < 1e-9  # no direction to point at: keep the current one
    to = torch.where(at_hip, v, to)
    unit = [x / x.norm(dim=-1, keepdim=True).clamp_min(1e-12) for x in (v, to)]
    s = _shortest_arc(*unit)
    hip_w_new = s @ hip_w
    par_rest = parent_rot @ rest[0]
    hip_new = _clamp_angle(par_rest.transpose(-1, -2) @ hip_w_new, leg.max_angle[0])
    knee_w_new = par_rest @ hip_new @ rest[1] @ knee_new
    ankle_new = _clamp_angle((knee_w_new @ rest[2]).transpose(-1, -2) @ target_rot, leg.max_angle[2])
    return hip_new, knee_new, ankle_new


def pivot_into_reach(hip_pos: torch.Tensor, ankle_pos: torch.Tensor, ankle_rot: torch.Tensor, corners: torch.Tensor,
                     reach: float, max_angle: float = math.radians(30.0)) -> tuple[torch.Tensor, torch.Tensor]:
    """Raise the heel of feet whose ankle is farther than `reach` from the hip, rolling them over the toe edge.

    The toe edge keeps its place and the ankle moves on a circle about it, towards the hip (as in
    push-off): by the smallest roll that brings it within `reach` (closed form: the squared distance is a
    sinusoid of the roll angle), or, where no roll up to `max_angle` does, by the roll that brings it
    closest. Feet within reach are returned unchanged. Always the toe edge: a choice between toe and heel
    would switch discontinuously while the hip passes over a foot that is out of reach.

    Args:
        hip_pos: (..., 3) hip joint positions.
        ankle_pos, ankle_rot: (..., 3), (..., 3, 3) wanted ankle body poses.
        corners: (4, 3) sole corners in the ankle frame, the toe pair (+x) first.
        reach: the largest hip-ankle distance wanted [m].

    Returns:
        The adjusted ankle positions and rotations.
    """
    need = (ankle_pos - hip_pos).norm(dim=-1) > reach
    if not bool(need.any()):
        return ankle_pos, ankle_rot
    hp, ap, ar = hip_pos[need], ankle_pos[need], ankle_rot[need]  # only the feet out of reach
    p = ap + (ar @ corners[:2].mean(0)[:, None])[..., 0]  # toe edge midpoint: the pivot
    k, w, h = ar[..., :, 1], ap - p, hp - p  # roll axis (the foot's lateral axis), arm, pivot -> hip
    # |R(a) w - h|^2 = |w|^2 + |h|^2 - 2 (A cos a + B sin a + C), Rodrigues' formula for R(a) w
    kw = (k * w).sum(-1, keepdim=True)
    big_a = (h * (w - k * kw)).sum(-1)
    big_b = (h * torch.cross(k, w, dim=-1)).sum(-1)
    big_c = (h * k).sum(-1) * kw[..., 0]
    m = 0.5 * ((w * w).sum(-1) + (h * h).sum(-1) - reach * reach) - big_c  # want A cos a + B sin a >= m
    rho = torch.sqrt(big_a * big_a + big_b * big_b).clamp_min(1e-12)
    phi = torch.atan2(big_b, big_a)  # the roll that brings the ankle closest
    alpha = torch.where(m <= rho, phi - torch.acos((m / rho).clamp(-1.0, 1.0)), phi)
    alpha = alpha.clamp(0.0, max_angle)
    rot = rotvec_to_matrix(k * alpha[..., None])
    ankle_pos, ankle_rot = ankle_pos.clone(), ankle_rot.clone()
    ankle_pos[need], ankle_rot[need] = p + (rot @ w[..., None])[..., 0], rot @ ar
    return ankle_pos, ankle_rot


# ------------------------------------------------------------------------------------ detection


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) of the True runs of a 1-D bool array (stop exclusive)."""
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist(), strict=True))


def detect_stances(height: np.ndarray, speed: np.ndarray, cfg: FootLockConfig, rise: np.ndarray | None = None
                   ) -> np.ndarray:
    """Stance labels (R, T) of R foot tracks from their lowest sole corner's height (R, T) [m], horizontal
    speed (R, T) [m/s] and upward speed `rise` (R, T) [m/s].

    Hysteresis (enter below `enter_height` and `enter_speed` with a vertical speed below `exit_rise` either
    way, stay below `exit_height`, `exit_speed` and a rise of `exit_rise`), then gaps shorter than `min_gap`
    are closed and stances shorter than `min_stance` dropped.
    """
    r, t = height.shape
    enter = (height < cfg.enter_height) & (speed < cfg.enter_speed)
    stay = (height < cfg.exit_height) & (speed < cfg.exit_speed)
    if rise is not None:
        enter &= np.abs(rise) < cfg.exit_rise
        stay &= rise < cfg.exit_rise
    on = np.zeros((r, t), bool)
    state = np.zeros(r, bool)
    for i in range(t):  # vectorised over the tracks
        state = np.where(state, stay[:, i], enter[:, i])
        on[:, i] = state
    out = np.zeros_like(on)
    for k in range(r):
        runs = _runs(on[k])
        merged: list[list[int]] = []
        for s, e in runs:
            if merged and s - merged[-1][1] < cfg.min_gap:
                merged[-1][1] = e
            else:
                merged.append([s, e])
        for s, e in merged:
            if e - s >= cfg.min_stance:
                out[k, s:e] = True
    return out


def _hermite(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Cubic Hermite basis h00, h10, h01, h11 at tau in [0, 1]."""
    t2, t3 = tau * tau, tau * tau * tau
    return 2 * t3 - 3 * t2 + 1, t3 - 2 * t2 + tau, 3 * t2 - 2 * t3, t3 - t2


@dataclasses.dataclass
class Schedule:
    """How each frame of R foot tracks (R, T) takes the lock corrections d of the stances around it:
    w_a d[src_a] + v_a (d[src_a] - d[src_a - 1]) + w_b d[src_b] + v_b (d[src_b + 1] - d[src_b])
    (see `correction_schedule`); a source of -1 contributes nothing."""

    src_a: np.ndarray  # last stance frame before (in stance: the frame itself), or -1
    w_a: np.ndarray  # weight of its correction
    v_a: np.ndarray  # weight of its correction's rate (per frame) at the stance's end
    src_b: np.ndarray  # first stance frame after, or -1
    w_b: np.ndarray
    v_b: np.ndarray


def correction_schedule(stance: np.ndarray, blend: int, bridge: int) -> Schedule:
    """Weights with which each frame takes the lock corrections of the stances around it.

    In stance a frame takes its own correction. Over a swing of at most `bridge` frames the correction
    follows the cubic Hermite curve from the previous stance's last correction to the next stance's first,
    with the corrections' rates of change there as end tangents: the corrected foot leaves and reaches
    its locks with the locked foot's velocity (no jump in foot speed at a stance boundary), and the extra
    distance the locked foot travels is spread over the whole swing. After (before) the other stances,
    and at the clip's ends, the correction goes to zero over `blend` frames (at most half the gap) along
    the Hermite curve with a zero end tangent.
    """
    r, t = stance.shape
    sa, sb = np.full((r, t), -1, np.int64), np.full((r, t), -1, np.int64)
    wa, va, wb, vb = (np.zeros((r, t)) for _ in range(4))
    for k in range(r):
        runs = _runs(stance[k])
        for i, (s, e) in enumerate(runs):
            sa[k, s:e], wa[k, s:e] = np.arange(s, e), 1.0
            nxt = runs[i + 1][0] if i + 1 < len(runs) else None
            prv = runs[i - 1][1] if i > 0 else None
            g = (nxt - e) if nxt is not None else None
            if g is not None and g <= bridge:  # bridged into the next stance, frames e .. nxt-1
                span = g + 1  # frames from e-1 to nxt
                tt = np.arange(e, nxt)
                h00, h10, h01, h11 = _hermite((tt - e + 1) / span)
                sa[k, tt], wa[k, tt], va[k, tt] = e - 1, h00, h10 * span
                sb[k, tt], wb[k, tt], vb[k, tt] = nxt, h01, h11 * span
            else:  # faded out over frames e .. e+n-1
                n = blend if g is None else min(blend, g // 2)
                j = np.arange(n)
                j = j[e + j < t]
                h00, h10, _, _ = _hermite((j + 1) / (n + 1))
                sa[k, e + j], wa[k, e + j], va[k, e + j] = e - 1, h00, h10 * (n + 1)
            if prv is None or s - prv > bridge:  # faded in over frames s-n .. s-1
                n = blend if prv is None else min(blend, (s - prv) // 2)
                j = np.arange(1, n + 1)
                j = j[s - j >= 0]
                _, _, h01, h11 = _hermite((n + 1 - j) / (n + 1))
                sb[k, s - j], wb[k, s - j], vb[k, s - j] = s, h01, h11 * (n + 1)
    return Schedule(sa, wa, va, sb, wb, vb)


def _reachable_anchor(x: torch.Tensor, centre: torch.Tensor, r2: torch.Tensor, ids: torch.Tensor, iters: int
                      ) -> torch.Tensor:
    """Move per-stance points x (S, 2) into the intersection of their frames' disks (centre (F, 2), squared
    radius r2 (F,), stance index ids (F,)): each iteration projects every point onto its most violated disk.

    Frames whose disk is empty (r2 <= 0: out of reach whatever the anchor) are ignored. Where the disks of a
    stance do not intersect, the point ends up between them (the violations balanced, roughly).
    """
    ok = r2 > 0
    if iters <= 0 or not bool(ok.any()):
        return x
    centre, r, ids = centre[ok], r2[ok].sqrt(), ids[ok]
    n = x.shape[0]
    for _ in range(iters):
        off = x[ids] - centre
        dist = off.norm(dim=-1)
        viol = dist - r
        worst = torch.full((n,), -1.0, dtype=x.dtype, device=x.device).scatter_reduce(0, ids, viol, reduce="amax")
        pick = (viol >= worst[ids]) & (viol > 0)
        if not bool(pick.any()):
            break
        # the most violated frame of each violating stance (one of them where several tie)
        target = centre + off * (r / dist.clamp_min(1e-12))[:, None]
        idx = torch.nonzero(pick).flatten()
        x = x.clone()
        x[ids[idx]] = target[idx]
    return x


# ------------------------------------------------------------------------------------ cleanup


@dataclasses.dataclass
class FootLockResult:
    """What `FootLock.__call__` did: cleaned joints and the stance labels and lock weights per foot."""

    joint_quat: torch.Tensor  # (B, T, J, 4) cleaned local joint rotations (input dtype and device)
    contacts: torch.Tensor  # (B, T, 2) bool stance labels
    weight: torch.Tensor  # (B, T, 2) weight of the lock corrections (1 in stance, between stances < 1)


class FootLock:
    """Foot-contact cleanup of a skeleton's clips (see the module docstring)."""

    def __init__(self, skeleton: object | None = None, cfg: FootLockConfig | None = None,
                 feet: tuple[str, str] = FEET, fps: float = FPS) -> None:
        """Prepare the legs and sole corners.

        Args:
            skeleton: `warp_boxloco.motion.Skeleton` (None: the shipped humanoid).
            cfg: thresholds (None: defaults).
            feet: ankle joint names; each carries the box geom of its sole.
            fps: frame rate of the clips.
        """
        self.skel = skeleton if skeleton is not None else motion("skeleton").humanoid_skeleton()
        self.cfg = cfg or FootLockConfig()
        self.fps = fps
        self.feet = feet
        margin = math.radians(self.cfg.limit_margin_deg)
        self.legs = [Leg.of(self.skel, f, margin) for f in feet]
        self.corners = []  # (4, 3) sole-box bottom corners in each ankle body frame
        for f in feet:
            pos, half = self.skel.boxes[self.skel.index(f) + 1]
            sx, sy = np.array([1, 1, -1, -1]), np.array([1, -1, 1, -1])
            self.corners.append(np.stack([pos[0] + sx * half[0], pos[1] + sy * half[1],
                                          np.full(4, pos[2] - half[2])], 1))
        # bodies from the root to each hip's parent (usually the root itself)
        self.chains = []
        for leg in self.legs:
            chain, b = [], int(self.skel.joint_parent[leg.hip])
            while b > 0:
                chain.append(b - 1)
                b = int(self.skel.joint_parent[b - 1])
            self.chains.append(chain[::-1])

    # ------------------------------------------------------------------ forward kinematics
    def _leg_fk(self, i: int, rp: torch.Tensor, rr: torch.Tensor, jr: torch.Tensor) -> dict[str, torch.Tensor]:
        """World frames of leg i: parent rotation, hip position, hip/knee locals, ankle position and rotation."""
        skel, leg = self.skel, self.legs[i]
        dt, dev = rp.dtype, rp.device

        def t(x: np.ndarray) -> torch.Tensor:
            return torch.as_tensor(np.asarray(x, float), dtype=dt, device=dev)

        pos, rot = rp, rr
        for j in self.chains[i]:
            pos = pos + (rot @ t(skel.offsets[j])[:, None])[..., 0]
            rot = rot @ quat_to_matrix(t(skel.rest_quat[j])) @ jr[..., j, :, :]
        out = {"parent_rot": rot, "hip_pos": pos + (rot @ t(skel.offsets[leg.hip])[:, None])[..., 0]}
        r = rot
        p = out["hip_pos"]
        for name, j in (("hip", leg.hip), ("knee", leg.knee), ("ankle", leg.ankle)):
            if name != "hip":
                p = p + (r @ t(skel.offsets[j])[:, None])[..., 0]
            r = r @ quat_to_matrix(t(skel.rest_quat[j])) @ jr[..., j, :, :]
            out[name + "_rot"] = r
        out["ankle_pos"] = p
        return out

    # ------------------------------------------------------------------ the cleanup
    @torch.no_grad()
    def __call__(self, root_pos: torch.Tensor, root_quat: torch.Tensor, joint_quat: torch.Tensor) -> FootLockResult:
        """Lock the stance feet of a batch of clips.

        Args:
            root_pos: (B, T, 3) root positions (unchanged by the cleanup).
            root_quat: (B, T, 4) root orientations, wxyz (unchanged).
            joint_quat: (B, T, J, 4) local joint rotations, wxyz.

        Returns:
            `FootLockResult`: the new joint rotations (only hips, knees and ankles differ, and only on
            frames with a lock correction), stance labels and correction weights.
        """
        threads = torch.get_num_threads()
        if joint_quat.device.type == "cpu" and threads > 1:
            # the tensors are small ((B, T) per leg): intra-op threads only add wake-up latency, which on a
            # busy machine reaches milliseconds per elementwise op (the whole cleanup takes ~10 ms alone)
            torch.set_num_threads(1)
        try:
            return self._clean(root_pos, root_quat, joint_quat)
        finally:
            torch.set_num_threads(threads)

    def _clean(self, root_pos: torch.Tensor, root_quat: torch.Tensor, joint_quat: torch.Tensor) -> FootLockResult:
        out_dtype, dev = joint_quat.dtype, joint_quat.device
        f64 = dict(dtype=torch.float64, device=dev)
        rp, rr = root_pos.to(**f64), quat_to_matrix(root_quat.to(**f64))
        jq = joint_quat.to(**f64)
        jr = quat_to_matrix(jq)  # (B, T, J, 3, 3)
        new_q = jq.clone()
        contacts, weights = [], []
        for i, leg in enumerate(self.legs):
            fk = self._leg_fk(i, rp, rr, jr)
            stance, sched, a_tgt, r_tgt, lifted = self._targets(leg, fk, torch.as_tensor(self.corners[i], **f64))
            contacts.append(torch.as_tensor(stance, device=dev))
            weights.append(torch.as_tensor(sched.w_a + sched.w_b, **f64).clamp(0.0, 1.0))
            if a_tgt is None:
                continue
            act = torch.as_tensor((sched.src_a >= 0) | (sched.src_b >= 0), device=dev) | lifted
            hip, knee, ankle = two_bone_ik(leg, fk["parent_rot"], fk["hip_pos"], jr[..., leg.hip, :, :],
                                           jr[..., leg.knee, :, :], a_tgt, r_tgt, soft=self.cfg.soft_reach)
            for j, m in ((leg.hip, hip), (leg.knee, knee), (leg.ankle, ankle)):
                qn, qo = matrix_to_quat(m), jq[..., j, :]
                qn = torch.where((qn * qo).sum(-1, keepdim=True) < 0, -qn, qn)  # the input's hemisphere
                new_q[..., j, :] = torch.where(act[..., None], qn, qo)
        return FootLockResult(new_q.to(out_dtype), torch.stack(contacts, -1), torch.stack(weights, -1).to(out_dtype))

    def _targets(self, leg: Leg, fk: dict[str, torch.Tensor], cl: torch.Tensor
                 ) -> tuple[np.ndarray, Schedule, torch.Tensor | None, torch.Tensor | None, torch.Tensor | None]:
        """Stance labels, correction schedule, ankle targets (B, T, 3), (B, T, 3, 3) of one leg and the frames
        (B, T) whose foot was lifted out of the ground.

        `cl` holds the leg's sole corners (4, 3) in the ankle frame; targets are None without any stance.
        """
        cfg, fps = self.cfg, self.fps
        a_gen, r_gen = fk["ankle_pos"], fk["ankle_rot"]  # (B, T, 3), (B, T, 3, 3)
        b, t = a_gen.shape[:2]
        f64 = dict(dtype=a_gen.dtype, device=a_gen.device)
        dev = a_gen.device
        # ---- detection: height and horizontal speed of the lowest corner (a material point)
        pts = a_gen[..., None, :] + (r_gen[..., None, :, :] @ cl[:, :, None])[..., 0]  # (B, T, 4, 3)
        height, low = pts[..., 2].min(-1)
        ix = low[:, :-1, None, None].expand(-1, -1, 1, 3)
        dp = (torch.gather(pts[:, 1:], 2, ix) - torch.gather(pts[:, :-1], 2, ix))[:, :, 0] * fps  # (B, T-1, 3)
        vel = torch.stack([dp[..., :2].norm(dim=-1), dp[..., 2]], -1)  # horizontal speed, rise
        per = torch.zeros(b, t, 2, **f64)
        if t > 1:  # mean of the two adjacent intervals (one at the ends)
            per[:, :-1] += vel
            per[:, 1:] += vel
            per[:, 1:-1] *= 0.5
        stance = detect_stances(height.cpu().numpy(), per[..., 0].cpu().numpy(), cfg, per[..., 1].cpu().numpy())
        sched = correction_schedule(stance, cfg.blend, cfg.bridge)
        if not stance.any():
            return stance, sched, None, None, None
        st = torch.as_tensor(stance, device=dev)
        # ---- stance ids: one per run, over the whole batch, and means over each stance
        starts = st & ~torch.cat([torch.zeros_like(st[:, :1]), st[:, :-1]], 1)
        sid = torch.cumsum(starts.flatten().long(), 0).reshape(b, t) - 1
        sid = torch.where(st, sid, torch.full_like(sid, -1))
        ns = int(starts.sum())
        on = sid.flatten() >= 0
        ids = sid.flatten()[on]
        per_frame = sid.clamp_min(0)  # index of each frame's stance (garbage off stance)
        count = torch.zeros(ns, **f64).index_add_(0, ids, torch.ones(len(ids), **f64))

        def stance_mean(x: torch.Tensor) -> torch.Tensor:  # (B, T, ...) -> (ns, ...)
            acc = torch.zeros(ns, *x.shape[2:], **f64).index_add_(0, ids, x.reshape(b * t, *x.shape[2:])[on])
            return acc / count.reshape(ns, *([1] * (x.dim() - 2)))

        # ---- locked orientation: the stance's mean heading, the generated tilt levelled where nearly flat
        fwd = r_gen[..., :, 0]
        yaw = torch.atan2(fwd[..., 1], fwd[..., 0])
        m = stance_mean(torch.stack([torch.cos(yaw), torch.sin(yaw)], -1))
        yaw_lock = torch.atan2(m[:, 1], m[:, 0])[per_frame]
        tilt = _yaw_matrix(-yaw) @ r_gen  # heading removed
        tilt_ang = torch.acos(tilt[..., 2, 2].clamp(-1.0, 1.0))
        keep = level_tilt(tilt_ang, math.radians(cfg.level_deg), math.radians(cfg.level_band_deg))
        keep = keep / tilt_ang.clamp_min(1e-9)  # factor on the tilt's rotation vector
        r_lock = _yaw_matrix(yaw_lock) @ rotvec_to_matrix(matrix_to_rotvec(tilt) * keep[..., None])
        # ---- locked position: the contact point (corners weighted towards the lowest) does not slip
        cz = (r_lock[..., None, :, :] @ cl[:, :, None])[..., 0]  # (B, T, 4, 3) corner offsets, world axes
        wc = torch.softmax(-(cz[..., 2] - cz[..., 2].min(-1, keepdim=True).values) / cfg.pivot_softness, -1)
        piv = (wc[..., None] * cl).sum(-2)  # (B, T, 3) in the foot frame
        same = torch.zeros_like(st)
        same[:, 1:] = st[:, 1:] & (sid[:, 1:] == sid[:, :-1])
        step = torch.zeros(b, t, 3, **f64)  # ankle step that keeps frame t-1's contact point in place
        step[:, 1:] = ((r_lock[:, :-1] - r_lock[:, 1:]) @ piv[:, :-1, :, None])[..., 0]
        cum = torch.cumsum(torch.where(same[..., None], step, torch.zeros_like(step)), 1)
        first = torch.full((ns,), b * t, dtype=torch.long, device=dev).scatter_reduce(
            0, ids, torch.arange(b * t, device=dev)[on], reduce="amin")  # first frame of each stance
        disp = cum - cum.reshape(b * t, 3)[first][per_frame]  # displacement since the stance's first frame
        # height: the lowest corner at its generated height, lifted out of the ground
        z_lock = height.clamp_min(cfg.ground) - cz[..., 2].min(-1).values
        # anchor: the locked contact points fit the generated ones in the least-squares sense, then move to
        # where the leg reaches the locked ankle on every frame of the stance (when such a place exists)
        piv_gen = a_gen + (r_gen @ piv[..., None])[..., 0]
        piv_lock = (r_lock @ piv[..., None])[..., 0]
        anchor = stance_mean(piv_gen[..., :2] - disp[..., :2] - piv_lock[..., :2])  # (ns, 2)
        # the ankle, anchor + disp_t, must lie within the disk about hip_t - disp_t of radius r_t: the reach
        # is the leg's length, plus up to `push_off_reach` for a foot behind the hip (beyond `pivot_reach`
        # short of the leg's length the foot raises its heel to get there, `pivot_into_reach`)
        hip = fk["hip_pos"]
        behind = ((hip - a_gen)[..., :2] * fwd[..., :2]).sum(-1) / fwd[..., :2].norm(dim=-1).clamp_min(1e-9)
        reach = leg.length + cfg.push_off_reach * _smoothstep(behind / 0.1)
        r2 = (reach**2 - (z_lock - hip[..., 2]) ** 2).clamp_min(0.0)
        anchor = _reachable_anchor(anchor, (hip[..., :2] - disp[..., :2]).reshape(b * t, 2)[on],
                                   r2.reshape(b * t)[on], ids, cfg.anchor_iters)
        xy_lock = anchor[per_frame] + disp[..., :2]
        # where no anchor reaches every frame, the foot is dragged along the edge of the reach (it slides)
        rel = xy_lock - hip[..., :2]
        dist = rel.norm(dim=-1)
        r = r2.sqrt()
        xy_lock = torch.where((dist > r)[..., None], hip[..., :2] + rel * (r / dist.clamp_min(1e-12))[..., None],
                              xy_lock)
        # ---- targets: the generated foot plus the corrections of the stances around it (in stance its own)
        sch = {k: torch.as_tensor(v, device=dev) for k, v in dataclasses.asdict(sched).items()}
        last = t - 1

        def carried(d: torch.Tensor, max_rate: float) -> torch.Tensor:  # stance corrections (B, T, ...) -> all frames
            d = torch.where(st.reshape(b, t, *([1] * (d.dim() - 2))), d, torch.zeros_like(d))

            def at(idx: torch.Tensor) -> torch.Tensor:
                ii = idx.clamp(0, last).reshape(b, t, *([1] * (d.dim() - 2))).expand_as(d)
                return torch.gather(d, 1, ii)

            def wgt(w: torch.Tensor) -> torch.Tensor:
                return w.to(d.dtype).reshape(b, t, *([1] * (d.dim() - 2)))

            ia, ib = sch["src_a"], sch["src_b"]
            da, db = at(ia), at(ib)
            # rates at the stance ends: within the stance (one-frame stances would give 0)
            ra = torch.where(wgt(((ia - 1) >= 0) & (ia >= 0)) > 0, da - at(ia - 1), torch.zeros_like(da))
            rb = torch.where(wgt(ib >= 0) > 0, at(ib + 1) - db, torch.zeros_like(db))
            # rates bounded (per frame): a fast slide at a stance end must not throw the swing far off its path
            for r_ in (ra, rb):
                size = r_.norm(dim=-1, keepdim=True) if r_.dim() > 2 else r_.abs()
                r_ *= (max_rate / size.clamp_min(1e-12)).clamp(max=1.0)
            return wgt(sch["w_a"]) * da + wgt(sch["v_a"]) * ra + wgt(sch["w_b"]) * db + wgt(sch["v_b"]) * rb

        xy = a_gen[..., :2] + carried(xy_lock - a_gen[..., :2], cfg.max_rate)
        z = a_gen[..., 2] + carried(z_lock - a_gen[..., 2], cfg.max_rate)
        rv = carried(matrix_to_rotvec(r_lock @ r_gen.transpose(-1, -2)), cfg.max_rate / 0.1)  # world frame
        r_tgt = torch.where(st[..., None, None], r_lock, rotvec_to_matrix(rv) @ r_gen)
        # no sole corner below the ground on any frame: swinging feet that dip into it are lifted out
        floor = cfg.ground - (r_tgt[..., None, :, :] @ cl[:, :, None])[..., 0][..., 2].min(-1).values
        lifted = z < floor
        a_tgt = torch.cat([xy, torch.maximum(z, floor)[..., None]], -1)
        if cfg.pivot_reach > 0:
            a_tgt, r_tgt = pivot_into_reach(fk["hip_pos"], a_tgt, r_tgt, cl, leg.length - cfg.pivot_reach)
        return stance, sched, a_tgt, r_tgt, lifted
