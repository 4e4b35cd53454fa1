"""Parallel long-form generation (paper 4.1.5) and the checked waypoint interface.

A trajectory is a start pose and K waypoints (x, y, yaw), 0.5 s apart. Window j (j = 0..K-2) starts at
waypoint j (the start pose is waypoint 0) and reaches waypoints j+1 and j+2, so window j's second
segment and window j+1's first segment cover the same frames with the same anchors. The sampler's
state is therefore kept per *segment*, (B, K, N, D): at every denoising step the K-1 windows are
gathered from it, denoised as one batch, and their x0 estimates scattered back, blending the two
windows that share a segment (a linear cross-fade by default, or their mean, see `overlap_weights`). Each step's
state is thus consistent on every overlap by construction. The cross-fade takes both frames of a seam from
the window whose middle it is, where the model's x0 jumps; `seam_repair` replaces that jump of the joints
by the motion around it in every step's estimate.

Waypoints that the model cannot follow (steps longer or more sideways than the corpus ever walks in
0.5 s, stops more abrupt than the corpus decelerates, turns faster than it turns) are clamped with a
`WaypointWarning` or rejected with a `WaypointError`, never passed on silently.
"""

from __future__ import annotations

import dataclasses
import math
import os
import warnings
from typing import Literal

import numpy as np
import torch

from .cudagraph import GraphCache
from .footlock import FootLock, FootLockConfig
from .model import DiffusionConfig, MotionDenoiser
from .representation import (
    FPS,
    Layout,
    condition_from_waypoints,
    decode_segments,
    matrix_to_quat,
    waypoint_pose,
)
from .schedule import CosineSchedule, ddim_sample, guided

# Classifier-free guidance weight of generation, evaluation and the bench (1: no guidance, one network pass per
# step). Measured on the shipped 53 k-step model, 297 trajectories: 1 beats 2 on every metric (bidirectional
# 0.99 vs 1.49 mm, skate 1.30 vs 1.42 cm/s, seams 10.92 vs 11.25 deg at seams) at half the network passes; on the
# 13.7 k-step model 2 had been better (3.9 vs 4.2 mm). docs/diffusion.md "Guidance, sampler steps".
DEFAULT_GUIDANCE = 1.0

DEFAULT_CHECKPOINT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "checkpoints", "diffusion.pt")
"""The shipped checkpoint, loaded by `MotionGenerator.load()` without a path."""


class WaypointError(ValueError):
    """Waypoints are malformed or outside what the model can walk (see the message for which and why)."""


class WaypointWarning(UserWarning):
    """Waypoints were outside what the model can walk and have been clamped."""


@dataclasses.dataclass(frozen=True)
class WaypointLimits:
    """Per-segment (0.5 s) motion the training corpus covers; waypoints outside are clamped or rejected.

    Displacements are in the heading frame of the segment's start waypoint (x forward, y left).
    """

    dx_min: float = -0.3
    """Most backward step [m]."""
    dx_max: float = 1.0
    """Longest forward step [m]."""
    dy_max: float = 0.35
    """Largest sideways step, either side [m]."""
    dstep_max: float = 0.3
    """Largest change of step length between consecutive segments [m] (how fast it starts and stops)."""
    dyaw_max: float = 1.2
    """Largest heading change in one segment [rad]."""

    @staticmethod
    def from_steps(steps: np.ndarray, dsteps: np.ndarray, dyaws: np.ndarray, margin: float = 1.1) -> WaypointLimits:
        """Limits that cover everything the corpus does (its extremes, widened by `margin` and 2 cm / 1 deg).

        Args:
            steps: (S, 2) local (dx, dy) of every corpus segment.
            dsteps: (S2,) changes of step length between consecutive segments.
            dyaws: (S,) heading changes per segment [rad].
            margin: factor applied to every bound.
        """
        lo, hi = steps.min(0), steps.max(0)
        return WaypointLimits(
            dx_min=float(min(lo[0], 0.0) * margin - 0.02), dx_max=float(hi[0] * margin + 0.02),
            dy_max=float(max(abs(lo[1]), abs(hi[1])) * margin + 0.02),
            dstep_max=float(np.abs(dsteps).max() * margin + 0.02),
            dyaw_max=float(np.abs(dyaws).max() * margin + math.radians(1.0)),
        )  # fmt: skip


