"""Simulator benchmarks: `python -m warp_boxloco.bench physics|contact --device cpu|cuda --nworld N [--json]`.

Scenario `physics`: the shipped humanoid dropped 2 cm onto the ground holding its rest pose under stable PD
(the paper's gains), dt = 1/120 s. We time `nstep` steps after a warm-up (a CUDA graph of the whole
loop on GPU). The baseline runs the same MJCF at the same dt in the same process: MuJoCo C on one
thread (CPU; its per-world-step time times nworld), or MuJoCo Warp (GPU). MuJoCo has no stable PD
for ball joints, so its copy of the model holds the pose with joint springs and dampers of the same
gains (kp, kd); that is its closest equivalent and costs it nothing extra. The last output line is
one JSON object: device, nworld, steps_per_second, baseline, baseline_steps_per_second, ratio.
Scenario `contact`: the same humanoid plus 4 resting boxes (a stack of 3 on a 0.5 m platform and one
on the ground), every object in the same contact solve; steps are physics steps of 1/120 s.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import time

import numpy as np
import warp as wp

import warp_boxloco as wb
from warp_boxloco.builder import check_grouped_stages
from warp_boxloco.mjcf import MJCFError

DROP = 0.02


def contact_scene_xml() -> str:
    """Humanoid standing plus 4 resting boxes: a stack of 3 (0.4, 0.3, 0.2 m) on a 0.5 m platform, one on the ground."""
    from warp_boxloco.objects import Box, Platform, scene_xml

    boxes = [Box("b1", (0.4, 0.4, 0.4), (1.0, 0, 0.5 + 0.2005)), Box("b2", (0.3, 0.3, 0.3), (1.0, 0, 0.9 + 0.151)),
             Box("b3", (0.2, 0.2, 0.2), (1.0, 0, 1.2 + 0.1015)), Box("g", (0.3, 0.3, 0.3), (0, 0.8, 0.1505))]
    return scene_xml(boxes, [Platform("platform", (0.6, 0.6, 0.5), (1.0, 0, 0.25))])


def _scene_path(what: str, path: str | None) -> str | None:
    if what != "contact":
        return path
    import os
    import tempfile

    fd, tmp = tempfile.mkstemp(suffix=".xml", prefix="boxloco_contact_")
    with os.fdopen(fd, "w") as f:
        f.write(contact_scene_xml())
    return tmp


def baseline_xml(path: str | None = None) -> str:
    """The MJCF with each PD gain turned into joint stiffness/damping (MuJoCo's closest equivalent)."""
    spec = wb.load_spec(path)
    xml = open(spec.path).read()
    for j, name in enumerate(spec.jnt_name):
        d = spec.jnt_dofadr[j]
        if spec.dof_kp[d] <= 0:
            continue
        gains = rf'\1 stiffness="{spec.dof_kp[d]:g}" damping="{spec.dof_kd[d]:g}"'
        xml = re.sub(rf'(<joint name="{name}")', gains, xml)
    return xml


def bench_ours(device: str, nworld: int, nstep: int, path: str | None = None, tree_parallel: bool | None = None,
               profile: bool = False, pgs_groups: bool = True, branch_factor: bool = True,
               concurrent_contacts: bool = True, cpu_threads: int = 1, block_dim: int = 0,
               pgs_shared: bool | None = None, register_cap: bool = True,
               grouped_stages: tuple[str, ...] = ()) -> dict:
    """Steps/s of our simulator (CUDA graph on GPU); with `profile`, ns per world-step of every stage (timed one
    at a time, in one stream: the stages that `step` overlaps on a GPU are each counted whole)."""
    options = wb.SimOptions(tree_parallel=tree_parallel, pgs_groups=pgs_groups, pgs_shared=pgs_shared,
                            branch_factor=branch_factor, concurrent_contacts=concurrent_contacts,
                            cpu_threads=cpu_threads, block_dim=block_dim, register_cap=register_cap,
                            grouped_stages=grouped_stages)
    model = wb.load_model(path, nworld=nworld, device=device, options=options)
    state, control = model.state(), model.control()
    q0 = np.tile(model.spec.qpos0, (nworld, 1)).astype(np.float32)
    q0[:, 2] += DROP
    start = wp.array(q0, dtype=float, device=model.device)

    def reset():
        wp.copy(state.qpos, start)
        state.qvel.zero_()

    reset()
    wb.step(model, state, control, nstep=2)  # compile
    wp.synchronize_device(model.device)
    graph = None
    if wp.get_device(model.device).is_cuda:
        with wp.ScopedCapture(device=model.device) as cap:
            wb.step(model, state, control, nstep=nstep)
        graph = cap.graph
    reset()
    wp.synchronize_device(model.device)
    t0, c0 = time.perf_counter(), time.process_time()
    if graph is not None:
        wp.capture_launch(graph)
    else:
        wb.step(model, state, control, nstep=nstep)
    wp.synchronize_device(model.device)
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0
    ncon = state.ncon.numpy()
    # the last step's PGS sweeps per group in use (one problem per world, slot 0, without groups)
    ngroup = state.arrays.ngroup.numpy() if model.pgs_groups else np.ones(nworld, int)
    sweeps = state.arrays.group_sweeps.numpy()
    used = np.concatenate([sweeps[:n, w] for w, n in enumerate(ngroup) if n > 0] or [np.zeros(1, int)])
    out = {"steps_per_second": nworld * nstep / wall, "wall_s": wall, "cpu_s": cpu,
           "steps_per_cpu_second": nworld * nstep / max(cpu, 1e-9), "contacts_mean": float(ncon.mean()),
           "rows_mean": float(state.arrays.nefc.numpy().mean()), "flags": int(state.flags.numpy().max()),
           "root_height_m": float(state.qpos.numpy()[:, 2].mean()),
           # the humanoid sways over the timed second (qpos0 under the paper's gains does not balance it for long)
           "root_speed_m_s": float(np.linalg.norm(state.qvel.numpy()[:, :3], axis=1).mean()),
           "tree_parallel": model.tree_parallel,
           "pgs_sweeps_mean": float(used.mean()), "pgs_sweeps_max": int(used.max()),
           "pgs": "shared" if model.pgs_shared else "groups" if model.pgs_groups else "world",
           "factor": "branch" if model.tree_parallel and model.branch_factor else "serial",
           "concurrent_contacts": model.concurrent_contacts, "cpu_threads": model.cpu_threads,
           "block_dim": model.block_dim, "register_cap": model.register_cap,
           "grouped": ",".join(model.grouped_stages)}
    if profile:
        out["profile_ns_per_world_step"] = profile_stages(model, state, control, nstep)
    return out


def profile_stages(model, state, control, nstep: int) -> dict:
    """Time every launch of the step separately (CUDA events on GPU, wall clock on CPU), ns per world-step.

    Launches run one by one here, without the graph, so the stages add up to a little more than the step."""
    from warp_boxloco.physics import launch_stage, step_launches

    launches = step_launches(model, state, control)
    dev = wp.get_device(model.device)
    total = dict.fromkeys((name for name, *_ in launches), 0.0)  # seconds
    for _ in range(nstep):
        if dev.is_cuda:
            events = [wp.Event(device=dev, enable_timing=True) for _ in range(len(launches) + 1)]
            wp.record_event(events[0])
            for i, (_name, kernel, dim, inputs) in enumerate(launches):
                launch_stage(kernel, dim, inputs, dev, block_dim=model.block_dim)
                wp.record_event(events[i + 1])
            wp.synchronize_device(dev)
            for i, (name, *_rest) in enumerate(launches):
                total[name] += 1e-3 * wp.get_event_elapsed_time(events[i], events[i + 1])
        else:
            for name, kernel, dim, inputs in launches:
                t0 = time.perf_counter()
                launch_stage(kernel, dim, inputs, dev, block_dim=model.block_dim)
                total[name] += time.perf_counter() - t0
    return {name: 1e9 * s / (nstep * model.nworld) for name, s in total.items()}


def bench_mujoco_c(nstep: int, path: str | None = None, nworld: int = 1) -> dict:
    """MuJoCo C, one thread, same scenario: the `nstep`-step drop of every one of our `nworld` worlds, run one
    world after another (the same work as ours; one world's 120 steps alone take a few ms, too short to time)."""
    import mujoco

    m = mujoco.MjModel.from_xml_string(baseline_xml(path))
    d = mujoco.MjData(m)
    d.qpos[2] += DROP
    mujoco.mj_forward(m, d)
    q0 = d.qpos.copy()
    for _ in range(10):
        mujoco.mj_step(m, d)
    wall = cpu = 0.0
    for _ in range(max(nworld, 1)):
        mujoco.mj_resetData(m, d)
        d.qpos[:] = q0
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(nstep):
            mujoco.mj_step(m, d)
        wall += time.perf_counter() - t0
        cpu += time.process_time() - c0
    n = nstep * max(nworld, 1)
    return {"steps_per_second": n / wall, "steps_per_cpu_second": n / max(cpu, 1e-9), "wall_s": wall,
            "contacts_end": int(d.ncon), "root_height_m": float(d.qpos[2])}


def bench_mujoco_warp(nworld: int, nstep: int, path: str | None = None) -> dict:
    """MuJoCo Warp on the GPU, same MJCF and dt, CUDA graph of the loop."""
    import mujoco
    import mujoco_warp as mjw

    mjm = mujoco.MjModel.from_xml_string(baseline_xml(path))
    mjd = mujoco.MjData(mjm)
    mjd.qpos[2] += DROP
    mujoco.mj_forward(mjm, mjd)
    m = mjw.put_model(mjm)
    d = mjw.put_data(mjm, mjd, nworld=nworld, nconmax=48, njmax=192)
    mjw.step(m, d)
    wp.synchronize()
    with wp.ScopedCapture() as cap:
        for _ in range(nstep):
            mjw.step(m, d)
    d2 = mjw.put_data(mjm, mjd, nworld=nworld, nconmax=48, njmax=192)
    with wp.ScopedCapture() as cap2:
        for _ in range(nstep):
            mjw.step(m, d2)
    wp.synchronize()
    t0 = time.perf_counter()
    wp.capture_launch(cap2.graph)
    wp.synchronize()
    wall = time.perf_counter() - t0
    del cap
    return {"steps_per_second": nworld * nstep / wall, "wall_s": wall}


def _stage_list(text: str) -> tuple[str, ...]:
    """--grouped's comma list, checked by builder.check_grouped_stages (argparse reports a bad name)."""
    try:
        return check_grouped_stages([x.strip() for x in text.split(",") if x.strip()])
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _run(args, scene: str | None) -> dict:
    """Ours and the baseline `args.repeat` times, one after the other (noise on a shared machine hits both
    alike); the figures are the medians, the ratio the median of the runs' ratios."""
    tree_parallel = {"auto": None, "on": True, "off": False}[args.tree_parallel]
    runs = []
    for k in range(max(args.repeat, 1)):
        ours = bench_ours(args.device, args.nworld, args.nstep, scene, tree_parallel, args.profile and k == 0,
                          pgs_groups=args.pgs != "world",
                          pgs_shared={"auto": None, "shared": True}.get(args.pgs, False),
                          branch_factor=args.factor == "branch",
                          concurrent_contacts=args.concurrent == "on", cpu_threads=args.cpu_threads,
                          block_dim=args.block_dim, register_cap=args.register_cap == "on",
                          grouped_stages=args.grouped)
        base = None
        if not args.no_baseline:
            if wp.get_device(args.device).is_cuda:
                base = bench_mujoco_warp(args.nworld, args.nstep, scene)
            else:
                base = bench_mujoco_c(args.nstep, scene, args.nworld)
        runs.append((ours, base))
    ours = dict(runs[0][0])
    ours["steps_per_second"] = float(np.median([o["steps_per_second"] for o, _ in runs]))
    ours["steps_per_cpu_second"] = float(np.median([o["steps_per_cpu_second"] for o, _ in runs]))
    dev = wp.get_device(args.device)
    out = {"benchmark": args.what, "device": str(dev), "device_name": dev.name,
           "nworld": args.nworld, "nstep": args.nstep, "dt": 1.0 / 120.0, "steps_per_second": ours["steps_per_second"],
           "ns_per_world_step": 1e9 / ours["steps_per_second"], "repeat": len(runs), "ours": ours}
    if args.no_baseline:
        out.update(baseline=None, baseline_steps_per_second=None, ratio=None)
        return out
    out["baseline"] = "mujoco_warp" if wp.get_device(args.device).is_cuda else "mujoco_c_1_thread"
    base = dict(runs[0][1])
    base["steps_per_second"] = float(np.median([b["steps_per_second"] for _, b in runs]))
    out["baseline_steps_per_second"] = base["steps_per_second"]
    out["baseline_detail"] = base
    out["ratio"] = float(np.median([o["steps_per_second"] / b["steps_per_second"] for o, b in runs]))
    if len(runs) > 1:
        out["ratios"] = [o["steps_per_second"] / b["steps_per_second"] for o, b in runs]
    if "steps_per_cpu_second" in base:
        # process CPU time: robust to other jobs sharing the cores, since both sides run on one thread
        cpu_ratios = [o["steps_per_cpu_second"] / b["steps_per_cpu_second"] for o, b in runs]
        out["ratio_cpu_time"] = float(np.median(cpu_ratios))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m warp_boxloco.bench", description=__doc__.splitlines()[0])
    parser.add_argument("what", choices=["physics", "contact"],
                        help="physics: humanoid standing; "
                             "contact: humanoid + 4 resting boxes (stack of 3 on a platform)")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--nworld", type=int, default=64)
    parser.add_argument("--nstep", type=int, default=120)
    parser.add_argument("--model", default=None, help="MJCF file (default: the shipped humanoid)")
    parser.add_argument("--no-baseline", action="store_true")
    parser.add_argument("--json", action="store_true", help="print only the JSON line")
    parser.add_argument("--tree-parallel", choices=["auto", "on", "off"], default="auto",
                        help="smooth dynamics one thread per body/dof and world (auto: on for CUDA)")
    parser.add_argument("--pgs", choices=["auto", "groups", "shared", "world"], default="auto",
                        help="PGS per independent row group (one thread each on the tree-parallel path; shared: "
                             "sweeping in GPU shared memory, SimOptions.pgs_shared; auto: shared on a GPU where a "
                             "world holds one row-group tree, as the standing humanoid) or per world")
    parser.add_argument("--factor", choices=["branch", "serial"], default="branch",
                        help="tree-parallel path: branch-parallel LTDL of the system matrix, or one thread per world")
    parser.add_argument("--concurrent", choices=["on", "off"], default="on",
                        help="GPU, tree-parallel Euler path: contact stages on a second stream beside the smooth "
                             "stages and the factor (SimOptions.concurrent_contacts)")
    parser.add_argument("--profile", action="store_true", help="also time every stage (ns per world-step)")
    parser.add_argument("--cpu-threads", type=int, default=1,
                        help="CPU threads of our step (SimOptions.cpu_threads; default 1, as the MuJoCo C baseline: "
                             "the ratio compares one core with one core)")
    parser.add_argument("--repeat", type=int, default=1,
                        help="run ours and the baseline this many times, alternating; report medians")
    parser.add_argument("--block-dim", type=int, default=0,
                        help="GPU threads per block of the step's launches (SimOptions.block_dim; 0: the kernel "
                             "modules' own, 64)")
    parser.add_argument("--grouped", default=(), type=_stage_list,
                        help="comma list of stages (trunk_rows) launched in blocks of one group "
                             "of 32 worlds' threads (SimOptions.grouped_stages)")
    parser.add_argument("--register-cap", choices=["on", "off"], default="on",
                        help="GPU: efc_a and the narrow phase from kernels capped at kernels.pipeline.REGISTER_CAP "
                             "registers a thread (SimOptions.register_cap)")
    args = parser.parse_args(argv)
    wp.config.quiet = True
    wp.init()
    scene = _scene_path(args.what, args.model)
    try:
        out = _run(args, scene)
    except MJCFError as exc:  # a malformed or missing --model: the message names the file, line and problem
        print(f"error: {exc}", file=sys.stderr)
        return 2
    finally:
        if scene != args.model:
            os.unlink(scene)
    if not args.json:
        ours = out["ours"]
        print(f"ours: {ours['steps_per_second']:.0f} steps/s on {out['device']} ({args.nworld} worlds)")
        for name, ns in ours.get("profile_ns_per_world_step", {}).items():
            print(f"  {name:16s} {ns:10.1f} ns per world-step")
        if out.get("baseline"):
            print(f"{out['baseline']}: {out['baseline_steps_per_second']:.0f} steps/s, ratio {out['ratio']:.2f}"
                  + (f" (by CPU time {out['ratio_cpu_time']:.2f})" if "ratio_cpu_time" in out else ""))
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
