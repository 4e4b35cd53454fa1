"""High-level planning: kinodynamic A* over (x, y, heading), spline smoothing, and the task sequencer.

`plan_task(scene)` turns a scene's current and goal arrangements into a primitive path
(walk -> pick -> carry -> put -> ...) whose walks and carries carry waypoints every 0.5 s.
"""

from __future__ import annotations

from warp_boxloco.planner.astar import Goal, LatticePath, make_primitives, search
from warp_boxloco.planner.config import PlannerConfig
from warp_boxloco.planner.grid import Footprint, Grid, Inflation, PlanningError, build_grid, clearance
from warp_boxloco.planner.motion import Motion, plan_motion, stance_goals
from warp_boxloco.planner.sequencer import Move, Step, hanoi, plan_task, sequence_moves
from warp_boxloco.planner.smooth import Trajectory, smooth

__all__ = [
    "Footprint",
    "Goal",
    "Grid",
    "Inflation",
    "LatticePath",
    "Motion",
    "Move",
    "PlannerConfig",
    "PlanningError",
    "Step",
    "Trajectory",
    "build_grid",
    "clearance",
    "hanoi",
    "make_primitives",
    "plan_motion",
    "plan_task",
    "search",
    "sequence_moves",
    "smooth",
    "stance_goals",
]
