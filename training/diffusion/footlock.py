"""Foot-contact cleanup of generated motion: stance detection, foot locking, analytic leg IK.

The diffusion model's planted feet slide (docs/diffusion.md). Production motion pipelines remove that
after generation; this module does the same on batches of generated clips, in torch (float64 inside,
one CPU thread: the tensors are small). Both legs of every clip go through one pass as (legs x clips,
frames) tracks, and nothing waits for the device: run boundaries come from running maxima of frame
indices instead of Python loops over runs, iterations have fixed counts, there is no boolean-mask
indexing and no numpy round trip, so on CUDA the whole cleanup is captured once per input shape as a
CUDA graph and replayed (`FootLock(cuda_graph=...)`):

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

from .cudagraph import GraphCache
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


def _clamp_angle(m: torch.Tensor, max_angle: float | torch.Tensor) -> torch.Tensor:
    """Rotations scaled down (about their own axis) to at most `max_angle` [rad; a float, or a tensor that
    broadcasts against the batch dimensions of m, where inf means unlimited]."""
    if not isinstance(max_angle, torch.Tensor):
        if not math.isfinite(max_angle):
            return m
        max_angle = torch.tensor(max_angle, dtype=m.dtype, device=m.device)
    max_angle = max_angle[..., None]
    r = matrix_to_rotvec(m)
    ang = r.norm(dim=-1, keepdim=True)
    over = ang > max_angle  # no early exit when nothing is over: that would be a host sync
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
class LegTensors:
    """The fixed geometry of one or several legs as tensors (`Leg.tensors`, `LegTensors.stack`): every field
    has leading dimensions that broadcast against the batch dimensions of the IK's inputs."""

    rest_hip: torch.Tensor  # (..., 3, 3) rest rotations of hip, knee and ankle
    rest_knee: torch.Tensor
    rest_ankle: torch.Tensor
    knee_offset: torch.Tensor  # (..., 3)
    ankle_offset: torch.Tensor  # (..., 3)
    flex_axis: torch.Tensor  # (..., 3)
    l1: torch.Tensor  # (...) thigh length
    l2: torch.Tensor  # (...) shin length
    max_hip: torch.Tensor  # (...) ball-joint ranges [rad] (inf: unlimited)
    max_knee: torch.Tensor
    max_ankle: torch.Tensor
    limited: tuple[bool, bool, bool]  # whether any hip / knee / ankle range is finite (else no clamping)

    @property
    def length(self) -> torch.Tensor:
        """Thigh plus shin length [m], (...)."""
        return self.l1 + self.l2

    @staticmethod
    def stack(legs: list[LegTensors]) -> LegTensors:
        """Legs stacked along a new leading dimension."""
        fields = [f.name for f in dataclasses.fields(LegTensors) if f.name != "limited"]
        lim = tuple(any(lg.limited[i] for lg in legs) for i in range(3))
        return LegTensors(**{k: torch.stack([getattr(lg, k) for lg in legs]) for k in fields}, limited=lim)

    def expand(self, fn: object) -> LegTensors:
        """Every tensor field mapped through `fn(tensor, trailing_dims)` (e.g. to repeat it per trajectory)."""
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name == "limited":
                out[f.name] = v
                continue
            trailing = 2 if f.name.startswith("rest") else 1 if f.name.endswith(("offset", "axis")) else 0
            out[f.name] = fn(v, trailing)
        return LegTensors(**out)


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

    def tensors(self, dtype: torch.dtype = torch.float64, device: torch.device | str = "cpu") -> LegTensors:
        """The geometry as tensors (built once per call site: copying it to a GPU is a host sync)."""
        def t(x: object) -> torch.Tensor:
            return torch.as_tensor(np.asarray(x, float), dtype=dtype, device=device)

        rest = quat_to_matrix(t(self.rest))
        return LegTensors(rest[0], rest[1], rest[2], t(self.knee_offset), t(self.ankle_offset), t(self.flex_axis),
                          t(np.linalg.norm(self.knee_offset)), t(np.linalg.norm(self.ankle_offset)),
                          *(t(a) for a in self.max_angle), limited=tuple(math.isfinite(a) for a in self.max_angle))


