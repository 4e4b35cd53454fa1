"""Task sequencer: current and goal arrangements -> moves -> a primitive path (walk, pick, carry, put, ...).

Moves follow blocks-world rules: only the top of a stack moves, a move puts objects where they end up
only once everything below them is final, and otherwise a clear, misplaced object is set aside on a free
platform. Up to `max_carry` objects that sit on each other in the same order in the goal travel as one
stack. Tower-of-Hanoi scenes (`task == "hanoi"`) use the recursive solution instead: one disk at a time,
never on a smaller one, 2^n - 1 moves.
"""

from __future__ import annotations

import copy
import dataclasses

import numpy as np

from warp_boxloco.planner.config import PlannerConfig
from warp_boxloco.planner.grid import PlanningError, carry_inflation, scene_footprints
from warp_boxloco.planner.motion import plan_motion
from warp_boxloco.scene import GROUND, Scene, check_scene, stacks

_SITE_TOL = 0.02  # [m] two stacks closer than this stand at the same site


@dataclasses.dataclass
class Site:
    """A place where one stack stands: on a platform or on the ground."""

    base: str
    xy: np.ndarray
    names: list[str]
    """Objects there now, bottom first."""

    @property
    def label(self) -> str:
        """Readable name: the platform, or ground@(x, y)."""
        return self.base if self.base != GROUND else f"{GROUND}@({self.xy[0]:.2f}, {self.xy[1]:.2f})"


@dataclasses.dataclass
class Move:
    """Move the top `objects` (bottom first) of site `src` onto site `dst`."""

    objects: list[str]
    src: int
    dst: int


@dataclasses.dataclass
class Step:
    """One primitive of the primitive path."""

    type: str
    """"walk", "pick", "carry" or "put"."""
    objects: list[str]
    """Objects picked, carried or put (bottom first); for a walk, the ones about to be picked."""
    waypoints: np.ndarray
    """(k, 3) x [m], y [m], heading [rad]: every 0.5 s for walk/carry, the stance for pick/put."""
    site: str = ""
    duration: float = 0.0
    trajectory: object | None = None
    targets: np.ndarray | None = None
    """(k, 3) where a put leaves the objects' centres [m] (None for other steps)."""

    @property
    def object(self) -> str:
        """The bottom object of `objects`."""
        return self.objects[0]

    def to_json(self) -> dict:
        """JSON-ready dict: type, object, objects, site, duration, waypoints."""
        return {
            "type": self.type,
            "object": self.object,
            "objects": list(self.objects),
            "site": self.site,
            "duration": round(float(self.duration), 6),
            "waypoints": np.round(self.waypoints, 6).tolist(),
            **({} if self.targets is None else {"targets": np.round(self.targets, 6).tolist()}),
        }


def _find_site(sites: list[Site], base: str, xy: np.ndarray) -> int:
    for i, s in enumerate(sites):
        if s.base == base and np.linalg.norm(s.xy - xy) < _SITE_TOL:
            return i
    sites.append(Site(base, np.asarray(xy, np.float64).copy(), []))
    return len(sites) - 1


def build_sites(scene: Scene) -> tuple[list[Site], dict[str, tuple[int, int]]]:
    """Sites of the current and goal stacks plus free platforms, and each object's goal (site, level)."""
    sites: list[Site] = []
    for st in stacks(scene):
        sites[_find_site(sites, st.base, st.xy)].names = list(st.names)
    goal: dict[str, tuple[int, int]] = {}
    for st in stacks(scene, goal=True):
        i = _find_site(sites, st.base, st.xy)
        for lvl, n in enumerate(st.names):
            goal[n] = (i, lvl)
    for p in scene.platforms:
        if not any(s.base == p.name for s in sites):
            sites.append(Site(p.name, p.center[:2].copy(), []))
    return sites, goal