def _wrap(a: np.ndarray | float) -> np.ndarray:
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def check_waypoints(
    start: np.ndarray, waypoints: np.ndarray, limits: WaypointLimits, on_bad: Literal["clamp", "raise"] = "clamp"
) -> np.ndarray:
    """Validate a waypoint path, clamping (with a warning) or rejecting what the model cannot walk.

    Clamping walks the path in order and moves each offending waypoint to the nearest admissible pose
    given the (already clamped) previous ones; later waypoints keep their requested positions.

    Args:
        start: (3,) start pose (x, y, yaw) [m, m, rad].
        waypoints: (K, 3) waypoints (x, y, yaw), 0.5 s apart, K >= 2.
        limits: what the model covers.
        on_bad: "clamp" or "raise".

    Returns:
        (K, 3) admissible waypoints (a copy).

    Raises:
        WaypointError: malformed input (shape, non-finite values, K < 2), or any violation when on_bad="raise".
    """
    start = np.asarray(start, dtype=np.float64)
    wps = np.array(waypoints, dtype=np.float64)
    if start.shape != (3,) or wps.ndim != 2 or wps.shape[1] != 3:
        raise WaypointError(f"start must be (3,) and waypoints (K, 3) of (x, y, yaw); got {start.shape}, {wps.shape}")
    if wps.shape[0] < 2:
        raise WaypointError(f"need at least 2 waypoints (one window), got {wps.shape[0]}")
    if not (np.isfinite(start).all() and np.isfinite(wps).all()):
        bad = sorted(set(np.nonzero(~np.isfinite(wps))[0].tolist()))
        raise WaypointError(f"non-finite values in start or in waypoints {bad}")
    path = np.vstack([start, wps])  # (K+1, 3)
    problems: list[str] = []
    prev_len = None
    for k in range(1, path.shape[0]):
        x0, y0, yaw0 = path[k - 1]
        c, s = math.cos(yaw0), math.sin(yaw0)
        dxw, dyw = path[k, 0] - x0, path[k, 1] - y0
        dx, dy = c * dxw + s * dyw, -s * dxw + c * dyw  # step in the previous waypoint's heading frame
        why = []
        if not limits.dx_min <= dx <= limits.dx_max:
            why.append(f"forward step {dx:.2f} m outside [{limits.dx_min:.2f}, {limits.dx_max:.2f}]")
            dx = min(max(dx, limits.dx_min), limits.dx_max)
        if abs(dy) > limits.dy_max:
            why.append(f"sideways step {dy:.2f} m beyond +-{limits.dy_max:.2f}")
            dy = math.copysign(limits.dy_max, dy)
        length = math.hypot(dx, dy)
        if prev_len is not None and abs(length - prev_len) > limits.dstep_max:
            target = prev_len + math.copysign(limits.dstep_max, length - prev_len)
            kind = "stops" if length < prev_len else "speeds up"
            why.append(f"{kind} too abruptly (step {prev_len:.2f} -> {length:.2f} m, "
                       f"max change {limits.dstep_max:.2f})")
            if length > 1e-9:
                dx, dy = dx * target / length, dy * target / length
            else:  # a full stop requested from a walk: keep walking forward, slower
                dx, dy = target, 0.0
            length = target
        dyaw = float(_wrap(path[k, 2] - yaw0))
        if abs(dyaw) > limits.dyaw_max:
            why.append(f"turn {math.degrees(dyaw):.0f} deg beyond +-{math.degrees(limits.dyaw_max):.0f}")
            dyaw = math.copysign(limits.dyaw_max, dyaw)
        if why:
            problems.append(f"waypoint {k - 1}: " + "; ".join(why))
            path[k] = [x0 + c * dx - s * dy, y0 + s * dx + c * dy, yaw0 + dyaw]
        prev_len = length
    if problems:
        text = "waypoints outside what the motion model can walk in 0.5 s:\n  " + "\n  ".join(problems)
        if on_bad == "raise":
            raise WaypointError(text)
        warnings.warn(text + "\n(clamped)", WaypointWarning, stacklevel=2)
    return path[1:]


