"""Fitting the gait synthesizer's style to the DeepMimic walk and turn cycles (pybullet's motion clips).

How (`fit_style`): each clip is retargeted onto the humanoid (`retarget.DEEPMIMIC_MAP`), so every angle
below is measured on our own skeleton, exactly as the synthesizer sets it:

* walk ratio = step length / cadence [m per step/min], from the straight walks (each clip is one loop:
  cadence = 2 steps / loop duration, step length = distance / 2);
* arm lead = the time shift of the forward offset between the feet that correlates best with the upper
  arm's forward angle in the chest frame (the arms lead the legs by ~50 ms), and arm swing per metre =
  the least-squares slope of that angle on the shifted offset (all six clips; the sign is the
  synthesizer's convention);
* elbow flexion per radian of forward arm swing = slope of elbow angle on the swing angle (all clips);
* elbow flexion when walking (`elbow_walk`, reached at the clips' mean speed `style_speed`), trunk lean
  (chest pitch against the heading, less the synthesizer's per-speed term) and arm adduction = means
  over the clips;
* pelvis twist per metre = slope of pelvis yaw (against the straight path heading) on the foot offset,
  from the straight walks;
* swing height = the clearance bump that makes a synthesized walk's ankle rise over the cycle equal to
  the straight walks' (the rise grows one for one with the bump);
* stance centre = how far ahead of the root a foot lands, as a fraction of its whole travel relative to
  the root (ahead at landing + behind at lift-off), from the straight walks: the synthesizer places each
  foot under the root at that fraction of its stance, so landing and push-off legs are as spread as
  DeepMimic's.

`python -m warp_boxloco.motion fit-style` rewrites `assets/motion/gait_style.json` ("fitted" is what
`synth.GaitStyle`/`GaitConfig` load, "clips" the per-clip measurements, "validation_rms" the RMS
difference of phase-aligned joint curves (`joint_curves`) between the DeepMimic walk and a synthesized
walk at its speed). Without pybullet the shipped file is used as is.
"""

from __future__ import annotations

import json
import os
import pathlib

import numpy as np

from . import quat as Q
from .clip import MotionClip

CLIPS = ["humanoid3d_walk.txt", "walker/0walk_forward.txt", "walker/turn_left0.txt", "walker/turn_left1.txt",
         "walker/turn_right0.txt", "walker/turn_right1.txt"]
STRAIGHT = CLIPS[:2]


def measure(clip: MotionClip, loop: bool = True) -> dict[str, float]:
    """Gait measures of a humanoid clip (one gait cycle if `loop`): see the module docstring."""
    sk = clip.skeleton
    xp, xq = clip.fk()
    dur = clip.num_frames / clip.fps
    yaw = np.unwrap(Q.yaw(clip.root_quat))
    h = np.linspace(yaw[0], yaw[-1], clip.num_frames)  # heading of the (curved) path
    hq = Q.from_axis_angle(np.array([0.0, 0.0, 1.0]), h)
    la, ra = sk.index("lankle") + 1, sk.index("rankle") + 1
    fwd = Q.rotate(Q.conj(hq), xp[:, la] - xp[:, ra])[:, 0]  # left minus right, forward
    ch = sk.index("chest") + 1
    ua = Q.rotate(Q.conj(xq[:, ch]), xp[:, sk.index("lelbow") + 1] - xp[:, sk.index("lshoulder") + 1])
    swing_fwd = np.arctan2(ua[:, 0], -ua[:, 2])
    abduction = np.arctan2(ua[:, 1], -ua[:, 2])
    up = Q.rotate(Q.conj(hq), Q.rotate(xq[:, ch], np.array([0.0, 0.0, 1.0])))
    dist = float(np.linalg.norm(clip.root_pos[-1, :2] - clip.root_pos[0, :2]))
    ahead = Q.rotate(Q.conj(hq), xp[:, la] - xp[:, 0])[:, 0]  # left ankle ahead of the root
    # arms lead the legs a little: the circular shift of the foot offset that best explains the swing
    m = clip.num_frames - 1 if loop else clip.num_frames  # a loop's last frame repeats its first
    lags = range(-8, 9) if loop else range(1)
    corr = [np.corrcoef(np.roll(fwd[:m], -k), swing_fwd[:m])[0, 1] for k in lags]
    lead = list(lags)[int(np.argmin(corr))]  # swing is forward when the *other* foot leads: most negative
    return {
        "arm_lead_s": lead / clip.fps,
        "arm_swing_per_m_at_lead": float(-np.polyfit(np.roll(fwd[:m], -lead), swing_fwd[:m], 1)[0]),
        "speed": dist / dur,
        "cadence": 2.0 / dur if loop else float("nan"),
        "step_length": dist / 2.0,
        "arm_swing_per_m": float(-np.polyfit(fwd, swing_fwd, 1)[0]),
        "elbow": float(np.mean(Q.angle(clip.joint_quat[:, sk.index("lelbow")]))),
        "elbow_per_swing": float(np.polyfit(swing_fwd, Q.angle(clip.joint_quat[:, sk.index("lelbow")]), 1)[0]),
        "trunk_lean": float(np.mean(np.arcsin(np.clip(up[:, 0], -1, 1)))),
        "pelvis_twist_per_m": float(-np.polyfit(fwd, yaw - h, 1)[0]),
        "arm_down": float(np.pi / 2 - np.mean(abduction)),
        "pelvis_height_mean": float(np.mean(clip.root_pos[:, 2])),
        "stance_centre": float(ahead.max() / (ahead.max() - ahead.min())),
        "ankle_rise": float(xp[:, la, 2].max() - xp[:, la, 2].min()),
    }


