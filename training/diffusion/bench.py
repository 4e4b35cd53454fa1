"""Generation speed: `python -m training.diffusion.bench [--checkpoint PATH] [--steps 10] [--device cpu]`.

Times the long-form generation of 10 s of walking (20 waypoints, 19 windows in one batch) and prints
one JSON line. Without a checkpoint it times a freshly initialised model of the default size (the
speed does not depend on the weights).
"""

from __future__ import annotations

import argparse
import json
import sys

import torch


def main(argv: list[str] | None = None) -> int:
    """Entry point; prints {"seconds_per_10s_motion", "steps", "guidance", "threads", "device", "params"}."""
    from .evaluate import time_generation
    from .longform import MotionGenerator, Normalizer
    from .model import DiffusionConfig, MotionDenoiser, count_parameters

    p = argparse.ArgumentParser(prog="python -m training.diffusion.bench", description=__doc__.split("\n")[0])
    p.add_argument("--checkpoint", default="", help="diffusion.pt (default: untrained model of the default size)")
    p.add_argument("--steps", type=int, default=10, help="DDIM steps")
    p.add_argument("--guidance", type=float, default=1.0, help="classifier-free guidance weight (2 passes when != 1)")
    p.add_argument("--device", default="cpu")
    p.add_argument("--threads", type=int, default=0, help="torch CPU threads (0 = torch default)")
    p.add_argument("--repeats", type=int, default=7)
    p.add_argument("--bf16", action="store_true", help="bfloat16 autocast for the network")
    a = p.parse_args(list(sys.argv[1:] if argv is None else argv))
    if a.threads > 0:
        torch.set_num_threads(a.threads)
    if a.checkpoint:
        gen = MotionGenerator.load(a.checkpoint, a.device)
    else:
        cfg = DiffusionConfig()
        d = cfg.layout.dim
        gen = MotionGenerator(MotionDenoiser(cfg), Normalizer(torch.zeros(d), torch.ones(d), torch.zeros(18),
                                                              torch.ones(18)), device=a.device)
    sec = time_generation(gen, a.steps, a.guidance, a.repeats, a.bf16)
    print(json.dumps({"seconds_per_10s_motion": round(sec, 4), "steps": a.steps, "guidance": a.guidance, "bf16": a.bf16,
                      "threads": torch.get_num_threads(), "device": a.device, "params": count_parameters(gen.model),
                      "checkpoint": a.checkpoint or None}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
