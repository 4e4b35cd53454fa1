"""Kinodynamic A*: optimality against brute-force Dijkstra on the same lattice, clearance, and errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

from warp_boxloco.planner.astar import HEADINGS, NH, Goal, make_primitives, search, wrap
from warp_boxloco.planner.config import PlannerConfig
from warp_boxloco.planner.grid import Footprint, Inflation, PlanningError, build_grid

CFG = PlannerConfig()
RES = 0.1


def _random_room(seed: int, n: int, half: float) -> list[Footprint]:
    rng = np.random.default_rng(seed)
    fps = []
    for i in range(n):
        c = rng.uniform(-half, half, 2)
        if np.min(np.linalg.norm(c - np.array([[-half + 0.3, -half + 0.3], [half - 0.3, half - 0.3]]), axis=1)) < 0.8:
            continue
        fps.append(Footprint(f"o{i}", c, rng.uniform(0.05, 0.3, 2), float(rng.uniform(0, math.pi)), 0.0, 1.0))
    return fps


def _dijkstra_cost(grid, prims, start_xy, start_h, goal: Goal) -> float:
    """Brute force: enumerate every lattice state and edge, then run scipy's Dijkstra to a virtual goal."""
    ny, nx = grid.shape
    nstate = NH * ny * nx
    sid = lambda ix, iy, h: (h * ny + iy) * nx + ix  # noqa: E731
    rows, cols, w = [], [], []
    for h in range(NH):
        for iy in range(ny):
            for ix in range(nx):
                if not grid.free[iy, ix]:
                    continue
                for p in prims[h]:
                    cells = p.cells + np.array([ix, iy])
                    if len(cells) and (
                        cells.min() < 0
                        or np.any(cells[:, 0] >= nx)
                        or np.any(cells[:, 1] >= ny)
                        or not grid.free[cells[:, 1], cells[:, 0]].all()
                    ):
                        continue
                    end = p.corners[-1] if len(p.corners) else np.zeros(2, int)
                    rows.append(sid(ix, iy, h))
                    cols.append(sid(ix + int(end[0]), iy + int(end[1]), p.h1))
                    w.append(p.cost)
    gx, gy = grid.cell(goal.xy)
    term = 1.0 / CFG.max_turn_rate + CFG.turn_penalty
    for h in range(NH):  # terminal turn onto the goal heading, into a virtual node
        rows.append(sid(gx, gy, h))
        cols.append(nstate)
        w.append(abs(wrap(goal.heading - HEADINGS[h])) * term + 1e-12)
    # A virtual source with the initial turn onto the nearest lattice heading.
    sx, sy = grid.cell(start_xy)
    h0 = int(np.argmin(np.abs(wrap(HEADINGS - start_h))))
    rows.append(nstate + 1)
    cols.append(sid(sx, sy, h0))
    w.append(abs(wrap(HEADINGS[h0] - start_h)) * term + 1e-12)
    best: dict[tuple[int, int], float] = {}  # coo -> csr would sum parallel edges; keep the cheapest
    for r, c, x in zip(rows, cols, w, strict=False):
        best[(r, c)] = min(x, best.get((r, c), math.inf))
    (rows, cols), w = zip(*best.keys(), strict=False), list(best.values())
    g = sp.coo_matrix((w, (rows, cols)), shape=(nstate + 2, nstate + 2)).tocsr()
    dist = dijkstra(g, directed=True, indices=nstate + 1)
    return float(dist[nstate]) - 2e-12


