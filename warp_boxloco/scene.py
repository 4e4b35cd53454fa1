"""The project's plain scene type (numpy only): movable objects, platforms, obstacles, goals and stacks.

`usd.scene` reads and writes it as a UsdPhysics stage; the planner and task sequencer consume it.
World frame: Z up, x forward, y left; metres, kilograms, radians. Quaternions are (w, x, y, z).

Stacking is explicit: every object names what it rests on (`support`, and `goal_support` for the goal
arrangement): another object's name, a platform's name or `GROUND`. `check_scene` verifies that these
names agree with the geometry, so a scene can be trusted by the sequencer.
"""

from __future__ import annotations

import dataclasses

import numpy as np

GROUND = "ground"
"""Support name of objects standing on the ground plane z = 0."""

SHAPES = ("box", "cylinder")
"""Shapes of movable objects."""

_SUPPORT_TOL = 0.01  # [m] how far an object's bottom may float above / sink into its support


class SceneError(ValueError):
    """A scene that is inconsistent or physically impossible; the message names the object and the problem."""


def yaw_quat(yaw: float) -> np.ndarray:
    """Quaternion (w, x, y, z) of a rotation by `yaw` [rad] about +z."""
    return np.array([np.cos(yaw / 2.0), 0.0, 0.0, np.sin(yaw / 2.0)])


def quat_yaw(q: np.ndarray) -> float:
    """Heading [rad] of the body x axis of quaternion q (w, x, y, z), projected on the ground plane."""
    w, x, y, z = (float(v) for v in q)
    return float(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


def _is_upright(q: np.ndarray, tol: float = 1e-6) -> bool:
    """True if q is a pure rotation about z (so the local z axis stays vertical)."""
    return abs(float(q[1])) < tol and abs(float(q[2])) < tol


@dataclasses.dataclass
class StaticBox:
    """A static box collider: a platform (things may be put on it) or an obstacle (to walk around)."""

    name: str
    center: np.ndarray
    """Centre of the box in the world [m], (3,)."""
    size: np.ndarray
    """Full extents along the box's local x, y, z [m], (3,)."""
    yaw: float = 0.0
    """Rotation about +z [rad]."""

    def __post_init__(self) -> None:
        self.center = np.asarray(self.center, dtype=np.float64).reshape(3)
        self.size = np.asarray(self.size, dtype=np.float64).reshape(3)
        self.yaw = float(self.yaw)

    @property
    def top(self) -> float:
        """Height of the top face [m]."""
        return float(self.center[2] + 0.5 * self.size[2])


@dataclasses.dataclass
class SceneObject:
    """A movable rigid object (box or upright cylinder) with its current and goal pose."""

    name: str
    shape: str
    """"box" or "cylinder" (axis along local z)."""
    size: np.ndarray
    """Full extents along local x, y, z [m], (3,); a cylinder has size (2r, 2r, height)."""
    mass: float
    """[kg]"""
    position: np.ndarray
    """Centre in the world [m], (3,)."""
    quat: np.ndarray
    """Orientation (w, x, y, z), (4,)."""
    support: str | None = GROUND
    """What it rests on now: an object name, a platform name or GROUND (None: `infer_supports` finds it)."""
    goal_position: np.ndarray | None = None
    """Goal centre [m], (3,), or None if the object may stay where it is."""
    goal_quat: np.ndarray | None = None
    """Goal orientation (w, x, y, z), (4,)."""
    goal_support: str | None = None
    """What it rests on in the goal arrangement (None: `infer_supports` finds it)."""

    def __post_init__(self) -> None:
        self.size = np.asarray(self.size, dtype=np.float64).reshape(3)
        self.position = np.asarray(self.position, dtype=np.float64).reshape(3)
        self.quat = np.asarray(self.quat, dtype=np.float64).reshape(4)
        self.mass = float(self.mass)
        if self.goal_position is not None:
            self.goal_position = np.asarray(self.goal_position, dtype=np.float64).reshape(3)
            self.goal_quat = (
                np.array([1.0, 0, 0, 0])
                if self.goal_quat is None
                else np.asarray(self.goal_quat, np.float64).reshape(4)
            )

    @property
    def has_goal(self) -> bool:
        """True if the object has a goal pose."""
        return self.goal_position is not None

    @property
    def height(self) -> float:
        """Vertical extent [m] (objects stay upright)."""
        return float(self.size[2])


@dataclasses.dataclass
class CharacterStart:
    """Where the character starts: root position, heading, and optionally a full MuJoCo qpos."""

    position: np.ndarray
    """Root (pelvis) position [m], (3,)."""
    heading: float = 0.0
    """Facing direction about +z [rad], 0 = +x."""
    qpos: np.ndarray | None = None
    """Full generalized coordinates (nq,), or None for the rest pose placed at position/heading."""

    def __post_init__(self) -> None:
        self.position = np.asarray(self.position, dtype=np.float64).reshape(3)
        self.heading = float(self.heading)
        if self.qpos is not None:
            self.qpos = np.asarray(self.qpos, dtype=np.float64).reshape(-1)


@dataclasses.dataclass
class Scene:
    """A rearrangement task: objects with current and goal poses among platforms and obstacles."""

    name: str
    objects: list[SceneObject]
    platforms: list[StaticBox]
    obstacles: list[StaticBox]
    character: CharacterStart
    bounds: np.ndarray = dataclasses.field(default_factory=lambda: np.array([[-5.0, -5.0], [5.0, 5.0]]))
    """Walkable area [[xmin, ymin], [xmax, ymax]] [m]."""
    task: str = "rearrange"
    """"rearrange" (any legal stacking moves) or "hanoi" (one disk at a time, never on a smaller one)."""

    def __post_init__(self) -> None:
        self.bounds = np.asarray(self.bounds, dtype=np.float64).reshape(2, 2)

    def object(self, name: str) -> SceneObject:
        """The object called `name` (SceneError if there is none)."""
        for o in self.objects:
            if o.name == name:
                return o
        raise SceneError(f"scene {self.name!r}: no object {name!r}")

    def platform(self, name: str) -> StaticBox:
        """The platform called `name` (SceneError if there is none)."""
        for p in self.platforms:
            if p.name == name:
                return p
        raise SceneError(f"scene {self.name!r}: no platform {name!r}")


def _footprint_inside(xy: np.ndarray, box: StaticBox, margin: float = 0.0) -> bool:
    """True if point xy lies inside the box's ground footprint grown by `margin`."""
    c, s = np.cos(box.yaw), np.sin(box.yaw)
    d = xy - box.center[:2]
    local = np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1]])
    return bool(np.all(np.abs(local) <= 0.5 * box.size[:2] + margin))