def two_bone_ik(
    leg: Leg | LegTensors,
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
        leg: the leg's geometry (`Leg`, or `LegTensors` whose fields broadcast against the batch
            dimensions: several legs in one call).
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
    g = leg.tensors(parent_rot.dtype, parent_rot.device) if isinstance(leg, Leg) else leg
    r0, r1, r2 = g.rest_hip, g.rest_knee, g.rest_ankle
    ko, ao, fx = g.knee_offset[..., :, None], g.ankle_offset[..., :, None], g.flex_axis[..., :, None]
    l1, l2 = g.l1, g.l2
    hip_w = parent_rot @ r0 @ hip_local  # hip body world rotation
    thigh = (hip_w @ ko)[..., 0]  # hip -> knee, world
    knee_w = hip_w @ r1 @ knee_local
    shin = (knee_w @ ao)[..., 0]  # knee -> ankle, world
    # bend-plane normal, oriented as anatomical flexion; the hip's flexion axis where the leg is straight
    flex_w = (hip_w @ fx)[..., 0]
    n_raw = torch.cross(thigh, shin, dim=-1)
    sign = torch.where((n_raw * flex_w).sum(-1, keepdim=True) < 0, -1.0, 1.0).to(parent_rot.dtype)
    n = sign * n_raw + (1e-5 * l1 * l2)[..., None] * flex_w  # (the flexion axis decides only for a straight knee)
    n = n / n.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    phi = torch.atan2((torch.cross(thigh, shin, dim=-1) * n).sum(-1), (thigh * shin).sum(-1))  # signed flexion
    d = (target_pos - hip_pos).norm(dim=-1)
    if soft > 0:
        da = l1 + l2 - soft
        d = torch.where(d > da, da + soft * (1 - torch.exp(-(d - da).clamp_min(0) / soft)), d)
    cos_t = ((d * d - l1 * l1 - l2 * l2) / (2 * l1 * l2)).clamp(-1.0, 1.0)
    phi_t = torch.acos(cos_t)  # 0 (straight, also beyond reach) .. pi
    if g.limited[1]:
        phi_t = torch.minimum(phi_t, g.max_knee)
    # knee: rotate the shin about n (world) by the flexion change; in the hip frame about hip_w^T n
    n_hip = (hip_w.transpose(-1, -2) @ n[..., None])[..., 0]
    dq = _axis_rotation(n_hip, phi_t - phi)
    # knee_w = hip_w rest1 knee_local -> hip_w dq rest1 knee_local, so knee_local' = rest1^T dq rest1 knee_local
    knee_new = r1.transpose(-1, -2) @ dq @ r1 @ knee_local
    if g.limited[1]:
        knee_new = _clamp_angle(knee_new, g.max_knee)
    # hip: shortest arc from the current hip->ankle direction onto the target direction
    shin_new = (hip_w @ r1 @ knee_new @ ao)[..., 0]
    v = thigh + shin_new
    to = target_pos - hip_pos
    at_hip = to.norm(dim=-1, keepdim=True) < 1e-9  # no direction to point at: keep the current one
    to = torch.where(at_hip, v, to)
    unit = [x / x.norm(dim=-1, keepdim=True).clamp_min(1e-12) for x in (v, to)]
    s = _shortest_arc(*unit)
    hip_w_new = s @ hip_w
    par_rest = parent_rot @ r0
    hip_new = par_rest.transpose(-1, -2) @ hip_w_new
    if g.limited[0]:
        hip_new = _clamp_angle(hip_new, g.max_hip)
    knee_w_new = par_rest @ hip_new @ r1 @ knee_new
    ankle_new = (knee_w_new @ r2).transpose(-1, -2) @ target_rot
    if g.limited[2]:
        ankle_new = _clamp_angle(ankle_new, g.max_ankle)
    return hip_new, knee_new, ankle_new


