"""The in-training held-out evaluations of walk runs against their training time, one line per log.

    PYTHONPATH=. python tools/plot_heldout.py --out reports/walk_anneal_heldout.png \
        policies/walk_scratch/log.csv:"KL 0.02 throughout (from scratch)" \
        policies/walk_hold/log.csv+policies/walk_anneal/log_1521_2006.csv.gz:"KL annealed 0.02 -> 0.002 over 1020-2400"

Each argument is LOG[+LOG...][:LABEL]: the logs joined in order are one line (a run whose later rows are kept
apart, gzipped or not); a log of a branch may hold only its own rows (its clock continues the parent's).
Plots r_joint of the held-out clips (live weights; the weights' average dashed where the log has it) with the
falls marked, and the 0.94 line the issue asks for. Prints one JSON object: per log, its best r_joint without falls.
"""

from __future__ import annotations

import argparse
import csv
import gzip
import json


def read(path: str) -> list[dict[str, float]]:
    out = []
    with (gzip.open if path.endswith(".gz") else open)(path, "rt", newline="") as f:
        for r in csv.DictReader(f):
            if r.get("eval_score"):
                row = {"minutes": float(r["wall_s"]) / 60.0, "iteration": int(r["iteration"]),
                       "r_joint": float(r["eval_r_joint"]), "falls": float(r["eval_falls"])}
                if r.get("eval_ema_score"):
                    row |= {"ema_r_joint": float(r["eval_ema_r_joint"]), "ema_falls": float(r["eval_ema_falls"])}
                out.append(row)
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("logs", nargs="+", help="LOG[+LOG...][:LABEL]")
    p.add_argument("--out", required=True, help="PNG to write")
    a = p.parse_args()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 4.5))
    summary = {}
    for spec in a.logs:
        path, _, label = spec.partition(":")
        rows = [r for p in path.split("+") for r in read(p)]
        label = label or path
        t = [r["minutes"] for r in rows]
        line, = ax.plot(t, [r["r_joint"] for r in rows], marker=".", lw=1, label=label)
        fell = [r for r in rows if r["falls"] > 0]
        ax.scatter([r["minutes"] for r in fell], [r["r_joint"] for r in fell], marker="x", color=line.get_color())
        ema = [r for r in rows if "ema_r_joint" in r]
        if ema:
            ax.plot([r["minutes"] for r in ema], [r["ema_r_joint"] for r in ema], ls="--", lw=1,
                    color=line.get_color(), label=f"{label}: weights' average")
        up = [r for r in rows if r["falls"] == 0]
        best = max(up, key=lambda r: r["r_joint"]) if up else None
        summary[label] = best and {k: best[k] for k in ("iteration", "minutes", "r_joint")}
    ax.axhline(0.94, color="grey", lw=0.8, ls=":")
    ax.set_ylim(0.85, 0.96)
    ax.set_xlabel("training time [min]")
    ax.set_ylabel("held-out r_joint (x: a trajectory fell)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    fig.savefig(a.out, dpi=110)
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
