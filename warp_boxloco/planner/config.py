"""Planner settings: human locomotion limits, body and carry geometry, grid resolution."""

from __future__ import annotations

import dataclasses
import math


@dataclasses.dataclass(frozen=True)
class PlannerConfig:
    """Settings of the kinodynamic A* planner, the spline smoother and the task sequencer."""

    resolution: float = 0.05
    """Grid cell size [m]."""
    step_length: float = 0.2
    """Length of the shortest straight motion primitive [m]."""
    body_radius: float = 0.2
    """Radius of the character's ground footprint [m]: every collider is inflated by it."""
    carry_offset: float = 0.3
    """Horizontal distance of a carried box's centre in front of the root [m]."""
    chest_depth: float = 0.12
    """Torso half depth [m]: a carried object's centre is at least this plus its own half depth in front."""
    carry_bottom: float = 0.75
    """Height of a carried stack's bottom face [m]: colliders taller than this are inflated by the box too."""
    standoff: float = 0.5
    """Root-to-object-centre distance of the pick/put stance [m], grown for big objects."""
    max_speed: float = 1.4
    """Walking speed limit [m/s] (human walking: 1.2-1.6)."""
    carry_speed: float = 1.0
    """Speed limit while carrying [m/s]."""
    max_accel: float = 1.0
    """Tangential acceleration limit [m/s^2]."""
    max_turn_rate: float = math.radians(120.0)
    """Heading rate limit [rad/s]."""
    turn_penalty: float = 0.05
    """Extra A* cost per radian of heading change [s/rad], to prefer straighter paths."""
    knot_spacing: float = 0.5
    """Spacing of cubic-spline knots along the lattice path [m]."""
    waypoint_dt: float = 0.5
    """Time between waypoints [s] (N = 15 frames at 30 fps in the paper)."""
    heuristic: str = "geodesic"
    """"geodesic" (2-D obstacle-aware distance, fast) or "euclidean" (admissible: provably optimal)."""
    heuristic_weight: float = 1.2
    """Weighted A*: the heuristic is multiplied by this; path costs stay within about this factor of the lattice
    optimum (measured <= 1.06 at 1.2 in the benchmark). 1.0 with heuristic="euclidean" is exactly optimal."""
    max_expansions: int = 2_000_000
    """A* gives up after this many expansions."""
    max_carry: int = 3
    """Most objects carried at once (a stack picked up together)."""
    max_carry_mass: float = 12.0
    """Most total mass carried at once [kg]."""
    max_carry_height: float = 1.0
    """Most total height of a carried stack [m]."""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, float) and f.name != "turn_penalty" and not v > 0:
                raise ValueError(f"PlannerConfig.{f.name} must be positive, got {v}")
        if self.heuristic not in ("geodesic", "euclidean"):
            raise ValueError(f"PlannerConfig.heuristic must be 'geodesic' or 'euclidean', got {self.heuristic!r}")
