"""Procedural, footstep-driven gait synthesizer for the humanoid (numpy only, deterministic from a seed).

Pipeline (one clip):

1. **Commands** (`sample_commands`): piecewise segments (idle, forward, side, back, diagonal, turn in
   place) with a speed, a facing offset of the travel direction and a turn rate; the local velocity and
   turn rate pass through an acceleration limit and a Gaussian smoother, giving starts and stops.
   Integrating them gives the root path and heading.
2. **Footsteps** (`plan_footsteps`): a step scheduler walks along time. It steps while the command
   moves or turns, or while a foot is off its nominal spot (so every stop ends with both feet planted
   under the body). Each foot lands where the root path (known in advance) will pass over it at the
   fraction `stance_centre` of its stance, shifted sideways for side steps, never crossing or
   overlapping the other foot and within a step-length cap. The cadence follows the walk ratio (step
   length capped by the leg), with floors for slow, side, backward and turning steps, timed for the
   fastest command during the step; swing is 80 % of the step period.
3. **Feet** (`foot_trajectories`): stance feet are fixed in the world, with heel-strike and toe-off
   roll (the foot pivots about its heel or toe edge, so the contact edge does not move); swing feet
   follow a min-jerk path with a clearance bump peaking early, are lifted if any sole corner would dip
   below 0 and pushed sideways if they would cut through the standing foot.
4. **Pelvis**: path + lateral sway towards the support foot, twist with the step, roll toward stance,
   height = the lower of a nominal height and the legs' reach, entered and left along parabolas
   (bounded vertical acceleration) and kept below the reach limit, giving the vertical bob.
5. **Legs** by analytic two-link IK with the knee in the plane of the foot's heading, ankles set to
   the foot orientation; **spine** counter-twists the pelvis and leans with speed, acceleration and
   turning; the **head** is stabilised; **arms** swing against the legs, elbows bending with the swing.

The style (walk ratio, stance centre, swing height, arm swing, elbow bend, trunk lean, pelvis twist,
arm adduction) comes from `assets/motion/gait_style.json`, which `style.fit_style` fits to the DeepMimic
walk/turn cycles when pybullet is installed (`python -m warp_boxloco.motion fit-style`).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import pathlib

import numpy as np

from . import quat as Q
from .clip import MotionClip
from .skeleton import Skeleton, humanoid_skeleton

MODES = ("idle", "forward", "side", "back", "turn")
SYNTH_VERSION = 17  # bump when the synthesizer's output changes: corpus builds do not resume across versions
_Z = np.array([0.0, 0.0, 1.0])
_X = np.array([1.0, 0.0, 0.0])
_Y = np.array([0.0, 1.0, 0.0])


STYLE_JSON = pathlib.Path(__file__).resolve().parents[1] / "assets" / "motion" / "gait_style.json"


@functools.lru_cache(maxsize=1)
def _style_file() -> dict[str, float]:
    try:
        return json.loads(STYLE_JSON.read_text())["fitted"]
    except (OSError, KeyError, json.JSONDecodeError):
        return {}


def _fitted(key: str, default: float) -> float:
    return float(_style_file().get(key, default))


@dataclasses.dataclass(frozen=True)
class GaitStyle:
    """Style amplitudes of the upper body and pelvis; defaults from `assets/motion/gait_style.json` (`style.py`)."""

    arm_swing_per_m: float = 0.5
    """Shoulder flexion [rad] per metre of forward offset between the feet."""
    arm_lead: float = 0.0
    """How far ahead in time [s] the arm swing follows the feet's forward offset."""
    arm_down: float = 1.36
    """Shoulder adduction from the T-pose [rad] (about 78 degrees)."""
    elbow_base: float = 0.25
    """Elbow flexion standing [rad]."""
    elbow_walk: float = 0.6
    """Elbow flexion when walking at `style_speed` or faster [rad]."""
    style_speed: float = 0.85
    """Walking speed of the fitted clips [m/s]."""
    elbow_per_swing: float = 0.2
    """Extra elbow flexion per radian of forward arm swing."""
    trunk_lean_base: float = 0.03
    """Forward trunk lean when walking [rad]."""
    trunk_lean_per_speed: float = 0.06
    """Extra trunk lean per m/s [rad s/m]."""
    pelvis_twist_per_m: float = 0.15
    """Pelvis yaw [rad] per metre of forward offset between the feet."""
    pelvis_roll: float = 0.05
    """Pelvis roll toward the stance side in single support [rad]."""
    sway_gain: float = 0.45
    """Fraction of the support foot's lateral offset the pelvis sways towards (at zero speed)."""