def footprint_radius(obj: SceneObject) -> float:
    """Radius [m] of the object's ground footprint's circumcircle."""
    if obj.shape == "cylinder":
        return float(0.5 * max(obj.size[0], obj.size[1]))
    return float(0.5 * np.hypot(obj.size[0], obj.size[1]))


def _check_support(scene: Scene, obj: SceneObject, pos: np.ndarray, support: str, which: str, goal: bool) -> None:
    """Raise SceneError if `obj` placed at `pos` does not rest on `support`."""
    bottom = pos[2] - 0.5 * obj.height
    if support == GROUND:
        top, inside = 0.0, True
    elif any(p.name == support for p in scene.platforms):
        plat = scene.platform(support)
        top, inside = plat.top, _footprint_inside(pos[:2], plat)
    elif any(o.name == support for o in scene.objects):
        below = scene.object(support)
        below_pos = below.goal_position if goal else below.position
        if below_pos is None:
            raise SceneError(
                f"scene {scene.name!r}: object {obj.name!r} {which} rests on {support!r}, which has no goal"
            )
        top = below_pos[2] + 0.5 * below.height
        inside = bool(np.linalg.norm(pos[:2] - below_pos[:2]) <= 0.5 * min(below.size[0], below.size[1]))
    else:
        raise SceneError(f"scene {scene.name!r}: object {obj.name!r} {which} rests on unknown {support!r}")
    if abs(bottom - top) > _SUPPORT_TOL or not inside:
        raise SceneError(
            f"scene {scene.name!r}: object {obj.name!r} {which} at {np.round(pos, 3).tolist()} does not rest on "
            f"{support!r} (bottom {bottom:.3f} m, support top {top:.3f} m, centred over it: {inside})"
        )


