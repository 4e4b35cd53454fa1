"""Cubic-spline smoothing of lattice paths and their time parametrization under human limits.

The lattice polyline is replaced by a natural cubic spline through knots every `knot_spacing` metres.
Where the spline would cut closer to a collider than the inflation radius (checked exactly, densely),
the lattice points of that stretch become knots too, down to the certified polyline itself. The path
is then timed: speed <= min(v_max, w_max / curvature) with acceleration passes (start and end at rest),
turns on the spot where the heading must change while standing, and every piece at least as long as its
heading change takes at the turn-rate limit. The duration is rounded up to whole waypoint periods
(slowing down keeps every limit), and waypoints (x, y, heading) are sampled every `waypoint_dt`.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from warp_boxloco.planner.config import PlannerConfig
from warp_boxloco.planner.grid import Footprint, Inflation, clearance

_DS = 0.01  # [m] dense sampling step along the path


@dataclasses.dataclass
class Trajectory:
    """A timed ground-plane path of the root."""

    t: np.ndarray
    """(n,) node times [s], from 0 to `duration`."""
    xy: np.ndarray
    """(n, 2) root positions [m]."""
    heading: np.ndarray
    """(n,) facing direction [rad], unwrapped (continuous)."""
    waypoints: np.ndarray
    """(k, 3) x [m], y [m], heading [rad] at t = 0, dt, 2 dt, ..., duration."""
    waypoint_dt: float
    duration: float
    max_speed: float
    """Largest speed between nodes [m/s]."""
    max_turn_rate: float
    """Largest heading rate between nodes [rad/s]."""
    max_curvature: float
    """Largest curvature while moving [1/m] (in-place turns excluded)."""
    min_clearance: float
    """Smallest slack [m] to the inflation radius along the path (>= 0)."""
    length: float
    """Path length [m]."""


def _dedupe(points: np.ndarray) -> np.ndarray:
    keep = np.ones(len(points), bool)
    keep[1:] = np.linalg.norm(np.diff(points, axis=0), axis=1) > 1e-9
    return points[keep]


def _dense(points: np.ndarray, knots: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """Dense samples (m, 2) and tangent angles (m,) of a spline through points[knots] (None: the polyline)."""
    if knots is None or len(knots) < 3:
        src = points if knots is None else points[knots]
        seg = np.linalg.norm(np.diff(src, axis=0), axis=1)  # (k-1,)
        xy, th = [src[:1]], []
        for a, b, L in zip(src[:-1], src[1:], seg, strict=False):
            n = max(1, int(np.ceil(L / _DS)))
            xy.append(a + np.linspace(0, 1, n + 1)[1:, None] * (b - a))
            th.append(np.full(n, np.arctan2(b[1] - a[1], b[0] - a[0])))
        th = np.concatenate(th)
        return np.concatenate(xy), np.concatenate([th[:1], th])
    from scipy.interpolate import CubicSpline

    src = points[knots]
    u = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(src, axis=0), axis=1))])  # chord length
    spline = CubicSpline(u, src, bc_type="natural")
    n = max(2, int(np.ceil(u[-1] / _DS)) * 2)
    uu = np.linspace(0.0, u[-1], n + 1)
    d = spline(uu, 1)  # (m, 2)
    return spline(uu), np.arctan2(d[:, 1], d[:, 0])


def _knot_indices(points: np.ndarray, spacing: float) -> np.ndarray:
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    marks = np.arange(spacing, s[-1] - 0.5 * spacing, spacing)
    idx = np.searchsorted(s, marks)
    return np.unique(np.concatenate([[0], idx, [len(points) - 1]]))


def time_path(
    xy: np.ndarray, theta: np.ndarray, start_heading: float, goal_heading: float, v_max: float, cfg: PlannerConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Time a dense path under speed, acceleration and turn-rate limits, at rest at both ends.

    Args:
        xy: (m, 2) dense positions [m].
        theta: (m,) tangent angles [rad] (walking direction).
        start_heading: heading before the path [rad]; the character first turns on the spot to theta[0].
        goal_heading: heading wanted at the end [rad]; the character turns on the spot at the end.
        v_max: speed limit [m/s].
        cfg: acceleration and turn-rate limits.

    Returns:
        t (n,), xy (n, 2), heading (n,) of the nodes, heading unwrapped.
    """
    wrap = lambda a: (a + np.pi) % (2 * np.pi) - np.pi  # noqa: E731
    th = np.concatenate([[start_heading], theta, [goal_heading]])
    pos = np.concatenate([xy[:1], xy, xy[-1:]])  # (n, 2): turn on the spot at both ends
    heading = start_heading + np.concatenate([[0.0], np.cumsum(wrap(np.diff(th)))])  # (n,) unwrapped
    ds = np.linalg.norm(np.diff(pos, axis=0), axis=1)  # (n-1,)
    dth = np.abs(np.diff(heading))  # (n-1,)
    s = np.concatenate([[0.0], np.cumsum(ds)])
    with np.errstate(divide="ignore", invalid="ignore"):
        kappa_seg = np.where(ds > 1e-12, dth / np.maximum(ds, 1e-12), np.where(dth > 1e-12, np.inf, 0.0))
    kappa = np.maximum(np.concatenate([[np.inf], kappa_seg]), np.concatenate([kappa_seg, [np.inf]]))  # (n,)
    with np.errstate(divide="ignore"):
        vlim = np.minimum(v_max, cfg.max_turn_rate / kappa)  # (n,), 0 at both ends
    # Reachable speeds: v_i^2 = min_j (vlim_j^2 + 2 a |s_i - s_j|) over j before (then after) i.
    a2 = 2.0 * cfg.max_accel
    fwd = a2 * s + np.minimum.accumulate(vlim**2 - a2 * s)
    bwd = -a2 * s + np.minimum.accumulate((vlim**2 + a2 * s)[::-1])[::-1]
    v = np.sqrt(np.maximum(np.minimum(fwd, bwd), 0.0))  # (n,)
    vsum = v[:-1] + v[1:]
    with np.errstate(divide="ignore", invalid="ignore"):
        dt_move = np.where(vsum > 1e-9, 2.0 * ds / np.maximum(vsum, 1e-12), 2.0 * np.sqrt(ds / cfg.max_accel))
    dt = np.maximum(np.where(ds > 0, dt_move, 0.0), dth / cfg.max_turn_rate)  # (n-1,)
    t = np.concatenate([[0.0], np.cumsum(dt)])
    return t, pos, heading


