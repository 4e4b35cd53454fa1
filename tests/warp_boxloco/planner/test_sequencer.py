"""Task sequencer: blocks-world moves on hand-made cases, Tower of Hanoi, and the primitive path."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from warp_boxloco.planner.config import PlannerConfig
from warp_boxloco.planner.grid import PlanningError
from warp_boxloco.planner.sequencer import hanoi, plan_task, sequence_moves
from warp_boxloco.scene import CharacterStart, Scene, SceneObject, StaticBox, stacks

CFG = PlannerConfig()
PLATFORM_XY = {"P1": (-1.5, 1.5), "P2": (1.5, 1.5), "P3": (0.0, -1.5), "P4": (1.5, -1.5)}


def _scene(start: dict[str, list[str]], goal: dict[str, list[str]], widths=None, task="rearrange", obstacles=()):
    """Platforms P1..P4 (0.5 m tall); `start`/`goal` map a platform to its stack (bottom first)."""
    plats = [StaticBox(n, [x, y, 0.25], [0.6, 0.6, 0.5]) for n, (x, y) in PLATFORM_XY.items()]
    top = {p.name: p.top for p in plats}
    objs = {}
    for base, names in start.items():
        z, below = top[base], base
        for n in names:
            w = 0.4 if widths is None else widths[n]
            o = SceneObject(
                n,
                "box" if widths is None else "cylinder",
                [w, w, 0.25],
                1.0,
                [*PLATFORM_XY[base], z + 0.125],
                [1, 0, 0, 0],
                below,
            )
            objs[n], z, below = o, z + 0.25, n
    for base, names in goal.items():
        z, below = top[base], base
        for n in names:
            objs[n].goal_position, objs[n].goal_quat, objs[n].goal_support = (
                np.array([*PLATFORM_XY[base], z + 0.125]),
                np.array([1.0, 0, 0, 0]),
                below,
            )
            z, below = z + 0.25, n
    return Scene(
        "test",
        list(objs.values()),
        plats,
        list(obstacles),
        CharacterStart([0, 0, 0.95]),
        np.array([[-3.0, -3.0], [3.0, 3.0]]),
        task,
    )


def _simulate(scene: Scene, cfg: PlannerConfig = CFG, hanoi_rule: bool = False) -> tuple[list, dict]:
    """Replay the moves with blocks-world rules and return them and the final stacks per site label."""
    sites, moves = sequence_moves(scene, cfg)
    state = {s.label: list(s.names) for s in sites}
    for mv in moves:
        src, dst = sites[mv.src].label, sites[mv.dst].label
        k = len(mv.objects)
        assert state[src][-k:] == mv.objects, "only the top of a stack may move"
        assert k <= cfg.max_carry
        if hanoi_rule and state[dst]:
            assert scene.object(state[dst][-1]).size[0] > scene.object(mv.objects[0]).size[0], "larger on smaller"
        state[src] = state[src][:-k]
        state[dst] = state[dst] + mv.objects
    return moves, {k: v for k, v in state.items() if v}


def _goal_stacks(scene: Scene) -> dict:
    return {st.base: st.names for st in stacks(scene, goal=True)}


def test_unstack_and_restack_in_reverse_order():
    """A stack a,b,c restacked as c,b,a elsewhere takes three single moves, top first."""
    s = _scene({"P1": ["a", "b", "c"]}, {"P2": ["c", "b", "a"]})
    moves, final = _simulate(s)
    assert [m.objects for m in moves] == [["c"], ["b"], ["a"]]
    assert final == _goal_stacks(s) == {"P2": ["c", "b", "a"]}


def test_restack_same_order_carries_the_stack_at_once():
    """Moving a stack in the same order is one move carrying 3 boxes; with max_carry 2 it needs a buffer."""
    s = _scene({"P1": ["a", "b", "c"]}, {"P2": ["a", "b", "c"]})
    moves, final = _simulate(s)
    assert [m.objects for m in moves] == [["a", "b", "c"]] and final == {"P2": ["a", "b", "c"]}
    cfg2 = dataclasses.replace(CFG, max_carry=2)
    moves, final = _simulate(s, cfg2)
    assert [m.objects for m in moves] == [["c"], ["a", "b"], ["c"]] and final == {"P2": ["a", "b", "c"]}


def test_swap_two_boxes_through_a_third_platform():
    """Swapping the boxes of two platforms sets one aside on a free platform: three moves."""
    s = _scene({"P1": ["a"], "P2": ["b"]}, {"P1": ["b"], "P2": ["a"]})
    moves, final = _simulate(s)
    assert len(moves) == 3 and final == {"P1": ["b"], "P2": ["a"]}
    aside = moves[0]
    assert len(aside.objects) == 1 and moves[2].objects == aside.objects  # the one set aside comes back last


def test_swap_without_a_free_platform_is_a_clear_error():
    """With every platform taken, the sequencer says it needs one more platform."""
    s = _scene({"P1": ["a"], "P2": ["b"], "P3": ["c"], "P4": ["d"]}, {"P1": ["b"], "P2": ["a"]})
    with pytest.raises(PlanningError, match="no free platform"):
        sequence_moves(s, CFG)


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5])
def test_hanoi_solver_is_minimal_and_legal(n):
    """hanoi(n) has 2^n - 1 moves, moves only top disks, never a larger disk on a smaller one."""
    moves = hanoi(n)
    assert len(moves) == 2**n - 1
    pegs = [list(range(n - 1, -1, -1)), [], []]  # disk 0 smallest, bottom first
    for disk, a, b in moves:
        assert pegs[a][-1] == disk and (not pegs[b] or pegs[b][-1] > disk)
        pegs[b].append(pegs[a].pop())
    assert pegs == [[], [], list(range(n - 1, -1, -1))]


def test_hanoi_scene_takes_seven_moves():
    """The 3-disk Hanoi scene is solved in 7 legal moves (the generic sequencer would carry all at once)."""
    widths = {"d0": 0.55, "d1": 0.45, "d2": 0.35}
    s = _scene({"P1": ["d0", "d1", "d2"]}, {"P2": ["d0", "d1", "d2"]}, widths, task="hanoi")
    moves, final = _simulate(s, hanoi_rule=True)
    assert len(moves) == 7 and final == {"P2": ["d0", "d1", "d2"]}
    assert [len(m.objects) for m in moves] == [1] * 7
    generic = dataclasses.replace(s, task="rearrange")
    assert len(sequence_moves(generic, CFG)[1]) == 1


def test_primitive_path_of_a_swap():
    """plan_task yields walk, pick, carry, put per move, stances facing the object, JSON-ready."""
    s = _scene({"P1": ["a"], "P2": ["b"]}, {"P1": ["b"], "P2": ["a"]})
    steps = plan_task(s)
    assert [st.type for st in steps] == ["walk", "pick", "carry", "put"] * 3
    pos = {o.name: o.position[:2] for o in s.objects}
    where = {n: pos[n] for n in pos}
    for st in steps:
        assert st.waypoints.shape[1] == 3
        if st.type in ("walk", "carry"):
            assert st.duration == pytest.approx(0.5 * (len(st.waypoints) - 1)) and st.duration > 0
        if st.type in ("pick", "put"):
            x, y, h = st.waypoints[0]
            target = where[st.object] if st.type == "pick" else np.array(PLATFORM_XY.get(st.site, (np.nan, np.nan)))
            d = target - np.array([x, y])
            assert CFG.standoff - 1e-9 <= np.linalg.norm(d) <= CFG.standoff + 0.3 + 1e-9
            assert np.cos(np.arctan2(d[1], d[0]) - h) == pytest.approx(1.0)
            if st.type == "put":
                where[st.object] = target
    assert json.loads(json.dumps([st.to_json() for st in steps]))[0]["type"] == "walk"
    # Consecutive primitives chain: each starts where the previous one ended.
    for a, b in zip(steps[:-1], steps[1:], strict=False):
        assert np.allclose(a.waypoints[-1][:2], b.waypoints[0][:2])


def test_unreachable_object_error_names_it():
    """A box walled in by tall obstacles gives a PlanningError naming the box."""
    walls = [
        StaticBox(f"wall{i}", [-1.5 + dx, 1.5 + dy, 1.0], [sx, sy, 2.0])
        for i, (dx, dy, sx, sy) in enumerate(
            [(0.8, 0, 0.1, 1.7), (-0.8, 0, 0.1, 1.7), (0, 0.8, 1.7, 0.1), (0, -0.8, 1.7, 0.1)]
        )
    ]
    s = _scene({"P1": ["boxA"]}, {"P2": ["boxA"]}, obstacles=walls)
    with pytest.raises(PlanningError, match="object 'boxA' is unreachable"):
        plan_task(s)


def test_hanoi_example_plan_stacks_disks_legally():
    """The Hanoi example plans 7 pick/put pairs; every put lands on the peg top or on a wider disk."""
    from usd.examples import example_scene

    scene = example_scene("hanoi")
    steps = plan_task(scene)
    puts = [s for s in steps if s.type == "put"]
    assert len(puts) == 7 and sum(s.type == "pick" for s in steps) == 7
    pegs = {p.name: [] for p in scene.platforms}
    where = {o.name: scene.platforms[0].name for o in scene.objects}
    pegs[scene.platforms[0].name] = [o.name for o in scene.objects]  # widest at the bottom
    for put in puts:
        disk = put.object
        pegs[where[disk]].remove(disk)
        below = pegs[put.site]
        obj = scene.object(disk)
        if below:
            assert scene.object(below[-1]).size[0] > obj.size[0]
        expect_z = scene.platform(put.site).top + sum(scene.object(n).height for n in below) + 0.5 * obj.height
        assert put.targets[0][2] == pytest.approx(expect_z)
        assert np.allclose(put.targets[0][:2], scene.platform(put.site).center[:2])
        below.append(disk)
        where[disk] = put.site
    assert pegs[scene.platforms[2].name] == [o.name for o in scene.objects]