def _support_chain(scene: Scene, name: str, goal: bool) -> list[str]:
    """Names from `name` down to its base (platform or GROUND); SceneError on a cycle."""
    chain, seen = [name], {name}
    while True:
        o = scene.object(chain[-1])
        nxt = o.goal_support if goal else o.support
        if nxt is None:
            nxt = o.support
        if nxt in seen:
            raise SceneError(f"scene {scene.name!r}: support cycle through {sorted(seen)}")
        chain.append(nxt)
        if not any(x.name == nxt for x in scene.objects):
            return chain
        seen.add(nxt)


def infer_supports(scene: Scene) -> None:
    """Fill unset supports (`support`/`goal_support` = None) from the geometry, in place.

    An object rests on the platform or object whose top is within 1 cm of its bottom and whose
    footprint holds its centre, else on the ground if its bottom is at z = 0. Goals are matched against
    platforms and other goals (and objects without a goal).
    """
    for goal in (False, True):
        for o in scene.objects:
            if (goal and (not o.has_goal or o.goal_support is not None)) or (not goal and o.support is not None):
                continue
            pos = o.goal_position if goal else o.position
            bottom = pos[2] - 0.5 * o.height
            found = GROUND if abs(bottom) <= _SUPPORT_TOL else None
            for p in scene.platforms:
                if abs(bottom - p.top) <= _SUPPORT_TOL and _footprint_inside(pos[:2], p):
                    found = p.name
            for b in scene.objects:
                bpos = b.goal_position if goal and b.has_goal else b.position
                if b is not o and abs(bottom - (bpos[2] + 0.5 * b.height)) <= _SUPPORT_TOL:
                    if np.linalg.norm(pos[:2] - bpos[:2]) <= 0.5 * min(b.size[0], b.size[1]):
                        found = b.name
            if found is None:
                where = "goal" if goal else "start"
                raise SceneError(
                    f"scene {scene.name!r}: object {o.name!r} {where} rests on nothing (bottom {bottom:.3f} m)"
                )
            if goal:
                o.goal_support = found
            else:
                o.support = found


def _check_finite(scene: Scene) -> None:
    """NaN or infinite numbers anywhere in a scene: every comparison with them is false, so without this a NaN
    goal would pass the geometric checks below and reach the planner."""
    def bad(*values: object) -> bool:
        return any(v is not None and not np.all(np.isfinite(np.asarray(v, dtype=float))) for v in values)

    if bad(scene.bounds):
        raise SceneError(f"scene {scene.name!r}: bounds {np.asarray(scene.bounds).tolist()} are not finite")
    for box in [*scene.platforms, *scene.obstacles]:
        if bad(box.center, box.size, box.yaw):
            raise SceneError(f"scene {scene.name!r}: collider {box.name!r} has a non-finite centre, size or yaw "
                             f"({np.asarray(box.center).tolist()}, {np.asarray(box.size).tolist()}, {box.yaw})")
    for o in scene.objects:
        for what, value in (("position", o.position), ("orientation", o.quat), ("size", o.size), ("mass", o.mass),
                            ("goal position", o.goal_position), ("goal orientation", o.goal_quat)):
            if bad(value):
                raise SceneError(f"scene {scene.name!r}: object {o.name!r} {what} {np.asarray(value).tolist()} "
                                 "is not finite")
    c = scene.character
    if bad(c.position, c.heading, c.qpos):
        raise SceneError(f"scene {scene.name!r}: character start (position {np.asarray(c.position).tolist()}, "
                         f"heading {c.heading}, qpos) is not finite")


