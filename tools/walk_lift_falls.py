"""Which of training.eval's straight walks a policy falls on, beside how high the reference lifts its feet.

For each seed, the evaluation's 32 diffusion straight walks (0.8 m/s from standing, `training.eval`) are
generated, their reference ankles posed by our kinematics, and each walk's worst 1.5-s window found: the one in
which the foot that lifts least lifts least (the ankle's highest point in the window; standing, it sits at
0.075 m). The policy's mean then tracks the walks for 10 s, as the evaluation does, and the falls are listed.
A walk whose reference shuffles (a foot barely leaving the ground for 1.5 s at 0.8 m/s) asks for what a body
can hardly do; the table tells such falls from those at the gait's start.

`PYTHONPATH=. python tools/walk_lift_falls.py --checkpoint policies/walk/policy.pt [--seeds 10] [--out F.json]`
prints one line per seed and, last, a JSON summary (falls by lift bin; every walk's row goes to --out).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import warnings

import numpy as np
import torch

WINDOW_S = 1.5
BINS = ((0.0, 0.10), (0.10, 0.12), (0.12, 0.15), (0.15, 1.0))  # worst-window lift of the ankle [m]


def worst_lift(ankles: np.ndarray, fps: float = 30.0) -> tuple[float, float]:
    """(lowest max-lift of either ankle over WINDOW_S windows from 1 s on, end of that window [s]) of (T, 2, 3)."""
    w = int(round(WINDOW_S * fps))
    best, end = np.inf, 0.0
    for a in range(int(fps), ankles.shape[0] - w + 1):
        lift = float(ankles[a : a + w, :, 2].max(axis=0).min())
        if lift < best:
            best, end = lift, (a + w) / fps
    return best, end


def main() -> None:
    import warp as wp

    wp.config.quiet = True
    import warp_boxloco as wb
    from training.diffusion.longform import MotionGenerator
    from training.eval import EvalConfig, _library_from_clips, _make_env, load_policy, straight_walk_clips, track
    from training.runner import make_library

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", default="policies/walk/policy.pt")
    ap.add_argument("--diffusion-checkpoint", default="training/diffusion/checkpoints/diffusion.pt")
    ap.add_argument("--seeds", type=int, default=10, help="seeds 0..N-1 of the evaluation's straight-walk set")
    ap.add_argument("--out", default=None, help="write every walk's row here (JSON)")
    args = ap.parse_args()

    torch.set_num_threads(2)
    cfg, policy, norm, _ = load_policy(args.checkpoint, "cpu")
    cfg = dataclasses.replace(cfg, corpus_minutes=30.0)
    topo, _ = make_library(cfg, generated=False)
    gen = MotionGenerator.load(args.diffusion_checkpoint, device="cpu")
    n, seconds = EvalConfig.nworld, EvalConfig.seconds  # training.eval's straight set and horizon
    rows, kin, state, ankles_idx = [], None, None, None
    for seed in range(args.seeds):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            clips = straight_walk_clips(gen, n, seconds, seed)
        qs = [c.to_qpos().astype(np.float32) for c in clips]
        if kin is None or kin.nworld != qs[0].shape[0]:
            kin = wb.load_model(nworld=qs[0].shape[0])  # one world per frame
            state = kin.state()
            names = list(kin.spec.body_name)[1:]  # xpos drops the world body
            ankles_idx = [names.index("lankle"), names.index("rankle")]
        lifts = []
        for q in qs:
            state.qpos.assign(q)
            wb.kinematics(kin, state)
            lifts.append(worst_lift(state.xpos.numpy()[:, ankles_idx].copy(), clips[0].fps))
        env = _make_env(cfg, _library_from_clips(clips, topo), n, "cpu")
        fall_time = track(env, policy, norm, env.library.clip_start.copy(), seconds)["fall_time"]
        for i in range(n):
            fell = bool(np.isfinite(fall_time[i]))
            rows.append({"seed": seed, "walk": i, "lift_m": round(lifts[i][0], 4), "lift_window_end_s": lifts[i][1],
                         "fall_s": round(float(fall_time[i]), 3) if fell else None})
        print(f"seed {seed}: falls " + ", ".join(
            f"walk {i} at {fall_time[i]:.2f} s (lift {lifts[i][0]:.3f} m, window to {lifts[i][1]:.2f} s)"
            for i in np.argsort(fall_time) if np.isfinite(fall_time[i])), flush=True)
    lift = np.array([r["lift_m"] for r in rows])
    falls = np.array([r["fall_s"] is not None for r in rows])
    summary = {"checkpoint": args.checkpoint, "walks": len(rows), "falls": int(falls.sum()),
               "lift_median_m": float(np.median(lift)), "lift_p10_m": float(np.percentile(lift, 10)),
               "by_lift": [{"lift_m": [lo, hi], "walks": int(((lift >= lo) & (lift < hi)).sum()),
                            "falls": int((falls & (lift >= lo) & (lift < hi)).sum())} for lo, hi in BINS]}
    if args.out:
        with open(args.out, "w") as f:
            json.dump({"summary": summary, "walks": rows}, f, indent=1)
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
