"""Train a policy: ``python -m training.run [--task walk|diffusion] [options]``.

With no flags it runs the README's CPU job: a walk-only tracking policy (MoE-PPO) on a small batch
of worlds for a few minutes, logging to runs/walk/log.csv and writing runs/walk/checkpoint.pt,
policy.pt and a USD animation of a rollout. ``--resume runs/walk/checkpoint.pt`` continues the same
schedule; ``--init runs/walk/checkpoint.pt`` starts a new one (say, more worlds) from its weights.
``--task diffusion`` hands the remaining arguments to the motion-diffusion trainer
(`training.diffusion.train`; its ``--nproc N`` is data-parallel too, without importing warp).
The last line printed is one JSON object summarising the run.
"""

from __future__ import annotations

import json
import sys

TASKS = ("walk", "diffusion")


def split_task(argv: list[str]) -> tuple[str, list[str]]:
    """Pull ``--task NAME`` / ``--task=NAME`` out of argv (default walk)."""
    rest, task = [], "walk"
    i = 0
    while i < len(argv):
        a = argv[i]
        if a == "--task":
            if i + 1 >= len(argv):
                raise SystemExit("error: --task needs a value (" + ", ".join(TASKS) + ")")
            task = argv[i + 1]
            i += 2
            continue
        if a.startswith("--task="):
            task = a.split("=", 1)[1]
        else:
            rest.append(a)
        i += 1
    return task, rest


def parse_walk(argv: list[str]) -> tuple[object, dict | None]:
    """Parse the walk task's flags; for --resume, merge with (and check against) the checkpoint's config."""
    import dataclasses

    from training import checkpoint as ckpt
    from training.config import BUDGET_FIELDS, RunConfig, apply_cpu_profile, parse_cli
    from training.runner import config_from_dict

    cfg = parse_cli(
        RunConfig,
        argv,
        "python -m training.run --task walk",
        "Train the walk-only MoE tracking policy with PPO on the Warp simulator.",
    )
    if cfg.init is not None:
        from training.config import warm_start_config

        state = ckpt.load(cfg.init, task="walk")
        return warm_start_config(cfg, state["config"], argv), state
    if cfg.resume is None:
        return apply_cpu_profile(cfg, argv), None
    from training.runner import Trainer

    state = Trainer.attach_worlds(ckpt.load(cfg.resume, task="walk"), cfg.resume)
    merged = ckpt.check_config(
        cfg.resume, state["config"], dataclasses.asdict(cfg), dataclasses.asdict(RunConfig()), BUDGET_FIELDS
    )
    return config_from_dict(merged), state


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the process exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    task, rest = split_task(argv)
    if task == "diffusion":
        from training.diffusion.train import main as diffusion_main

        return int(diffusion_main(rest) or 0)
    if task != "walk":
        print(f"error: unknown task {task!r}; choose from {', '.join(TASKS)}", file=sys.stderr)
        return 2
    try:
        cfg, state = parse_walk(rest)
        import dataclasses

        cfg = dataclasses.replace(cfg, nproc=cfg.resolved_nproc())
        if cfg.nproc > 1:
            from training.runner import launch_distributed

            summary = launch_distributed(cfg, state)
        else:
            from training.runner import train

            summary = train(cfg, state)
    except ValueError as exc:  # our errors (config, checkpoint, device, corpus, MJCF) are ValueErrors
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:
        from training.distributed import RankError

        if not isinstance(exc, RankError):
            raise
        print(f"error: {exc}", file=sys.stderr)
        return 3
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