def pivot_into_reach(hip_pos: torch.Tensor, ankle_pos: torch.Tensor, ankle_rot: torch.Tensor, corners: torch.Tensor,
                     reach: float | torch.Tensor, max_angle: float = math.radians(30.0)
                     ) -> tuple[torch.Tensor, torch.Tensor]:
    """Raise the heel of feet whose ankle is farther than `reach` from the hip, rolling them over the toe edge.

    The toe edge keeps its place and the ankle moves on a circle about it, towards the hip (as in
    push-off): by the smallest roll that brings it within `reach` (closed form: the squared distance is a
    sinusoid of the roll angle), or, where no roll up to `max_angle` does, by the roll that brings it
    closest. Feet within reach are returned unchanged. Always the toe edge: a choice between toe and heel
    would switch discontinuously while the hip passes over a foot that is out of reach.

    Computed for every foot and selected (no boolean indexing, no host sync).

    Args:
        hip_pos: (..., 3) hip joint positions.
        ankle_pos, ankle_rot: (..., 3), (..., 3, 3) wanted ankle body poses.
        corners: (4, 3) sole corners in the ankle frame, the toe pair (+x) first (or (..., 4, 3), per foot).
        reach: the largest hip-ankle distance wanted [m] (or a tensor broadcasting against (...)).

    Returns:
        The adjusted ankle positions and rotations.
    """
    need = (ankle_pos - hip_pos).norm(dim=-1) > reach
    hp, ap, ar = hip_pos, ankle_pos, ankle_rot
    p = ap + (ar @ corners[..., :2, :].mean(-2)[..., :, None])[..., 0]  # toe edge midpoint: the pivot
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
    return (torch.where(need[..., None], p + (rot @ w[..., None])[..., 0], ankle_pos),
            torch.where(need[..., None, None], rot @ ar, ankle_rot))


# ------------------------------------------------------------------------------------ detection
#
# Everything below works on whole (tracks, frames) tensors at once: run boundaries come from running maxima
# of frame indices (`_last_true`, `_next_true`), never from Python loops over runs, so the cleanup runs on a
# GPU without host syncs.


def _last_true(mask: torch.Tensor) -> torch.Tensor:
    """Per frame of (R, T) bool tracks, the index of the last True frame at or before it (-1: none)."""
    idx = torch.arange(mask.shape[-1], device=mask.device).expand_as(mask)
    return torch.where(mask, idx, -1).cummax(-1).values


def _next_true(mask: torch.Tensor) -> torch.Tensor:
    """Per frame of (R, T) bool tracks, the index of the first True frame at or after it (T: none)."""
    return mask.shape[-1] - 1 - _last_true(mask.flip(-1)).flip(-1)


def detect_stances(height: np.ndarray | torch.Tensor, speed: np.ndarray | torch.Tensor, cfg: FootLockConfig,
                   rise: np.ndarray | torch.Tensor | None = None) -> np.ndarray | torch.Tensor:
    """Stance labels (R, T) of R foot tracks from their lowest sole corner's height (R, T) [m], horizontal
    speed (R, T) [m/s] and upward speed `rise` (R, T) [m/s] (numpy in, numpy out; torch stays on its device).

    Hysteresis (enter below `enter_height` and `enter_speed` with a vertical speed below `exit_rise` either
    way, stay below `exit_height`, `exit_speed` and a rise of `exit_rise`), then gaps shorter than `min_gap`
    are closed and stances shorter than `min_stance` dropped.
    """
    as_numpy = isinstance(height, np.ndarray)
    h, v = torch.as_tensor(height), torch.as_tensor(speed)
    t = h.shape[-1]
    enter = (h < cfg.enter_height) & (v < cfg.enter_speed)
    stay = (h < cfg.exit_height) & (v < cfg.exit_speed)
    if rise is not None:
        rise = torch.as_tensor(rise)
        enter &= rise.abs() < cfg.exit_rise
        stay &= rise < cfg.exit_rise
    # the hysteresis state on = stay if on before else enter, in closed form: each frame sets (enter and
    # stay), resets (neither), keeps (stay only) or toggles (enter only) the state; the state is the last
    # set/reset's value, flipped by an odd number of toggles since
    event = enter == stay
    toggle = (enter & ~stay).long().cumsum(-1)
    last = _last_true(event)
    lc = last.clamp_min(0)
    base = torch.gather(enter, -1, lc) & (last >= 0)
    flips = toggle - torch.where(last >= 0, torch.gather(toggle, -1, lc), torch.zeros_like(toggle))
    on = base ^ (flips % 2 == 1)
    # close gaps shorter than min_gap between two stances, then drop stances shorter than min_stance
    prev_on, next_on = _last_true(on), _next_true(on)
    on = on | ((prev_on >= 0) & (next_on < t) & (next_on - prev_on - 1 < cfg.min_gap))
    prev_off, next_off = _last_true(~on), _next_true(~on)
    out = on & (next_off - prev_off - 1 >= cfg.min_stance)
    return out.cpu().numpy() if as_numpy else out


