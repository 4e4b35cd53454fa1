"""The command line of a tiny `training.run` walk job (seconds on CPU), shared by the training tests."""

from __future__ import annotations

_FLAGS = {
    "--nworld": "4",
    "--ppo.num-steps": "4",
    "--ppo.num-minibatches": "2",
    "--ppo.num-epochs": "2",
    "--corpus-minutes": "0.5",
    "--heldout-every": "0",
    "--net.num-experts": "2",
    "--net.expert-hidden": "16",
    "--net.gate-hidden": "16",
    "--nproc": "1",
}


def tiny_walk(overrides: dict[str, str | None] | None = None, *, usd: bool = False) -> list[str]:
    """Arguments of a tiny walk run: 4 worlds, 4-step rollouts, 2 experts of 16 units, half a minute of corpus.

    Args:
        overrides: flag -> value; a flag not in the defaults is added, None leaves a default flag out.
        usd: keep the USD rollout export (off: most tests do not need it and it costs seconds).
    """
    flags = {**_FLAGS, **(overrides or {})}
    args = [a for k, v in flags.items() if v is not None for a in (k, v)]
    return [*args, "--no-progress"] + ([] if usd else ["--no-usd"])
