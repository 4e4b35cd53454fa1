"""`python -m warp_boxloco plan SCENE.usda [--goals GOALS.usda] [--json]`: the primitive path and waypoints."""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import time

import numpy as np


def main(argv: list[str] | None = None) -> int:
    """Plan a USD scene and print the primitive path; with --json the last line is one JSON object.

    Returns:
        0 on success, 2 if the scene is invalid or a goal is unreachable (the message names the object).
    """
    from warp_boxloco.planner.config import PlannerConfig
    from warp_boxloco.planner.grid import PlanningError
    from warp_boxloco.planner.sequencer import plan_task
    from warp_boxloco.scene import SceneError

    ap = argparse.ArgumentParser(prog="python -m warp_boxloco plan", description=__doc__.splitlines()[0])
    ap.add_argument("scene", help="scene stage (.usda/.usd), e.g. from `python -m usd.scene new`")
    ap.add_argument("--goals", default=None, metavar="GOALS.usda",
                    help="stage of the goal arrangement: the same boxes (by name) where they should end up")
    ap.add_argument("--json", action="store_true", help="print one JSON object on the last line")
    ap.add_argument("--resolution", type=float, default=PlannerConfig.resolution, help="grid cell [m]")
    args = ap.parse_args(argv)
    # This is a command-line entry point: it may use the USD layer above the library (loaded lazily).
    read_scene = importlib.import_module("usd.scene").read_scene
    t0 = time.perf_counter()
    try:
        scene = read_scene(args.scene, goals=args.goals)
        steps = plan_task(scene, PlannerConfig(resolution=args.resolution))
    except (SceneError, PlanningError) as e:
        print(f"error: {args.scene}: {e}" if args.scene not in str(e) else f"error: {e}", file=sys.stderr)
        if args.json:
            print(json.dumps({"scene": args.scene, "error": str(e)}))
        return 2
    seconds = time.perf_counter() - t0
    if not args.json:
        for i, s in enumerate(steps):
            print(f"{i:3d} {s.type:5s} {'+'.join(s.objects):24s} {s.site:24s} {s.duration:6.1f} s")
            print("      " + " ".join(f"({x:.2f}, {y:.2f}, {np.degrees(h):.0f}deg)" for x, y, h in s.waypoints))
    out = {
        "scene": args.scene,
        "task": scene.task,
        "moves": sum(s.type == "pick" for s in steps),
        "duration_s": round(sum(s.duration for s in steps), 3),
        "planning_s": round(seconds, 3),
        "primitives": [s.to_json() for s in steps],
    }
    print(
        json.dumps(out)
        if args.json
        else f"{out['moves']} moves, {out['duration_s']} s of walking, planned in {seconds:.2f} s"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