def sequence_moves(scene: Scene, cfg: PlannerConfig) -> tuple[list[Site], list[Move]]:
    """Moves that turn the current arrangement into the goal one (blocks-world rules, or Hanoi).

    Args:
        scene: a checked scene.
        cfg: carry limits.

    Returns:
        The sites (in their initial state) and the moves.

    Raises:
        PlanningError: if the goal cannot be reached (e.g. no free platform to set objects aside).
    """
    sites, goal = build_sites(scene)
    if scene.task == "hanoi":
        return sites, hanoi_site_moves(scene, sites, goal)
    state = [list(s.names) for s in sites]
    where = {n: i for i, names in enumerate(state) for n in names}
    mass = {o.name: o.mass for o in scene.objects}
    height = {o.name: o.height for o in scene.objects}
    goal_stack: dict[int, list[str]] = {}
    for n, (i, _lvl) in sorted(goal.items(), key=lambda kv: kv[1][1]):
        goal_stack.setdefault(i, []).append(n)
    goal_sites = {i for i, _ in goal.values()}

    def final(n: str) -> bool:
        i, lvl = goal[n]
        return where[n] == i and state[i][: lvl + 1] == goal_stack[i][: lvl + 1]

    def ready(n: str) -> bool:  # n may go to its goal right now
        i, lvl = goal[n]
        return state[i] == goal_stack[i][:lvl]

    moves: list[Move] = []
    for _ in range(4 * len(goal) + 4):
        if all(final(n) for n in goal):
            return sites, moves
        tops = [names[-1] for names in state if names]
        best = None
        for i, names in enumerate(state):  # direct moves, largest group first
            for k in range(min(cfg.max_carry, len(names)), 0, -1):
                grp = names[-k:]
                if any(final(n) for n in grp) or not ready(grp[0]):
                    continue
                gi, lvl = goal[grp[0]]
                if goal_stack[gi][lvl : lvl + k] != grp or gi == i:
                    continue
                if sum(mass[n] for n in grp) > cfg.max_carry_mass or sum(height[n] for n in grp) > cfg.max_carry_height:
                    continue
                if best is None or k > len(best.objects):
                    best = Move(grp, i, gi)
                break
        if best is None:  # set a misplaced clear object aside
            for n in tops:
                if final(n):
                    continue
                i = where[n]
                free = [
                    j
                    for j, s in enumerate(sites)
                    if j != i and s.base != GROUND and not state[j] and j not in goal_sites
                ]
                if not free:  # borrow an empty goal site whose object is still buried
                    free = [j for j, s in enumerate(sites) if j != i and s.base != GROUND and not state[j]]
                if free:
                    j = min(free, key=lambda j: np.linalg.norm(sites[j].xy - sites[i].xy))
                    best = Move([n], i, j)
                    break
            if best is None:
                raise PlanningError(f"no free platform to set {tops} aside; add a platform to scene {scene.name!r}")
        k = len(best.objects)
        state[best.src] = state[best.src][:-k]
        state[best.dst] = state[best.dst] + best.objects
        for n in best.objects:
            where[n] = best.dst
        moves.append(best)
    raise PlanningError(f"scene {scene.name!r}: the sequencer did not converge")


def hanoi(n: int, src: int = 0, dst: int = 2, aux: int = 1) -> list[tuple[int, int, int]]:
    """The 2^n - 1 moves (disk, from, to) of the Tower of Hanoi; disk 0 is the smallest."""
    if n == 0:
        return []
    return [*hanoi(n - 1, src, aux, dst), (n - 1, src, dst), *hanoi(n - 1, aux, dst, src)]