def _hermite(tau: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Cubic Hermite basis h00, h10, h01, h11 at tau in [0, 1]."""
    t2, t3 = tau * tau, tau * tau * tau
    return 2 * t3 - 3 * t2 + 1, t3 - 2 * t2 + tau, 3 * t2 - 2 * t3, t3 - t2


@dataclasses.dataclass
class Schedule:
    """How each frame of R foot tracks (R, T) takes the lock corrections d of the stances around it:
    w_a d[src_a] + v_a (d[src_a] - d[src_a - 1]) + w_b d[src_b] + v_b (d[src_b + 1] - d[src_b])
    (see `correction_schedule`); a source of -1 contributes nothing. Arrays of the stance labels' kind
    (numpy or torch, int64 sources and float64 weights)."""

    src_a: np.ndarray | torch.Tensor  # last stance frame before (in stance: the frame itself), or -1
    w_a: np.ndarray | torch.Tensor  # weight of its correction
    v_a: np.ndarray | torch.Tensor  # weight of its correction's rate (per frame) at the stance's end
    src_b: np.ndarray | torch.Tensor  # first stance frame after, or -1
    w_b: np.ndarray | torch.Tensor
    v_b: np.ndarray | torch.Tensor


def correction_schedule(stance: np.ndarray | torch.Tensor, blend: int, bridge: int) -> Schedule:
    """Weights with which each frame takes the lock corrections of the stances around it.

    In stance a frame takes its own correction. Over a swing of at most `bridge` frames the correction
    follows the cubic Hermite curve from the previous stance's last correction to the next stance's first,
    with the corrections' rates of change there as end tangents: the corrected foot leaves and reaches
    its locks with the locked foot's velocity (no jump in foot speed at a stance boundary), and the extra
    distance the locked foot travels is spread over the whole swing. After (before) the other stances,
    and at the clip's ends, the correction goes to zero over `blend` frames (at most half the gap) along
    the Hermite curve with a zero end tangent.
    """
    as_numpy = isinstance(stance, np.ndarray)
    st = torch.as_tensor(stance)
    t = st.shape[-1]
    f64 = dict(dtype=torch.float64, device=st.device)
    idx = torch.arange(t, device=st.device).expand_as(st)
    prev, nxt = _last_true(st), _next_true(st)  # last stance frame at or before, first at or after
    off, has_prev, has_next = ~st, prev >= 0, nxt < t
    gap = nxt - prev - 1  # off frames between the two stances (with either missing: to the clip's end)
    bridged = off & has_prev & has_next & (gap <= bridge)
    n_out = torch.where(has_next, gap // 2, torch.full_like(gap, blend)).clamp(max=blend)  # fade-out length
    n_in = torch.where(has_prev, gap // 2, torch.full_like(gap, blend)).clamp(max=blend)  # fade-in length
    fade_out = off & has_prev & ~bridged & (idx - prev <= n_out)
    fade_in = off & has_next & ~bridged & (nxt - idx <= n_in)
    span = (gap + 1).to(**f64)  # bridged: frames from the last stance frame to the next stance's first
    h00, h10, h01, h11 = _hermite((idx - prev).to(**f64) / span)
    o00, o10, _, _ = _hermite((idx - prev).to(**f64) / (n_out + 1).to(**f64))
    _, _, i01, i11 = _hermite((n_in + 1 - (nxt - idx)).to(**f64) / (n_in + 1).to(**f64))
    zero, one, none = torch.zeros(st.shape, **f64), torch.ones(st.shape, **f64), torch.full_like(idx, -1)
    src_a = torch.where(st, idx, torch.where(bridged | fade_out, prev, none))
    w_a = torch.where(st, one, torch.where(bridged, h00, torch.where(fade_out, o00, zero)))
    v_a = torch.where(bridged, h10 * span, torch.where(fade_out, o10 * (n_out + 1), zero))
    src_b = torch.where(bridged | fade_in, nxt, none)
    w_b = torch.where(bridged, h01, torch.where(fade_in, i01, zero))
    v_b = torch.where(bridged, h11 * span, torch.where(fade_in, i11 * (n_in + 1), zero))
    out = Schedule(src_a, w_a, v_a, src_b, w_b, v_b)
    if as_numpy:
        out = Schedule(*(x.cpu().numpy() for x in dataclasses.astuple(out)))
    return out


def _reachable_anchor(x: torch.Tensor, centre: torch.Tensor, r2: torch.Tensor, ids: torch.Tensor, iters: int,
                      valid: torch.Tensor | None = None) -> torch.Tensor:
    """Move per-stance points x (S, 2) into the intersection of their frames' disks (centre (F, 2), squared
    radius r2 (F,), stance index ids (F,); frames where `valid` is False take no part): each iteration
    projects every point onto its most violated disk.

    Frames whose disk is empty (r2 <= 0: out of reach whatever the anchor) are ignored. Where the disks of a
    stance do not intersect, the point ends up between them (the violations balanced, roughly). Always
    `iters` iterations (no early exit, which would be a host sync): once no disk is violated they change
    nothing.
    """
    if iters <= 0:
        return x
    ok = r2 > 0 if valid is None else valid & (r2 > 0)
    r = r2.clamp_min(0.0).sqrt()
    n = x.shape[0]
    frame = torch.where(ok, torch.arange(len(ids), device=x.device), -1)
    worst0 = torch.full((n,), -1.0, dtype=x.dtype, device=x.device)
    sel0 = torch.full((n,), -1, dtype=torch.long, device=x.device)
    for _ in range(iters):
        off = x[ids] - centre
        dist = off.norm(dim=-1)
        viol = torch.where(ok, dist - r, -1.0)  # ignored frames never count as violated
        worst = worst0.scatter_reduce(0, ids, viol, reduce="amax")
        pick = (viol >= worst[ids]) & (viol > 0)
        # the most violated frame of each violating stance (the last of them where several tie)
        sel = sel0.scatter_reduce(0, ids, torch.where(pick, frame, -1), reduce="amax")
        target = centre + off * (r / dist.clamp_min(1e-12))[:, None]
        x = torch.where((sel >= 0)[:, None], target[sel.clamp_min(0)], x)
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
                 feet: tuple[str, str] = FEET, fps: float = FPS, cuda_graph: bool = True) -> None:
        """Prepare the legs and sole corners.

        Args:
            skeleton: `warp_boxloco.motion.Skeleton` (None: the shipped humanoid).
            cfg: thresholds (None: defaults).
            feet: ankle joint names; each carries the box geom of its sole.
            fps: frame rate of the clips.
            cuda_graph: on CUDA, capture the cleanup once per input shape as a CUDA graph and replay it (the
                cleanup is some 1,800 small kernels without host syncs: eager launching costs far more than
                running them); False, or a failed capture, runs it eagerly. Same kernels, same results.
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
        self._joints = [j for leg in self.legs for j in (leg.hip, leg.knee, leg.ankle)]  # (L * 3) leg joints
        self._cache: dict[tuple[torch.dtype, str], dict] = {}  # constants per dtype and device (`_constants`)
        self._graphs = GraphCache(name="foot-lock CUDA graph", eager_first=False)  # one graph per input shape
        self._graphs.enabled = cuda_graph

    @property
    def cuda_graph(self) -> bool:
        """Whether the cleanup runs as a captured CUDA graph on CUDA (False after a failed capture)."""
        return self._graphs.enabled

    def _constants(self, dtype: torch.dtype, device: torch.device) -> dict:
        """Leg geometry, sole corners and chain frames as tensors on `device`, built once (copying constants
        to a GPU on every call would be a host sync each)."""
        key = (dtype, str(device))
        if key not in self._cache:
            def t(x: object) -> torch.Tensor:
                return torch.as_tensor(np.asarray(x, float), dtype=dtype, device=device)

            skel = self.skel
            self._cache[key] = {
                "legs": LegTensors.stack([leg.tensors(dtype, device) for leg in self.legs]),  # fields (L, ...)
                "corners": t(np.stack(self.corners)),  # (L, 4, 3)
                "hip_offset": t(np.stack([skel.offsets[leg.hip] for leg in self.legs])),  # (L, 3)
                "chains": [[(j, t(skel.offsets[j]), quat_to_matrix(t(skel.rest_quat[j]))) for j in ch]
                           for ch in self.chains],
                "joints": torch.as_tensor(self._joints, dtype=torch.long, device=device),
            }
        return self._cache[key]

    # ------------------------------------------------------------------ forward kinematics
    def _fk(self, c: dict, rp: torch.Tensor, rr: torch.Tensor, jr: torch.Tensor) -> dict[str, torch.Tensor]:
        """World frames of all legs at once, (L, B, T, ...): parent rotation, hip position, hip / knee locals,
        ankle position and rotation."""
        n_legs = len(self.legs)
        frames = []
        for chain in c["chains"][: 1 if all(ch == self.chains[0] for ch in self.chains) else n_legs]:
            pos, rot = rp, rr
            for j, off, rest in chain:
                pos = pos + (rot @ off[:, None])[..., 0]
                rot = rot @ rest @ jr[..., j, :, :]
            frames.append((pos, rot))
        if len(frames) == 1:  # the usual case: both hips hang from the same body
            pos, rot = (x.expand(n_legs, *x.shape) for x in frames[0])
        else:
            pos, rot = (torch.stack(x) for x in zip(*frames, strict=True))
        b, t = jr.shape[:2]
        loc = jr[:, :, c["joints"]].reshape(b, t, n_legs, 3, 3, 3).permute(2, 3, 0, 1, 4, 5)  # (L, 3, B, T, 3, 3)
        g = c["legs"].expand(lambda x, _: x.reshape(x.shape[:1] + (1, 1) + x.shape[1:]))  # against (L, B, T)
        hip_off = c["hip_offset"][:, None, None]
        hip_pos = pos + (rot @ hip_off[..., None])[..., 0]
        hip_rot = rot @ g.rest_hip @ loc[:, 0]
        knee_pos = hip_pos + (hip_rot @ g.knee_offset[..., None])[..., 0]
        knee_rot = hip_rot @ g.rest_knee @ loc[:, 1]
        ankle_pos = knee_pos + (knee_rot @ g.ankle_offset[..., None])[..., 0]
        ankle_rot = knee_rot @ g.rest_ankle @ loc[:, 2]
        return {"parent_rot": rot, "hip_pos": hip_pos, "hip_local": loc[:, 0], "knee_local": loc[:, 1],
                "ankle_pos": ankle_pos, "ankle_rot": ankle_rot}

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
        if joint_quat.device.type == "cuda" and self.cuda_graph:
            return self._replay(root_pos, root_quat, joint_quat)
        threads = torch.get_num_threads()
        if joint_quat.device.type == "cpu" and threads > 1:
            # the tensors are small ((B, T) per leg): intra-op threads only add wake-up latency, which on a
            # busy machine reaches milliseconds per elementwise op (the whole cleanup takes ~10 ms alone)
            torch.set_num_threads(1)
        try:
            return self._clean(root_pos, root_quat, joint_quat)
        finally:
            torch.set_num_threads(threads)

    def _replay(self, root_pos: torch.Tensor, root_quat: torch.Tensor, joint_quat: torch.Tensor) -> FootLockResult:
        """`_clean` on CUDA through a CUDA graph captured on the first call with these shapes (at most 4 kept)."""
        return self._graphs.run("clean", self._clean, root_pos, root_quat, joint_quat)

    def _clean(self, root_pos: torch.Tensor, root_quat: torch.Tensor, joint_quat: torch.Tensor) -> FootLockResult:
        """Both legs of all clips in one pass: every (leg, clip) pair is one track of T frames (leg-major), so
        detection, locking and IK run once on (L * B, T) tensors; no host syncs."""
        out_dtype, dev = joint_quat.dtype, joint_quat.device
        f64 = dict(dtype=torch.float64, device=dev)
        rp, rr = root_pos.to(**f64), quat_to_matrix(root_quat.to(**f64))
        jq = joint_quat.to(**f64)
        jr = quat_to_matrix(jq)  # (B, T, J, 3, 3)
        b, t = jq.shape[:2]
        n_legs = len(self.legs)
        c = self._constants(torch.float64, dev)
        fk = {k: v.reshape(n_legs * b, t, *v.shape[3:]) for k, v in self._fk(c, rp, rr, jr).items()}
        def per_track(x: torch.Tensor, _: int = 0) -> torch.Tensor:  # (L, ...) -> (L * B, 1, ...)
            return x[:, None, None].expand(x.shape[0], b, 1, *x.shape[1:]).reshape(-1, 1, *x.shape[1:])

        g = c["legs"].expand(per_track)  # each track's leg, against (L * B, T)
        cl = per_track(c["corners"])  # (L * B, 1, 4, 3)
        stance, sched, a_tgt, r_tgt, lifted = self._targets(g, fk, cl)
        # a leg with no stance anywhere in the batch is left exactly as generated
        any_stance = stance.reshape(n_legs, b * t).any(-1)[:, None].expand(n_legs, b).reshape(-1, 1)
        act = ((sched.src_a >= 0) | (sched.src_b >= 0) | lifted) & any_stance
        hip, knee, ankle = two_bone_ik(g, fk["parent_rot"], fk["hip_pos"], fk["hip_local"], fk["knee_local"],
                                       a_tgt, r_tgt, soft=self.cfg.soft_reach)

        def per_clip(x: torch.Tensor) -> torch.Tensor:  # (L * B, T, ...) -> (B, T, L, ...)
            x = x.reshape(n_legs, b, t, *x.shape[2:])
            return x.permute(1, 2, 0, *range(3, x.dim()))

        qn = per_clip(matrix_to_quat(torch.stack([hip, knee, ankle], 2))).reshape(b, t, 3 * n_legs, 4)
        qo = jq[:, :, c["joints"]]
        qn = torch.where((qn * qo).sum(-1, keepdim=True) < 0, -qn, qn)  # the input's hemisphere
        act = per_clip(act)[..., None].expand(b, t, n_legs, 3).reshape(b, t, 3 * n_legs)
        new_q = jq.clone()
        new_q[:, :, c["joints"]] = torch.where(act[..., None], qn, qo)
        weight = (sched.w_a + sched.w_b).clamp(0.0, 1.0)
        return FootLockResult(new_q.to(out_dtype), per_clip(stance).contiguous(),
                              per_clip(weight).to(out_dtype).contiguous())

    def _targets(self, leg: LegTensors, fk: dict[str, torch.Tensor], cl: torch.Tensor
                 ) -> tuple[torch.Tensor, Schedule, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Stance labels (R, T), correction schedule, ankle targets (R, T, 3), (R, T, 3, 3) of R foot tracks and
        the frames (R, T) whose foot was lifted out of the ground.

        `leg` holds each track's leg geometry and `cl` its sole corners (R, 1, 4, 3) in the ankle frame.
        """
        cfg, fps = self.cfg, self.fps
        a_gen, r_gen = fk["ankle_pos"], fk["ankle_rot"]  # (R, T, 3), (R, T, 3, 3)
        b, t = a_gen.shape[:2]
        f64 = dict(dtype=a_gen.dtype, device=a_gen.device)
        dev = a_gen.device
        # ---- detection: height and horizontal speed of the lowest corner (a material point)
        pts = a_gen[..., None, :] + (r_gen[..., None, :, :] @ cl[..., None])[..., 0]  # (R, T, 4, 3)
        height, low = pts[..., 2].min(-1)
        ix = low[:, :-1, None, None].expand(-1, -1, 1, 3)
        dp = (torch.gather(pts[:, 1:], 2, ix) - torch.gather(pts[:, :-1], 2, ix))[:, :, 0] * fps  # (R, T-1, 3)
        vel = torch.stack([dp[..., :2].norm(dim=-1), dp[..., 2]], -1)  # horizontal speed, rise
        per = torch.zeros(b, t, 2, **f64)
        if t > 1:  # mean of the two adjacent intervals (one at the ends)
            per[:, :-1] += vel
            per[:, 1:] += vel
            per[:, 1:-1] *= 0.5
        st = detect_stances(height, per[..., 0], cfg, per[..., 1])
        sched = correction_schedule(st, cfg.blend, cfg.bridge)
        # ---- stance ids: the flat index of each stance's first frame (a buffer of R * T stances, mostly unused)
        starts = st & ~torch.cat([torch.zeros_like(st[:, :1]), st[:, :-1]], 1)
        flat = torch.arange(b * t, device=dev).reshape(b, t)
        sid = torch.where(st, torch.where(starts, flat, -1).cummax(1).values, -1)
        per_frame = sid.clamp_min(0)  # index of each frame's stance (garbage off stance)
        ns, ids, on = b * t, per_frame.flatten(), st.flatten()
        count = torch.zeros(ns, **f64).index_add_(0, ids, on.to(a_gen.dtype)).clamp_min(1.0)

        def stance_mean(x: torch.Tensor) -> torch.Tensor:  # (R, T, ...) -> (ns, ...)
            xf = x.reshape(b * t, *x.shape[2:])
            xf = torch.where(on.reshape(-1, *([1] * (xf.dim() - 1))), xf, torch.zeros_like(xf))
            acc = torch.zeros(ns, *x.shape[2:], **f64).index_add_(0, ids, xf)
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
        cz = (r_lock[..., None, :, :] @ cl[..., None])[..., 0]  # (R, T, 4, 3) corner offsets, world axes
        wc = torch.softmax(-(cz[..., 2] - cz[..., 2].min(-1, keepdim=True).values) / cfg.pivot_softness, -1)
        piv = (wc[..., None] * cl).sum(-2)  # (R, T, 3) in the foot frame
        same = torch.zeros_like(st)
        same[:, 1:] = st[:, 1:] & (sid[:, 1:] == sid[:, :-1])
        step = torch.zeros(b, t, 3, **f64)  # ankle step that keeps frame t-1's contact point in place
        step[:, 1:] = ((r_lock[:, :-1] - r_lock[:, 1:]) @ piv[:, :-1, :, None])[..., 0]
        cum = torch.cumsum(torch.where(same[..., None], step, torch.zeros_like(step)), 1)
        disp = cum - cum.reshape(b * t, 3)[per_frame]  # displacement since the stance's first frame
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
        anchor = _reachable_anchor(anchor, (hip[..., :2] - disp[..., :2]).reshape(b * t, 2), r2.reshape(b * t),
                                   ids, cfg.anchor_iters, valid=on)
        xy_lock = anchor[per_frame] + disp[..., :2]
        # where no anchor reaches every frame, the foot is dragged along the edge of the reach (it slides)
        rel = xy_lock - hip[..., :2]
        dist = rel.norm(dim=-1)
        r = r2.sqrt()
        xy_lock = torch.where((dist > r)[..., None], hip[..., :2] + rel * (r / dist.clamp_min(1e-12))[..., None],
                              xy_lock)
        # ---- targets: the generated foot plus the corrections of the stances around it (in stance its own)
        sch = {f.name: getattr(sched, f.name) for f in dataclasses.fields(sched)}
        last = t - 1

        def carried(d: torch.Tensor, max_rate: float) -> torch.Tensor:  # stance corrections (R, T, ...) -> all frames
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
        floor = cfg.ground - (r_tgt[..., None, :, :] @ cl[..., None])[..., 0][..., 2].min(-1).values
        lifted = z < floor
        a_tgt = torch.cat([xy, torch.maximum(z, floor)[..., None]], -1)
        if cfg.pivot_reach > 0:
            a_tgt, r_tgt = pivot_into_reach(fk["hip_pos"], a_tgt, r_tgt, cl, leg.length - cfg.pivot_reach)
        return st, sched, a_tgt, r_tgt, lifted
