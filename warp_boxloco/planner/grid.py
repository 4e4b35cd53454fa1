"""Ground-plane collision geometry: footprints of colliders, exact clearance, and the inflated occupancy grid."""

from __future__ import annotations

import dataclasses

import numpy as np

from warp_boxloco.scene import Scene, SceneObject, StaticBox


class PlanningError(ValueError):
    """No plan exists (unreachable goal, start inside an obstacle, no free stance); the message says which."""


@dataclasses.dataclass
class Footprint:
    """A collider's shadow on the ground: a rotated rectangle (radius 0) or a disc (half = 0)."""

    name: str
    center: np.ndarray
    """(2,) [m]"""
    half: np.ndarray
    """(2,) half extents along the local axes [m]; zeros for a disc."""
    yaw: float = 0.0
    radius: float = 0.0
    """Disc radius [m] (or the corner rounding of a rectangle)."""
    top: float = np.inf
    """Height of the collider's top [m]: decides whether a carried box clears it."""

    def distance(self, xy: np.ndarray) -> np.ndarray:
        """Euclidean distance [m] from points (..., 2) to the footprint (0 inside)."""
        d = np.asarray(xy, dtype=np.float64) - self.center  # (..., 2)
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        local = np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], axis=-1)
        out = np.maximum(np.abs(local) - self.half, 0.0)  # (..., 2)
        return np.maximum(np.hypot(out[..., 0], out[..., 1]) - self.radius, 0.0)

    def bbox(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned bounds (lo, hi) of the footprint, each (2,)."""
        c, s = abs(np.cos(self.yaw)), abs(np.sin(self.yaw))
        ext = np.array([c * self.half[0] + s * self.half[1], s * self.half[0] + c * self.half[1]]) + self.radius
        return self.center - ext, self.center + ext


def box_footprint(box: StaticBox) -> Footprint:
    """Footprint of a static box collider."""
    return Footprint(box.name, box.center[:2].copy(), 0.5 * box.size[:2], box.yaw, 0.0, box.top)


def object_footprint(obj: SceneObject, position: np.ndarray | None = None, quat: np.ndarray | None = None) -> Footprint:
    """Footprint of a movable object at its current pose (or at `position`/`quat`)."""
    pos = obj.position if position is None else position
    q = obj.quat if quat is None else quat
    top = float(pos[2] + 0.5 * obj.height)
    if obj.shape == "cylinder":
        return Footprint(obj.name, pos[:2].copy(), np.zeros(2), 0.0, 0.5 * float(obj.size[0]), top)
    yaw = float(np.arctan2(2.0 * (q[0] * q[3] + q[1] * q[2]), 1.0 - 2.0 * (q[2] ** 2 + q[3] ** 2)))
    return Footprint(obj.name, pos[:2].copy(), 0.5 * obj.size[:2], yaw, 0.0, top)


@dataclasses.dataclass
class Inflation:
    """How far the root must stay from colliders: `low` from all, `high` from those taller than `height`."""

    low: float
    high: float
    height: float = np.inf

    def radius(self, fp: Footprint) -> float:
        """Required root distance [m] from footprint `fp`."""
        return self.high if fp.top > self.height else self.low


def carry_distance(cfg, obj: SceneObject) -> float:
    """How far in front of the root [m] a carried object's centre is held (big objects further out)."""
    return max(cfg.carry_offset, cfg.chest_depth + 0.5 * float(obj.size[0]))


def carry_inflation(cfg, carried: list[SceneObject]) -> Inflation:
    """Inflation while carrying `carried` (empty: just the body radius).

    The carried stack sweeps a disc of radius (holding distance + footprint radius) around the root, at
    heights above `cfg.carry_bottom`; colliders lower than that only meet the legs.
    """
    if not carried:
        return Inflation(cfg.body_radius, cfg.body_radius)
    from warp_boxloco.scene import footprint_radius

    reach = max(carry_distance(cfg, o) + footprint_radius(o) for o in carried)
    return Inflation(cfg.body_radius, max(cfg.body_radius, reach), cfg.carry_bottom)


def clearance(xy: np.ndarray, footprints: list[Footprint], inflation: Inflation) -> np.ndarray:
    """Exact slack [m] of root positions (..., 2): min over colliders of distance minus required radius."""
    xy = np.asarray(xy, dtype=np.float64)
    out = np.full(xy.shape[:-1], np.inf)
    for fp in footprints:
        out = np.minimum(out, fp.distance(xy) - inflation.radius(fp))
    return out


@dataclasses.dataclass
class Grid:
    """Inflated occupancy grid; cell (iy, ix) has its centre at origin + (ix + 0.5, iy + 0.5) * resolution."""

    origin: np.ndarray
    """(2,) lower-left corner [m]."""
    resolution: float
    free: np.ndarray
    """(ny, nx) bool: the root may be anywhere within guard distance of this cell's centre."""
    guard: float
    """Extra inflation [m] that makes cell-centre tests safe for every point of a primitive."""
    footprints: list[Footprint]
    inflation: Inflation

    @property
    def shape(self) -> tuple[int, int]:
        """(ny, nx) of the grid."""
        return self.free.shape

    def cell(self, xy: np.ndarray) -> tuple[int, int]:
        """(ix, iy) of the cell containing point xy."""
        ij = np.floor((np.asarray(xy, np.float64) - self.origin) / self.resolution).astype(int)
        return int(ij[0]), int(ij[1])

    def center(self, ix: int | np.ndarray, iy: int | np.ndarray) -> np.ndarray:
        """Centre(s) of cell(s) [m], (..., 2)."""
        return self.origin + (np.stack([ix, iy], axis=-1) + 0.5) * self.resolution

    def is_free(self, xy: np.ndarray) -> bool:
        """True if point xy lies in a free cell."""
        ix, iy = self.cell(xy)
        ny, nx = self.free.shape
        return 0 <= ix < nx and 0 <= iy < ny and bool(self.free[iy, ix])


def build_grid(bounds: np.ndarray, footprints: list[Footprint], inflation: Inflation, resolution: float) -> Grid:
    """Rasterize inflated footprints into a free-space grid over `bounds` [[xmin, ymin], [xmax, ymax]].

    A cell is free if the exact clearance at its centre exceeds the guard 1.5 * resolution. Motion
    primitives are checked at the cells of samples spaced at most half a cell apart, so any point of a
    primitive is within 0.25 + 0.71 < 1.5 cells of a checked centre: a path through free cells keeps at
    least the inflation radius from every collider (clearance is 1-Lipschitz).

    Args:
        bounds: walkable area [m], (2, 2); the root stays inside it by the body radius.
        footprints: colliders.
        inflation: required distances.
        resolution: cell size [m].

    Returns:
        The grid.
    """
    bounds = np.asarray(bounds, dtype=np.float64)
    nx, ny = (int(np.ceil(v)) for v in (bounds[1] - bounds[0]) / resolution)
    guard = 1.5 * resolution
    xs = bounds[0, 0] + (np.arange(nx) + 0.5) * resolution  # (nx,)
    ys = bounds[0, 1] + (np.arange(ny) + 0.5) * resolution  # (ny,)
    # Keep the root inside the bounds by the body radius: the bounds are walls.
    wall = inflation.low + guard
    free = (xs[None, :] >= bounds[0, 0] + wall) & (xs[None, :] <= bounds[1, 0] - wall)
    free = free & (ys[:, None] >= bounds[0, 1] + wall) & (ys[:, None] <= bounds[1, 1] - wall)  # (ny, nx)
    for fp in footprints:
        reach = inflation.radius(fp) + guard
        lo, hi = fp.bbox()
        i0, j0 = np.floor((lo - reach - bounds[0]) / resolution).astype(int)
        i1, j1 = np.ceil((hi + reach - bounds[0]) / resolution).astype(int)
        i0, j0, i1, j1 = max(i0, 0), max(j0, 0), min(i1, nx), min(j1, ny)
        if i0 >= i1 or j0 >= j1:
            continue
        pts = np.stack(np.meshgrid(xs[i0:i1], ys[j0:j1]), axis=-1)  # (h, w, 2)
        free[j0:j1, i0:i1] &= fp.distance(pts) > reach
    return Grid(bounds[0].copy(), resolution, free, guard, list(footprints), inflation)


def scene_footprints(scene: Scene, exclude: set[str] = frozenset(), low: set[str] = frozenset()) -> list[Footprint]:
    """Footprints of a scene's platforms, obstacles and objects.

    Args:
        scene: the scene (objects at their current poses).
        exclude: names left out (objects being carried).
        low: names whose top is treated as ground level, i.e. only the body inflation applies to them
            (the stack being picked from or put onto: the carried box reaches over it by design).
    """
    fps = [box_footprint(b) for b in [*scene.platforms, *scene.obstacles] if b.name not in exclude]
    fps += [object_footprint(o) for o in scene.objects if o.name not in exclude]
    for fp in fps:
        if fp.name in low:
            fp.top = 0.0
    return fps
