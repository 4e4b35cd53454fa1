"""Planner benchmark: a 10 x 10 m cluttered room at 5 cm, corner to corner; prints JSON on the last line.

    python -m warp_boxloco.planner.bench [--json] [--seeds 5] [--obstacles 30]

Times grid rasterization, A* (heuristic included), spline smoothing and their total per seed, and
compares each weighted-A* cost with the optimal (weight 1) lattice cost.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time

import numpy as np

from warp_boxloco.planner.astar import Goal, make_primitives, search
from warp_boxloco.planner.config import PlannerConfig
from warp_boxloco.planner.grid import Footprint, Inflation, build_grid
from warp_boxloco.planner.smooth import smooth


def cluttered_room(seed: int, n: int = 30, size: float = 10.0) -> list[Footprint]:
    """Random rectangles and discs (0.2-1.2 m) in a size x size room, keeping the two corners clear."""
    rng = np.random.default_rng(seed)
    half = 0.5 * size
    fps = []
    while len(fps) < n:
        c = rng.uniform(-half + 0.5, half - 0.5, 2)
        if min(np.linalg.norm(c - (-half + 0.6)), np.linalg.norm(c - (half - 0.6))) < 1.5:
            continue
        if rng.random() < 0.8:
            fps.append(
                Footprint(f"box_{len(fps)}", c, rng.uniform(0.1, 0.6, 2), float(rng.uniform(0, np.pi)), 0.0, 1.0)
            )
        else:
            fps.append(Footprint(f"disc_{len(fps)}", c, np.zeros(2), 0.0, float(rng.uniform(0.1, 0.4)), 1.0))
    return fps


def run_once(seed: int, n: int, cfg: PlannerConfig) -> dict:
    """Plan corner to corner in one random room; times in milliseconds."""
    fps = cluttered_room(seed, n)
    bounds = np.array([[-5.0, -5.0], [5.0, 5.0]])
    inflation = Inflation(cfg.body_radius, cfg.body_radius)
    start, goal = np.array([-4.4, -4.4, 0.0]), Goal(np.array([4.4, 4.4]), np.pi / 2)
    prims = make_primitives(cfg.resolution, cfg.step_length, cfg.max_speed, cfg.max_turn_rate, cfg.turn_penalty)
    t0 = time.perf_counter()
    grid = build_grid(bounds, fps, inflation, cfg.resolution)
    t1 = time.perf_counter()
    path = search(
        grid,
        start[:2],
        start[2],
        [goal],
        prims,
        cfg.max_speed,
        cfg.max_turn_rate,
        cfg.turn_penalty,
        heuristic=cfg.heuristic,
        weight=cfg.heuristic_weight,
    )
    t2 = time.perf_counter()
    pts = path.points.copy()
    pts[0], pts[-1] = start[:2], goal.xy
    traj = smooth(pts, start[2], goal.heading, fps, inflation, cfg)
    t3 = time.perf_counter()
    opt = search(
        grid,
        start[:2],
        start[2],
        [goal],
        prims,
        cfg.max_speed,
        cfg.max_turn_rate,
        cfg.turn_penalty,
        heuristic="euclidean",
        weight=1.0,
    )
    return {
        "seed": seed,
        "grid_ms": 1e3 * (t1 - t0),
        "search_ms": 1e3 * (t2 - t1),
        "smooth_ms": 1e3 * (t3 - t2),
        "total_ms": 1e3 * (t3 - t0),
        "expansions": path.expansions,
        "cost_s": path.cost,
        "optimal_cost_s": opt.cost,
        "duration_s": traj.duration,
        "length_m": traj.length,
        "max_speed": traj.max_speed,
        "max_turn_rate_deg": float(np.degrees(traj.max_turn_rate)),
        "max_curvature": traj.max_curvature,
        "min_clearance_m": traj.min_clearance,
        "free_fraction": float(grid.free.mean()),
    }


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print one JSON object on the last line."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print only the JSON line")
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--obstacles", type=int, default=30)
    ap.add_argument("--repeat", type=int, default=3, help="timed runs per seed (the fastest counts)")
    args = ap.parse_args(argv)
    cfg = PlannerConfig()
    make_primitives(cfg.resolution, cfg.step_length, cfg.max_speed, cfg.max_turn_rate, cfg.turn_penalty)  # warm
    runs = []
    for seed in range(args.seeds):
        reps = [run_once(seed, args.obstacles, cfg) for _ in range(args.repeat)]
        runs.append(min(reps, key=lambda r: r["total_ms"]))
        if not args.json:
            r = runs[-1]
            print(
                f"seed {seed}: total {r['total_ms']:.1f} ms (grid {r['grid_ms']:.1f}, A* {r['search_ms']:.1f}, "
                f"spline {r['smooth_ms']:.1f}), cost {r['cost_s']:.2f} s vs optimal {r['optimal_cost_s']:.2f} s"
            )
    tot = np.array([r["total_ms"] for r in runs])
    out = {
        "bench": "planner_astar_10x10m_5cm",
        "resolution_m": cfg.resolution,
        "room_m": 10.0,
        "obstacles": args.obstacles,
        "heuristic": cfg.heuristic,
        "heuristic_weight": cfg.heuristic_weight,
        "median_total_ms": float(np.median(tot)),
        "max_total_ms": float(tot.max()),
        "budget_ms": 100.0,
        "within_budget": bool(np.median(tot) <= 100.0),
        "max_cost_ratio": float(max(r["cost_s"] / r["optimal_cost_s"] for r in runs)),
        "max_speed": float(max(r["max_speed"] for r in runs)),
        "max_turn_rate_deg": float(max(r["max_turn_rate_deg"] for r in runs)),
        "min_clearance_m": float(min(r["min_clearance_m"] for r in runs)),
        "max_curvature": float(max(r["max_curvature"] for r in runs)),
        "p90_total_ms": float(np.percentile(tot, 90)),
        "cpu": platform.processor() or platform.machine(),
        "runs": runs,
    }
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
