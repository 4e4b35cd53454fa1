"""Kinodynamic A* on a state lattice over (x, y, heading) with time-optimal costs.

States are grid cells times 16 headings. The headings are the directions of the lattice vectors
(1,0), (2,1), (1,1), (1,2), ... so that straight moves end exactly on cells. Motion primitives from each
heading: a short and a long straight step, walking turns to the neighbouring headings (one lattice step
along the old heading, one along the new), and turns on the spot. The cost of a primitive is its
duration under the speed and turn-rate limits, max(length / v, |turn| / w), plus a small turn penalty.
The heuristic is the larger of two lower bounds: distance / v (Euclidean, or the obstacle-aware 8-connected
geodesic scaled by 1/1.0824) and the remaining heading change to the nearest goal heading / w.
"""

from __future__ import annotations

import dataclasses
import functools
import heapq
import math

import numpy as np

from warp_boxloco.planner.grid import Grid, PlanningError

DIRS = np.array(
    [
        (1, 0),
        (2, 1),
        (1, 1),
        (1, 2),
        (0, 1),
        (-1, 2),
        (-1, 1),
        (-2, 1),
        (-1, 0),
        (-2, -1),
        (-1, -1),
        (-1, -2),
        (0, -1),
        (1, -2),
        (1, -1),
        (2, -1),
    ]
)
"""(16, 2) lattice direction of each heading index, counter-clockwise from +x."""
NH = len(DIRS)
HEADINGS = np.arctan2(DIRS[:, 1], DIRS[:, 0])
"""(16,) heading angle [rad] of each heading index."""
_SQRT2_OCTILE = 1.0 / (math.cos(math.pi / 8) + (math.sqrt(2) - 1) * math.sin(math.pi / 8))  # 1 / 1.0824