def load_style() -> GaitStyle:
    """The shipped fitted style (hand-set defaults where the file lacks a field)."""
    fields = {f.name for f in dataclasses.fields(GaitStyle)}
    return GaitStyle(**{k: float(v) for k, v in _style_file().items() if k in fields})


@dataclasses.dataclass(frozen=True)
class GaitConfig:
    """Sampler and gait parameters of the synthesizer."""

    fps: float = 30.0
    """Output frame rate [Hz]."""
    max_speed: float = 1.6
    """Largest forward speed [m/s]."""
    max_side_speed: float = 0.6
    """Largest side-step speed, and cap of the lateral part of any command [m/s]."""
    max_back_speed: float = 1.0
    """Largest backward speed [m/s]."""
    max_turn_rate: float = math.radians(90.0)
    """Largest turn rate [rad/s]."""
    segment_seconds: tuple[float, float] = (1.5, 4.5)
    """Duration range of a command segment [s]."""
    mode_probs: tuple[float, float, float, float, float] = (0.10, 0.42, 0.22, 0.19, 0.07)
    """Probabilities of idle, forward (incl. diagonal), side, back, turn-in-place segments."""
    accel: float = 1.4
    """Limit of the command's acceleration [m/s^2]."""
    turn_accel: float = math.radians(240.0)
    """Limit of the turn rate's change [rad/s^2]."""
    smooth_seconds: float = 0.15
    """Gaussian sigma of the command smoother [s]."""
    step_width: float = 0.13
    """Nominal distance between the feet's centre lines [m]."""
    min_foot_gap: float = 0.105
    """Smallest lateral distance between the ankles [m] (the feet never cross)."""
    max_step: float = 0.85
    """Largest distance between the two feet at landing [m]."""
    swing_height: float = dataclasses.field(default_factory=lambda: _fitted("swing_height", 0.07))
    """Swing-foot clearance bump [m] on top of the lift-off to landing path (fit to DeepMimic's ankle rise)."""
    walk_ratio: float = dataclasses.field(default_factory=lambda: _fitted("walk_ratio", 0.0064))
    """Step length / cadence [m per step/min] (fit to DeepMimic; humans: about 0.0065)."""
    stance_centre: float = dataclasses.field(default_factory=lambda: _fitted("stance_centre", 0.5))
    """Fraction of a stance at which the root passes over the foot (fit to DeepMimic; 0.5 = mid-stance)."""
    min_cadence: float = 1.4
    """Slowest stepping [steps/s] (slow walks, steps in place)."""
    max_side_step: float = 0.3
    """Largest sideways travel per step [m]; side steps raise the cadence beyond it."""
    max_back_step: float = 0.4
    """Largest backward travel per step [m] (backward steps are short); faster backing raises the cadence."""
    max_turn_step: float = math.radians(45.0)
    """Largest turn per step [rad]; fast turns raise the cadence beyond it."""
    max_step_length: float = 0.66
    """Longest step [m]: the legs' reach (0.81 m) limits it; faster walking raises the cadence instead."""
    swing_fraction: float = 0.8
    """Swing time / step period (the rest is double support)."""
    pelvis_height_drop: float = 0.02
    """Nominal pelvis lowering per m/s [m s/m], before the legs' reach limit."""
    style: GaitStyle = dataclasses.field(default_factory=lambda: load_style())

    def cadence(self, speed: float, lateral: float = 0.0, turn: float = 0.0, backward: float = 0.0) -> float:
        """Steps per second at `speed` [m/s] (lateral part `lateral`, backward part `backward` >= 0 [m/s],
        turn rate `turn` [rad/s]).

        Step length sqrt(60 * walk_ratio * speed) capped at `max_step_length`; side steps, backward steps
        and turns step at least as often as `max_side_step`, `max_back_step` and `max_turn_step` require.
        """
        v = max(speed, 0.0)
        step = min(math.sqrt(60.0 * self.walk_ratio * v), self.max_step_length)
        return max(self.min_cadence, v / step if step > 1e-9 else 0.0, abs(lateral) / self.max_side_step,
                   max(backward, 0.0) / self.max_back_step, abs(turn) / self.max_turn_step)


