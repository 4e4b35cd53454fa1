"""The PGS stop: sweeps end once no row velocity changes by more than `SimOptions.solver_tolerance`."""

from __future__ import annotations

import numpy as np

import warp_boxloco as wb
from warp_boxloco.builder import finalize
from warp_boxloco.mjcf import spec_from_string
from warp_boxloco.objects import Box, scene_xml


def _stack_sweeps(mass: float, tolerance: float) -> tuple[int, float]:
    """PGS sweeps summed over 1.5 s and the fastest box at the end: a stack of three (0.4, 0.3, 0.2 m; masses
    mass, mass / 2, mass / 4) on the ground."""
    boxes = [Box("a", (0.4, 0.4, 0.4), (0.0, 0.0, 0.21), mass=mass),
             Box("b", (0.3, 0.3, 0.3), (0.02, 0.0, 0.57), mass=mass / 2),
             Box("c", (0.2, 0.2, 0.2), (-0.01, 0.01, 0.83), mass=mass / 4)]
    xml = scene_xml(boxes, humanoid=False)
    m = finalize(spec_from_string(xml), nworld=1, device="cpu", options=wb.SimOptions(solver_tolerance=tolerance))
    s, c = m.state(), m.control()
    total = 0
    for _ in range(180):  # the stack lands (cold start: the most sweeps), then rests
        wb.step(m, s, c)
        total += int(s.arrays.group_sweeps.numpy()[0, 0])
    speed = float(np.abs(s.qvel.numpy()[0]).max())
    return total, speed


def test_light_and_heavy_stacks_sweep_alike_and_a_tighter_stop_sweeps_more():
    """Judged in velocity (A_rr |d lambda|), a stack 1000x heavier takes the same sweeps (an impulse threshold
    would keep sweeping the heavy one: its impulses are 1000x larger); both come to rest below 1 mm/s; a tolerance
    100x tighter takes more sweeps."""
    light, v_light = _stack_sweeps(0.1, 1e-5)
    heavy, v_heavy = _stack_sweeps(100.0, 1e-5)
    tight, _ = _stack_sweeps(1.0, 1e-7)
    loose, _ = _stack_sweeps(1.0, 1e-5)
    assert abs(light - heavy) <= 0.02 * light
    assert v_light < 1e-3 and v_heavy < 1e-3
    assert tight > 1.3 * loose
