"""Generation speed: `python -m training.diffusion.bench [--checkpoint PATH] [--steps 10] [--device cpu]`.

Times the long-form generation of 10 s of walking (20 waypoints, 19 windows in one batch, then the
foot-contact cleanup unless `--no-foot-lock`) and prints one JSON line. Without a checkpoint it times a
freshly initialised model of the default size (the speed does not depend on the weights).
`--into reports/diffusion.json` writes the CPU number into an evaluation report
(`seconds_per_10s_motion.cpu`) and a note on where it was measured into the `diffusion_extra.json`
beside it: issue 5's CPU timing is of the 2-core dev CPU, while the GPU run's evaluation times the GPU
box's own CPU.
"""

from __future__ import annotations

import argparse
import json
import os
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
    p.add_argument("--guidance", type=float, default=2.0, help="classifier-free guidance weight (2 passes when != 1)")
    p.add_argument("--device", default="cpu")
    p.add_argument("--threads", type=int, default=0, help="torch CPU threads (0 = torch default)")
    p.add_argument("--repeats", type=int, default=7)
    p.add_argument("--bf16", action="store_true", help="bfloat16 autocast for the network")
    p.add_argument("--no-foot-lock", action="store_true", help="time the model alone, without the foot-contact "
                   "cleanup that generation runs by default")
    p.add_argument("--into", default="", help="diffusion.json whose seconds_per_10s_motion.cpu to replace (CPU only)")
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
    sec = time_generation(gen, a.steps, a.guidance, a.repeats, a.bf16, foot_lock=not a.no_foot_lock)
    if a.into:
        if a.device != "cpu":
            print("error: --into takes the CPU timing only (--device cpu)", file=sys.stderr)
            return 2
        _write_cpu_timing(a.into, sec, argv if argv is not None else sys.argv[1:])
    print(json.dumps({"seconds_per_10s_motion": round(sec, 4), "steps": a.steps, "guidance": a.guidance, "bf16": a.bf16,
                      "foot_lock": not a.no_foot_lock,
                      "threads": torch.get_num_threads(), "device": a.device, "params": count_parameters(gen.model),
                      "checkpoint": a.checkpoint or None}))
    return 0


def _write_cpu_timing(report_path: str, seconds: float, argv: list[str]) -> None:
    """Replace the report's CPU timing and record where it came from in the extra report beside it."""
    from .evaluate import _cpu_model

    with open(report_path) as f:
        report = json.load(f)
    before = report.setdefault("seconds_per_10s_motion", {}).get("cpu")
    report["seconds_per_10s_motion"]["cpu"] = seconds
    extra_path = os.path.join(os.path.dirname(report_path) or ".", "diffusion_extra.json")
    extra = {}
    if os.path.exists(extra_path):
        with open(extra_path) as f:
            extra = json.load(f)
    extra["cpu_timing"] = {"seconds_per_10s_motion": seconds, "threads": torch.get_num_threads(),
                           "cpu_model": _cpu_model(), "command": "python -m training.diffusion.bench " + " ".join(argv),
                           "note": "measured on the 2-core dev CPU with the shipped checkpoint; the evaluation's own "
                                   "CPU number was replaced", "replaced_seconds": before}
    for path, obj in ((report_path, report), (extra_path, extra)):
        tmp = path + ".tmp"
        with open(tmp, "w") as f:
            json.dump(obj, f, indent=2)
        os.replace(tmp, path)


if __name__ == "__main__":
    sys.exit(main())