@pytest.mark.parametrize("seed", [0, 5, 6])
def test_astar_cost_equals_bruteforce_dijkstra(seed):
    """With the Euclidean heuristic and weight 1, A* finds exactly the Dijkstra optimum of the lattice."""
    half = 1.2
    fps = _random_room(seed, 6, half)
    grid = build_grid(np.array([[-half, -half], [half, half]]), fps, Inflation(0.1, 0.1), RES)
    prims = make_primitives(RES, 0.2, 1.4, CFG.max_turn_rate, CFG.turn_penalty)
    start_h = 0.3 * seed
    start, goal = np.array([-half + 0.3, -half + 0.3]), Goal(np.array([half - 0.3, half - 0.3]), 2.0)
    ref = _dijkstra_cost(grid, prims, start, start_h, goal)
    assert np.isfinite(ref)
    path = search(
        grid, start, start_h, [goal], prims, 1.4, CFG.max_turn_rate, CFG.turn_penalty, heuristic="euclidean", weight=1.0
    )
    assert path.cost == pytest.approx(ref, abs=1e-9)
    fast = search(
        grid,
        start,
        start_h,
        [goal],
        prims,
        1.4,
        CFG.max_turn_rate,
        CFG.turn_penalty,
        heuristic="geodesic",
        weight=CFG.heuristic_weight,
    )
    assert ref - 1e-9 <= fast.cost <= CFG.heuristic_weight * ref


def _rect_distance(p: np.ndarray, fp: Footprint) -> np.ndarray:
    """Independent point-to-rotated-rectangle distance: 0 inside, else the nearest of the 4 edges."""
    c, s = math.cos(fp.yaw), math.sin(fp.yaw)
    ax, ay = np.array([c, s]), np.array([-s, c])
    corners = np.array(
        [fp.center + sx * fp.half[0] * ax + sy * fp.half[1] * ay for sx, sy in ((1, 1), (-1, 1), (-1, -1), (1, -1))]
    )
    d = np.full(len(p), np.inf)
    for a, b in zip(corners, np.roll(corners, -1, axis=0), strict=False):
        t = np.clip(((p - a) @ (b - a)) / ((b - a) @ (b - a)), 0, 1)
        d = np.minimum(d, np.linalg.norm(p - (a + t[:, None] * (b - a)), axis=1))
    local = np.stack([(p - fp.center) @ ax, (p - fp.center) @ ay], axis=1)
    inside = np.all(np.abs(local) <= fp.half, axis=1)
    return np.where(inside, 0.0, d)


def _slalom() -> list[Footprint]:
    """Three walls with offset doors 0.7 m wide: the path must turn hard right next to the door posts."""
    walls = []
    for i, (x, door) in enumerate(((-1.5, 1.5), (0.0, -1.5), (1.5, 1.5))):
        lo, hi = door - 0.35, door + 0.35
        walls.append(Footprint(f"w{i}a", np.array([x, 0.5 * (-3.0 + lo)]), np.array([0.05, 0.5 * (lo + 3.0)])))
        walls.append(Footprint(f"w{i}b", np.array([x, 0.5 * (hi + 3.0)]), np.array([0.05, 0.5 * (3.0 - hi)])))
    return walls


@pytest.mark.parametrize("room", ["seed3", "seed6", "slalom"])
def test_smoothed_path_keeps_inflation_radius(room):
    """The smoothed, timed path never comes closer than the body radius to any obstacle."""
    from warp_boxloco.planner.motion import plan_motion

    fps = _slalom() if room == "slalom" else _random_room(int(room[4:]), 16, 3.0)
    inflation = Inflation(CFG.body_radius, CFG.body_radius)
    m = plan_motion(
        np.array([[-3.0, -3.0], [3.0, 3.0]]),
        fps,
        inflation,
        np.array([-2.6, -2.6, 0.0]),
        None,
        CFG,
        CFG.max_speed,
        "test",
        goals=[Goal(np.array([2.6, 2.6]), 1.0)],
    )
    xy = m.trajectory.xy
    gaps = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    assert gaps.max() <= 0.011  # dense enough for the check below to bound the whole curve
    dmin = min(_rect_distance(xy, fp).min() for fp in fps)
    assert dmin >= CFG.body_radius + 0.5 * gaps.max() - 1e-9, dmin
    assert np.allclose(m.trajectory.xy[-1], [2.6, 2.6]) and np.allclose(m.trajectory.xy[0], [-2.6, -2.6])


