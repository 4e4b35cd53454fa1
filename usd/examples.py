"""Example scenes (plain `warp_boxloco.scene.Scene` objects): rearrange, stack, hanoi and cylinders."""

from __future__ import annotations

import numpy as np

from warp_boxloco.scene import GROUND, CharacterStart, Scene, SceneObject, StaticBox, yaw_quat

KINDS = ("rearrange", "stack", "hanoi", "cylinders")
"""Names accepted by `example_scene`."""

PLATFORM_SIZE = np.array([0.45, 0.45, 0.5])
"""Default pedestal: 0.45 m square, 0.5 m tall (the paper's default put-down height)."""


def pedestal(name: str, x: float, y: float, height: float = 0.5, width: float = 0.45) -> StaticBox:
    """A square platform standing on the ground."""
    return StaticBox(name, [x, y, 0.5 * height], [width, width, height])


def on(
    obj: SceneObject, support: StaticBox | SceneObject | None, xy=None, yaw: float = 0.0, goal: bool = False
) -> None:
    """Place `obj` (or its goal when goal=True) on a platform, on another object (its goal or pose) or the ground."""
    if support is None:
        top, name, xy = 0.0, GROUND, xy
    elif isinstance(support, StaticBox):
        top, name = support.top, support.name
        xy = support.center[:2] if xy is None else xy
    else:
        pos = support.goal_position if goal else support.position
        top, name, xy = pos[2] + 0.5 * support.height, support.name, pos[:2]
    pos = np.array([xy[0], xy[1], top + 0.5 * obj.height])
    if goal:
        obj.goal_position, obj.goal_quat, obj.goal_support = pos, yaw_quat(yaw), name
    else:
        obj.position, obj.quat, obj.support = pos, yaw_quat(yaw), name


def _box(name: str, size: float | tuple = 0.4, mass: float = 2.0, shape: str = "box") -> SceneObject:
    s = np.broadcast_to(np.asarray(size, np.float64), (3,)).copy()
    return SceneObject(name, shape, s, mass, np.zeros(3), yaw_quat(0.0))


def _walls() -> list[StaticBox]:
    """Clutter of the default room: two tall shelves, a low bench and a pillar."""
    return [
        StaticBox("shelf_0", [0.0, 1.2, 0.9], [0.4, 2.0, 1.8]),
        StaticBox("shelf_1", [1.6, -1.6, 0.9], [2.0, 0.4, 1.8], yaw=0.3),
        StaticBox("bench_0", [-1.5, -1.8, 0.25], [1.2, 0.4, 0.5]),
        StaticBox("pillar_0", [2.2, 1.4, 1.25], [0.35, 0.35, 2.5]),
    ]


def example_scene(kind: str = "rearrange") -> Scene:
    """Build an example scene.

    Args:
        kind: "rearrange" (three boxes among obstacles, the default), "stack" (three boxes into one
            stack), "hanoi" (three disks on three pegs) or "cylinders" (three cylinders to rearrange).

    Returns:
        A scene that passes `check_scene`.
    """
    start = CharacterStart([-3.0, 0.0, 0.955], heading=0.0)
    bounds = np.array([[-4.0, -4.0], [4.0, 4.0]])
    if kind in ("rearrange", "cylinders"):
        plats = [
            pedestal(f"platform_{i}", x, y)
            for i, (x, y) in enumerate([(-1.5, 2.5), (-1.8, -0.5), (0.8, -0.2), (3.0, 2.8), (3.0, -0.4), (-0.2, -3.0)])
        ]
        shape = "box" if kind == "rearrange" else "cylinder"
        objs = [
            _box(f"{shape}_{i}", (0.4, 0.4, h), m, shape)
            for i, (h, m) in enumerate([(0.4, 2.0), (0.3, 1.5), (0.35, 1.0)])
        ]
        for o, src, dst in zip(objs, plats[:3], plats[3:], strict=False):
            on(o, src)
            on(o, dst, goal=True, yaw=0.0)
        return Scene(kind, objs, plats, _walls(), start, bounds, "rearrange")
    if kind == "stack":
        plats = [
            pedestal(f"platform_{i}", x, y)
            for i, (x, y) in enumerate([(-1.5, 2.5), (-1.8, -0.5), (0.8, -0.2), (3.0, 2.8)])
        ]
        objs = [_box(f"box_{i}", (0.4, 0.4, 0.3), 1.0 + 0.5 * i) for i in range(3)]
        for o, src in zip(objs, plats[:3], strict=False):
            on(o, src)
        on(objs[0], plats[3], goal=True)
        on(objs[1], objs[0], goal=True)
        on(objs[2], objs[1], goal=True)
        return Scene(kind, objs, plats, _walls(), start, bounds, "rearrange")
    if kind == "hanoi":
        plats = [pedestal(f"peg_{i}", x, 0.0, height=0.4, width=0.6) for i, x in enumerate([-1.0, 0.5, 2.0])]
        disks = [_box(f"disk_{i}", (d, d, 0.12), 1.0, "cylinder") for i, d in enumerate([0.55, 0.45, 0.35])]
        below_now, below_goal = plats[0], plats[2]
        for d in disks:
            on(d, below_now)
            on(d, below_goal, goal=True)
            below_now = below_goal = d
            below_goal = d
        return Scene(kind, disks, plats, [], CharacterStart([-2.5, -1.5, 0.955], 0.0), bounds, "hanoi")
    raise ValueError(f"unknown example scene kind {kind!r}; choose one of {KINDS}")
