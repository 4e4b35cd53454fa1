"""Branch a walk run into a new KL schedule: ``python -m training.branch CHECKPOINT --out DIR --hold``.

A resume must keep every field that defines the schedule (`training.config.BUDGET_FIELDS`), so a run cannot
change its recipe half way. A branch may, where the new recipe gives every iteration already trained the same
KL target as the old one: the branch is then the state a from-scratch run of the new recipe would have reached,
and its further iterations are that run's. Only the adaptive schedule's KL target fields may change
(`PPOConfig.desired_kl`, `desired_kl_final`, `kl_anneal_start`, `kl_anneal_end`); the target of each past
iteration must be the same float32 (what the captured update reads) and the same float64 to 1e-12 (what the
host's learning-rate rule compares).

``--hold`` keeps the target at its value of the checkpoint's iteration from there on (the anneal ends there).
Writes DIR/checkpoint.pt with the new config (and a ``branches`` list saying from where and what changed),
copies the files a resume reads beside it (policy_ema.pt, policy_best.pt, worlds.pt, log.csv; the config inside
a policy file is rewritten too) and DIR/config.json. Resume it with ``python -m training.run --resume
DIR/checkpoint.pt --out DIR``.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import pathlib
import shutil
import sys
from typing import Any

import numpy as np

from training import checkpoint as ckpt
from training.config import PPOConfig
from training.runner import config_from_dict

__all__ = ["SCHEDULE_FIELDS", "branch", "check_same_past", "main"]

SCHEDULE_FIELDS = ("desired_kl", "desired_kl_final", "kl_anneal_start", "kl_anneal_end")
"""The PPOConfig fields a branch may change."""

_BESIDE = ("policy_ema.pt", "policy_best.pt", "worlds.pt", "log.csv")


def check_same_past(old: PPOConfig, new: PPOConfig, iteration: int) -> None:
    """Raise ValueError naming the first of iterations 1..`iteration` whose KL target the new schedule changes."""
    for i in range(1, iteration + 1):
        a, b = old.desired_kl_at(i), new.desired_kl_at(i)
        if np.float32(a) != np.float32(b) or not math.isclose(a, b, rel_tol=1e-12, abs_tol=0.0):
            raise ValueError(
                f"the new KL schedule changes iteration {i}'s target ({a!r} -> {b!r}), which the checkpoint has "
                f"already trained (to {iteration}): not a branch of this run"
            )


def hold_changes(ppo: PPOConfig, iteration: int) -> dict[str, Any]:
    """The changes of ``--hold``: the same geometric curve up to `iteration`, ending there at its value there.

    Raises:
        ValueError: the target is not annealing at `iteration`.
    """
    if ppo.desired_kl_final is None or not ppo.kl_anneal_start < iteration < ppo.kl_anneal_end:
        raise ValueError(f"its KL target is not annealing at iteration {iteration}: nothing to hold")
    return {"desired_kl_final": ppo.desired_kl_at(iteration), "kl_anneal_end": iteration}


def branch(
    source: str | pathlib.Path, out: str | pathlib.Path, changes: dict[str, Any], hold: bool = False
) -> dict[str, Any]:
    """Write the branch of checkpoint `source` with PPOConfig `changes` (`hold`: `hold_changes` at its
    iteration) into folder `out`; returns its config.

    Raises:
        CheckpointError: unreadable checkpoint.
        ValueError: a field outside SCHEDULE_FIELDS, an invalid schedule, a changed past, nothing to hold,
            `out` = the source's folder.
    """
    source, out = pathlib.Path(source), pathlib.Path(out)
    bad = sorted(set(changes) - set(SCHEDULE_FIELDS))
    if bad:
        raise ValueError(f"a branch may change only {', '.join(SCHEDULE_FIELDS)}; not {', '.join(bad)}")
    if out.resolve() == source.parent.resolve():
        raise ValueError(f"{out}: the branch needs a folder of its own (it holds {source.name})")
    state = ckpt.load(source, task="walk")
    n = int(state["iteration"])
    old = config_from_dict(state["config"]).ppo
    try:
        if hold:
            changes = hold_changes(old, n)
        new = dataclasses.replace(old, **changes)  # __post_init__ checks the schedule
        check_same_past(old, new, n)
    except ValueError as exc:
        raise ValueError(f"{source}: {exc}") from None
    diff = {k: [getattr(old, k), getattr(new, k)] for k in SCHEDULE_FIELDS if getattr(old, k) != getattr(new, k)}
    config = {**state["config"], "ppo": {**state["config"]["ppo"], **{k: v[1] for k, v in diff.items()}}}
    out.mkdir(parents=True, exist_ok=True)
    for name in _BESIDE:
        side = source.with_name(name)
        if not side.is_file():
            continue
        if name.endswith(".pt") and name != "worlds.pt":
            policy = ckpt.load(side, task="walk")
            ckpt.save_atomic({k: v for k, v in policy.items() if k != "format"} | {"config": config}, out / name)
        else:
            shutil.copyfile(side, out / name)
    record = {"iteration": n, "source": str(source), "changes": diff}
    body = {k: v for k, v in state.items() if k != "format"}
    body |= {"config": config, "branches": [*state.get("branches", []), record]}
    ckpt.save_atomic(body, out / "checkpoint.pt")  # last: a folder with checkpoint.pt is a whole branch
    ckpt.write_json_atomic(config, out / "config.json")
    return config


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the process exit code."""
    p = argparse.ArgumentParser(prog="python -m training.branch", description=__doc__.split("\n\n")[0])
    p.add_argument("checkpoint", help="checkpoint.pt of the run to branch")
    p.add_argument("--out", required=True, help="folder of the branch")
    p.add_argument("--hold", action="store_true", help="keep the KL target at its value of the checkpoint's "
                   "iteration from there on")
    for name in SCHEDULE_FIELDS:
        p.add_argument(f"--ppo.{name.replace('_', '-')}", dest=name, type=float if "kl_anneal" not in name else int)
    a = p.parse_args(argv)
    changes = {k: getattr(a, k) for k in SCHEDULE_FIELDS if getattr(a, k) is not None}
    try:
        if a.hold and changes:
            raise ValueError("--hold sets the schedule itself: name no --ppo flag beside it")
        if not (a.hold or changes):
            raise ValueError("nothing to change: give --hold or a --ppo flag")
        config = branch(a.checkpoint, a.out, changes, hold=a.hold)
    except ValueError as exc:  # CheckpointError is one
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"branch: {a.out}/checkpoint.pt, ppo " + ", ".join(f"{k}={config['ppo'][k]}" for k in SCHEDULE_FIELDS))
    return 0


if __name__ == "__main__":
    sys.exit(main())