def wrap(a: np.ndarray | float) -> np.ndarray | float:
    """Angle(s) wrapped to [-pi, pi)."""
    return (
        (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi
        if isinstance(a, np.ndarray)
        else (a + math.pi) % (2 * math.pi) - math.pi
    )


def nearest_heading(theta: float) -> int:
    """Index of the lattice heading closest to angle theta [rad]."""
    return int(np.argmin(np.abs(wrap(HEADINGS - theta))))


@dataclasses.dataclass
class Primitive:
    """One lattice move from heading `h0`."""

    h0: int
    h1: int
    corners: np.ndarray
    """(k, 2) int cell offsets of the polyline's points after the start (last = end offset)."""
    cells: np.ndarray
    """(m, 2) int cell offsets to check for collision (samples at most half a cell apart)."""
    length: float
    """[m]"""
    turn: float
    """Signed heading change [rad]."""
    cost: float
    """[s]"""


def _cells_along(points: np.ndarray, res: float) -> np.ndarray:
    """Cell offsets (m, 2) of samples spaced <= half a cell along a polyline of cell offsets (k, 2)."""
    out = []
    for a, b in zip(points[:-1], points[1:], strict=False):
        n = max(1, int(np.ceil(2.0 * np.linalg.norm(b - a))))
        t = np.linspace(0.0, 1.0, n + 1)[:, None]
        out.append(np.rint(a + t * (b - a)).astype(int))
    cells = np.unique(np.concatenate(out), axis=0)
    return cells[np.any(cells != 0, axis=1)] if len(cells) > 1 else cells


@functools.lru_cache(maxsize=16)
def make_primitives(
    res: float, step_length: float, speed: float, turn_rate: float, turn_penalty: float
) -> list[list[Primitive]]:
    """Motion primitives per start heading (a list of NH lists).

    Args:
        res: cell size [m].
        step_length: target length of the short straight step [m].
        speed: walking speed [m/s] that the costs assume.
        turn_rate: heading rate limit [rad/s].
        turn_penalty: extra cost per radian turned [s/rad].
    """
    prims: list[list[Primitive]] = []
    steps = [max(1, int(round(step_length / (res * np.linalg.norm(d))))) for d in DIRS]

    def make(h0: int, h1: int, pts: list[np.ndarray]) -> Primitive:
        poly = np.array([np.zeros(2, int), *pts])
        length = float(np.sum(np.linalg.norm(np.diff(poly, axis=0), axis=1)) * res)
        turn = float(wrap(HEADINGS[h1] - HEADINGS[h0]))
        cost = max(length / speed, abs(turn) / turn_rate) + turn_penalty * abs(turn)
        cells = _cells_along(poly, res) if length > 0 else np.zeros((0, 2), int)
        return Primitive(h0, h1, poly[1:], cells, length, turn, cost)

    for h in range(NH):
        row = []
        a = steps[h] * DIRS[h]
        row.append(make(h, h, [DIRS[h]]))  # one lattice vector: makes every cell reachable
        row.append(make(h, h, [a]))
        row.append(make(h, h, [4 * a]))
        for dh in (-2, -1, 1, 2):
            h1 = (h + dh) % NH
            row.append(make(h, h1, [a, a + steps[h1] * DIRS[h1]]))
        for dh in (-1, 1):
            row.append(make(h, (h + dh) % NH, []))
        # Drop duplicates (at coarse resolution the unit and short steps coincide).
        seen, unique = set(), []
        for p in row:
            key = (p.h1, tuple(p.corners[-1]) if len(p.corners) else (0, 0))
            if key not in seen:
                seen.add(key)
                unique.append(p)
        prims.append(unique)
    return prims


@dataclasses.dataclass
class Goal:
    """A goal pose: the root at `xy` [m] facing `heading` [rad]."""

    xy: np.ndarray
    heading: float


@dataclasses.dataclass
class LatticePath:
    """The result of a search: lattice states and the polyline through them."""

    states: list[tuple[int, int, int]]
    """(ix, iy, h) per state, start first."""
    points: np.ndarray
    """(n, 2) polyline [m] through the cell centres, primitive corners included."""
    cost: float
    """Total cost [s] including the final turn onto the goal heading."""
    goal_index: int
    expansions: int


def geodesic_heuristic(grid: Grid, goal_cells: list[tuple[int, int]]) -> np.ndarray:
    """8-connected obstacle-aware distance [m] to the nearest goal cell, (ny, nx); inf where unreachable."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import dijkstra

    ny, nx = grid.shape
    free = grid.free
    idx = np.arange(ny * nx).reshape(ny, nx)
    rows, cols, w = [], [], []
    for dy, dx, d in ((0, 1, 1.0), (1, 0, 1.0), (1, 1, math.sqrt(2)), (1, -1, math.sqrt(2))):
        x0, x1 = max(0, -dx), nx - max(0, dx)  # columns x whose neighbour x + dx exists
        m = free[: ny - dy, x0:x1] & free[dy:, x0 + dx : x1 + dx]
        rows.append(idx[: ny - dy, x0:x1][m])
        cols.append(idx[dy:, x0 + dx : x1 + dx][m])
        w.append(np.full(int(m.sum()), d * grid.resolution))
    g = sp.csr_matrix((np.concatenate(w), (np.concatenate(rows), np.concatenate(cols))), shape=(ny * nx, ny * nx))
    src = [iy * nx + ix for ix, iy in goal_cells]
    dist = dijkstra(g, directed=False, indices=src, min_only=True)
    return dist.reshape(ny, nx)


def search(
    grid: Grid,
    start_xy: np.ndarray,
    start_heading: float,
    goals: list[Goal],
    prims: list[list[Primitive]],
    speed: float,
    turn_rate: float,
    turn_penalty: float = 0.0,
    heuristic: str = "geodesic",
    max_expansions: int = 2_000_000,
    what: str = "goal",
    weight: float = 1.0,
) -> LatticePath:
    """A* from a start pose to the cheapest of several goal poses.

    The start and goals snap to their cells and nearest lattice headings; reaching a goal cell costs the
    remaining turn onto its exact heading. With heuristic="euclidean" the search is optimal on the lattice;
    "geodesic" uses the 8-connected obstacle-aware distance scaled by 1/1.0824 (tight, near-optimal).

    Args:
        grid: inflated occupancy grid.
        start_xy: start root position [m], (2,).
        start_heading: [rad]
        goals: candidate goal poses.
        prims: from `make_primitives` at the same resolution.
        speed: speed [m/s] used by the heuristic (the primitives' speed).
        turn_rate: [rad/s] for the final turn cost.
        turn_penalty: [s/rad] as in the primitives.
        heuristic: "geodesic" or "euclidean".
        max_expansions: give up after this many expansions.
        what: name of the goal for error messages (e.g. "object 'box_1'").
        weight: heuristic inflation (weighted A*): the cost is within `weight` times the optimum.

    Returns:
        The cheapest path found.

    Raises:
        PlanningError: if the start is blocked, no goal is free, or no goal is reachable.
    """
    ny, nx = grid.shape
    sx, sy = grid.cell(start_xy)
    if not grid.is_free(start_xy):
        raise PlanningError(
            f"start {np.round(start_xy, 3).tolist()} is inside an inflated obstacle (planning to {what})"
        )
    goal_cost: dict[int, list[tuple[float, int]]] = {}  # cell -> [(terminal cost, goal index)]
    goal_cells = []
    for gi, g in enumerate(goals):
        if not grid.is_free(g.xy):
            continue
        ix, iy = grid.cell(g.xy)
        goal_cells.append((ix, iy))
        goal_cost.setdefault(iy * nx + ix, []).append((gi, g.heading))
    if not goal_cells:
        raise PlanningError(f"{what} is unreachable: every stance pose is blocked")
    if heuristic == "geodesic":
        hgrid = geodesic_heuristic(grid, goal_cells) * _SQRT2_OCTILE
        if not np.isfinite(hgrid[sy, sx]):
            raise PlanningError(f"{what} is unreachable from {np.round(start_xy, 2).tolist()}: no free path")
    elif heuristic == "euclidean":
        from scipy.ndimage import label

        # Lattice moves sweep 8-connected cell chains, so another 8-connected component is unreachable.
        comp = label(grid.free, structure=np.ones((3, 3), int))[0]
        if not any(comp[gy, gx] == comp[sy, sx] for gx, gy in goal_cells):
            raise PlanningError(f"{what} is unreachable from {np.round(start_xy, 2).tolist()}: no free path")
        gxy = np.array(goal_cells, dtype=np.float64)  # (ngoal, 2)
        ys, xs = np.mgrid[0:ny, 0:nx]
        hgrid = np.full((ny, nx), np.inf)
        for gx, gy in gxy:
            hgrid = np.minimum(hgrid, np.hypot(xs - gx, ys - gy) * grid.resolution)
    else:
        raise ValueError(f"unknown heuristic {heuristic!r}")
    # Cost-to-go lower bound [s] (times the weight), per cell; inf marks cells that cannot reach a goal.
    hflat = (hgrid.ravel() * (weight / speed)).tolist()
    # Turning is a second lower bound: every primitive lasts at least |turn| / w, so reaching a goal heading
    # takes at least the smallest remaining heading change over the turn rate (admissible; max with distance).
    goal_headings = np.array([g.heading for g in goals])
    hturn = [float(np.min(np.abs(wrap(goal_headings - HEADINGS[h])))) * weight / turn_rate for h in range(NH)]

    free = grid.free.ravel().tolist()
    # Per primitive: the earlier primitive whose cells are a subset of its own (checked first, -1 if none),
    # the flat offsets of the remaining cells, the bounds of all its cells, its end offset, heading, cost.
    table = []
    for row in prims:
        trow = []
        sets = [set(map(tuple, p.cells.tolist())) for p in row]
        for k, p in enumerate(row):
            req = max((j for j in range(k) if sets[j] and sets[j] <= sets[k]), key=lambda j: len(sets[j]), default=-1)
            extra = sets[k] - (sets[req] if req >= 0 else set())
            flat = [int(dy) * nx + int(dx) for dx, dy in sorted(extra, key=lambda d: abs(d[0]) + abs(d[1]))]
            lo = p.cells.min(axis=0) if len(p.cells) else np.zeros(2, int)
            hi = p.cells.max(axis=0) if len(p.cells) else np.zeros(2, int)
            end = p.corners[-1] if len(p.corners) else np.zeros(2, int)
            trow.append(
                (
                    req,
                    flat,
                    int(lo[0]),
                    int(lo[1]),
                    int(hi[0]),
                    int(hi[1]),
                    int(end[1]) * nx + int(end[0]),
                    p.h1,
                    p.cost,
                )
            )
        table.append(trow)

    ncell = nx * ny
    h_start = nearest_heading(start_heading)
    start = h_start * ncell + sy * nx + sx
    start_cost = abs(wrap(HEADINGS[h_start] - start_heading)) * (1.0 / turn_rate + turn_penalty)
    g = {start: start_cost}
    parent: dict[int, tuple[int, int]] = {start: (-1, -1)}
    heap = [(start_cost + max(hflat[start % ncell], hturn[h_start]), -start_cost, start)]
    closed = bytearray(NH * ncell)
    push, pop, inf = heapq.heappush, heapq.heappop, math.inf
    final = None  # (cost, state, goal index)
    expansions = 0
    while heap:
        f, gs, s = pop(heap)
        gs = -gs
        if s < 0:  # the virtual goal: all cheaper states are done
            final = (gs, -s - 1)
            break
        if closed[s]:
            continue
        closed[s] = 1
        expansions += 1
        if expansions > max_expansions:
            raise PlanningError(f"{what}: search gave up after {max_expansions} expansions")
        h, c = divmod(s, ncell)
        cy, cx = divmod(c, nx)
        if c in goal_cost:
            for gi, gh in goal_cost[c]:
                term = abs(wrap(gh - HEADINGS[h])) * (1.0 / turn_rate + turn_penalty)
                key = -(s * len(goals) + gi) - 1
                push(heap, (gs + term, -(gs + term), key))
        ok_k = []  # validity of this expansion's primitives so far
        for k, (req, flat, lox, loy, hix, hiy, endoff, h1, cost) in enumerate(table[h]):
            ok = (req < 0 or ok_k[req]) and cx + lox >= 0 and cy + loy >= 0 and cx + hix < nx and cy + hiy < ny
            if ok:
                for o in flat:
                    if not free[c + o]:
                        ok = False
                        break
            ok_k.append(ok)
            if not ok:
                continue
            t = h1 * ncell + c + endoff
            gt = gs + cost
            if gt < g.get(t, inf):
                g[t] = gt
                parent[t] = (s, k)
                hd, ht = hflat[c + endoff], hturn[h1]
                push(heap, (gt + (hd if hd > ht else ht), -gt, t))
    if final is None:
        raise PlanningError(f"{what} is unreachable from {np.round(start_xy, 2).tolist()}: no collision-free path")
    cost, key = final
    s_end, gi = divmod(key, len(goals))
    # Walk back through the parents.
    chain = []
    s = s_end
    while s != -1:
        chain.append(s)
        s = parent[s][0]
    chain.reverse()
    states = []
    pts = []
    for i, s in enumerate(chain):
        h, c = divmod(s, ncell)
        cy, cx = divmod(c, nx)
        states.append((cx, cy, h))
        if i == 0:
            pts.append((cx, cy))
        else:
            ps, k = parent[s]
            ph, pc = divmod(ps, ncell)
            py, px = divmod(pc, nx)
            for dx, dy in prims[ph][k].corners:
                pts.append((px + int(dx), py + int(dy)))
    cells = np.array(pts, dtype=np.float64)
    points = grid.origin + (cells + 0.5) * grid.resolution
    return LatticePath(states, points, float(cost), int(gi), expansions)