def smooth(
    points: np.ndarray,
    start_heading: float,
    goal_heading: float,
    footprints: list[Footprint],
    inflation: Inflation,
    cfg: PlannerConfig,
    v_max: float | None = None,
) -> Trajectory:
    """Smooth and time a lattice polyline, keeping the exact clearance, and sample waypoints.

    Args:
        points: (k, 2) polyline [m] (exact start first, exact goal last).
        start_heading: current heading [rad].
        goal_heading: heading wanted at the goal [rad].
        footprints: colliders, for the exact clearance check.
        inflation: required distances to them.
        cfg: limits and sampling.
        v_max: speed limit [m/s] (default cfg.max_speed).

    Returns:
        The timed trajectory with waypoints every cfg.waypoint_dt.
    """
    v_max = cfg.max_speed if v_max is None else v_max
    pts = _dedupe(np.asarray(points, dtype=np.float64))
    if len(pts) == 1:
        xy, theta = pts, np.array([start_heading])
        slack = float(np.min(clearance(xy, footprints, inflation))) if footprints else np.inf
    else:
        knots = _knot_indices(pts, cfg.knot_spacing)
        for _ in range(12):
            xy, theta = _dense(pts, knots)
            slack_all = clearance(xy, footprints, inflation) if footprints else np.full(len(xy), np.inf)
            # Samples are <= _DS / 2 apart along u, and clearance is 1-Lipschitz: demand that much slack.
            bad = slack_all < 0.5 * _DS
            if not bad.any():
                break
            # Pin the spline to the lattice points nearest to where it cuts too close.
            near = np.argmin(np.linalg.norm(xy[bad][:, None, :] - pts[None, :, :], axis=2), axis=1)
            add = np.clip((near[:, None] + np.arange(-2, 3)[None, :]).ravel(), 0, len(pts) - 1)
            new = np.unique(np.concatenate([knots, add]))
            if len(new) == len(knots):
                break
            knots = new
        else:
            bad = np.array([True])
        if bad.any():  # the lattice polyline is certified by the grid's guard
            xy, theta = _dense(pts, None)
            slack_all = clearance(xy, footprints, inflation) if footprints else np.full(len(xy), np.inf)
        slack = float(np.min(slack_all))
    t, pos, heading = time_path(xy, theta, start_heading, goal_heading, v_max, cfg)
    duration = float(t[-1])
    periods = max(1, int(np.ceil(duration / cfg.waypoint_dt - 1e-9)))
    if duration > 0:
        t = t * (periods * cfg.waypoint_dt / duration)
    duration = periods * cfg.waypoint_dt
    tw = np.arange(periods + 1) * cfg.waypoint_dt
    wx = np.interp(tw, t, pos[:, 0])
    wy = np.interp(tw, t, pos[:, 1])
    wh = np.interp(tw, t, heading)
    dt = np.diff(t)
    ds = np.linalg.norm(np.diff(pos, axis=0), axis=1)
    dth = np.abs(np.diff(heading))
    moving = ds > 1e-9
    with np.errstate(divide="ignore", invalid="ignore"):
        speed = np.where(dt > 0, ds / np.where(dt > 0, dt, 1.0), 0.0)
        rate = np.where(dt > 0, dth / np.where(dt > 0, dt, 1.0), 0.0)
        curv = np.where(moving, dth / np.where(moving, ds, 1.0), 0.0)
    # In-place turns (start and end) have no curvature; corners of a polyline fallback do.
    inner = curv[1:-1] if len(curv) > 2 else curv
    return Trajectory(
        t=t,
        xy=pos,
        heading=heading,
        waypoints=np.stack([wx, wy, wh], axis=1),
        waypoint_dt=cfg.waypoint_dt,
        duration=duration,
        max_speed=float(speed.max(initial=0.0)),
        max_turn_rate=float(rate.max(initial=0.0)),
        max_curvature=float(inner.max(initial=0.0)),
        min_clearance=slack,
        length=float(ds.sum()),
    )
