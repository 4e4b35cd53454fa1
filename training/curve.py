"""Learning curve of a walk run: ``python -m training.curve runs/walk/log.csv [--out curve.png] [--json]``.

Reads the CSV log written by `training.run` (one row per PPO iteration) and

* prints the means of the first and the last ``--window`` iterations (default 20) of the episode
  return, the per-step reward and its tracking / smoothness parts, the episode length and r_joint
  (the numbers quoted in README and docs/walk_cpu_tuning.md), as one JSON object;
* with ``--out``, plots episode return, per-step reward, episode length and the critic's health (value loss on a
  log scale, and its explained variance where the log has it) against the iteration, each with a centred moving
  average (matplotlib, Agg backend). A critic that drifts off shows there before the policy degrades.

The tracking part of the reward is ``reward - w_smooth * r_smooth`` (w_smooth from the run's
config.json beside the log, 1 by default): the per-step reward is linear in its terms, so their
per-iteration means split the same way.
"""

from __future__ import annotations

import argparse
import csv
import json
import pathlib
import sys

import numpy as np

KEYS = ("ep_return", "ep_return_uniform", "reward", "r_track", "r_smooth", "ep_len", "r_joint", "loss/value",
        "value/explained_variance")


def read_log(path: str | pathlib.Path) -> dict[str, np.ndarray]:
    """Columns of a training log as float arrays (r_track added where r_smooth was logged)."""
    path = pathlib.Path(path)
    try:
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
    except OSError as e:
        raise ValueError(f"{path}: cannot read the training log ({e.strerror or e})") from None
    if not rows:
        raise ValueError(f"{path}: no iterations logged")
    missing = [k for k in ("iteration", "env_steps", "wall_s") if k not in rows[0]]
    if missing:
        raise ValueError(f"{path}: not a training.run log (no column {', '.join(missing)})")
    cols = {k: np.full(len(rows), np.nan) for k in rows[0]}
    for i, r in enumerate(rows):
        for k, col in cols.items():
            if r.get(k) not in (None, ""):
                try:
                    col[i] = float(r[k])
                except ValueError:
                    raise ValueError(f"{path}: row {i + 2}, column {k}: {r[k]!r} is not a number") from None
    w_smooth = 1.0
    cfg = path.with_name("config.json")
    if cfg.is_file():
        w_smooth = float(json.loads(cfg.read_text()).get("env", {}).get("w_smooth", 1.0))
    if "r_smooth" in cols:
        cols["r_track"] = cols["reward"] - w_smooth * cols["r_smooth"]
    return cols


def summary(cols: dict[str, np.ndarray], window: int = 20) -> dict[str, object]:
    """First / last `window`-iteration means of the quoted quantities, iterations, samples and wall time."""
    out: dict[str, object] = {
        "iterations": int(cols["iteration"][-1]),
        "env_steps": int(cols["env_steps"][-1]),
        "wall_s": round(float(cols["wall_s"][-1]), 1),
        "window": window,
    }
    for k in KEYS:
        if k in cols:
            head, tail = cols[k][:window], cols[k][-window:]
            if np.isnan(head).all() or np.isnan(tail).all():
                continue  # a column that older versions of the log did not fill
            out[k] = [round(float(np.nanmean(head)), 3), round(float(np.nanmean(tail)), 3)]
    return out


def moving_average(x: np.ndarray, width: int) -> np.ndarray:
    """Centred moving average of width `width` (shrinking at the ends), same length as x."""
    width = max(1, min(width, len(x)))
    c = np.cumsum(np.concatenate([[0.0], x]))
    half = width // 2
    idx = np.arange(len(x))
    lo, hi = np.clip(idx - half, 0, len(x)), np.clip(idx - half + width, 0, len(x))
    return (c[hi] - c[lo]) / (hi - lo)


def _plot_series(ax, it: np.ndarray, y: np.ndarray, color: str, key: str, width: int) -> None:
    """Raw values faintly, their moving average over the logged iterations boldly (unlogged rows left out)."""
    ok = ~np.isnan(y)
    ax.plot(it[ok], y[ok], color=color, alpha=0.25, lw=0.8)
    ax.plot(it[ok], moving_average(y[ok], width), color=color, lw=2.0, label=f"{key} ({width}-it. mean)")


def plot(cols: dict[str, np.ndarray], out: str | pathlib.Path, width: int = 20, title: str | None = None) -> None:
    """Episode return, per-step reward (with its tracking and smoothness parts), episode length and, where logged,
    the critic's value loss and explained variance."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    it = cols["iteration"]
    panels = [
        ("episode return", [("ep_return", "C0")]),
        ("per-step reward", [("reward", "C1"), ("r_track", "C2"), ("r_smooth", "C3")]),
        ("episode length [s]", [("ep_len", "C4")]),
    ]
    critic = "loss/value" in cols and not np.isnan(cols["loss/value"]).all()
    if critic:
        panels.append(("value loss (log)", [("loss/value", "C5")]))
    fig, axes = plt.subplots(len(panels), 1, figsize=(7, 2.7 * len(panels)), sharex=True)
    for ax, (label, series) in zip(axes, panels, strict=True):
        shown = [key for key, _ in series if key in cols]
        for key, color in series:
            if key in shown:
                _plot_series(ax, it, cols[key], color, key, width)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        if shown:
            ax.legend(loc="upper left", fontsize=8)
    if critic:
        axes[-1].set_yscale("log")
        ev = cols.get("value/explained_variance")
        if ev is not None and not np.isnan(ev).all():
            twin = axes[-1].twinx()
            _plot_series(twin, it, ev, "C6", "value/explained_variance", width)
            twin.set_ylabel("explained variance")
            twin.legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("PPO iteration")
    s = summary(cols, width)
    fig.suptitle(
        title
        or f"walk PPO: {s['iterations']} iterations, {s['env_steps'] / 1e6:.2f} M samples, {s['wall_s'] / 60:.1f} min",
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """Entry point; prints the summary JSON, writes the plot with --out."""
    p = argparse.ArgumentParser(prog="python -m training.curve", description=__doc__.splitlines()[0])
    p.add_argument("log", help="log.csv of a walk run")
    p.add_argument("--out", help="PNG to write")
    p.add_argument("--window", type=int, default=20, help="iterations of the first/last means and the moving average")
    p.add_argument("--title")
    a = p.parse_args(argv)
    try:
        cols = read_log(a.log)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if a.out:
        plot(cols, a.out, a.window, a.title)
    print(json.dumps(summary(cols, a.window)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
