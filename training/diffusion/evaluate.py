"""Evaluate a diffusion checkpoint: `python -m training.eval --task diffusion --checkpoint PATH [--n 297] [--json]`.

Reference trajectories are cut from a held-out synthesized corpus (seed = the training corpus seed +
1000): the ground-truth root's heading frames every 0.5 s give a start pose and K waypoints (10 s,
K = 20, where clips are long enough). The model generates the whole trajectory in one long-form batch;
the same generated features are decoded bidirectionally and egocentric-only (the paper's ablation
through the same network; `--ego-checkpoint` evaluates a separately trained egocentric model instead).

Writes `OUT_DIR/diffusion.json` with exactly the keys of issue 5, `OUT_DIR/diffusion_fig11.png` (the
two error distributions, as the paper's Fig. 11) and `OUT_DIR/diffusion_extra.json` (seam continuity,
guidance and sampler-step comparisons, the reference corpus's own foot skate, definitions).
"""

from __future__ import annotations

import argparse
import dataclasses
import inspect
import json
import math
import os
import sys
import time
import warnings

import numpy as np
import torch

from .longform import DEFAULT_GUIDANCE, Generated, MotionGenerator, WaypointWarning
from .motion_data import motion
from .representation import Layout, decode_segments, matrix_yaw, quat_to_matrix, waypoint_pose, wrap_angle

WAYPOINT_STRIDE = 15