# ---------------------------------------------------------------------------------------------- commands
def _smooth(x: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian filter along axis 0 with edge padding; sigma in frames."""
    if sigma <= 0:
        return x
    r = int(3 * sigma) + 1
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    k /= k.sum()
    pad = np.concatenate([np.repeat(x[:1], r, 0), x, np.repeat(x[-1:], r, 0)])
    out = np.empty_like(x, dtype=np.float64)
    flat = pad.reshape(pad.shape[0], -1)
    res = np.stack([np.convolve(flat[:, i], k, mode="valid") for i in range(flat.shape[1])], axis=1)
    out[...] = res.reshape(x.shape)
    return out


def _rate_limit(x: np.ndarray, limit: float) -> np.ndarray:
    """Follow x (T, d) with steps of at most `limit` in norm per frame."""
    y = np.empty_like(x)
    y[0] = x[0]
    for t in range(1, len(x)):
        d = x[t] - y[t - 1]
        n = np.linalg.norm(d)
        y[t] = y[t - 1] + (d if n <= limit else d * (limit / n))
    return y


def sample_commands(cfg: GaitConfig, seconds: float, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Per-frame commands: local velocity (T, 2) in the facing frame [m/s] and turn rate (T,) [rad/s].

    The clip starts and ends with an idle stretch, so it begins and finishes standing.
    """
    n = int(round(seconds * cfg.fps))
    vel = np.zeros((n, 2))
    omega = np.zeros(n)
    t = int(0.7 * cfg.fps)
    while t < n - int(1.5 * cfg.fps):
        mode = rng.choice(len(MODES), p=np.asarray(cfg.mode_probs) / np.sum(cfg.mode_probs))
        dur = int(rng.uniform(*cfg.segment_seconds) * cfg.fps)
        v = np.zeros(2)
        w = 0.0
        if MODES[mode] == "forward":
            speed = cfg.max_speed if rng.uniform() < 0.12 else rng.uniform(0.15, cfg.max_speed)
            # mostly straight ahead, sometimes diagonal
            off = 0.0 if rng.uniform() < 0.75 else rng.choice([-1, 1]) * math.radians(rng.uniform(15, 45))
            v = speed * np.array([math.cos(off), math.sin(off)])
            r = rng.uniform()
            w = 0.0 if r < 0.45 else (rng.choice([-1, 1]) * cfg.max_turn_rate if r < 0.6 else
                                       rng.uniform(-1, 1) * cfg.max_turn_rate)
            # tight fast turns: keep the centripetal demand human (|v w| <~ 1.2 m/s^2)
            w = float(np.clip(w, -1.2 / max(speed, 1e-3), 1.2 / max(speed, 1e-3)))
        elif MODES[mode] == "side":
            speed = rng.uniform(0.1, cfg.max_side_speed)
            v = speed * np.array([0.0, rng.choice([-1.0, 1.0])])
            w = 0.0 if rng.uniform() < 0.7 else rng.uniform(-0.4, 0.4) * cfg.max_turn_rate
        elif MODES[mode] == "back":
            speed = rng.uniform(0.1, cfg.max_back_speed)
            off = math.pi + (0.0 if rng.uniform() < 0.8 else rng.uniform(-0.4, 0.4))
            v = speed * np.array([math.cos(off), math.sin(off)])
            w = 0.0 if rng.uniform() < 0.7 else rng.uniform(-0.4, 0.4) * cfg.max_turn_rate
        elif MODES[mode] == "turn":
            w = rng.choice([-1, 1]) * rng.uniform(0.4, 1.0) * cfg.max_turn_rate
            dur = min(dur, int(2.5 * cfg.fps))
        else:
            dur = int(rng.uniform(0.8, 2.5) * cfg.fps)
        vel[t:t + dur] = v
        omega[t:t + dur] = w
        t += dur
    # the lateral part of any command stays a side-step speed, less when also walking fast forwards
    lat_cap = cfg.max_side_speed * (1.0 - 0.5 * np.clip(np.abs(vel[:, 0]) / cfg.max_speed, 0.0, 1.0))
    vel[:, 1] = np.clip(vel[:, 1], -lat_cap, lat_cap)
    vel[n - int(1.5 * cfg.fps):] = 0.0
    omega[n - int(1.5 * cfg.fps):] = 0.0
    dt = 1.0 / cfg.fps
    vel = _smooth(_rate_limit(vel, cfg.accel * dt), cfg.smooth_seconds * cfg.fps)
    omega = _smooth(_rate_limit(omega[:, None], cfg.turn_accel * dt)[:, 0], cfg.smooth_seconds * cfg.fps)
    return {"vel_local": vel, "omega": omega}


def scripted_commands(cfg: GaitConfig, seconds: float, vx: float = 0.0, vy: float = 0.0, omega: float = 0.0,
                      idle: float = 0.7) -> dict[str, np.ndarray]:
    """Commands that stand `idle` s, move with local velocity (vx, vy) and turn rate omega, then stop.

    The same acceleration limit and smoothing as `sample_commands` apply (starts and stops are smooth).
    """
    n = int(round(seconds * cfg.fps))
    a, b = int(idle * cfg.fps), n - int(max(idle, 1.5) * cfg.fps)
    vel = np.zeros((n, 2))
    om = np.zeros(n)
    vel[a:b] = [vx, vy]
    om[a:b] = omega
    dt = 1.0 / cfg.fps
    vel = _smooth(_rate_limit(vel, cfg.accel * dt), cfg.smooth_seconds * cfg.fps)
    om = _smooth(_rate_limit(om[:, None], cfg.turn_accel * dt)[:, 0], cfg.smooth_seconds * cfg.fps)
    return {"vel_local": vel, "omega": om}


def integrate_path(cfg: GaitConfig, cmd: dict[str, np.ndarray], yaw0: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Root ground path (T, 2) [m] and heading (T,) [rad] from the commands (trapezoidal integration)."""
    dt = 1.0 / cfg.fps
    om = cmd["omega"]
    heading = yaw0 + np.concatenate([[0.0], np.cumsum(0.5 * (om[1:] + om[:-1]) * dt)])
    c, s = np.cos(heading), np.sin(heading)
    vl = cmd["vel_local"]
    vw = np.stack([c * vl[:, 0] - s * vl[:, 1], s * vl[:, 0] + c * vl[:, 1]], axis=1)
    path = np.concatenate([[np.zeros(2)], np.cumsum(0.5 * (vw[1:] + vw[:-1]) * dt, axis=0)])
    return path, heading


def mode_labels(cmd: dict[str, np.ndarray]) -> np.ndarray:
    """Per-frame mode index into MODES from the commanded local velocity and turn rate."""
    vl = cmd["vel_local"]
    speed = np.linalg.norm(vl, axis=1)
    ang = np.abs(np.degrees(np.arctan2(vl[:, 1], vl[:, 0])))
    out = np.where(ang < 45, 1, np.where(ang <= 135, 2, 3))
    still = speed < 0.05
    out = np.where(still, np.where(np.abs(cmd["omega"]) > math.radians(10), 4, 0), out)
    return out.astype(np.int8)


# ---------------------------------------------------------------------------------------------- body
def _yaw_q(a: np.ndarray) -> np.ndarray:
    return Q.from_axis_angle(_Z, a)


def _leg_ik(skel: Skeleton, hip_name: str, pelvis_q: np.ndarray, hip_w: np.ndarray, ankle_w: np.ndarray,
            foot_q: np.ndarray, foot_fwd: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Two-link leg IK: hip, knee, ankle local quats (T, 4) and the reach error (T,) [m].

    The knee bends about the thigh's y axis (flexion moves the foot backwards) and points along the
    foot's heading projected off the hip-ankle line.
    """
    h = skel.index(hip_name)
    k, a = h + 1, h + 2
    l1 = float(np.linalg.norm(skel.offsets[k]))
    l2 = float(np.linalg.norm(skel.offsets[a]))
    d = Q.rotate(Q.conj(pelvis_q), ankle_w - hip_w)  # (T, 3) in the pelvis frame
    dist = np.linalg.norm(d, axis=1)
    reach = np.clip(dist, abs(l1 - l2) + 1e-3, (l1 + l2) * (1.0 - 1e-6))
    err = dist - reach
    cos_inner = np.clip((l1 * l1 + l2 * l2 - reach * reach) / (2 * l1 * l2), -1.0, 1.0)
    knee = np.pi - np.arccos(cos_inner)  # (T,) flexion
    av = np.stack([-l2 * np.sin(knee), np.zeros_like(knee), -l1 - l2 * np.cos(knee)], axis=1)
    ah = Q.normalize(av)
    ae = np.stack([-ah[:, 2], np.zeros_like(knee), ah[:, 0]], axis=1)  # in-plane, towards +x
    u = d / np.maximum(dist, 1e-9)[:, None]
    kf = Q.rotate(Q.conj(pelvis_q), foot_fwd)
    fwd = Q.normalize(kf - np.sum(kf * u, axis=1, keepdims=True) * u)
    A = np.stack([ah, ae, np.cross(ah, ae)], axis=2)  # columns
    B = np.stack([u, fwd, np.cross(u, fwd)], axis=2)
    hip_rel = Q.from_matrix(B @ np.transpose(A, (0, 2, 1)))
    hip_local = Q.mul(Q.conj(skel.rest_quat[h]), hip_rel)
    knee_local = Q.from_axis_angle(_Y, knee)
    shin_w = Q.mul(Q.mul(Q.mul(pelvis_q, skel.rest_quat[h]), hip_local), Q.mul(skel.rest_quat[k], knee_local))
    ankle_local = Q.mul(Q.conj(Q.mul(shin_w, skel.rest_quat[a])), foot_q)
    return Q.canonical(hip_local), Q.canonical(knee_local), Q.canonical(ankle_local), err


def _parabolic_erosion(x: np.ndarray, k: float, r: int) -> np.ndarray:
    """min_j x[j] + k (i - j)^2 over |i - j| <= r: the highest curve below x whose dips open as parabolas.

    With k = a / (2 fps^2) a dip of x is entered and left with at most vertical acceleration a, so the
    pelvis only lowers around the moments the legs need it (double support), not for a whole window.
    """
    pad = np.concatenate([np.full(r, x[0]), x, np.full(r, x[-1])])
    win = np.lib.stride_tricks.sliding_window_view(pad, 2 * r + 1)  # (T, 2r + 1)
    off = k * (np.arange(-r, r + 1) ** 2)
    return np.min(win + off, axis=1)


def _erode_box(x: np.ndarray, r: int) -> np.ndarray:
    """Erosion (min over +-r) then a box mean over +-r; the result never exceeds x."""
    pad = np.concatenate([np.full(r, x[0]), x, np.full(r, x[-1])])
    win = np.lib.stride_tricks.sliding_window_view(pad, 2 * r + 1)
    e = win.min(axis=1)
    pad = np.concatenate([np.full(r, e[0]), e, np.full(r, e[-1])])
    return np.lib.stride_tricks.sliding_window_view(pad, 2 * r + 1).mean(axis=1)


def clamp_to_limits(skel: Skeleton, jq: np.ndarray) -> np.ndarray:
    """Scale ball-joint rotations (T, J, 4) down to their range and hinge twists into theirs (last resort).

    The planner keeps poses inside the limits; this only catches the rare extreme frame, and the
    corpus metrics (skate, penetration) are measured after it, so any effect on the feet shows.
    """
    out = jq.copy()
    for j, kind in enumerate(skel.joint_type):
        lo, hi = skel.joint_range[j]
        if kind == "ball":
            rv = Q.to_rotvec(jq[:, j])
            ang = np.linalg.norm(rv, axis=1)
            k = np.where(ang > hi, hi * (1 - 1e-9) / np.maximum(ang, 1e-12), 1.0)
            out[:, j] = Q.from_rotvec(rv * k[:, None])
        else:
            _, tw = Q.swing_twist(jq[:, j], skel.joint_axis[j])
            out[:, j] = Q.from_axis_angle(skel.joint_axis[j], np.clip(tw, lo, hi))
    return out


def synthesize_clip(seconds: float, seed: int | np.random.SeedSequence, cfg: GaitConfig | None = None,
                    skeleton: Skeleton | None = None, name: str = "", commands: dict[str, np.ndarray] | None = None
                    ) -> MotionClip:
    """Synthesize one clip of about `seconds` seconds, deterministic from `seed`.

    `commands` (e.g. from `scripted_commands`) replaces the random command sampler.

    Returns:
        A `MotionClip` of the humanoid with contacts ["lankle", "rankle"] and labels "mode" (index into
        MODES), "speed_cmd" [m/s] and "turn_cmd" [rad/s].
    """
    from .footsteps import FootGeometry, foot_trajectories, plan_footsteps

    cfg = cfg or GaitConfig()
    st = cfg.style
    skel = skeleton or humanoid_skeleton()
    rng = np.random.default_rng(seed)
    cmd = sample_commands(cfg, seconds, rng) if commands is None else commands
    path, heading = integrate_path(cfg, cmd, yaw0=float(rng.uniform(-np.pi, np.pi)) if commands is None else 0.0)
    if commands is None:
        path = path + rng.uniform(-2.0, 2.0, size=2)
    n = len(path)
    la = skel.index("lankle") + 1
    box_pos, box_half = skel.boxes[la]
    geom = FootGeometry(box_pos=box_pos, box_half=box_half)
    steps, initial = plan_footsteps(cfg, path, heading, cmd, geom, rng)
    feet = foot_trajectories(cfg, steps, initial, n, geom)
    speed = np.linalg.norm(cmd["vel_local"], axis=1)
    fps = cfg.fps
    # --- feet in the heading frame: forward offset between the feet drives arm swing and pelvis twist
    c, s = np.cos(heading), np.sin(heading)
    rel = feet["ankle"][0, :, :2] - feet["ankle"][1, :, :2]
    fwd_lr = _smooth(c * rel[:, 0] + s * rel[:, 1], 0.05 * fps)  # (T,) left minus right, forward
    # --- support weight of the left foot, then the pelvis sway towards the support
    st_l, st_r = feet["stance"][0].astype(float), feet["stance"][1].astype(float)
    w_l = np.where(st_l + st_r > 0, st_l / np.maximum(st_l + st_r, 1.0), 0.5)
    w_l = _smooth(w_l, 0.08 * fps)
    centre = w_l[:, None] * feet["ankle"][0, :, :2] + (1 - w_l[:, None]) * feet["ankle"][1, :, :2]
    lat_axis = np.stack([-s, c], axis=1)
    lat = np.sum((centre - path) * lat_axis, axis=1)
    gain = st.sway_gain * (1.0 - 0.4 * np.clip(speed / cfg.max_speed, 0, 1))
    sway = np.clip(_smooth(gain * lat, 0.06 * fps), -0.05, 0.05)
    activity = np.clip(_smooth((speed > 0.05).astype(float), 0.2 * fps), 0, 1)
    # standing still is never perfectly still: a slow weight shift (1.5 cm, ~0.2 Hz, random phase) and a
    # slight fore-aft drift while both feet are down and the command is idle
    both = _smooth((feet["stance"][0] & feet["stance"][1]).astype(float), 0.3 * fps)
    tt = np.arange(n) / fps
    f0, p0, p1 = rng.uniform(0.15, 0.25), rng.uniform(0, 2 * np.pi), rng.uniform(0, 2 * np.pi)
    idle = both * (1.0 - activity)
    sway = sway + 0.015 * idle * np.sin(2 * np.pi * f0 * tt + p0)
    fore = 0.01 * idle * np.sin(2 * np.pi * 0.7 * f0 * tt + p1)
    root_xy = path + sway[:, None] * lat_axis + fore[:, None] * np.stack([c, s], axis=1)
    # --- pelvis orientation
    twist = -st.pelvis_twist_per_m * fwd_lr
    roll = st.pelvis_roll * (2 * w_l - 1) * activity
    acc = np.gradient(_smooth(cmd["vel_local"][:, 0], 0.1 * fps)) * fps
    lean = (st.trunk_lean_base * activity + st.trunk_lean_per_speed * cmd["vel_local"][:, 0].clip(0)
            + 0.02 * np.clip(acc, -1.5, 1.5))
    pel_q = Q.mul(Q.mul(_yaw_q(heading + twist), Q.from_axis_angle(_Y, 0.3 * lean)), Q.from_axis_angle(_X, roll))
    # --- pelvis height: nominal, capped by the reach of both legs
    hips = [skel.offsets[skel.index("lhip")], skel.offsets[skel.index("rhip")]]
    lmax = float(np.linalg.norm(skel.offsets[skel.index("lknee")]) + np.linalg.norm(skel.offsets[skel.index("lankle")]))
    h_nom = skel.root_rest_height - 0.003 - cfg.pelvis_height_drop * speed
    cap = np.full(n, np.inf)
    flat_q = _yaw_q(heading + twist)
    for side in (0, 1):
        hip_xy = root_xy + Q.rotate(flat_q, hips[side])[:, :2]
        dxy = np.linalg.norm(feet["ankle"][side, :, :2] - hip_xy, axis=1)
        lim = 0.995 * lmax
        dz = np.sqrt(np.maximum(lim * lim - dxy * dxy, 0.05))
        cap = np.minimum(cap, feet["ankle"][side, :, 2] + dz - hips[side][2])
    # pelvis height below the reach cap everywhere: parabolic dips (vertical acceleration <= 4 m/s^2),
    # then a 3-frame erosion + box filter that removes the kinks and keeps it below the cap
    height = _erode_box(_parabolic_erosion(np.minimum(h_nom, cap), 4.0 / (2 * fps * fps), int(0.5 * fps)),
                        max(1, int(round(0.035 * fps))))
    root_pos = np.concatenate([root_xy, height[:, None]], axis=1)
    # --- legs
    jq = Q.identity((n, skel.njoint))
    reach_err = np.zeros(n)
    for side, hip_name in ((0, "lhip"), (1, "rhip")):
        foot_q = Q.mul(_yaw_q(feet["yaw"][side]), Q.from_axis_angle(_Y, feet["pitch"][side]))
        fwd = Q.rotate(_yaw_q(feet["yaw"][side]), _X)
        hip_w = root_pos + Q.rotate(pel_q, hips[side])
        hq, kq, aq, err = _leg_ik(skel, hip_name, pel_q, hip_w, feet["ankle"][side], foot_q, fwd)
        h = skel.index(hip_name)
        jq[:, h], jq[:, h + 1], jq[:, h + 2] = hq, kq, aq
        reach_err = np.maximum(reach_err, err)
    # --- spine: undo pelvis twist and roll, lean with speed/acceleration, lean into turns
    turn_lean = np.clip(-0.08 * cmd["omega"] * np.clip(cmd["vel_local"][:, 0], 0, None), -0.12, 0.12)
    spine_q = Q.mul(Q.mul(_yaw_q(-twist / 3.0), Q.from_axis_angle(_Y, 0.7 * lean / 3.0)),
                    Q.from_axis_angle(_X, (turn_lean - roll) / 3.0))
    for name_ in ("lowerback", "upperback", "chest"):
        jq[:, skel.index(name_)] = spine_q
    # --- head: keep it level, looking slightly into the turn
    from .skeleton import fk

    _, xq = fk(skel, root_pos, pel_q, jq)
    chest_w = xq[:, skel.index("chest") + 1]
    head_target = Q.mul(_yaw_q(heading + 0.25 * cmd["omega"]), Q.from_axis_angle(_Y, 0.08))
    neck_total = Q.mul(Q.conj(chest_w), head_target)
    half = Q.slerp(Q.identity((n,)), neck_total, 0.5)
    jq[:, skel.index("lowerneck")] = half
    jq[:, skel.index("upperneck")] = half
    # --- arms: swing against the legs (left arm forward when the right foot is forward)
    tt_all = np.arange(n) / fps
    sw = st.arm_swing_per_m * np.interp(tt_all + st.arm_lead, tt_all, fwd_lr)  # (T,) arms lead the legs
    elbow = st.elbow_base + (st.elbow_walk - st.elbow_base) * np.clip(speed / st.style_speed, 0.0, 1.0)
    flip = np.array([1.0, -1.0, 1.0, -1.0])  # sagittal mirror of a quaternion
    for side in (0, 1):
        # computed for a left arm, mirrored for the right: each swings forward (negative about y) when the
        # opposite foot is ahead
        swing = sw if side == 0 else -sw
        sh = Q.mul(Q.from_axis_angle(_Y, swing), Q.from_axis_angle(_X, -np.full(n, st.arm_down)))
        # the elbow bends further as the arm swings forward (negative swing is forward)
        el = Q.from_axis_angle(_Z, -np.clip(elbow - st.elbow_per_swing * swing, 0.0, None))
        if side == 1:
            sh, el = sh * flip, el * flip
        pre = "l" if side == 0 else "r"
        jq[:, skel.index(pre + "shoulder")] = sh
        jq[:, skel.index(pre + "elbow")] = el
    clamped = clamp_to_limits(skel, jq)
    n_clamped = np.any(np.abs(clamped - jq) > 1e-9, axis=2).sum(axis=1)  # (T,) joints moved into range
    jq = clamped
    contacts = feet["stance"].T.copy()
    clip = MotionClip(fps=fps, root_pos=root_pos, root_quat=pel_q, joint_quat=jq, skeleton=skel,
                      contacts=contacts, contact_names=["lankle", "rankle"],
                      labels={"mode": mode_labels(cmd), "speed_cmd": speed.astype(np.float32),
                              "turn_cmd": cmd["omega"].astype(np.float32),
                              "reach_error": reach_err.astype(np.float32),
                              "clamped_joints": n_clamped.astype(np.int8)}, name=name)
    return clip
