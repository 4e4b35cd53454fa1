"""`python -m warp_boxloco demo`: the humanoid dropped onto the ground, holding a standing pose under
stable PD; prints what happened (contacts, penetration, drift, speed, steps/s).

Why stiffer gains than the paper's for a statue: with the paper's gains the ankles' stiffness
(2 x 100 N m/rad) is below the toppling stiffness m g h of a 66 kg body whose centre of mass is
0.95 m up (about 620 N m/rad), so a PD-held statue tips over in about two seconds, as a real body
without feedback would (`--gain-scale 1` shows it); the learned policies supply that feedback. The
demo scales every gain by 8 so that the pose alone is stable and the contacts can be judged.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np
import warp as wp

import warp_boxloco as wb
from warp_boxloco.spec import ModelSpec


def standing_pose(spec: ModelSpec | None = None) -> np.ndarray:
    """qpos of the humanoid standing upright, arms down by its sides (feet on the ground)."""
    spec = spec or wb.load_spec()
    q = spec.qpos0.copy()
    for name, angle in (("lshoulder", -math.radians(78)), ("rshoulder", math.radians(78))):
        a = spec.jnt_qposadr[spec.joint_id(name)]
        q[a : a + 4] = [math.cos(angle / 2), math.sin(angle / 2), 0.0, 0.0]
    return q


def run_standing(nworld: int = 1, seconds: float = 10.0, drop: float = 0.02, device: str = "cpu",
                 gain_scale: float = 8.0, integrator: str | None = None) -> dict:
    """Drop the humanoid from `drop` m in its standing pose and hold it under stable PD with every
    gain scaled by `gain_scale` (`integrator`: SimOptions.integrator); return what happened."""
    model = wb.load_model(None, nworld=nworld, device=device, options=wb.SimOptions(integrator=integrator))
    model.set_per_world("dof_kp", model.spec.dof_kp[None] * gain_scale)
    model.set_per_world("dof_kd", model.spec.dof_kd[None] * gain_scale)
    state, control = model.state(), model.control()
    q0 = standing_pose(model.spec)
    qpos = np.tile(q0, (nworld, 1))
    qpos[:, 2] += drop
    state.qpos.assign(qpos.astype(np.float32))
    control.pd_target.assign(np.tile(q0, (nworld, 1)).astype(np.float32))
    wb.kinematics(model, state)
    feet = [model.spec.body_id(n) for n in ("lankle", "rankle")]
    foot_geoms = [g for g in range(model.spec.ngeom) if model.spec.geom_bodyid[g] in feet]
    nstep = int(round(seconds / model.dt))
    start_xy = None
    rec = {"root_speed": [], "root_xy": [], "penetration": [], "ncon": []}
    t0 = time.perf_counter()
    for i in range(nstep):
        wb.step(model, state, control)
        qp = state.qpos.numpy()
        qv = state.qvel.numpy()
        if i == int(round(1.0 / model.dt)):
            start_xy = qp[:, :2].copy()
        ncon = state.ncon.numpy()
        depth = state.con_depth.numpy()
        pair = state.con_pair.numpy()
        pen = np.zeros(nworld)
        for w in range(nworld):
            for c in range(ncon[w]):
                if model.pair_geom[pair[w, c], 1] in foot_geoms or model.pair_geom[pair[w, c], 0] in foot_geoms:
                    pen[w] = max(pen[w], depth[w, c])
        rec["root_speed"].append(np.linalg.norm(qv[:, :3], axis=1))
        rec["root_xy"].append(qp[:, :2].copy())
        rec["penetration"].append(pen)
        rec["ncon"].append(ncon.copy())
    wp.synchronize()
    wall = time.perf_counter() - t0
    speed = np.array(rec["root_speed"])  # (nstep, nworld)
    after = int(round(1.0 / model.dt))
    xy = np.array(rec["root_xy"])
    drift = np.linalg.norm(xy[after:] - start_xy[None], axis=2).max() if start_xy is not None else float("nan")
    qp = state.qpos.numpy()
    return {
        "seconds": seconds,
        "nworld": nworld,
        "root_height_m": float(qp[:, 2].mean()),
        "root_drift_after_1s_m": float(drift),
        "root_speed_max_after_1s_m_s": float(speed[after:].max()) if nstep > after else float("nan"),
        "foot_penetration_max_m": float(np.array(rec["penetration"]).max()),
        "contacts_mean": float(np.array(rec["ncon"]).mean()),
        "flags": int(state.flags.numpy().max()),
        "fell": bool(qp[:, 2].min() < 0.7),
        "world_steps_per_second": nstep * nworld / wall,
    }


def main(argv: list[str] | None = None) -> int:
    """Entry point of `python -m warp_boxloco demo`."""
    parser = argparse.ArgumentParser(prog="python -m warp_boxloco demo", description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--nworld", type=int, default=1)
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--gain-scale", type=float, default=8.0, help="PD gain multiplier (1: the paper's gains)")
    args = parser.parse_args(argv)
    wp.config.quiet = True
    out = run_standing(args.nworld, args.seconds, device=args.device, gain_scale=args.gain_scale)
    print(f"humanoid dropped from 2 cm, {args.seconds:.0f} s at dt = 1/120 s on {args.device}, "
          f"gains x{args.gain_scale:g}:")
    print(f"  {'fell over' if out['fell'] else 'stood'}; root height {out['root_height_m']:.3f} m, "
          f"drift after 1 s {100 * out['root_drift_after_1s_m']:.2f} cm, "
          f"max root speed after 1 s {100 * out['root_speed_max_after_1s_m_s']:.2f} cm/s")
    print(f"  foot penetration max {1000 * out['foot_penetration_max_m']:.2f} mm, "
          f"{out['contacts_mean']:.1f} contacts on "
          f"average, {out['world_steps_per_second']:.0f} world-steps/s (including per-step host readback)")
    print(json.dumps(out))
    return 0