def reference_trajectories(clips: list, n: int, k: int = 20, seed: int = 0) -> tuple[np.ndarray, np.ndarray, list]:
    """Start poses and waypoints of n random pieces of the clips.

    Args:
        clips: MotionClips at 30 fps.
        n: number of trajectories.
        k: waypoints per trajectory (frames k*15 + 1 are needed; clips too short are skipped, and k is
            reduced to the longest clip when none is long enough).
        seed: random source of clip and offset choice.

    Returns:
        start (n, 3), waypoints (n, k, 3) as (x, y, yaw), and the n (clip index, first frame) pairs.
    """
    longest = max(c.num_frames for c in clips)
    k = min(k, (longest - 1) // WAYPOINT_STRIDE)
    if k < 2:
        raise ValueError(f"reference clips are too short: {longest} frames, a trajectory needs "
                         f"{2 * WAYPOINT_STRIDE + 1}")
    need = k * WAYPOINT_STRIDE + 1
    ok = [i for i, c in enumerate(clips) if c.num_frames >= need]
    weights = np.array([clips[i].num_frames - need + 1 for i in ok], dtype=np.float64)
    rng = np.random.default_rng(seed)
    starts, wps, picks = [], [], []
    for ci in rng.choice(ok, size=n, p=weights / weights.sum()):
        c = clips[ci]
        f0 = int(rng.integers(0, c.num_frames - need + 1))
        fr = f0 + WAYPOINT_STRIDE * np.arange(k + 1)
        rot = quat_to_matrix(torch.as_tensor(c.root_quat[fr], dtype=torch.float64))
        pose = np.column_stack([c.root_pos[fr, :2], matrix_yaw(rot).numpy()])  # (k+1, 3)
        starts.append(pose[0])
        wps.append(pose[1:])
        picks.append((int(ci), f0))
    return np.stack(starts), np.stack(wps), picks


def waypoint_errors(gen: Generated, root_rot_mode: torch.Tensor, root_pos_mode: torch.Tensor) -> tuple[np.ndarray, ...]:
    """Per-waypoint root position [m] and heading [deg] errors, (B, K) each, of one decoding."""
    n = WAYPOINT_STRIDE
    at = torch.arange(n - 1, root_pos_mode.shape[1], n)  # frames N, 2N, ... (0-based index N-1, ...)
    wp = gen.waypoints.to(root_pos_mode)
    pos_err = (root_pos_mode[:, at, :2] - wp[..., :2]).norm(dim=-1)
    yaw_err = wrap_angle(matrix_yaw(root_rot_mode[:, at]) - wp[..., 2]).abs() * 180.0 / math.pi
    return pos_err.cpu().numpy(), yaw_err.cpu().numpy()


def foot_skate(clips: list, use_labels: bool = False) -> float:
    """Pooled foot skate [cm/s] of clips with the project's metric (`warp_boxloco.motion.metrics.foot_metrics`).

    That metric follows each sole-box corner within 1 cm of the ground in two consecutive frames while
    the foot is labelled in contact. Generated clips carry no labels, so by default every frame counts
    as labelled and the 1 cm corner height alone decides contact; `use_labels` keeps a clip's own labels.
    """
    foot_metrics = motion("metrics").foot_metrics

    total, count = 0.0, 0
    for c in clips:
        if not use_labels or c.contacts is None:
            c = dataclasses.replace(c, contacts=np.ones((c.num_frames, 2), bool), contact_names=["lankle", "rankle"])
        m = foot_metrics(c)
        total, count = total + m["skate_sum_m_s"], count + m["skate_count"]
    return 100.0 * total / max(count, 1)


def foot_skate_weighted(clips: list, height: float = 0.025) -> float:
    """Foot skate [cm/s] in the form common in the motion-generation literature (LEMO, GMD, OmniControl).

    Contact is decided by height alone, softly: a sole-box corner (followed as a material point, so heel
    and toe roll are not skate) whose mean height h over two consecutive frames is below `height` counts
    with weight 2 - 2^(h / height) (1 on the ground, 0 at the threshold) times its horizontal speed; the sum
    is divided by the number of such corner-intervals. No labels are used, so the reference corpus is
    measured exactly like the generated motion.
    """
    Q = motion("quat")  # noqa: N806

    total, count = 0.0, 0
    for c in clips:
        xpos, xquat = c.fk()
        for foot in ("lankle", "rankle"):
            b = c.skeleton.index(foot) + 1
            pos, half = c.skeleton.boxes[b]
            sx, sy = np.array([1, 1, -1, -1]), np.array([1, -1, 1, -1])
            corners = np.stack([pos[0] + sx * half[0], pos[1] + sy * half[1], np.full(4, pos[2] - half[2])], 1)
            pts = xpos[:, b, None] + Q.rotate(xquat[:, b, None], corners[None])  # (T, 4, 3)
            h = np.clip(0.5 * (pts[1:, :, 2] + pts[:-1, :, 2]), 0.0, None)  # (T-1, 4)
            v = np.linalg.norm(pts[1:, :, :2] - pts[:-1, :, :2], axis=-1) * c.fps
            low = h < height
            total += float(np.sum(np.where(low, (2.0 - 2.0 ** (h / height)) * v, 0.0)))
            count += int(low.sum())
    return 100.0 * total / max(count, 1)


def joint_limit_violations(clips: list, tol_deg: float = 1.0) -> dict[str, float]:
    """Joint-frames beyond the MJCF ranges by more than `tol_deg` (the project's metric), count and fraction."""
    jlv = motion("metrics").joint_limit_violations

    count = sum(jlv(c, tol=math.radians(tol_deg)) for c in clips)
    total = sum(c.num_frames * c.skeleton.njoint for c in clips)
    return {"count": int(count), "fraction": count / max(total, 1)}


def foot_ground_fraction(clips: list, near: float = 0.01) -> float:
    """Fraction of frames with some sole corner of either foot within `near` of the ground (feet not floating)."""
    Q = motion("quat")  # noqa: N806

    frames = hits = 0
    for c in clips:
        xpos, xquat = c.fk()
        low = np.zeros(c.num_frames, bool)
        for foot in ("lankle", "rankle"):
            b = c.skeleton.index(foot) + 1
            pos, half = c.skeleton.boxes[b]
            sx, sy = np.array([1, 1, -1, -1]), np.array([1, -1, 1, -1])
            corners = np.stack([pos[0] + sx * half[0], pos[1] + sy * half[1], np.full(4, pos[2] - half[2])], 1)
            pts = xpos[:, b, None] + Q.rotate(xquat[:, b, None], corners[None])  # (T, 4, 3)
            low |= (pts[..., 2] < near).any(-1)
        frames, hits = frames + c.num_frames, hits + int(low.sum())
    return hits / max(frames, 1)


def body_parts() -> dict[str, list[int]]:
    """Joint indices of the humanoid's legs (hips, knees, ankles) and of the rest ("upper_body")."""
    names = motion("skeleton").humanoid_skeleton().joint_names
    legs = [i for i, nm in enumerate(names) if any(s in nm for s in ("hip", "knee", "ankle"))]
    return {"legs": legs, "upper_body": [i for i in range(len(names)) if i not in legs]}


def seam_continuity(gen: Generated, n_seg: int = WAYPOINT_STRIDE, parts: dict[str, list[int]] | None = None
                    ) -> dict[str, float]:
    """Frame-to-frame joint rotation change [deg] at segment seams versus inside segments.

    Seams are the transitions between frame kN and kN + 1, where consecutive windows meet. `parts`
    (name -> joint indices) adds the p99s of those joints alone under `<name>_seam_p99_deg` / `<name>_inside_p99_deg`.
    """
    r = quat_to_matrix(gen.joint_quat.float())  # (B, F, M, 3, 3)
    rel = r[:, 1:].transpose(-1, -2) @ r[:, :-1]
    cos = ((rel.diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2).clamp(-1, 1)
    ang = torch.rad2deg(torch.acos(cos))  # (B, F-1, M)
    is_seam = torch.zeros(ang.shape[1], dtype=torch.bool)
    is_seam[n_seg - 1 :: n_seg] = True
    inside, seam = ang[:, ~is_seam].flatten().cpu().numpy(), ang[:, is_seam].flatten().cpu().numpy()
    return {"inside_p99_deg": float(np.percentile(inside, 99)), "seam_p99_deg": float(np.percentile(seam, 99)),
            "inside_mean_deg": float(inside.mean()), "seam_mean_deg": float(seam.mean()),
            "seam_max_deg": float(seam.max()), "inside_max_deg": float(inside.max()),
            **{f"{nm}_{where}_p99_deg": float(np.percentile(ang[:, m][..., js].flatten().cpu().numpy(), 99))
               for nm, js in (parts or {}).items() for where, m in (("seam", is_seam), ("inside", ~is_seam))}}


def seam_phase_matched(gen: Generated, n_seg: int = WAYPOINT_STRIDE, boot: int = 100, seed: int = 0
                       ) -> dict | None:
    """The pooled seam criterion of `seam_continuity` with the legs' gait phase held equal, and its noise.

    Each leg's transition (frame i -> i + 1) is a swing, touch-down, lift-off or stance one, by the cleanup's
    stance labels (`gen.contacts`). The generated steps are not uniformly phased against the 0.5 s waypoint
    grid, so seams and the inside of segments see different mixes of these (and a swinging leg turns several
    times as fast as a planted one). `inside_phase_matched_p99_deg` is the pooled inside p99 with each leg
    joint's inside transitions reweighted to the seams' mix of its leg's phases (other joints unweighted);
    `legs_by_phase` compares seams and inside within each phase; `bootstrap_seam_minus_inside_p99_deg` is
    the spread of (seam p99 - inside p99) over resamplings of the trajectories. None without stance labels.
    """
    if gen.contacts is None:
        return None
    from .footlock import FEET, Leg

    skel = motion("skeleton").humanoid_skeleton()
    if gen.joint_quat.shape[2] != len(skel.joint_names):
        return None
    r = quat_to_matrix(gen.joint_quat.double())
    rel = r[:, 1:].transpose(-1, -2) @ r[:, :-1]
    ang = torch.rad2deg(torch.acos(((rel.diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2).clamp(-1, 1))).cpu().numpy()
    c = gen.contacts.cpu().numpy().astype(np.int64)  # (B, F, 2)
    phase = 2 * c[:, :-1] + c[:, 1:]  # 0 swing, 1 touch-down, 2 lift-off, 3 stance, per leg
    seam = np.zeros(ang.shape[1], bool)
    seam[n_seg - 1 :: n_seg] = True
    leg_of = {j: i for i, f in enumerate(FEET) for j in (lambda lg: (lg.hip, lg.knee, lg.ankle))(Leg.of(skel, f))}
    names = ("swing", "touch_down", "lift_off", "stance")

    def share(ph: np.ndarray) -> np.ndarray:
        return np.bincount(ph.ravel(), minlength=4) / max(ph.size, 1)

    vs, vi, wi = [], [], []
    for j in range(ang.shape[2]):
        s_, i_ = ang[:, seam, j].ravel(), ang[:, ~seam, j].ravel()
        w = np.full(i_.shape, 1.0)
        if j in leg_of:
            ps, pi = share(phase[:, seam, leg_of[j]]), share(phase[:, ~seam, leg_of[j]])
            w = np.where(pi > 0, ps / np.maximum(pi, 1e-12), 0.0)[phase[:, ~seam, leg_of[j]].ravel()]
        vs.append(s_)
        vi.append(i_)
        wi.append(w * len(s_) / len(i_))
    vs, vi, wi = np.concatenate(vs), np.concatenate(vi), np.concatenate(wi)
    order = np.argsort(vi)
    cw = np.cumsum(wi[order])
    matched = float(vi[order][min(np.searchsorted(cw, 0.99 * cw[-1]), len(vi) - 1)])
    by_phase = {}
    for k, nm in enumerate(names):
        a = [ang[:, :, j][(phase[..., leg] == k) & m[None]] for j, leg in leg_of.items() for m in (seam, ~seam)]
        s_, i_ = np.concatenate(a[0::2]), np.concatenate(a[1::2])
        if len(s_) and len(i_):
            by_phase[nm] = {"seam_p99_deg": float(np.percentile(s_, 99)),
                            "inside_p99_deg": float(np.percentile(i_, 99)),
                            "seam_share": len(s_) / (len(leg_of) * ang.shape[0] * seam.sum()),
                            "inside_share": len(i_) / (len(leg_of) * ang.shape[0] * (~seam).sum())}
    rng = np.random.default_rng(seed)
    diffs = []
    for _ in range(boot):
        a = ang[rng.integers(0, ang.shape[0], ang.shape[0])]
        diffs.append(np.percentile(a[:, seam], 99) - np.percentile(a[:, ~seam], 99))
    return {"seam_p99_deg": float(np.percentile(vs, 99)), "inside_p99_deg": float(np.percentile(vi, 99)),
            "inside_phase_matched_p99_deg": matched, "legs_by_phase": by_phase,
            "bootstrap_seam_minus_inside_p99_deg": {"mean": float(np.mean(diffs)), "p5": float(np.percentile(diffs, 5)),
                                                     "p95": float(np.percentile(diffs, 95)), "resamples": boot}}


def root_seam_jump(root_pos: torch.Tensor, n_seg: int = WAYPOINT_STRIDE) -> dict[str, float]:
    """Root speed [m/s] across seams versus inside segments (a position jump shows as a speed spike)."""
    v = (root_pos[:, 1:] - root_pos[:, :-1]).norm(dim=-1) * 30.0  # (B, F-1)
    is_seam = torch.zeros(v.shape[1], dtype=torch.bool)
    is_seam[n_seg - 1 :: n_seg] = True
    acc = (v[:, 1:] - v[:, :-1]).abs()  # speed change between transitions
    seam_acc = acc[:, is_seam[1:] | is_seam[:-1]]
    in_acc = acc[:, ~(is_seam[1:] | is_seam[:-1])]
    return {"speed_change_seam_p99": float(torch.quantile(seam_acc.flatten(), 0.99)),
            "speed_change_inside_p99": float(torch.quantile(in_acc.flatten(), 0.99))}


def time_generation(gen: MotionGenerator, steps: int, guidance: float, repeats: int = 5, bf16: bool = False,
                    foot_lock: bool = True) -> float:
    """Median seconds to generate 10 s of motion (20 waypoints, one trajectory) on the generator's device.

    `foot_lock` includes the foot-contact cleanup (the shipped pipeline; False: the model alone).
    """
    t = np.arange(1, 21) * 0.5
    wps = np.column_stack([0.9 * t, 0.2 * np.sin(t), 0.1 * np.sin(t)])  # a gentle S-walk at 0.9 m/s
    g = torch.Generator().manual_seed(0)
    times = []
    for i in range(repeats + 2):
        if gen.device.type == "cuda":
            torch.cuda.synchronize()
        t0 = time.perf_counter()
        out = gen.generate(np.zeros(3), wps, steps=steps, guidance=guidance, generator=g, bf16=bf16,
                           foot_lock=foot_lock)
        if gen.device.type == "cuda":
            torch.cuda.synchronize()
        _ = out.joint_quat.sum().item()
        if i >= 2:  # first calls warm up kernels and allocators
            times.append(time.perf_counter() - t0)
    return float(np.median(times))


def generate_all(gen: MotionGenerator, start: np.ndarray, wps: np.ndarray, steps: int, guidance: float,
                 batch: int, seed: int, bidirectional: bool, bf16: bool = False, overlap: str = "ramp",
                 foot_lock: bool = True) -> tuple[Generated, int]:
    """Generate every trajectory in batches; returns the concatenation and the number clamped.

    With `foot_lock` the trajectories are foot-cleaned (the shipped pipeline) and keep their raw joints in
    `Generated.joint_quat_raw`.
    """
    try:
        from tqdm import tqdm
    except ImportError:  # progress bars are optional (the GPU box may lack tqdm)
        def tqdm(it: object, **_: object) -> object:
            return it

    outs, clamped = [], 0
    g = torch.Generator().manual_seed(seed)
    for i in tqdm(range(0, len(start), batch), desc="generate", disable=None):
        with warnings.catch_warnings(record=True) as w:
            warnings.simplefilter("always", WaypointWarning)
            outs.append(gen.generate(start[i : i + batch], wps[i : i + batch], steps=steps, guidance=guidance,
                                     bidirectional=bidirectional, generator=g, bf16=bf16, overlap=overlap,
                                     foot_lock=foot_lock))
        clamped += sum(str(x.message).count("waypoint ") for x in w if issubclass(x.category, WaypointWarning))
    cat = {f.name: (None if getattr(outs[0], f.name) is None else torch.cat([getattr(o, f.name).cpu() for o in outs]))
           for f in dataclasses.fields(Generated)}
    return Generated(**cat), clamped


def motion_clips(g: Generated, raw: bool = False) -> list:
    """MotionClips (30 fps) of generated trajectories, the cleaned joints or (`raw`) the model's own."""
    MotionClip = motion().MotionClip  # noqa: N806

    src = g.raw if raw else g
    return [MotionClip(fps=30.0, root_pos=src.root_pos[i].double().numpy(), root_quat=src.root_quat[i].double().numpy(),
                       joint_quat=src.joint_quat[i].double().numpy()) for i in range(len(src.root_pos))]


def evaluate(gen: MotionGenerator, ref_clips: list, n: int = 297, steps: int = 10, guidance: float = DEFAULT_GUIDANCE,
             batch: int = 64, seed: int = 0, ego_gen: MotionGenerator | None = None,
             extras: bool = True, overlap: str = "ramp", foot_lock: bool = True) -> tuple[dict, dict, dict]:
    """All metrics of a generator on n reference trajectories.

    The report's motion metrics (foot skate, joint limits; seams in the extra report) are of the shipped
    pipeline, i.e. after the foot-contact cleanup when `foot_lock` is on; the extra report also holds
    them for the raw model output (`*_raw` keys). Waypoint errors do not depend on the cleanup (it never
    moves the root).

    Returns:
        (report with the issue's keys except command/commit/device, extra metrics, per-trajectory errors).
    """
    start, wps, _ = reference_trajectories(ref_clips, n, seed=seed)
    lay = gen.layout
    path = torch.cat([torch.as_tensor(start, dtype=torch.float32)[:, None], torch.as_tensor(wps).float()], 1)

    def decode(g: Generated, layout: Layout, bidirectional: bool) -> tuple[torch.Tensor, torch.Tensor]:
        # root trajectory of the same features under either decoding (clamped waypoints as anchors)
        ap, ar = waypoint_pose(torch.cat([path[: len(g.waypoints), :1], g.waypoints.float()], 1))
        p, r, _ = decode_segments(layout, g.segments.float(), ap, ar, bidirectional, chain=bidirectional)
        return p, r

    t0 = time.perf_counter()
    out, clamped = generate_all(gen, start, wps, steps, guidance, batch, seed, lay.bidirectional, overlap=overlap,
                                foot_lock=foot_lock)
    gen_seconds = time.perf_counter() - t0
    bi_pos, bi_rot = decode(out, lay, True) if lay.bidirectional else (None, None)
    if ego_gen is not None:
        ego_out, _ = generate_all(ego_gen, start, wps, steps, guidance, batch, seed, False, overlap=overlap,
                                  foot_lock=foot_lock)
        ego_pos, ego_rot = decode(ego_out, ego_gen.layout, False)
    else:
        ego_out = out
        ego_pos, ego_rot = decode(out, lay, False)
    per, errs = {}, {}
    for name, (p, r, g) in {"bidirectional": (bi_pos, bi_rot, out), "egocentric": (ego_pos, ego_rot, ego_out)}.items():
        if p is None:
            continue
        pe, ye = waypoint_errors(g, r, p)
        per[name] = {"pos_m": pe.mean(1), "yaw_deg": ye.mean(1)}
        errs[name] = (pe, ye)

    def stats(v: np.ndarray) -> dict[str, float]:
        return {"mean": float(v.mean()), "p95": float(np.percentile(v, 95))}

    main_gen = out if lay.bidirectional else ego_out
    clips = motion_clips(main_gen)
    raw_clips = motion_clips(main_gen, raw=True) if main_gen.joint_quat_raw is not None else clips
    report = {
        "waypoint_error_m": {k: stats(v["pos_m"]) for k, v in per.items()},
        "heading_error_deg": {k: stats(v["yaw_deg"]) for k, v in per.items()},
        "foot_skate_cm_s": foot_skate(clips),
        "joint_limit_violations": joint_limit_violations(clips),
    }
    penetration = motion("metrics").foot_metrics
    njoint = len(motion("skeleton").humanoid_skeleton().joint_names)
    parts = body_parts() if main_gen.joint_quat.shape[2] == njoint else None
    n_ref = main_gen.joint_quat.shape[1]
    extra = {
        "n_trajectories": len(start), "waypoints_per_trajectory": int(wps.shape[1]), "sampler_steps": steps,
        "guidance": guidance, "overlap": overlap, "waypoints_clamped": clamped,
        "seam_width": inspect.signature(MotionGenerator.generate).parameters["seam_width"].default,
        "foot_cleanup": dataclasses.asdict(gen._foot_lock.cfg) if foot_lock and gen._foot_lock is not None else None,
        "foot_skate_raw_cm_s": foot_skate(raw_clips),
        "foot_skate_weighted_raw_2p5cm_cm_s": foot_skate_weighted(raw_clips),
        "seams_joint_raw": seam_continuity(main_gen.raw, parts=parts),
        "joint_limit_violations_raw": joint_limit_violations(raw_clips),
        "foot_on_ground_fraction_raw": foot_ground_fraction(raw_clips),
        "foot_penetration_max_cm": 100 * max(penetration(c)["penetration_m"] for c in clips),
        "foot_penetration_max_raw_cm": 100 * max(penetration(c)["penetration_m"] for c in raw_clips),
        "stance_fraction": float(main_gen.contacts.float().mean()) if main_gen.contacts is not None else None,
        "generation_seconds_all": gen_seconds,
        "reference_foot_skate_cm_s": foot_skate(ref_clips),
        "reference_foot_skate_labelled_cm_s": foot_skate(ref_clips, use_labels=True),
        "foot_skate_weighted_2p5cm_cm_s": foot_skate_weighted(clips),
        "reference_foot_skate_weighted_2p5cm_cm_s": foot_skate_weighted(ref_clips),
        "foot_on_ground_fraction": foot_ground_fraction(clips),
        "reference_foot_on_ground_fraction": foot_ground_fraction(ref_clips),
        "reference_joint_limit_violations": joint_limit_violations(ref_clips),
        "seams_joint": seam_continuity(main_gen, parts=parts),
        "reference_seams_joint": seam_continuity(Generated(None, None, torch.as_tensor(np.concatenate(
            [c.joint_quat[None, :n_ref] for c in ref_clips if c.num_frames >= n_ref])), None, None), parts=parts)
        if any(c.num_frames >= n_ref for c in ref_clips) else None,
        "seams_joint_phase_matched": seam_phase_matched(main_gen),
        "seams_root_bidirectional": root_seam_jump(bi_pos) if bi_pos is not None else None,
        "seams_root_egocentric": root_seam_jump(ego_pos),
        "pooled_waypoint_error_m": {k: stats(v[0].ravel()) for k, v in errs.items()},
        "definitions": {
            "waypoint_error_m": "per trajectory: mean over its waypoints of the horizontal distance between the "
                                "generated root at the waypoint frame and the waypoint; mean and p95 over trajectories",
            "heading_error_deg": "same for |yaw(root) - waypoint yaw|",
            "foot_skate_cm_s": "warp_boxloco.motion.metrics.foot_metrics with every frame labelled: mean horizontal "
                               "speed of sole corners within 1 cm of the ground in consecutive frames, pooled; "
                               "of the shipped pipeline (after the foot-contact cleanup, training/diffusion/"
                               "footlock.py); *_raw keys: the same metric of the model's own joints",
            "foot_cleanup": "the cleanup's settings (FootLockConfig): stance detection by sole-corner height "
                            "and speed with hysteresis, stance feet locked (no-slip contact point, one heading, "
                            "nearly flat soles levelled) by analytic leg IK; the root is never changed; None: off",
            "seams_joint": "frame-to-frame joint rotation change at segment seams vs inside segments, after the "
                           "cleanup; seams_joint_raw: of the model's own joints; legs_* (hips, knees, ankles) and "
                           "upper_body_* (every other joint) the same for those joints alone; "
                           "reference_seams_joint: the held-out corpus cut the same way (its 'seams' are no "
                           "seams: the corpus's own frame-to-frame p99)",
            "seams_joint_phase_matched": "seams_joint's pooled p99s with the gait phase held equal: the inside "
                                         "p99 with each leg joint's inside transitions reweighted to the seams' mix "
                                         "of its leg's swing / touch-down / lift-off / stance transitions (cleanup "
                                         "labels); legs_by_phase: seams vs inside within each phase; bootstrap: "
                                         "seam minus inside p99 over resampled trajectories (evaluate."
                                         "seam_phase_matched)",
            "seam_repair": "generation's seam_width: the joints' change across each seam (legs) or the three "
                           "changes around it (upper body) replaced by the cubic through the changes beyond, "
                           "the displacement faded out over seam_width frames, at every denoising step "
                           "(longform.seam_repair); 0: off",
            "stance_fraction": "fraction of (frame, foot) pairs the cleanup labels as stance",
            "foot_skate_weighted_2p5cm_cm_s": "the literature's soft height contact (LEMO/GMD form): sole corners "
                                              "with mean height h < 2.5 cm over two frames, horizontal speed "
                                              "weighted by 2 - 2^(h/2.5 cm), per contact corner-interval; "
                                              "the reference_ key is the held-out corpus under the same metric",
            "root_decoding": "bidirectional: each segment's egocentric root is anchored where the previous "
                             "segment ended (chain=True); egocentric ablation: anchored at the nominal waypoints",
            "joint_limit_violations": "joint-frames beyond the MJCF range by more than 1 deg, bidirectional output "
                                      "after the cleanup (joint_limit_violations_raw: before)",
        },
    }
    if extras and lay.bidirectional:
        m = min(64, len(start))
        for w in ((1.0,) if guidance != 1.0 else (2.0,)):  # the other guidance setting, for comparison
            o, _ = generate_all(gen, start[:m], wps[:m], steps, w, batch, seed, True, foot_lock=foot_lock)
            pb, rb = decode(o, lay, True)
            pe_, _ = waypoint_errors(o, rb, pb)
            pg, rg = decode(o, lay, False)
            pe2, _ = waypoint_errors(o, rg, pg)
            extra[f"guidance_{w:g}_first{m}"] = {
                "bidirectional_mean_m": float(pe_.mean()), "egocentric_mean_m": float(pe2.mean()),
                "baseline_bidirectional_mean_m": float(errs["bidirectional"][0][:m].mean()),
                "baseline_egocentric_mean_m": float(errs["egocentric"][0][:m].mean()),
                "foot_skate_cm_s": foot_skate(motion_clips(o)),
                "foot_skate_raw_cm_s": foot_skate(motion_clips(o, raw=True))}
        other = "ramp" if overlap == "mean" else "mean"
        o, _ = generate_all(gen, start[:m], wps[:m], steps, guidance, batch, seed, True, overlap=other,
                            foot_lock=foot_lock)
        pb, rb = decode(o, lay, True)
        extra[f"overlap_{other}_first{m}"] = {"seams_joint": seam_continuity(o, parts=parts),
                                              "seams_joint_raw": seam_continuity(o.raw, parts=parts),
                                              "seams_root": root_seam_jump(pb),
                                              "bidirectional_mean_m": float(waypoint_errors(o, rb, pb)[0].mean())}
        o, _ = generate_all(gen, start[:m], wps[:m], steps, guidance, batch, seed, True, bf16=True, foot_lock=False)
        pb, rb = decode(o, lay, True)
        pg, rg = decode(o, lay, False)
        extra[f"bf16_first{m}"] = {"bidirectional_mean_m": float(waypoint_errors(o, rb, pb)[0].mean()),
                                   "egocentric_mean_m": float(waypoint_errors(o, rg, pg)[0].mean())}
        for s in (5, 20):
            o, _ = generate_all(gen, start[:m], wps[:m], s, guidance, batch, seed, True, foot_lock=False)
            pb, rb = decode(o, lay, True)
            pg, rg = decode(o, lay, False)
            extra[f"steps_{s}_first{m}"] = {"bidirectional_mean_m": float(waypoint_errors(o, rb, pb)[0].mean()),
                                            "egocentric_mean_m": float(waypoint_errors(o, rg, pg)[0].mean())}
    return report, extra, per


def plot_errors(per: dict, path: str) -> None:
    """The paper's Fig. 11: per-trajectory waypoint error of both models, sorted, and their distributions."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    colors = {"bidirectional": "tab:blue", "egocentric": "tab:orange"}
    order = np.argsort(per["egocentric"]["pos_m"]) if "egocentric" in per else None
    for name, v in per.items():
        e = v["pos_m"] * 100
        ax[0].plot(e[order] if order is not None else e, ".", ms=3, color=colors[name], label=name)
        ax[1].hist(e, bins=40, alpha=0.6, color=colors[name], label=f"{name} (mean {e.mean():.1f} cm)")
    ax[0].set(xlabel="reference trajectory (sorted by egocentric error)", ylabel="mean waypoint error [cm]",
              yscale="log", title=f"Waypoint error per trajectory (n = {len(next(iter(per.values()))['pos_m'])})")
    ax[1].set(xlabel="mean waypoint error [cm]", ylabel="trajectories", title="Error distributions")
    for a in ax:
        a.legend()
        a.grid(alpha=0.3)
    fig.tight_layout()
    tmp = path + ".tmp.png"
    fig.savefig(tmp, dpi=120)
    plt.close(fig)
    os.replace(tmp, path)


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            names = [ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")]
        return f"{names[0]} x{len(names)}" if names else "unknown"
    except OSError:
        return "unknown"


def _earlier_cuda_timing(report_path: str) -> dict:
    """The CUDA timing of an existing report (written by `bench --into` on a GPU), kept by a CPU-only
    evaluation that cannot measure one; it still names its card, commit and command (`cuda_detail`)."""
    try:
        with open(report_path) as f:
            old = json.load(f).get("seconds_per_10s_motion") or {}
    except (OSError, ValueError):
        return {}
    if old.get("cuda") is None:
        return {}
    keep = {k: v for k, v in old.items() if k.startswith("cuda")}
    keep["cuda_detail"] = {**(keep.get("cuda_detail") or {}),
                           "kept_by_cpu_evaluation": "measured by the bench (cuda_detail.commit), not by this "
                                                     "evaluation, which ran without a GPU"}
    return keep


def _reference_clips(gen_ckpt: dict, minutes: float) -> list:
    corpus = motion("corpus")

    seed = int(gen_ckpt.get("meta", {}).get("corpus_seed", 0)) + 1000
    return corpus.synthesize_corpus(minutes, seed=seed)


def main(argv: list[str] | None = None) -> int:
    """Entry point; see the module docstring."""
    argv = list(sys.argv[1:] if argv is None else argv)
    p = argparse.ArgumentParser(prog="python -m training.eval --task diffusion", description=__doc__.split("\n")[0])
    p.add_argument("--checkpoint", required=True, help="diffusion.pt written by training "
                   "(or, alone: --plot-only OUT_DIR redraws the figure from its diffusion_per_trajectory.json)")
    p.add_argument("--ego-checkpoint", default="", help="separately trained egocentric model (default: same network)")
    p.add_argument("--n", type=int, default=297, help="reference trajectories")
    p.add_argument("--steps", type=int, default=10, help="DDIM sampler steps")
    p.add_argument("--guidance", type=float, default=DEFAULT_GUIDANCE, help="classifier-free guidance weight (1 = "
                   "none, the default: on the shipped model it beats 2 on every metric, docs/diffusion.md)")
    p.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    p.add_argument("--batch", type=int, default=64, help="trajectories per generation batch")
    p.add_argument("--ref-minutes", type=float, default=12.0, help="minutes of held-out reference corpus")
    p.add_argument("--out-dir", default="reports", help="where diffusion.json and the plot go")
    p.add_argument("--cpu-threads", type=int, default=2, help="torch threads for the CPU timing (the dev box has 2)")
    p.add_argument("--overlap", default="ramp", choices=["ramp", "mean"], help="merging of overlapping windows")
    p.add_argument("--no-extras", action="store_true", help="skip the guidance / step-count comparisons")
    p.add_argument("--no-foot-lock", action="store_true", help="evaluate the raw model output (no foot-contact "
                   "cleanup; the shipped pipeline cleans up, training/diffusion/footlock.py)")
    p.add_argument("--json", action="store_true", help="print the report JSON as the last line")
    if argv[:1] == ["--plot-only"]:  # redraw Fig. 11 from OUT_DIR/diffusion_per_trajectory.json
        out_dir = argv[1] if len(argv) > 1 else "reports"
        with open(os.path.join(out_dir, "diffusion_per_trajectory.json")) as f:
            per = {k: {m: np.asarray(v[m]) for m in v} for k, v in json.load(f).items()}
        plot_errors(per, os.path.join(out_dir, "diffusion_fig11.png"))
        return 0
    a = p.parse_args(argv)
    if not os.path.exists(a.checkpoint):
        print(f"error: checkpoint {a.checkpoint} not found", file=sys.stderr)
        return 2
    ckpt = torch.load(a.checkpoint, map_location="cpu", weights_only=False)
    gen = MotionGenerator.load(a.checkpoint, a.device)
    ego = MotionGenerator.load(a.ego_checkpoint, a.device) if a.ego_checkpoint else None
    ref = _reference_clips(ckpt, a.ref_minutes)
    report, extra, per = evaluate(gen, ref, a.n, a.steps, a.guidance, a.batch, ego_gen=ego, extras=not a.no_extras,
                                  overlap=a.overlap, foot_lock=not a.no_foot_lock)
    timing = {}
    threads = torch.get_num_threads()
    torch.set_num_threads(min(a.cpu_threads, threads))
    cpu_gen = MotionGenerator.load(a.checkpoint, "cpu")
    timing["cpu"] = time_generation(cpu_gen, a.steps, a.guidance, foot_lock=not a.no_foot_lock)
    extra["cpu_seconds_raw_model"] = time_generation(cpu_gen, a.steps, a.guidance, foot_lock=False)
    extra["cpu_seconds_bf16"] = time_generation(cpu_gen, a.steps, a.guidance, bf16=True, foot_lock=not a.no_foot_lock)
    torch.set_num_threads(threads)
    timing["cuda"] = (time_generation(gen, a.steps, a.guidance, foot_lock=not a.no_foot_lock)
                      if gen.device.type == "cuda" else None)
    if gen.device.type == "cuda":
        timing["cuda_device"] = torch.cuda.get_device_name(gen.device)
    else:
        timing.update(_earlier_cuda_timing(os.path.join(a.out_dir, "diffusion.json")))
    report["seconds_per_10s_motion"] = timing
    from .train import git_commit

    dev = a.device
    if gen.device.type == "cuda":
        dev += f" ({torch.cuda.get_device_name(gen.device)})"
    direct = sys.argv[0].endswith(os.path.join("diffusion", "evaluate.py"))
    prefix = "python -m training.diffusion.evaluate " if direct else "python -m training.eval --task diffusion "
    report.update(command=prefix + " ".join(argv), commit=git_commit(), device=dev)
    extra.update(cpu_timing_threads=min(a.cpu_threads, threads), cpu_model=_cpu_model(),
                 checkpoint_meta=ckpt.get("meta", {}))
    os.makedirs(a.out_dir, exist_ok=True)
    for name, obj in (("diffusion.json", report), ("diffusion_extra.json", extra)):
        tmp = os.path.join(a.out_dir, name + ".tmp")
        with open(tmp, "w") as f:
            json.dump(obj, f, indent=2)
        os.replace(tmp, os.path.join(a.out_dir, name))
    per_path = os.path.join(a.out_dir, "diffusion_per_trajectory.json")
    with open(per_path, "w") as f:  # the figure's data, so it can be redrawn (--plot-only) where matplotlib is
        json.dump({k: {m: v[m].tolist() for m in v} for k, v in per.items()}, f)
    try:
        plot_errors(per, os.path.join(a.out_dir, "diffusion_fig11.png"))
    except ImportError as exc:
        print(f"warning: no plot ({exc}); draw it later with --plot-only {a.out_dir}", file=sys.stderr)
    print(json.dumps(report) if a.json else json.dumps({"report": os.path.join(a.out_dir, "diffusion.json")}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