def test_start_inside_obstacle_and_walled_goal_raise():
    """A start inside an inflated obstacle and a goal enclosed by walls are clear PlanningErrors."""
    walls = [
        Footprint("w0", np.array([1.0, 0.0]), np.array([0.05, 1.0])),
        Footprint("w1", np.array([-1.0, 0.0]), np.array([0.05, 1.0])),
        Footprint("w2", np.array([0.0, 1.0]), np.array([1.0, 0.05])),
        Footprint("w3", np.array([0.0, -1.0]), np.array([1.0, 0.05])),
    ]
    grid = build_grid(np.array([[-3.0, -3.0], [3.0, 3.0]]), walls, Inflation(0.2, 0.2), 0.05)
    prims = make_primitives(0.05, 0.2, 1.4, CFG.max_turn_rate, CFG.turn_penalty)
    with pytest.raises(PlanningError, match="object 'box_7' is unreachable"):
        search(
            grid,
            np.array([-2.5, -2.5]),
            0.0,
            [Goal(np.zeros(2), 0.0)],
            prims,
            1.4,
            CFG.max_turn_rate,
            what="object 'box_7'",
        )
    for heuristic in ("euclidean", "geodesic"):
        with pytest.raises(PlanningError, match="unreachable"):
            search(
                grid,
                np.array([-2.5, -2.5]),
                0.0,
                [Goal(np.zeros(2), 0.0)],
                prims,
                1.4,
                CFG.max_turn_rate,
                heuristic=heuristic,
                what="object 'box_7'",
            )
    with pytest.raises(PlanningError, match="inside an inflated obstacle"):
        search(grid, np.array([1.05, 0.0]), 0.0, [Goal(np.array([2.5, 2.5]), 0.0)], prims, 1.4, CFG.max_turn_rate)


def test_carrying_inflates_tall_colliders_by_the_box():
    """Carrying a box, the root keeps body radius + box reach from tall walls, but only the body radius
    from low ones (the box passes over them); a door wide enough to walk through is too narrow to carry."""
    from warp_boxloco.planner.grid import carry_inflation
    from warp_boxloco.planner.motion import plan_motion
    from warp_boxloco.scene import SceneObject

    box = SceneObject("b", "box", [0.4, 0.4, 0.4], 1.0, [0, 0, 0.2], [1, 0, 0, 0])
    carry = carry_inflation(CFG, [box])
    # A 0.4 m box is held at chest depth + half its depth (0.12 + 0.2 m, more than carry_offset 0.3 m) in front.
    reach = max(CFG.carry_offset, CFG.chest_depth + 0.2) + 0.5 * math.hypot(0.4, 0.4)
    assert carry.high == pytest.approx(reach) and carry.low == CFG.body_radius
    # A wall across the room with a 0.8 m door: first tall (2 m), then low (0.4 m, the box passes over it).
    bounds = np.array([[-3.5, -3.5], [3.5, 3.5]])
    start, goal = np.array([-2.0, 0.0, 0.0]), [Goal(np.array([2.0, 0.0]), 0.0)]
    lengths = {}
    for top in (2.0, 0.4):
        wall = [
            Footprint("wall_a", np.array([0.0, -1.2]), np.array([0.05, 0.8]), top=top),
            Footprint("wall_b", np.array([0.0, 1.2]), np.array([0.05, 0.8]), top=top),
        ]
        walk = plan_motion(
            bounds, wall, Inflation(CFG.body_radius, CFG.body_radius), start, None, CFG, 1.4, "w", goals=goal
        )
        carried = plan_motion(bounds, wall, carry, start, None, CFG, 1.0, "c", goals=goal)
        d_walk = min(_rect_distance(walk.trajectory.xy, fp).min() for fp in wall)
        d_carry = min(_rect_distance(carried.trajectory.xy, fp).min() for fp in wall)
        assert CFG.body_radius <= d_walk < reach  # walking goes through the door
        if top > CFG.carry_bottom:
            assert d_carry >= reach  # carrying keeps the box off the tall wall: around its ends
        else:
            assert CFG.body_radius <= d_carry < reach  # the box clears the low wall: through the door
        lengths[top] = (walk.trajectory.length, carried.trajectory.length)
    assert lengths[2.0][1] > lengths[2.0][0] + 1.0 and lengths[0.4][1] < lengths[0.4][0] + 0.3
