"""Which of training.eval's held-out starts a policy falls on, and what the reference does there.

The report's held-out entry (`training.eval`, key ``held_out_clips``) tracks 32 starts spread evenly over the
corpus's held-out clips; one fall decides whether a policy meets issue 7's "no falls". For each policy and each
corpus length asked (30 minutes: the shipped report's set; 60: the set training evaluates) this lists the falling
starts: trajectory, start frame, clip, seconds to the fall, and the reference's root speed and yaw rate at the fall
and over the 2 s before it (a fall while the reference stands after a fast turn reads differently from one in a
sprint).

`PYTHONPATH=. python tools/walk_heldout_falls.py CKPT [CKPT ...] [--minutes 30 60] [--json]`
"""

from __future__ import annotations

import argparse
import dataclasses
import json

import numpy as np
import torch


def held_out_falls(path: str, minutes: float, nworld: int = 32, seconds: float = 10.0) -> dict:
    """The held-out tracking of checkpoint `path` on the `minutes`-long synthesized corpus, with its falls."""
    from training.eval import HeldOutTracking, load_policy
    from training.runner import make_library

    cfg, policy, norm, _ = load_policy(path, "cpu")
    if cfg.corpus is not None:
        raise SystemExit(f"{path}: trained on the corpus folder {cfg.corpus}; --minutes only changes a synthesized one")
    cfg = dataclasses.replace(cfg, corpus_minutes=minutes)
    _, lib = make_library(cfg, generated=False)
    held = HeldOutTracking(cfg, lib, nworld, seconds, "cpu")
    res = held(policy, norm)
    falls = []
    for k in np.nonzero(res["fell"])[0]:
        start, t = int(held.starts[k]), float(res["fall_time"][k])
        at = start + int(round(t * lib.fps))
        before = slice(max(start, at - int(round(2.0 * lib.fps))), at + 1)
        speed = np.linalg.norm(lib.qvel[:, :2], axis=1)  # root's horizontal speed [m/s]
        yaw = np.abs(lib.qvel[:, 5])  # |yaw rate| [rad/s]
        falls.append({"trajectory": int(k), "start_frame": start, "clip": lib.names[int(lib.frame_clip[start])],
                      "fall_s": round(t, 3), "speed_m_s": round(float(speed[at]), 3),
                      "yaw_rate_rad_s": round(float(yaw[at]), 3),
                      "max_speed_2s_before": round(float(speed[before].max()), 3),
                      "max_yaw_rate_2s_before": round(float(yaw[before].max()), 3)})
    return {"checkpoint": path, "corpus_minutes": minutes, "r_joint": round(res["r_joint"], 5),
            "r_translation": round(res["r_translation"], 5), "r_orientation": round(res["r_orientation"], 5),
            "falls": falls, "trajectories": nworld}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoints", nargs="+", help="walk policies or training checkpoints")
    parser.add_argument("--minutes", type=float, nargs="+", default=[30.0, 60.0],
                        help="synthesized corpus lengths whose held-out sets to track")
    parser.add_argument("--json", action="store_true", help="one JSON object per line instead of text")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    for path in args.checkpoints:
        for minutes in args.minutes:
            out = held_out_falls(path, minutes)
            if args.json:
                print(json.dumps(out), flush=True)
                continue
            print(f"{path} ({minutes:g}-min corpus): r {out['r_joint']:.4f} / {out['r_translation']:.4f} / "
                  f"{out['r_orientation']:.4f}, {len(out['falls'])} of {out['trajectories']} fall", flush=True)
            for f in out["falls"]:
                print(f"  trajectory {f['trajectory']}: {f['clip']} from frame {f['start_frame']}, falls at "
                      f"{f['fall_s']} s; reference {f['speed_m_s']} m/s, yaw {f['yaw_rate_rad_s']} rad/s there, "
                      f"at most {f['max_speed_2s_before']} m/s and {f['max_yaw_rate_2s_before']} rad/s in the 2 s "
                      "before", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
