"""One locomotion primitive: from the current root pose to a stance facing a target, as timed waypoints."""

from __future__ import annotations

import dataclasses

import numpy as np

from warp_boxloco.planner.astar import Goal, make_primitives, search
from warp_boxloco.planner.config import PlannerConfig
from warp_boxloco.planner.grid import Footprint, Grid, Inflation, PlanningError, build_grid
from warp_boxloco.planner.smooth import Trajectory, smooth

_RING_ANGLES = 16  # stance candidates per ring around a target
_RING_STEPS = (0.0, 0.05, 0.1, 0.15, 0.2, 0.3)  # [m] added to the stand-off until some stance is free


@dataclasses.dataclass
class Motion:
    """A planned walk or carry."""

    trajectory: Trajectory
    stance: np.ndarray
    """(3,) final x [m], y [m], heading [rad] (facing the target)."""
    cost: float
    """A* cost [s]."""
    expansions: int
    grid: Grid


def stance_goals(grid: Grid, target_xy: np.ndarray, standoff: float) -> list[Goal]:
    """Free stance poses facing `target_xy` on the smallest ring (>= standoff) that has any.

    A stance must be free in the grid and reach the target in a straight line: the segment from the
    stance to the target may cross only colliders whose top is at ground level in `grid.footprints`
    (the target's own stack and platform, which the caller lowers), never a wall between the two.

    Args:
        grid: the inflated grid the stance must be free in.
        target_xy: (2,) where the object is (or will be put) [m].
        standoff: preferred root-to-target distance [m].

    Returns:
        Candidate goals (possibly empty).
    """
    angles = np.arange(_RING_ANGLES) * (2 * np.pi / _RING_ANGLES)
    blockers = [fp for fp in grid.footprints if fp.top > 0.0]
    s = np.linspace(0.0, 1.0, 41)[:, None]  # (41, 1) samples along the reach
    for extra in _RING_STEPS:
        d = standoff + extra
        goals = []
        for a in angles:
            xy = target_xy - d * np.array([np.cos(a), np.sin(a)])
            if not grid.is_free(xy):
                continue
            reach = xy + s * (target_xy - xy)  # (41, 2)
            if any(np.min(fp.distance(reach)) <= 0.0 for fp in blockers):
                continue
            goals.append(Goal(xy, float(a)))
        if goals:
            return goals
    return []


def plan_motion(
    bounds: np.ndarray,
    footprints: list[Footprint],
    inflation: Inflation,
    start: np.ndarray,
    target_xy: np.ndarray,
    cfg: PlannerConfig,
    speed: float,
    what: str,
    goals: list[Goal] | None = None,
) -> Motion:
    """Plan from `start` (x, y, heading) to a stance facing `target_xy`, smooth and time it.

    Args:
        bounds: walkable area [[xmin, ymin], [xmax, ymax]] [m].
        footprints: colliders (the target's own stack included, with its top lowered by the caller).
        inflation: body (and carried box) inflation.
        start: (3,) root x, y [m] and heading [rad].
        target_xy: (2,) the object's position [m].
        cfg: planner settings.
        speed: walking speed limit for this motion [m/s].
        what: e.g. "object 'box_1'", used in error messages.
        goals: explicit goal poses instead of the stance ring.

    Returns:
        The motion.

    Raises:
        PlanningError: naming `what` if there is no free stance or no path.
    """
    grid = build_grid(bounds, footprints, inflation, cfg.resolution)
    if goals is None:
        goals = stance_goals(grid, np.asarray(target_xy, np.float64), cfg.standoff)
    if not goals:
        raise PlanningError(f"{what} is unreachable: no free stance around {np.round(target_xy, 2).tolist()}")
    prims = make_primitives(cfg.resolution, cfg.step_length, speed, cfg.max_turn_rate, cfg.turn_penalty)
    path = search(
        grid,
        start[:2],
        float(start[2]),
        goals,
        prims,
        speed,
        cfg.max_turn_rate,
        cfg.turn_penalty,
        heuristic=cfg.heuristic,
        max_expansions=cfg.max_expansions,
        what=what,
        weight=cfg.heuristic_weight,
    )
    goal = goals[path.goal_index]
    points = path.points.copy()
    points[0] = start[:2]
    points[-1] = goal.xy
    traj = smooth(points, float(start[2]), goal.heading, footprints, inflation, cfg, v_max=speed)
    stance = np.array([goal.xy[0], goal.xy[1], traj.heading[-1]])
    return Motion(traj, stance, path.cost, path.expansions, grid)