def hanoi_site_moves(scene: Scene, sites: list[Site], goal: dict[str, tuple[int, int]]) -> list[Move]:
    """Hanoi moves for a scene whose disks (widest at the bottom) all move from one platform to another."""
    src = [i for i, s in enumerate(sites) if s.names]
    if len(src) != 1:
        raise PlanningError(f"hanoi scene {scene.name!r}: all disks must start in one stack")
    disks = sites[src[0]].names
    width = [scene.object(n).size[0] for n in disks]
    if any(a <= b for a, b in zip(width[:-1], width[1:], strict=False)):
        raise PlanningError(f"hanoi scene {scene.name!r}: disks must get narrower towards the top")
    dst = {goal[n][0] for n in disks}
    if len(dst) != 1 or any(goal[n][1] != lvl for lvl, n in enumerate(disks)):
        raise PlanningError(f"hanoi scene {scene.name!r}: the goal must be the same stack on another platform")
    d = dst.pop()
    aux = [i for i, s in enumerate(sites) if i not in (src[0], d) and s.base != GROUND]
    if not aux:
        raise PlanningError(f"hanoi scene {scene.name!r}: needs a third platform")
    n = len(disks)
    # hanoi() numbers disks from the smallest; our stacks list them from the bottom (largest).
    return [Move([disks[n - 1 - k]], a, b) for k, a, b in hanoi(n, src[0], d, aux[0])]


def plan_task(scene: Scene, cfg: PlannerConfig | None = None) -> list[Step]:
    """The primitive path of a scene: walk -> pick -> carry -> put -> walk ..., with waypoints.

    Args:
        scene: the task (checked with `check_scene` first).
        cfg: planner settings.

    Returns:
        Steps in order.

    Raises:
        SceneError: if the scene is inconsistent.
        PlanningError: naming the object if a pick or put stance cannot be reached.
    """
    cfg = cfg or PlannerConfig()
    check_scene(scene)
    sites, moves = sequence_moves(scene, cfg)
    goal = build_sites(scene)[1]
    work = copy.deepcopy(scene)
    pose = np.array([*scene.character.position[:2], scene.character.heading])
    steps: list[Step] = []
    state = [list(s.names) for s in sites]
    goal_of = {o.name: o for o in scene.objects}
    for mv in moves:
        src, dst = sites[mv.src], sites[mv.dst]
        carried = [work.object(n) for n in mv.objects]
        what = f"object {mv.objects[0]!r}"
        low = set(state[mv.src]) | {src.base}
        fps = scene_footprints(work, low=low)
        walk = plan_motion(work.bounds, fps, carry_inflation(cfg, []), pose, src.xy, cfg, cfg.max_speed, what)
        steps.append(
            Step("walk", mv.objects, walk.trajectory.waypoints, src.label, walk.trajectory.duration, walk.trajectory)
        )
        steps.append(Step("pick", mv.objects, walk.stance[None, :], src.label))
        state[mv.src] = state[mv.src][: -len(mv.objects)]
        low = set(state[mv.dst]) | {dst.base}
        fps = scene_footprints(work, exclude=set(mv.objects), low=low)
        if goal_of[mv.objects[0]].has_goal and goal[mv.objects[0]][0] == mv.dst:
            what = f"goal of object {mv.objects[0]!r}"
        carry = plan_motion(
            work.bounds, fps, carry_inflation(cfg, carried), walk.stance, dst.xy, cfg, cfg.carry_speed, what
        )
        steps.append(
            Step(
                "carry", mv.objects, carry.trajectory.waypoints, dst.label, carry.trajectory.duration, carry.trajectory
            )
        )
        steps.append(Step("put", mv.objects, carry.stance[None, :], dst.label))
        # Put the objects down: z from the top of the destination stack, goal orientation when final.
        z = _top(work, dst, state[mv.dst])
        below = state[mv.dst][-1] if state[mv.dst] else dst.base
        for obj in carried:
            obj.position = np.array([dst.xy[0], dst.xy[1], z + 0.5 * obj.height])
            if goal_of[obj.name].has_goal and np.allclose(goal_of[obj.name].goal_position[:2], dst.xy, atol=_SITE_TOL):
                obj.quat = goal_of[obj.name].goal_quat.copy()
            obj.support = below
            below, z = obj.name, z + obj.height
        steps[-1].targets = np.array([o.position for o in carried])
        state[mv.dst] = state[mv.dst] + mv.objects
        pose = carry.stance
    return steps


def _top(scene: Scene, site: Site, names: list[str]) -> float:
    """Height of the top of the stack `names` at `site` [m]."""
    base = 0.0 if site.base == GROUND else scene.platform(site.base).top
    return base + sum(scene.object(n).height for n in names)
