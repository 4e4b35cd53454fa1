"""Plan an example (or given) scene and export a kinematic preview of the plan.

    python -m usd.demo [--kind rearrange|stack|hanoi|cylinders | --scene S.usda [--goals G.usda]] --out DIR
                       [--no-video]

Writes DIR/scene.usda, plan.json, anim.usd (Xform animation), anim.skel.usd, anim.bvh, preview.mp4 and
preview.png. The character is its rest pose carried along the planned waypoints (the motion itself is
the job of the diffusion model and the policies); objects ride in front of it between pick and put.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

from warp_boxloco.recording import Recording, scene_shapes, shapes_from_spec
from warp_boxloco.scene import Scene

HOLD_S = 1.0  # [s] standing still for each pick and put


def _yaw_quat(h: np.ndarray) -> np.ndarray:
    return np.stack([np.cos(h / 2), np.zeros_like(h), np.zeros_like(h), np.sin(h / 2)], axis=-1)


def plan_recording(scene: Scene, fps: float = 30.0, cfg=None) -> tuple[Recording, list]:
    """Plan `scene` and turn the plan into a recording of the rest-pose character and the objects.

    Returns:
        The recording and the planner's steps.
    """
    from warp_boxloco.mjcf import load_spec
    from warp_boxloco.motion import quat as Q
    from warp_boxloco.motion.skeleton import fk, humanoid_skeleton
    from warp_boxloco.planner import PlannerConfig, plan_task
    from warp_boxloco.planner.grid import carry_distance

    cfg = cfg or PlannerConfig()
    steps = plan_task(scene, cfg)
    names, parents, shapes = shapes_from_spec(load_spec())
    skel = humanoid_skeleton()
    rest_pos, rest_quat = fk(
        skel,
        np.array([0, 0, skel.root_rest_height]),
        np.array([1.0, 0, 0, 0]),
        np.tile(np.array([1.0, 0, 0, 0]), (skel.njoint, 1)),
    )
    onames, oshapes, statics = scene_shapes(scene)
    obj_pos = {o.name: o.position.copy() for o in scene.objects}
    obj_quat = {o.name: o.quat.copy() for o in scene.objects}
    heights = {o.name: o.height for o in scene.objects}
    frames_root, frames_obj = [], []  # (x, y, heading) and {name: (pos, quat)} per frame
    carried: list[str] = []
    pose = np.array([*scene.character.position[:2], scene.character.heading])
    dt = 1.0 / fps

    def carry_pose(root: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        z = cfg.carry_bottom + sum(heights[n] for n in carried[:k]) + 0.5 * heights[carried[k]]
        c, s = np.cos(root[2]), np.sin(root[2])
        d = max(carry_distance(cfg, scene.object(n)) for n in carried)  # the stack is held as one
        return np.array([root[0] + d * c, root[1] + d * s, z]), _yaw_quat(np.array(root[2]))

    def emit(root: np.ndarray, moving: dict[str, tuple[np.ndarray, np.ndarray]] | None = None) -> None:
        cur = {n: (obj_pos[n], obj_quat[n]) for n in onames}
        for k, n in enumerate(carried):
            cur[n] = carry_pose(root, k)
        cur.update(moving or {})
        frames_root.append(root.copy())
        frames_obj.append(cur)

    for st in steps:
        if st.type in ("walk", "carry"):
            tr = st.trajectory
            for t in np.arange(0.0, tr.duration, dt):
                pose = np.array(
                    [np.interp(t, tr.t, tr.xy[:, 0]), np.interp(t, tr.t, tr.xy[:, 1]), np.interp(t, tr.t, tr.heading)]
                )
                emit(pose)
            pose = np.array([*tr.xy[-1], tr.heading[-1]])
        else:  # pick / put: the objects glide between the platform and the arms
            n_hold = int(round(HOLD_S * fps))
            if st.type == "pick":
                start = {n: obj_pos[n].copy() for n in st.objects}
                carried = list(st.objects)
                goal = {n: carry_pose(pose, k)[0] for k, n in enumerate(carried)}
            else:
                start = {n: carry_pose(pose, k)[0] for k, n in enumerate(carried)}
                goal = {n: st.targets[k] for k, n in enumerate(carried)}
                carried = []
            for i in range(n_hold):
                s = (i + 1) / n_hold
                emit(pose, {n: ((1 - s) * start[n] + s * goal[n], obj_quat[n]) for n in st.objects})
            if st.type == "put":
                for n in st.objects:
                    obj_pos[n] = goal[n]
    root = np.array(frames_root)  # (T, 3)
    q_root = _yaw_quat(root[:, 2])  # (T, 4)
    body_pos = Q.rotate(q_root[:, None], rest_pos[None]) + np.column_stack([root[:, :2], np.zeros(len(root))])[:, None]
    body_quat = Q.mul(q_root[:, None], rest_quat[None])
    opos = np.array([[f[n][0] for n in onames] for f in frames_obj]).reshape(len(root), len(onames), 3)
    oquat = np.array([[f[n][1] for n in onames] for f in frames_obj]).reshape(len(root), len(onames), 4)
    paths = []  # the smoothed paths, every ~5 cm
    for s in steps:
        if s.type in ("walk", "carry"):
            xy = s.trajectory.xy[::5]
            paths.append(np.column_stack([xy, np.full(len(xy), 0.01)]))
    rec = Recording(
        fps, names, parents, body_pos, body_quat, shapes, onames, opos, oquat, oshapes, statics, paths, scene.name
    )
    return rec, steps


def main(argv: list[str] | None = None) -> int:
    """Command line; prints one JSON object on the last line."""
    from usd.animation import write_animation, write_skel_animation
    from usd.bvh import write_recording_bvh
    from usd.examples import KINDS, example_scene
    from usd.scene import read_scene, write_scene
    from warp_boxloco.planner.grid import PlanningError
    from warp_boxloco.scene import SceneError

    ap = argparse.ArgumentParser(prog="python -m usd.demo", description=__doc__.splitlines()[0])
    ap.add_argument("--kind", default="rearrange", choices=KINDS)
    ap.add_argument("--scene", default=None, help="plan this stage instead of an example")
    ap.add_argument("--goals", default=None, help="with --scene: a stage of the goal arrangement (same box names)")
    ap.add_argument("--out", required=True, help="output folder")
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--no-video", action="store_true")
    args = ap.parse_args(argv)
    if args.goals and not args.scene:
        ap.error("--goals needs --scene")
    try:
        scene = read_scene(args.scene, goals=args.goals) if args.scene else example_scene(args.kind)
        rec, steps = plan_recording(scene, args.fps)
    except (SceneError, PlanningError) as e:  # name the stage where the message does not (a planning error)
        where = args.scene if args.scene and args.scene not in str(e) else None
        print(f"error: {where}: {e}" if where else f"error: {e}", file=sys.stderr)
        return 2
    os.makedirs(args.out, exist_ok=True)
    write_scene(scene, os.path.join(args.out, "scene.usda"))
    with open(os.path.join(args.out, "plan.json"), "w") as f:
        json.dump({"primitives": [s.to_json() for s in steps]}, f)
    anim = os.path.join(args.out, "anim.usd")
    write_animation(rec, anim)
    write_skel_animation(rec, os.path.join(args.out, "anim.skel.usd"))
    write_recording_bvh(rec, os.path.join(args.out, "anim.bvh"))
    rec.save(os.path.join(args.out, "recording.npz"))
    info = {"out": args.out, "frames": rec.num_frames, "moves": sum(s.type == "pick" for s in steps)}
    if not args.no_video:
        from usd.preview import render

        info["png"] = render(anim, os.path.join(args.out, "preview.png"), progress=False)
        info["mp4"] = render(anim, os.path.join(args.out, "preview.mp4"))
    print(json.dumps(info))
    return 0


if __name__ == "__main__":
    sys.exit(main())
