"""Spline smoothing and timing: speed, turn-rate and acceleration limits, 0.5 s waypoints, end poses."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from warp_boxloco.planner.astar import Goal
from warp_boxloco.planner.config import PlannerConfig
from warp_boxloco.planner.grid import Footprint, Inflation
from warp_boxloco.planner.motion import plan_motion

LIMIT_SPEED = 1.6
LIMIT_TURN = math.radians(120.0)


def _room() -> list[Footprint]:
    return [
        Footprint("a", np.array([-1.0, 0.5]), np.array([0.3, 1.5]), 0.2),
        Footprint("b", np.array([1.2, -0.8]), np.array([0.6, 0.2]), -0.4),
        Footprint("c", np.array([0.3, 1.8]), np.zeros(2), 0.0, 0.4),
    ]


@pytest.mark.parametrize("max_speed", [1.0, LIMIT_SPEED])
def test_trajectory_respects_human_limits(max_speed):
    """Speed <= the limit (<= 1.6 m/s), heading rate <= 120 deg/s, and waypoints every 0.5 s on the path."""
    cfg = dataclasses.replace(PlannerConfig(), max_speed=max_speed)
    start = np.array([-2.5, -2.5, math.pi])  # facing away: the plan must turn first
    m = plan_motion(
        np.array([[-3.0, -3.0], [3.0, 3.0]]),
        _room(),
        Inflation(0.2, 0.2),
        start,
        None,
        cfg,
        max_speed,
        "test",
        goals=[Goal(np.array([2.4, 2.4]), -math.pi / 2)],
    )
    tr = m.trajectory
    dt = np.diff(tr.t)
    ds = np.linalg.norm(np.diff(tr.xy, axis=0), axis=1)
    dth = np.abs(np.diff(tr.heading))
    moving = dt > 0
    assert np.all(ds[~moving] == 0) and np.all(dth[~moving] == 0)  # no jump without time
    assert np.max(ds[moving] / dt[moving]) <= max_speed + 1e-9 <= LIMIT_SPEED + 1e-9
    assert np.max(dth[moving] / dt[moving]) <= LIMIT_TURN + 1e-9
    # Waypoints: exactly 0.5 s apart in time, lying on the timed path, from the start pose to the goal pose.
    wp = tr.waypoints
    assert tr.waypoint_dt == 0.5 and tr.duration == pytest.approx(0.5 * (len(wp) - 1))
    tw = 0.5 * np.arange(len(wp))
    assert np.allclose(wp[:, 0], np.interp(tw, tr.t, tr.xy[:, 0]))
    assert np.allclose(wp[:, 1], np.interp(tw, tr.t, tr.xy[:, 1]))
    assert np.allclose(wp[0], start) and np.allclose(wp[-1, :2], [2.4, 2.4])
    assert math.cos(wp[-1, 2] + math.pi / 2) == pytest.approx(1.0)
    # Consecutive waypoints obey the limits as well.
    assert np.all(np.linalg.norm(np.diff(wp[:, :2], axis=0), axis=1) <= 0.5 * max_speed + 1e-9)
    assert np.all(np.abs(np.diff(wp[:, 2])) <= 0.5 * LIMIT_TURN + 1e-9)


def test_speed_profile_obeys_acceleration_limit():
    """Along a straight walk from rest to rest the speed ramps at no more than max_accel."""
    cfg = PlannerConfig()
    m = plan_motion(
        np.array([[-3.0, -3.0], [3.0, 3.0]]),
        [],
        Inflation(0.2, 0.2),
        np.array([-2.475, 0.025, 0.0]),
        None,
        cfg,
        cfg.max_speed,
        "test",
        goals=[Goal(np.array([2.475, 0.025]), 0.0)],
    )
    tr = m.trajectory
    ds = np.linalg.norm(np.diff(tr.xy, axis=0), axis=1)
    dt = np.diff(tr.t)
    keep = ds > 0
    v = ds[keep] / dt[keep]  # segment speeds
    tm = 0.5 * (tr.t[:-1] + tr.t[1:])[keep]
    # Duration-rounding only slows down; compare with the rest-to-rest trapezoid: v <= a t and v <= a (T - t).
    assert np.all(v <= cfg.max_accel * tm + 0.05) and np.all(v <= cfg.max_accel * (tr.duration - tm) + 0.05)
    assert v.max() == pytest.approx(cfg.max_speed, rel=0.2)
    # 4.95 m (cell centres: a straight lattice line), ramps of 1 m/s^2 to 1.4 m/s: 4.95 / 1.4 + 1.4 = 4.94 s -> 5.0 s.
    assert tr.duration == pytest.approx(5.0)