# ------------------------------------------------------------------------- windows <-> segments


def segments_to_windows(seg: torch.Tensor) -> torch.Tensor:
    """Windows of consecutive segment pairs: (B, K, N, D) -> (B, K-1, 2N, D)."""
    return torch.cat([seg[:, :-1], seg[:, 1:]], dim=2)


def overlap_weights(n_windows: int, n_seg: int, mode: str = "ramp", device: torch.device | str | None = None
                    ) -> tuple[torch.Tensor, torch.Tensor]:
    """Weights of each window's first and second half when merging windows into segments.

    Inner segments are covered by two windows (the earlier one's second half, the later one's first half);
    the weights of the two sum to 1 on every frame. "mean" weighs both 1/2. "ramp" cross-fades linearly
    from the earlier window to the later one across the segment, (i + 1/2) / N for the later window, so
    that the two frames on either side of a segment seam both come (almost) entirely from the one window
    that contains that seam in its middle: no window's own discontinuity at its ends reaches the output.

    Returns:
        first (W, N) and second (W, N): weights of window j's first and second half (cached per shape and
        device: not to be modified).
    """
    key = (n_windows, n_seg, mode, str(device))
    if key not in _OVERLAP_WEIGHTS:  # built once per shape and device (generation merges at every step)
        _OVERLAP_WEIGHTS[key] = _overlap_weights(n_windows, n_seg, mode, device)
    return _OVERLAP_WEIGHTS[key]


_OVERLAP_WEIGHTS: dict[tuple, tuple[torch.Tensor, torch.Tensor]] = {}


def _overlap_weights(n_windows: int, n_seg: int, mode: str, device: torch.device | str | None
                     ) -> tuple[torch.Tensor, torch.Tensor]:
    ramp = (torch.arange(n_seg, dtype=torch.float32, device=device) + 0.5) / n_seg  # (N,)
    if mode == "mean":
        ramp = torch.full_like(ramp, 0.5)
    elif mode != "ramp":
        raise ValueError(f"overlap mode must be 'ramp' or 'mean', got {mode!r}")
    first = ramp.expand(n_windows, n_seg).clone()
    second = (1 - ramp).expand(n_windows, n_seg).clone()
    first[0] = 1.0  # segment 0 belongs to window 0 only
    second[-1] = 1.0  # the last segment to the last window only
    return first, second


def windows_to_segments(win: torch.Tensor, mode: str = "ramp") -> torch.Tensor:
    """Merge the windows that cover each segment (see `overlap_weights`): (B, K-1, 2N, D) -> (B, K, N, D)."""
    b, w, n2, d = win.shape
    n = n2 // 2
    first, second = overlap_weights(w, n, mode, win.device)  # (W, N) each
    acc = win.new_zeros(b, w + 1, n, d)
    acc[:, :-1] += win[:, :, :n] * first[..., None]
    acc[:, 1:] += win[:, :, n:] * second[..., None]
    return acc


def _lagrange(nodes: list[int], at: int) -> list[float]:
    """Weights of the polynomial through values at `nodes` evaluated at `at`."""
    w = []
    for i, xi in enumerate(nodes):
        p = 1.0
        for j, xj in enumerate(nodes):
            if j != i:
                p *= (at - xj) / (xi - xj)
        w.append(p)
    return w