def check_scene(scene: Scene) -> None:
    """Raise SceneError on the first physical inconsistency of a scene.

    Checks: unique names, finite numbers everywhere, positive sizes and masses, upright objects, supports that match the geometry
    (current and goal), goals not inside obstacles, goal supports resolving to a platform or the ground,
    at most one object on each object, and the character start inside the bounds and outside obstacles.

    Args:
        scene: the scene to check.

    Raises:
        SceneError: naming the object or collider and the problem.
    """
    names = [x.name for x in [*scene.objects, *scene.platforms, *scene.obstacles]]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup or GROUND in names:
        raise SceneError(f"scene {scene.name!r}: duplicate or reserved names {dup or [GROUND]}")
    _check_finite(scene)
    for o in scene.objects:
        if o.support is None or (o.has_goal and o.goal_support is None):
            raise SceneError(f"scene {scene.name!r}: object {o.name!r} has no support; call infer_supports first")
    for box in [*scene.platforms, *scene.obstacles]:
        if not np.all(np.isfinite(box.size)) or np.any(box.size <= 0):
            raise SceneError(f"scene {scene.name!r}: collider {box.name!r} has non-positive size {box.size.tolist()}")
    for o in scene.objects:
        if o.shape not in SHAPES:
            raise SceneError(f"scene {scene.name!r}: object {o.name!r} has unknown shape {o.shape!r}")
        if not np.all(np.isfinite(o.size)) or np.any(o.size <= 0):
            raise SceneError(f"scene {scene.name!r}: object {o.name!r} has non-positive size {o.size.tolist()}")
        if not np.isfinite(o.mass) or o.mass <= 0:
            raise SceneError(f"scene {scene.name!r}: object {o.name!r} has non-positive or missing mass {o.mass}")
        if not _is_upright(o.quat) or (o.has_goal and not _is_upright(o.goal_quat)):
            raise SceneError(f"scene {scene.name!r}: object {o.name!r} is not upright (only yaw rotations allowed)")
    for goal in (False, True):
        below_count: dict[str, str] = {}
        for o in scene.objects:
            pos = o.goal_position if goal and o.has_goal else o.position
            sup = o.goal_support if goal and o.has_goal else o.support
            which = "goal" if goal and o.has_goal else "start"
            if goal and not o.has_goal and any(x.has_goal and x.goal_support == o.name for x in scene.objects):
                raise SceneError(f"scene {scene.name!r}: a goal rests on {o.name!r}, which has no goal of its own")
            _check_support(scene, o, pos, sup, which, goal and o.has_goal)
            if sup in below_count and any(sup == x.name for x in scene.objects):
                raise SceneError(f"scene {scene.name!r}: {o.name!r} and {below_count[sup]!r} both rest on {sup!r}")
            below_count[sup] = o.name
            chain = _support_chain(scene, o.name, goal and o.has_goal)
            if goal and o.has_goal:
                for obs in scene.obstacles:
                    if _footprint_inside(pos[:2], obs, margin=0.0) and pos[2] - 0.5 * o.height < obs.top:
                        raise SceneError(
                            f"scene {scene.name!r}: goal of object {o.name!r} lies inside obstacle {obs.name!r}"
                        )
                if chain[-1] != GROUND and not any(p.name == chain[-1] for p in scene.platforms):
                    raise SceneError(f"scene {scene.name!r}: goal of {o.name!r} is not on a platform or the ground")
    lo, hi = scene.bounds
    p = scene.character.position
    if not (lo[0] <= p[0] <= hi[0] and lo[1] <= p[1] <= hi[1]):
        raise SceneError(f"scene {scene.name!r}: character start {p[:2].tolist()} is outside the bounds")
    for obs in [*scene.obstacles, *scene.platforms]:
        if _footprint_inside(p[:2], obs):
            raise SceneError(f"scene {scene.name!r}: character starts inside {obs.name!r}")


@dataclasses.dataclass
class Stack:
    """Objects resting on each other at one place, bottom first."""

    base: str
    """Platform name or GROUND."""
    xy: np.ndarray
    """Ground-plane position of the bottom object's centre [m], (2,)."""
    names: list[str]


def stacks(scene: Scene, goal: bool = False) -> list[Stack]:
    """Stacks of the current (or goal) arrangement, each bottom to top.

    Objects without a goal keep their current place in the goal arrangement.

    Args:
        scene: a scene that passed `check_scene`.
        goal: False for the current arrangement, True for the goal one.

    Returns:
        One Stack per object that rests directly on a platform or the ground.
    """
    on, pos = {}, {}
    for o in scene.objects:
        use_goal = goal and o.has_goal
        on[o.name] = o.goal_support if use_goal else o.support
        pos[o.name] = o.goal_position if use_goal else o.position
    result = []
    for o in scene.objects:
        if on[o.name] in on:  # rests on an object: not a stack bottom
            continue
        names, top = [o.name], o.name
        while True:
            above = [n for n, s in on.items() if s == top]
            if not above:
                break
            top = above[0]
            names.append(top)
        result.append(Stack(on[o.name], pos[o.name][:2].copy(), names))
    return result
