"""Generation speed: `python -m training.diffusion.bench [--checkpoint PATH] [--steps 10] [--device cpu|cuda]`.

Times the long-form generation of 10 s of walking (20 waypoints, 19 windows in one batch, then the
foot-contact cleanup unless `--no-foot-lock`) and prints one JSON line. Without a checkpoint it times a
freshly initialised model of the default size (the speed does not depend on the weights).

`--into reports/diffusion.json` writes the number into an evaluation report: with the cleanup (the
shipped pipeline) as `seconds_per_10s_motion.cpu` or `.cuda`, and without it as
`seconds_per_10s_motion.<device>_detail.seconds_without_foot_lock`; `<device>_detail` records the card
or CPU, steps, guidance, precision, threads, commit and command, and `cuda_device` names the GPU. Issue 5's
CPU timing is of the 2-core dev CPU (the GPU run's evaluation times the GPU box's own CPU), its GPU timing
of an H100: a number taken on another card says so in `cuda_device`. The same record goes into the
`diffusion_extra.json` beside the report (`cpu_timing`, `cuda_timing`).
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import torch


def main(argv: list[str] | None = None) -> int:
    """Entry point; prints {"seconds_per_10s_motion", "steps", "guidance", "threads", "device", "params", ...}."""
    from .evaluate import _cpu_model, time_generation
    from .footlock import FootLock
    from .longform import MotionGenerator, Normalizer
    from .model import DiffusionConfig, MotionDenoiser, count_parameters
    from .train import git_commit

    argv = list(sys.argv[1:] if argv is None else argv)
    p = argparse.ArgumentParser(prog="python -m training.diffusion.bench", description=__doc__.split("\n")[0])
    p.add_argument("--checkpoint", default="", help="diffusion.pt (default: untrained model of the default size)")
    p.add_argument("--steps", type=int, default=10, help="DDIM steps")
    p.add_argument("--guidance", type=float, default=1.0, help="classifier-free guidance weight (2 passes when != 1; "
                   "default 1 = longform.DEFAULT_GUIDANCE)")
    p.add_argument("--device", default="cpu")
    p.add_argument("--threads", type=int, default=0, help="torch CPU threads (0 = torch default)")
    p.add_argument("--repeats", type=int, default=7)
    p.add_argument("--bf16", action="store_true", help="bfloat16 autocast for the network")
    p.add_argument("--no-foot-lock", action="store_true", help="time the model alone, without the foot-contact "
                   "cleanup that generation runs by default")
    p.add_argument("--no-cuda-graph", action="store_true", help="run the foot-contact cleanup eagerly on CUDA "
                   "(default: captured once as a CUDA graph and replayed, footlock.FootLock)")
    p.add_argument("--no-sampler-graph", action="store_true", help="run the sampler eagerly on CUDA (default: "
                   "the whole denoising loop captured once as a CUDA graph and replayed, cudagraph.GraphCache)")
    p.add_argument("--into", default="", help="diffusion.json whose seconds_per_10s_motion.<device> to replace")
    a = p.parse_args(argv)
    if a.threads > 0:
        torch.set_num_threads(a.threads)
    if a.checkpoint:
        gen = MotionGenerator.load(a.checkpoint, a.device)
    else:
        cfg = DiffusionConfig()
        d = cfg.layout.dim
        gen = MotionGenerator(MotionDenoiser(cfg), Normalizer(torch.zeros(d), torch.ones(d), torch.zeros(18),
                                                              torch.ones(18)), device=a.device)
    if a.no_cuda_graph:
        gen._foot_lock = FootLock(cuda_graph=False)
    gen._sampler_graphs.enabled = not a.no_sampler_graph
    sec = time_generation(gen, a.steps, a.guidance, a.repeats, a.bf16, foot_lock=not a.no_foot_lock)
    dev = gen.device
    card = torch.cuda.get_device_name(dev) if dev.type == "cuda" else _cpu_model()
    record = {"seconds": sec, "foot_lock": not a.no_foot_lock, "steps": a.steps, "guidance": a.guidance,
              "precision": "bf16 autocast" if a.bf16 else "fp32", "repeats": a.repeats,
              "threads": torch.get_num_threads(), "card": card, "commit": git_commit(),
              "command": "python -m training.diffusion.bench " + " ".join(argv)}
    if dev.type == "cuda":
        record["foot_lock_cuda_graph"] = not a.no_cuda_graph
        record["sampler_cuda_graph"] = gen._sampler_graphs.enabled  # False also if the capture failed
    if a.into:
        if dev.type not in ("cpu", "cuda"):
            print(f"error: --into takes CPU or CUDA timings, not {dev.type}", file=sys.stderr)
            return 2
        write_timing(a.into, dev.type, record)
    print(json.dumps({"seconds_per_10s_motion": round(sec, 4), "steps": a.steps, "guidance": a.guidance, "bf16": a.bf16,
                      "foot_lock": not a.no_foot_lock, "threads": torch.get_num_threads(), "device": a.device,
                      "card": card, "params": count_parameters(gen.model), "checkpoint": a.checkpoint or None}))
    return 0


def write_timing(report_path: str, device: str, record: dict, note: str = "") -> None:
    """Put one timing `record` (from `main`: seconds, foot_lock, steps, guidance, precision, card, commit,
    command, ...) into a report's `seconds_per_10s_motion` and the `diffusion_extra.json` beside it.

    With the cleanup the seconds become `seconds_per_10s_motion[device]` (the shipped pipeline) and the other
    fields `[device + "_detail"]`; without it they become `[device + "_detail"]["seconds_without_foot_lock"]`
    (with that run's commit and command). For CUDA, `cuda_device` names the card.
    """
    with open(report_path) as f:
        report = json.load(f)
    timing = report.setdefault("seconds_per_10s_motion", {})
    detail = dict(timing.get(device + "_detail") or {})
    sec = record["seconds"]
    rest = {k: v for k, v in record.items() if k not in ("seconds", "foot_lock")}
    if record["foot_lock"]:
        before = timing.get(device)
        timing[device] = sec
        detail.update(rest)
        if before is not None and before != sec:
            detail["replaced_seconds"] = before
    else:
        detail["seconds_without_foot_lock"] = sec
        detail["without_foot_lock_commit"], detail["without_foot_lock_command"] = record["commit"], record["command"]
    if note:
        detail["note"] = note
    timing[device + "_detail"] = detail
    if device == "cuda":
        timing["cuda_device"] = record["card"]
    extra_path = os.path.join(os.path.dirname(report_path) or ".", "diffusion_extra.json")
    extra = {}
    if os.path.exists(extra_path):
        with open(extra_path) as f:
            extra = json.load(f)
    extra[device + "_timing"] = {"seconds_per_10s_motion": timing.get(device), **detail}
    for path, obj in ((report_path, report), (extra_path, extra)):
        tmp = path + ".tmp"
        with open(tmp, "w") as f:
            json.dump(obj, f, indent=2)
        os.replace(tmp, path)


if __name__ == "__main__":
    sys.exit(main())
