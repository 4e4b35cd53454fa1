"""Where a CPU world-step goes: every sub-stage of the fused per-world step timed alone (one thread).

`python tools/cpu_stage_profile.py [physics|contact] [--nworld 64] [--nstep 120]` prints one JSON line: µs per
world-step of each sub-stage (kinematics and velocities, bias forces, mass matrix, passive and PD forces, system
matrix with its LTDL, solve and unconstrained velocity, narrow phase, constraint rows, efc_x, efc_a, warm start,
PGS, impulses, integration and checks), their sum, and the fused step's own time for comparison. The stages run
in the step's order on the step's own functions, so the state evolves as under `warp_boxloco.step`; the module
of these kernels compiles once (~1 min on 2 cores). `bench --profile` times the launches of the separate-launch
path instead, whose `step_begin` holds the first eight of these.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import warp as wp

import warp_boxloco as wb
from kernels import constraint, pipeline, smooth
from kernels.layout import FRC_STEP, ControlArrays, ModelArrays, StateArrays
from warp_boxloco.bench import DROP, _scene_path


@wp.kernel
def kinematics_stage(m: ModelArrays, s: StateArrays, c: ControlArrays):
    w = wp.tid()
    smooth.kinematics_world(m, s, w)
    smooth.velocity_world(m, s, w)


def world_stage(fn):
    """A kernel of one thread per world running `fn(m, s, w)` (most stages are one such call)."""

    @wp.kernel
    def stage(m: ModelArrays, s: StateArrays, c: ControlArrays):
        fn(m, s, wp.tid())

    return stage


@wp.kernel
def passive_stage(m: ModelArrays, s: StateArrays, c: ControlArrays):
    smooth.passive_and_control_world(m, s, c, wp.tid(), FRC_STEP)


@wp.kernel
def system_stage(m: ModelArrays, s: StateArrays, c: ControlArrays):
    smooth.system_matrix_world(m, s, wp.tid(), FRC_STEP)


@wp.kernel
def solve_stage(m: ModelArrays, s: StateArrays, c: ControlArrays):
    w = wp.tid()
    for i in range(m.nv):
        s.tmp_v[i, w] = s.qfrc_smooth[i, w]
    smooth.solve_vec(m, s.qLD, w, s.tmp_v, w)
    pipeline.euler_kick_world(m, s, w)


STAGES = [("kinematics", kinematics_stage), ("bias", world_stage(smooth.bias_world)),
          ("mass", world_stage(smooth.mass_matrix_world)), ("passive_pd", passive_stage),
          ("system_factor", system_stage), ("solve_kick", solve_stage),
          ("collide", world_stage(constraint.collide_world)), ("rows", world_stage(constraint.make_rows_world)),
          ("efc_x", world_stage(pipeline.efc_x_world)), ("efc_a", world_stage(pipeline.efc_a_world)),
          ("efc_warm", world_stage(constraint.warm_velocity_world)), ("pgs", world_stage(pipeline.pgs_groups_world)),
          ("impulse", world_stage(constraint.impulse_world)), ("end", world_stage(pipeline.step_end_world))]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("what", nargs="?", default="contact", choices=["physics", "contact"])
    parser.add_argument("--nworld", type=int, default=64)
    parser.add_argument("--nstep", type=int, default=120)
    a = parser.parse_args()
    wp.config.quiet = True
    wp.init()
    scene = _scene_path(a.what, None)
    try:
        model = wb.load_model(scene, nworld=a.nworld, device="cpu", options=wb.SimOptions(cpu_threads=1))
    finally:
        if scene is not None:
            import os

            os.unlink(scene)
    state, control = model.state(), model.control()
    q0 = np.tile(model.spec.qpos0, (a.nworld, 1)).astype(np.float32)
    q0[:, 2] += DROP
    args = [model.arrays, state.arrays, control.arrays]

    def reset():
        state.qpos.assign(q0)
        state.qvel.zero_()

    reset()
    wp.launch(pipeline.check_kernel, dim=a.nworld, inputs=args[:2])
    for _, kernel in STAGES:  # compile and warm up
        wp.launch(kernel, dim=a.nworld, inputs=args)
    reset()
    total = dict.fromkeys((name for name, _ in STAGES), 0.0)
    for _ in range(a.nstep):
        wp.launch(pipeline.check_kernel, dim=a.nworld, inputs=args[:2])
        for name, kernel in STAGES:
            t0 = time.perf_counter()
            wp.launch(kernel, dim=a.nworld, inputs=args)
            total[name] += time.perf_counter() - t0
    us = {name: round(1e6 * t / (a.nstep * a.nworld), 3) for name, t in total.items()}
    reset()
    t0 = time.perf_counter()
    wb.step(model, state, control, nstep=a.nstep)
    fused = 1e6 * (time.perf_counter() - t0) / (a.nstep * a.nworld)
    print(json.dumps({"scene": a.what, "nworld": a.nworld, "nstep": a.nstep, "us_per_world_step": us,
                      "sum_us": round(sum(us.values()), 2), "fused_step_us": round(fused, 2),
                      "contacts_mean": float(state.ncon.numpy().mean()), "flags": int(state.flags.numpy().max())}))


if __name__ == "__main__":
    main()