CURVES = ("hip_flexion", "knee_flexion", "ankle_pitch", "shoulder_swing", "elbow_flexion", "pelvis_height")


def joint_curves(clip: MotionClip, bins: int = 50) -> dict[str, np.ndarray]:
    """Left-side sagittal joint curves [deg] (pelvis height [cm]) over one gait cycle, phase 0 = left foot ahead most.

    The clip must hold (at least) one steady cycle; frames are binned by phase (t - t0) / cycle, where the
    cycle length is the clip's (loops) and t0 the frame where the left ankle leads the right one most.
    """
    sk = clip.skeleton
    xp, xq = clip.fk()
    yaw = np.unwrap(Q.yaw(clip.root_quat))
    h = np.linspace(yaw[0], yaw[-1], clip.num_frames)
    hq = Q.from_axis_angle(np.array([0.0, 0.0, 1.0]), h)
    la, ra = sk.index("lankle") + 1, sk.index("rankle") + 1
    fwd = Q.rotate(Q.conj(hq), xp[:, la] - xp[:, ra])[:, 0]
    n = clip.num_frames
    phase = ((np.arange(n) - int(np.argmax(fwd))) % n) / n
    thigh = Q.rotate(Q.conj(xq[:, 0]), xp[:, sk.index("lknee") + 1] - xp[:, sk.index("lhip") + 1])
    ch = sk.index("chest") + 1
    ua = Q.rotate(Q.conj(xq[:, ch]), xp[:, sk.index("lelbow") + 1] - xp[:, sk.index("lshoulder") + 1])
    foot = Q.rotate(xq[:, la], np.array([1.0, 0.0, 0.0]))
    raw = {
        "hip_flexion": np.degrees(np.arctan2(thigh[:, 0], -thigh[:, 2])),
        "knee_flexion": np.degrees(Q.angle(clip.joint_quat[:, sk.index("lknee")])),
        "ankle_pitch": np.degrees(np.arcsin(np.clip(-foot[:, 2], -1, 1))),  # foot pitch, + = toe down
        "shoulder_swing": np.degrees(np.arctan2(ua[:, 0], -ua[:, 2])),
        "elbow_flexion": np.degrees(Q.angle(clip.joint_quat[:, sk.index("lelbow")])),
        "pelvis_height": 100.0 * clip.root_pos[:, 2],
    }
    idx = np.minimum((phase * bins).astype(int), bins - 1)
    out = {}
    for k, v in raw.items():
        sums = np.bincount(idx, v, bins)
        cnt = np.bincount(idx, None, bins)
        filled = cnt > 0
        out[k] = np.interp(np.arange(bins), np.flatnonzero(filled), sums[filled] / cnt[filled], period=bins)
    return out