def seam_repair(seg: torch.Tensor, feats: slice | torch.Tensor, width: int = 5, span: int = 1) -> torch.Tensor:
    """Replace the model's jump of features `feats` at every segment seam by the motion around it: (B, K, N, D) -> same.

    The frames on both sides of the seam between segments s and s+1 come (almost) entirely from window s
    ("ramp" merging), where they are that window's middle: the frame at which the root features change
    anchor. The trained model's x0 estimate jumps there (its upper body turns about 1.6x as far across its
    window middle, and 1.2x across the changes next to it, as between any other two frames, at every
    denoising step; the training windows start at random frames, so the data has no such jump). No other
    window sees both sides of a seam, so the jump cannot be reconciled from the overlaps. Instead, the
    2 * span - 1 frame-to-frame changes around the seam are replaced by the cubic through the changes
    `span` and `span` + 1 frames away on either side (acceleration peaks survive, a jump does not), and the
    displacement that removes is taken out as an offset, half on each side, fading out (smoothstep) over
    `width` frames beyond; frames farther from a seam are untouched.

    Args:
        seg: (B, K, N, D) features (merged segments; consistent on every overlap).
        feats: which features to repair, a slice or index tensor (joints' 6D; the root keeps its anchor changes).
        width: frames beyond the repaired changes on each side that the offset fades over.
        span: 1 repairs the change across the seam only, 2 also the one on either side.
    """
    b, k, n, d = seg.shape
    if k < 2 or width <= 0:
        return seg
    if not (1 <= span and span + 1 + width <= n // 2 + 1 and width >= 1):
        raise ValueError(f"seam span {span} + width {width} too wide for segments of {n} frames")
    # the repair is linear in the changes around each seam and the same at every seam (their zones do not
    # overlap): one gather, one small matmul and one scatter for all seams and features (a handful of
    # kernels per call rather than ~110: it runs at every denoising step)
    op, uses, zone = _seam_operator(k, n, span, width, seg.dtype, seg.device)
    x = seg.reshape(b, k * n, d)
    f = x[..., feats]
    v = f[:, 1:] - f[:, :-1]  # (B, KN-1, F): v[i] is the change from frame i to i+1
    corr = op @ v[:, uses]  # (B, K-1, Z, F): the correction of the frames in each seam's zone
    f = f.clone()
    f[:, zone] = f[:, zone] + corr
    out = x.clone()
    out[..., feats] = f
    return out.reshape(b, k, n, d)


_SEAM_OPERATORS: dict[tuple, tuple[torch.Tensor, torch.Tensor, torch.Tensor]] = {}


def _seam_operator(k: int, n: int, span: int, width: int, dtype: torch.dtype, device: torch.device
                   ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """`seam_repair`'s linear map for one seam, (Z, U), and the indices of the U changes it reads and the Z
    frames it corrects at each of the K-1 seams, (K-1, U) and (K-1, Z); built once per shape and device.

    About a seam whose change is c (from frame c to c + 1): the 2 span - 1 changes c - span + 1 .. c + span - 1
    are replaced by the cubic through the changes at c -+ span, c -+ (span + 1); the displacement this adds
    (their sum) is taken out half on each side, so frames c - span + 1 .. c + span get the running sum of the
    new-minus-old changes minus half the total, and the `width` frames beyond each side that offset faded
    by a smoothstep.
    """
    key = (k, n, span, width, dtype, str(device))
    if key not in _SEAM_OPERATORS:
        uses = list(range(-(span + 1), span + 2))  # change offsets read
        zone = list(range(-span + 1 - width, span + width + 1))  # frame offsets written
        nodes = [-(span + 1), -span, span, span + 1]
        iu, iz = {o: i for i, o in enumerate(uses)}, {o: i for i, o in enumerate(zone)}
        dv = []  # new minus old change of each repaired transition, as a row over the changes read
        for r in range(-span + 1, span):
            row = np.zeros(len(uses))
            for wi, o in zip(_lagrange(nodes, r), nodes, strict=True):
                row[iu[o]] += wi
            row[iu[r]] -= 1.0
            dv.append(row)
        total = sum(dv)
        op = np.zeros((len(zone), len(uses)))
        left = -span + 1  # first frame of the repaired zone; its last is span
        acc = -0.5 * total
        op[iz[left]] += acc
        for r, row in enumerate(dv):
            acc = acc + row
            op[iz[left + r + 1]] += acc
        u = np.arange(1, width + 1) / (width + 1)
        fade = 1 - u * u * (3 - 2 * u)  # smoothstep from 1 (next to the zone) down to 0
        for i in range(width):
            op[iz[left - 1 - i]] += -0.5 * total * fade[i]
            op[iz[span + 1 + i]] += 0.5 * total * fade[i]
        c = np.arange(1, k) * n - 1  # the change across each seam
        _SEAM_OPERATORS[key] = (torch.as_tensor(op, dtype=dtype, device=device),
                                torch.as_tensor(c[:, None] + np.array(uses), device=device),
                                torch.as_tensor(c[:, None] + np.array(zone), device=device))
    return _SEAM_OPERATORS[key]


# ------------------------------------------------------------------------------------ generator


@dataclasses.dataclass
class Normalizer:
    """Mean and std of features and conditions (computed on the training corpus).

    Feature statistics are either per feature, (D,), or per feature *and frame of the segment*, (N, D).
    The latter normalises each of a segment's N frames on its own: the root features jump between a
    segment's last frame and the next segment's first (their anchors change), and the goal-centric root
    at a waypoint frame is nearly constant; per-frame statistics remove the jump and magnify errors at
    the waypoints. Both halves of a window are segments, so one (N, D) table serves every segment.
    """

    x_mean: torch.Tensor  # (D,) or (N, D)
    x_std: torch.Tensor  # (D,) or (N, D)
    c_mean: torch.Tensor  # (18,)
    c_std: torch.Tensor  # (18,)

    def _seg(self, x: torch.Tensor) -> torch.Tensor:
        # (..., F, D) with F a multiple of N -> (..., F/N, N, D) when the statistics are per frame
        if self.x_mean.dim() == 1:
            return x
        n = self.x_mean.shape[0]
        return x.reshape(*x.shape[:-2], x.shape[-2] // n, n, x.shape[-1])

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        """Normalised features of x (..., F, D), F = 2N (windows) or N (segments)."""
        return ((self._seg(x) - self.x_mean) / self.x_std).reshape(x.shape)

    def denormalize(self, x: torch.Tensor) -> torch.Tensor:
        """Inverse of `normalize`."""
        return (self._seg(x) * self.x_std + self.x_mean).reshape(x.shape)

    def to(self, device: torch.device | str) -> Normalizer:
        """Copy onto a device."""
        return Normalizer(*(t.to(device) for t in (self.x_mean, self.x_std, self.c_mean, self.c_std)))

    def state_dict(self) -> dict[str, torch.Tensor]:
        """Tensors for a checkpoint."""
        return {k: v.cpu() for k, v in dataclasses.asdict(self).items()}


@dataclasses.dataclass
class Generated:
    """A batch of generated trajectories in the world frame of the waypoints.

    Attributes:
        root_pos: (B, K*N, 3) root positions of frames 1..K*N after the start.
        root_quat: (B, K*N, 4) root orientations, wxyz.
        joint_quat: (B, K*N, M, 4) local joint rotations, wxyz, the humanoid's joint order.
        segments: (B, K, N, D) the final un-normalised features per segment (the raw model output).
        waypoints: (B, K, 3) the (possibly clamped) waypoints that were followed.
        joint_quat_raw: (B, K*N, M, 4) the joint rotations as the model generated them, before the foot
            cleanup (`training.diffusion.footlock`); None when no cleanup ran (then `joint_quat` is raw).
        contacts: (B, K*N, 2) bool stance labels of the left and right foot found by the cleanup, or None.
    """

    root_pos: torch.Tensor
    root_quat: torch.Tensor
    joint_quat: torch.Tensor
    segments: torch.Tensor
    waypoints: torch.Tensor
    joint_quat_raw: torch.Tensor | None = None
    contacts: torch.Tensor | None = None

    @property
    def raw(self) -> Generated:
        """The same trajectories without the foot cleanup (itself when none ran)."""
        if self.joint_quat_raw is None:
            return self
        return Generated(self.root_pos, self.root_quat, self.joint_quat_raw, self.segments, self.waypoints)

    def clip(self, i: int = 0):  # noqa: ANN201 (MotionClip, imported lazily)
        """Trajectory i as a `warp_boxloco.motion.MotionClip` (30 fps); `.to_qpos()` gives humanoid qpos.

        The clip carries the cleaned joints and, when the foot cleanup ran, its stance labels as contacts
        of "lankle" and "rankle".
        """
        from .footlock import FEET
        from .motion_data import motion

        def np64(t: torch.Tensor) -> np.ndarray:
            return t.double().cpu().numpy()

        extra = {}
        if self.contacts is not None:
            extra = {"contacts": self.contacts[i].cpu().numpy(), "contact_names": list(FEET)}
        return motion().MotionClip(fps=30.0, root_pos=np64(self.root_pos[i]), root_quat=np64(self.root_quat[i]),
                                   joint_quat=np64(self.joint_quat[i]), name=f"diffusion_{i}", **extra)


class MotionGenerator:
    """A trained denoiser with its normaliser and waypoint limits; generates long-form walking."""

    def __init__(
        self,
        model: MotionDenoiser,
        norm: Normalizer,
        limits: WaypointLimits | None = None,
        device: torch.device | str = "cpu",
        cuda_graph: bool = True,
    ) -> None:
        """Wrap a model.

        Args:
            model: the denoiser (set to eval mode here).
            norm: its feature normaliser.
            limits: admissible waypoint steps (None: `WaypointLimits()` defaults).
            device: where to sample.
            cuda_graph: on CUDA, capture the whole sampler (every denoising step, guidance, merging and seam
                repair) once per input shape and settings as a CUDA graph and replay it (`cudagraph.GraphCache`).
        """
        self.device = torch.device(device)
        self.model = model.to(self.device).eval()
        self.cfg: DiffusionConfig = model.cfg
        self.layout: Layout = self.cfg.layout
        self.norm = norm.to(self.device)
        self.limits = limits or WaypointLimits()
        self.sched = CosineSchedule(self.cfg.timesteps).to(self.device)
        self._foot_lock: FootLock | None = None  # built on first use (needs the humanoid skeleton)
        self._seam_groups: list[tuple[torch.Tensor, int]] | None = None  # built on first use (`seam_groups`)
        self._sampler_graphs = GraphCache(name="diffusion sampler CUDA graph")
        self._sampler_graphs.enabled = cuda_graph

    @classmethod
    def load(cls, path: str | None = None, device: torch.device | str = "cpu") -> MotionGenerator:
        """Load a checkpoint written by `training.diffusion.train` (EMA weights); None: the shipped one.

        Raises:
            FileNotFoundError: no checkpoint at `path`.
            ValueError: the file is not a diffusion checkpoint (names the file and the missing entry or why
                it cannot be read).
        """
        path = path or DEFAULT_CHECKPOINT
        if not os.path.exists(path):
            raise FileNotFoundError(f"diffusion checkpoint {path} not found")
        try:
            ckpt = torch.load(path, map_location="cpu", weights_only=False)
        except Exception as exc:  # noqa: BLE001 - torch.load of a foreign file raises almost anything
            raise ValueError(f"{path}: not a readable diffusion checkpoint ({type(exc).__name__}: {exc})") from None
        missing = [k for k in ("config", "model", "norm") if not isinstance(ckpt, dict) or k not in ckpt]
        if missing:
            raise ValueError(f"{path}: not a diffusion checkpoint (missing {', '.join(missing)})")
        try:
            cfg = DiffusionConfig(**ckpt["config"])
            model = MotionDenoiser(cfg)
            model.load_state_dict(ckpt["model"])
            limits = WaypointLimits(**ckpt["limits"]) if ckpt.get("limits") else None
            norm = Normalizer(**ckpt["norm"])
        except (TypeError, RuntimeError, ValueError) as exc:  # another version's config or weights
            raise ValueError(f"{path}: diffusion checkpoint does not match this model ({type(exc).__name__}: "
                             f"{str(exc).splitlines()[0]})") from None
        return cls(model, norm, limits, device)

    @torch.no_grad()
    def sample_windows(
        self, cond: torch.Tensor, steps: int = 10, guidance: float = 1.0, generator: torch.Generator | None = None
    ) -> torch.Tensor:
        """Independent single windows (no long-form coupling).

        Args:
            cond: (B, 18) un-normalised conditions.
            steps: DDIM steps.
            guidance: classifier-free guidance weight (1 = none).
            generator: noise source.

        Returns:
            (B, 2N, D) un-normalised features.
        """
        n = self.norm
        c = (cond.to(self.device) - n.c_mean) / n.c_std
        shape = (cond.shape[0], self.cfg.n_frames, self.layout.dim)
        noise = torch.randn(shape, generator=generator).to(self.device)
        x = ddim_sample(lambda z, t: guided(self.model, z, t, c, guidance), self.sched, shape, steps, noise=noise)
        return n.denormalize(x)

    @torch.no_grad()
    def generate(
        self,
        start: np.ndarray | torch.Tensor,
        waypoints: np.ndarray | torch.Tensor,
        steps: int = 10,
        guidance: float = DEFAULT_GUIDANCE,
        bidirectional: bool = True,
        on_bad: Literal["clamp", "raise"] = "clamp",
        generator: torch.Generator | None = None,
        noise: torch.Tensor | None = None,
        bf16: bool = False,
        overlap: str = "ramp",
        foot_lock: bool | FootLockConfig = True,
        seam_width: int = 4,
        seam_steps: str = "all",
    ) -> Generated:
        """Generate walking through K waypoints, for one or a batch of trajectories.

        Args:
            start: (3,) or (B, 3) start poses (x, y, yaw).
            waypoints: (K, 3) or (B, K, 3) waypoints, 0.5 s apart, K >= 2.
            steps: DDIM steps (network evaluations; doubled in cost when guidance != 1).
            guidance: classifier-free guidance weight (default DEFAULT_GUIDANCE = 1, plain conditioning, as
                evaluated in reports/diffusion.json; another weight doubles the network passes).
            bidirectional: blend egocentric and goal-centric roots (False: egocentric only, the ablation).
            on_bad: clamp (with a `WaypointWarning`) or raise `WaypointError` on inadmissible waypoints.
            generator: noise source (CPU generator; the noise is moved to the device).
            noise: (B, K, N, D) initial noise instead of drawing it.
            bf16: run the network under bfloat16 autocast (about 2x faster on CPUs with AMX/AVX-512 bf16);
                the sampler state and decoding stay float32.
            overlap: how the two windows on each overlap are merged at every step, "ramp" or "mean"
                (see `overlap_weights`).
            foot_lock: clean up foot contacts after sampling (`training.diffusion.footlock`: stance feet
                locked by leg IK; the root is not changed): True (default settings), a `FootLockConfig`,
                or False for the raw model output. The raw joints stay in `Generated.joint_quat_raw`.
            seam_width: repair the model's joint jump at every segment seam (`seam_repair`, per
                `seam_groups`), its displacement faded out over this many frames; 0 = off.
            seam_steps: "all" repairs every step's merged x0 estimate (so the state the model denoises
                from next is seam-consistent, and the output, the last estimate, is repaired), "final"
                only the output (the root features then stay exactly the model's).

        Returns:
            `Generated` with K*N frames per trajectory.
        """
        start = np.asarray(start, dtype=np.float64)
        wps = np.asarray(waypoints, dtype=np.float64)
        if start.ndim == 1:
            start, wps = start[None], wps[None]
        if start.ndim != 2 or wps.ndim != 3 or start.shape[0] != wps.shape[0]:
            raise WaypointError(f"start (B, 3) and waypoints (B, K, 3) expected, got {start.shape}, {wps.shape}")
        wps = np.stack([check_waypoints(s, w, self.limits, on_bad) for s, w in zip(start, wps, strict=True)])
        path = torch.as_tensor(np.concatenate([start[:, None], wps], 1), dtype=torch.float32, device=self.device)
        b, k = wps.shape[:2]
        n, nrm, nn_ = self.cfg.n_seg, self.norm, self.layout.dim
        cond = (condition_from_waypoints(path) - nrm.c_mean) / nrm.c_std  # (B, K-1, 18)
        cond_flat = cond.reshape(b * (k - 1), -1)
        shape = (b, k, n, nn_)

        def sample(noise: torch.Tensor, cond_flat: torch.Tensor) -> torch.Tensor:
            def predict_x0(z: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
                win = segments_to_windows(z).reshape(b * (k - 1), 2 * n, nn_)  # (B(K-1), 2N, D)
                # autocast's weight cache must stay off under graph capture
                with torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=bf16, cache_enabled=False):
                    x0 = guided(self.model, win, t, cond_flat, guidance).float()
                x0 = windows_to_segments(x0.reshape(b, k - 1, 2 * n, nn_), overlap)  # one value per overlap frame
                if seam_width and seam_steps == "all":
                    x0 = nrm.normalize(self.repair_seams(nrm.denormalize(x0.reshape(b, k * n, nn_)).reshape(shape),
                                                         seam_width).reshape(b, k * n, nn_)).reshape(shape)
                return x0

            return ddim_sample(predict_x0, self.sched, shape, steps, noise=noise)

        if noise is None:
            noise = torch.randn(shape, generator=generator)
        elif tuple(noise.shape) != shape:
            raise ValueError(f"noise must have shape {shape}, got {tuple(noise.shape)}")
        noise = noise.to(self.device)
        if self.device.type == "cuda":
            key = (steps, guidance, bf16, overlap, seam_width, seam_steps)
            seg = self._sampler_graphs.run(key, sample, noise, cond_flat)
        else:
            seg = sample(noise, cond_flat)
        seg = nrm.denormalize(seg)  # (B, K, N, D)
        if seam_width and seam_steps == "final":
            seg = self.repair_seams(seg, seam_width)
        ap, ar = waypoint_pose(path)  # (B, K+1, 3), (B, K+1, 3, 3)
        pos, rot, joints = decode_segments(self.layout, seg, ap, ar, bidirectional, chain=bidirectional)
        out = Generated(pos, matrix_to_quat(rot), matrix_to_quat(joints), seg, torch.as_tensor(wps))
        if foot_lock is False:
            return out
        return self.clean_feet(out, None if foot_lock is True else foot_lock)

    def seam_groups(self) -> list[tuple[torch.Tensor, int]]:
        """(joint feature indices, span) for `seam_repair`: legs span 1, every other joint span 2.

        The model's x0 jump around its window middle covers one frame-to-frame change in the legs and
        three in the upper body (measured on the shipped checkpoint's final x0 estimates: mean upper-body
        change 0.37 / 0.50 / 0.33 deg across the three changes around the middle against 0.30 elsewhere,
        legs 3.4 / 3.1 / 3.2 against 3.2); span 2 on the legs would cut their real swing peaks.
        Without the humanoid skeleton (or another joint count) all joints get span 1.
        """
        if self._seam_groups is None:
            m, j0 = self.layout.n_joints, self.layout.joints.start
            legs: list[int] = []
            try:
                from .footlock import FEET, Leg
                from .motion_data import motion

                skel = motion("skeleton").humanoid_skeleton()
                if len(skel.joint_names) == m:
                    legs = sorted(j for f in FEET for j in (lambda lg: (lg.hip, lg.knee, lg.ankle))(Leg.of(skel, f)))
            except Exception:  # noqa: BLE001 (no skeleton: one group)
                legs = []
            feat = lambda js: torch.tensor([j0 + 6 * j + i for j in js for i in range(6)], device=self.device)  # noqa: E731
            other = [j for j in range(m) if j not in legs]
            self._seam_groups = [(feat(legs), 1), (feat(other), 2)] if legs else [(feat(other), 1)]
        return self._seam_groups

    def repair_seams(self, seg: torch.Tensor, width: int = 5) -> torch.Tensor:
        """`seam_repair` of the joints of un-normalised segments (B, K, N, D), per `seam_groups`."""
        for idx, span in self.seam_groups():
            seg = seam_repair(seg, idx, width, span)
        return seg

    def clean_feet(self, out: Generated, cfg: FootLockConfig | None = None) -> Generated:
        """`out` with its foot contacts cleaned up (`FootLock`), the raw joints kept in `joint_quat_raw`.

        Args:
            out: generated trajectories (raw: `out.joint_quat_raw` is None).
            cfg: cleanup settings (None: defaults).
        """
        if out.joint_quat_raw is not None:
            raise ValueError("these trajectories were cleaned up already")
        key = cfg or FootLockConfig()
        if self._foot_lock is None or self._foot_lock.cfg != key:
            self._foot_lock = FootLock(cfg=key, fps=FPS)
        res = self._foot_lock(out.root_pos, out.root_quat, out.joint_quat)
        return dataclasses.replace(out, joint_quat=res.joint_quat, joint_quat_raw=out.joint_quat, contacts=res.contacts)