def compare_to_synth(reference: MotionClip, cfg=None) -> dict[str, float]:  # noqa: ANN001
    """RMS difference [deg, cm] between a real cycle's curves and a synthesized steady walk at its speed."""
    from .synth import GaitConfig, scripted_commands, synthesize_clip

    cfg = cfg or GaitConfig()
    v = measure(reference)["speed"]
    clip = synthesize_clip(12.0, 0, cfg, commands=scripted_commands(cfg, 12.0, vx=v))
    cycle = int(round(2.0 / cfg.cadence(v) * cfg.fps))
    a, b = joint_curves(reference), joint_curves(clip.slice(150, 150 + cycle))
    return {k: float(np.sqrt(np.mean((a[k] - b[k]) ** 2))) for k in CURVES}


def fit_style(motion_dir: str | pathlib.Path) -> dict[str, object]:
    """Fit the style to the DeepMimic clips in `motion_dir`; returns {"fitted": {...}, "clips": {...}}."""
    from .deepmimic import read_deepmimic
    from .retarget import DEEPMIMIC_MAP, retarget
    from .synth import GaitStyle

    motion_dir = pathlib.Path(motion_dir)
    per = {name: measure(retarget(read_deepmimic(motion_dir / name), DEEPMIMIC_MAP)) for name in CLIPS}
    base = GaitStyle()
    v = float(np.mean([m["speed"] for m in per.values()]))
    straight = [per[n] for n in STRAIGHT]
    fitted = {
        "walk_ratio": float(np.mean([m["step_length"] / (60.0 * m["cadence"]) for m in straight])),
        "arm_swing_per_m": float(np.mean([m["arm_swing_per_m_at_lead"] for m in per.values()])),
        "arm_lead": float(np.mean([m["arm_lead_s"] for m in per.values()])),
        "elbow_walk": float(np.mean([m["elbow"] for m in per.values()])),
        "elbow_per_swing": float(np.mean([m["elbow_per_swing"] for m in per.values()])),
        "style_speed": v,
        "trunk_lean_base": float(np.mean([m["trunk_lean"] for m in per.values()]) - base.trunk_lean_per_speed * v),
        "pelvis_twist_per_m": float(np.mean([m["pelvis_twist_per_m"] for m in straight])),
        "arm_down": float(np.mean([m["arm_down"] for m in per.values()])),
        "stance_centre": float(np.mean([m["stance_centre"] for m in straight])),
    }
    # swing clearance: the ankle's rise over a cycle grows one for one with `swing_height`, so one
    # synthesized walk at the straight walks' speed gives the height that matches DeepMimic's rise
    from .synth import GaitConfig, scripted_commands, synthesize_clip

    cfg = GaitConfig(swing_height=0.07, walk_ratio=fitted["walk_ratio"], stance_centre=fitted["stance_centre"])
    vs = float(np.mean([m["speed"] for m in straight]))
    walk = synthesize_clip(12.0, 0, cfg, commands=scripted_commands(cfg, 12.0, vx=vs))
    synth_rise = measure(walk.slice(150, 150 + int(round(2.0 / cfg.cadence(vs) * cfg.fps))))["ankle_rise"]
    fitted["swing_height"] = float(0.07 + np.mean([m["ankle_rise"] for m in straight]) - synth_rise)
    return {"source": "DeepMimic clips in pybullet_data/data/motions (zlib; DeepMimic / Bullet)",
            "fitted": fitted, "clips": per}


def validate_style(motion_dir: str | pathlib.Path) -> dict[str, float]:
    """Curve RMS differences between the DeepMimic walk and the synthesizer with the shipped style."""
    from .deepmimic import read_deepmimic
    from .retarget import DEEPMIMIC_MAP, retarget

    ref = retarget(read_deepmimic(pathlib.Path(motion_dir) / "humanoid3d_walk.txt"), DEEPMIMIC_MAP)
    return compare_to_synth(ref)


def write_style(doc: dict[str, object], path: str | pathlib.Path) -> pathlib.Path:
    """Write the fit atomically."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n")
    os.replace(tmp, path)
    return path
