"""The GPU-shaped pieces of the step's solve: the branch-parallel LTDL against the serial one, PGS per row
group against PGS over the whole world, and the Delassus entries PGS reads between uncoupled rows."""

from __future__ import annotations

import numpy as np
import pytest

import warp_boxloco as wb
from warp_boxloco.bench import contact_scene_xml
from warp_boxloco.builder import dof_branches, finalize
from warp_boxloco.mjcf import spec_from_string
from warp_boxloco.physics import launch_stage, step_launches

NWORLD = 3


def _model(xml: str | None, device: str, **options) -> wb.Model:
    spec = wb.load_spec() if xml is None else spec_from_string(xml)
    return finalize(spec, nworld=NWORLD, device=device, options=wb.SimOptions(**options))


def _dropped(model: wb.Model, seed: int = 0):
    state, control = model.state(), model.control()
    rng = np.random.default_rng(seed)
    q = state.qpos.numpy()
    q[:, 2] += 0.02 + 0.03 * rng.random(NWORLD)
    state.qpos.assign(q)
    control.tau_residual.assign((rng.normal(size=(NWORLD, model.nv)) * 0.5).astype(np.float32))
    return state, control


def test_branches_of_the_humanoid_and_the_boxes():
    """Legs, head and arms hang below the pelvis and chest forks; each free box is one branch of its own."""
    spec = spec_from_string(contact_scene_xml())
    b = dof_branches(spec.dof_parentid)
    assert b["range"].tolist() == [[6, 14], [15, 23], [33, 38], [39, 48], [49, 58], [59, 64], [65, 70], [71, 76],
                                   [77, 82]]
    assert b["trunk"].tolist() == [0, 1, 2, 3, 4, 5, 24, 25, 26, 27, 28, 29, 30, 31, 32]
    chain = dof_branches(np.array([-1, 0, 1]))  # a pendulum chain: one branch, no trunk
    assert chain["range"].tolist() == [[0, 2]] and chain["trunk"].size == 0


def test_branch_parallel_factor_matches_serial(device):
    """One tree-parallel step with the branch-parallel LTDL gives the serial factor and solve to round-off."""
    out = {}
    for branch in (False, True):
        model = _model(contact_scene_xml(), device, tree_parallel=True, branch_factor=branch)
        state, control = _dropped(model)
        names = [name for name, *_ in step_launches(model, state, control)]
        assert ("branch_factor" in names) == branch and ("factor_solve" in names) != branch
        wb.step(model, state, control, nstep=3)
        out[branch] = (state.arrays.qLD.numpy(), state.arrays.qacc_smooth.numpy(), state.qpos.numpy())
    for a, b in zip(out[False], out[True], strict=True):
        np.testing.assert_allclose(b, a, rtol=1e-4, atol=1e-4 * np.abs(a).max())


@pytest.mark.parametrize("tree_parallel", [False, True])
def test_pgs_groups_match_whole_world_pgs(tree_parallel, device):
    """The humanoid, the box stack and the lone box are three independent PGS problems: solving them apart
    (one thread each on the tree-parallel path) follows the one-PGS trajectory to 1e-4 over 0.5 s."""
    res = {}
    for groups in (False, True):
        model = _model(contact_scene_xml(), device, tree_parallel=tree_parallel, pgs_groups=groups)
        state, control = _dropped(model, seed=1)
        wb.step(model, state, control, nstep=60)
        res[groups] = state.qpos.numpy(), state.arrays.ngroup.numpy()
    assert (res[True][1] == 3).all()
    np.testing.assert_allclose(res[True][0], res[False][0], atol=1e-4)


def test_delassus_zero_between_uncoupled_rows_in_a_span(device):
    """Rows of trees A, B, A (a box gripped by two plates and a box on top): every entry PGS reads in a row's
    span is exact zero where the rows share no tree, including those an earlier uncoupled row's span misses."""
    grip = """<mujoco><option timestep="0.008333"/><worldbody><geom type="plane" size="10 10 0.1"/>
      <body name="left" pos="0 0.225 1"><joint type="slide" axis="0 1 0"/>
        <geom type="box" size="0.15 0.025 0.15"/></body>
      <body name="right" pos="0 -0.225 1"><joint type="slide" axis="0 1 0"/>
        <geom type="box" size="0.15 0.025 0.15"/></body>
      <body name="box0" pos="0 0 1"><freejoint/><geom type="box" size="0.1 0.2 0.1" mass="1"/></body>
      <body name="box1" pos="0 0 1.201"><freejoint/><geom type="box" size="0.1 0.2 0.1" mass="1"/></body>
      </worldbody></mujoco>"""
    model = _model(grip, device)
    state, control = model.state(), model.control()
    wb.step(model, state, control, nstep=5)
    a = state.arrays
    for w in range(NWORLD):
        n = int(a.nefc.numpy()[w])
        trees = a.efc_tree.numpy()[:n, w]
        span = a.efc_span.numpy()[:n, w]
        amat = a.efc_a.numpy()[:n, :n, w]
        assert n >= 12
        for r in range(n):
            for k in range(span[r][0], span[r][1] + 1):
                if not set(trees[r][trees[r] >= 0]) & set(trees[k][trees[k] >= 0]):
                    assert amat[k, r] == 0.0 and amat[r, k] == 0.0


def test_concurrent_contact_stages_match_in_line(device):
    """The contact stages run on a second stream beside the smooth stages and the factor on a GPU (forked after
    the motion axes, joined before the joint-limit rows): the same bits as one stream, eager and as a CUDA graph.
    On the CPU only the launch order is at stake (one stream): it must put them where the fork and join are."""
    import warp as wp

    out = {}
    for concurrent in (False, True):
        model = _model(contact_scene_xml(), device, tree_parallel=True, concurrent_contacts=concurrent)
        state, control = _dropped(model, seed=4)
        names = [name for name, *_ in step_launches(model, state, control)]
        fork, join = names.index("inertia") + 1, names.index("limit_rows")
        assert names[fork:fork + 3] == ["collide", "order_contacts", "contact_rows"]
        assert names.index("branch_solve") < join < names.index("efc_x")
        wb.step(model, state, control, nstep=20)
        eager = [a.numpy().copy() for a in (state.qpos, state.qvel, state.arrays.con_force)]
        if wp.get_device(model.device).is_cuda:
            with wp.ScopedCapture(device=model.device) as cap:
                wb.step(model, state, control, nstep=5)
            wp.capture_launch(cap.graph)
        else:
            wb.step(model, state, control, nstep=5)
        out[concurrent] = eager + [a.numpy() for a in (state.qpos, state.qvel, state.arrays.con_force)]
        assert state.ncon.numpy().min() > 0
    for a, b in zip(out[False], out[True], strict=True):
        np.testing.assert_array_equal(b, a)


GRIP_STACK = """<mujoco><option timestep="0.008333"/><worldbody><geom type="plane" size="10 10 0.1"/>
  <body name="left" pos="0 0.225 1"><joint type="slide" axis="0 1 0"/><geom type="box" size="0.15 0.025 0.15"/></body>
  <body name="right" pos="0 -0.225 1"><joint type="slide" axis="0 1 0"/><geom type="box" size="0.15 0.025 0.15"/></body>
  <body name="box0" pos="0 0 1"><freejoint/><geom type="box" size="0.1 0.2 0.1" mass="1"/></body>
  <body name="box1" pos="0 0 1.201"><freejoint/><geom type="box" size="0.1 0.2 0.1" mass="1"/></body>
  <body name="box2" pos="0 0 1.402"><freejoint/><geom type="box" size="0.1 0.2 0.1" mass="1"/></body>
  </worldbody></mujoco>"""


@pytest.mark.parametrize("tree_parallel", [False, True])
@pytest.mark.parametrize("scene", ["humanoid_stack", "grip_stack"])
def test_delassus_blocks_all_written_and_symmetric(scene, tree_parallel, device):
    """`efc_a` writes each coupled pair of row blocks from one of the two blocks (half the span's pairs each):
    with A filled with NaN before that stage, every entry of a row's span comes out finite, coupled entries are
    symmetric bit for bit with a positive diagonal, and the rest of the step gives the bits of an ordinary step."""
    xml = contact_scene_xml() if scene == "humanoid_stack" else GRIP_STACK
    runs = []
    for poisoned in (False, True):
        model = _model(xml, device, tree_parallel=tree_parallel)
        state, control = _dropped(model, seed=2) if scene == "humanoid_stack" else (model.state(), model.control())
        wb.step(model, state, control, nstep=6)
        for name, kernel, dim, inputs in step_launches(model, state, control):
            if name == "efc_a" and poisoned:
                state.arrays.efc_a.fill_(float("nan"))
            # with the modules' own threads a block, as `step` launches them: Warp's default 256 would build a
            # second variant of each module on a GPU (minutes of NVRTC there; session 25's CUDA run stalled on it)
            launch_stage(kernel, dim, inputs, model.device, block_dim=model.block_dim)
            if name == "efc_a" and poisoned:
                a = state.arrays
                for w in range(NWORLD):
                    n = int(a.nefc.numpy()[w])
                    trees, span = a.efc_tree.numpy()[:n, w], a.efc_span.numpy()[:n, w]
                    amat = a.efc_a.numpy()[:n, :n, w]
                    assert n >= 30
                    for r in range(n):
                        lo, hi = span[r]
                        assert np.isfinite(amat[r, lo : hi + 1]).all(), (w, r)
                        for k in range(lo, hi + 1):
                            if set(trees[r][trees[r] >= 0]) & set(trees[k][trees[k] >= 0]):
                                assert amat[r, k] == amat[k, r]
                        assert amat[r, r] > 0.0
        runs.append([x.numpy().copy() for x in (state.qpos, state.qvel, state.con_force)])
    for a, b in zip(*runs, strict=True):
        np.testing.assert_array_equal(a, b)


# Two balls on the ground, one pushed against a wall: its rows come before and after the other's (pairs in geom
# order: ground-a, ground-b, wall-a), so two groups' spans interleave.
BALLS_WALL = """<mujoco><option timestep="0.008333"/><worldbody><geom type="plane" size="10 10 0.1"/>
  <geom name="wall" type="box" pos="0.2 0 0.5" size="0.05 1 0.5"/>
  <body name="a" pos="0 0 0.1"><freejoint/><geom type="sphere" size="0.1" mass="1"/></body>
  <body name="b" pos="-1 0 0.1"><freejoint/><geom type="sphere" size="0.1" mass="1"/></body>
  </worldbody></mujoco>"""


@pytest.mark.parametrize("scene", ["humanoid_boxes", "balls_wall"])
def test_pgs_in_shared_memory_matches_one_thread_pgs(scene, device):
    """The row groups' PGS sweeping in GPU shared memory (SimOptions.pgs_shared) follows the sweeps from memory:
    the humanoid with a box stack and a lone box (the humanoid's and the lone box's groups staged, the stack's 36
    rows past the 24 that fit, from memory), and two balls whose groups' rows interleave (each thread writes back
    its own group's rows only). On the CPU the kernel sweeps from memory, so the bits are the same; on a GPU the
    same operations on staged copies, to round-off, with the same sweep counts."""
    import warp as wp

    from kernels import pgs_shared, pipeline

    out = {}
    for on in (False, True):
        model = _model(contact_scene_xml() if scene == "humanoid_boxes" else BALLS_WALL, device, tree_parallel=True,
                       pgs_shared=on)
        if scene == "humanoid_boxes":
            state, control = _dropped(model, seed=2)
        else:
            state, control = model.state(), model.control()
            frc = np.zeros((NWORLD, model.nv), np.float32)
            frc[:, 0] = 5.0 + np.arange(NWORLD)  # ball a pressed against the wall [N]
            frc[:, 7] = -1.0  # ball b rolls away from it
            control.qfrc_applied.assign(frc)
        launches = {name: (k, dims) for name, k, dims, *_ in step_launches(model, state, control)}
        want = pgs_shared.pgs_group_shared_kernel if on else pipeline.pgs_group_kernel
        assert launches["pgs"][0] is want and tuple(launches["pgs"][1]) == (model.ntree, NWORLD)
        wb.step(model, state, control, nstep=60)
        a = state.arrays
        out[on] = (state.qpos.numpy(), state.qvel.numpy(), a.group_sweeps.numpy(), a.ngroup.numpy(),
                   a.group_span.numpy(), a.efc_group.numpy())
    ngroup, spans, group = out[True][3:]
    assert ngroup.min() >= 2
    size = [spans[g, w][1] - spans[g, w][0] + 1 for w in range(NWORLD) for g in range(ngroup[w])]
    assert min(size) <= pgs_shared.ROWS  # groups staged
    if scene == "humanoid_boxes":
        assert max(size) > pgs_shared.ROWS  # and one from memory
    else:  # another group's row inside a group's span, in every world
        assert all(any((group[spans[g, w][0] : spans[g, w][1] + 1, w] != g).any() for g in range(ngroup[w]))
                   for w in range(NWORLD))
    if wp.get_device(device).is_cuda:
        for a, b in zip(out[False][:2], out[True][:2], strict=True):
            np.testing.assert_allclose(b, a, atol=1e-4)
        assert np.abs(out[True][2].astype(int) - out[False][2]).max() <= 1
    else:
        for a, b in zip(out[False][:3], out[True][:3], strict=True):
            np.testing.assert_array_equal(b, a)


def test_register_cap_changes_the_kernels_not_the_results(device):
    """SimOptions.register_cap launches efc_a and the narrow phase from their kernels compiled with at most
    REGISTER_CAP registers a thread: the same code, so the same bits after a second of the humanoid with boxes on
    the CPU (which ignores the cap), and on a GPU the same state to round-off (register allocation changes no
    arithmetic, but the compiler may schedule and contract differently under the cap)."""
    import warp as wp

    from kernels import pipeline

    out = {}
    for on in (False, True):
        model = _model(contact_scene_xml(), device, tree_parallel=True, register_cap=on)
        state, control = _dropped(model, seed=3)
        launches = {name: k for name, k, *_ in step_launches(model, state, control)}
        assert launches["efc_a"] is (pipeline.efc_a_capped_kernel if on else pipeline.efc_a_kernel)
        assert launches["collide"] is (pipeline.collide_pairs_capped_kernel if on else pipeline.collide_pairs_kernel)
        wb.step(model, state, control, nstep=120)
        out[on] = (state.qpos.numpy(), state.qvel.numpy(), state.ncon.numpy())
    assert out[False][2].min() > 8  # the boxes rest on each other and the platform: pairs beyond the feet
    if wp.get_device(device).is_cuda:
        for a, b in zip(out[False][:2], out[True][:2], strict=True):
            np.testing.assert_allclose(b, a, atol=1e-4)
        np.testing.assert_array_equal(out[True][2], out[False][2])
    else:
        for a, b in zip(out[False], out[True], strict=True):
            np.testing.assert_array_equal(b, a)


def test_default_options_cap_registers_and_share_pgs_memory_for_one_tree():
    """Session 25's defaults: the register cap on everywhere (the CPU ignores it), the shared-memory PGS on a GPU
    only for a world of one row-group tree (the standing humanoid: one group, one wave of blocks), not for the
    benchmark's humanoid with boxes (five trees) nor on the CPU; an explicit choice stands; no row groups, none."""
    from warp_boxloco.builder import resolve_pgs_shared

    alone, boxes = _model(None, "cpu"), _model(contact_scene_xml(), "cpu")
    assert (alone.ntree, boxes.ntree) == (1, 5)
    assert alone.register_cap and boxes.register_cap and not alone.pgs_shared
    auto = wb.SimOptions()
    assert auto.pgs_shared is None
    assert resolve_pgs_shared(auto, True, alone.ntree)
    assert not resolve_pgs_shared(auto, True, boxes.ntree)
    assert not resolve_pgs_shared(auto, False, alone.ntree)
    assert resolve_pgs_shared(wb.SimOptions(pgs_shared=True), False, boxes.ntree)
    assert not resolve_pgs_shared(wb.SimOptions(pgs_shared=False), True, alone.ntree)
    assert not resolve_pgs_shared(wb.SimOptions(pgs_groups=False), True, alone.ntree)


# A trunk that forks three times (a torso with two arms, each arm's hand with two fingers, hinges and balls mixed):
# the forearms above the hands are trunk too, so trunk rows lie on different chains and branches hang at depths
# 3 to 11. A free box beside is a branch of its own with no trunk above it.
FORKED = """<mujoco><option timestep="0.008333"/><worldbody><geom type="plane" size="10 10 0.1"/>
  <body name="torso" pos="0 0 1.2"><freejoint/><geom type="capsule" fromto="0 0 -0.2 0 0 0.2" size="0.1"/>
    <body name="uarm_l" pos="0 0.2 0.2"><joint type="ball"/><geom type="capsule" fromto="0 0 0 0 0.3 0" size="0.04"/>
      <body name="farm_l" pos="0 0.3 0"><joint type="hinge" axis="0 0 1"/>
        <geom type="capsule" fromto="0 0 0 0 0.25 0" size="0.035"/>
        <body name="f1_l" pos="0 0.25 0.02"><joint type="hinge" axis="1 0 0"/><joint type="hinge" axis="0 0 1"/>
          <geom type="capsule" fromto="0 0 0 0 0.08 0" size="0.01"/></body>
        <body name="f2_l" pos="0 0.25 -0.02"><joint type="ball"/><geom type="sphere" size="0.02"/></body>
      </body></body>
    <body name="uarm_r" pos="0 -0.2 0.2"><joint type="hinge" axis="1 0 0"/>
      <geom type="capsule" fromto="0 0 0 0 -0.3 0" size="0.04"/>
      <body name="hand_r" pos="0 -0.3 0"><joint type="ball"/><geom type="sphere" size="0.04"/>
        <body name="f1_r" pos="0 -0.05 0"><joint type="hinge" axis="1 0 0"/><geom type="sphere" size="0.02"/></body>
        <body name="f2_r" pos="0 -0.05 0.03"><joint type="hinge" axis="0 1 0"/><geom type="sphere" size="0.02"/></body>
      </body></body>
  </body>
  <body name="box" pos="1 0 0.2"><freejoint/><geom type="box" size="0.1 0.1 0.1" mass="1"/></body>
  </worldbody></mujoco>"""


# A trunk longer than a block's ROWS warps (kernels.factor_grouped): a free sphere under a chain of 12 balls whose
# last holds two hinged leaves, so 6 + 36 = 42 trunk dofs and two one-dof branches.
LONG_TRUNK = (
    '<mujoco><option timestep="0.008333"/><default><joint armature="0.05" damping="1"/></default><worldbody>'
    '<geom type="plane" size="10 10 0.1"/><body pos="0 0 1"><freejoint/><geom type="sphere" size="0.08"/>'
    + "".join('<body pos="0 0 0.1"><joint type="ball"/><geom type="sphere" size="0.04"/>' for _ in range(12))
    + '<body pos="0.05 0 0"><joint type="hinge"/><geom type="sphere" size="0.03"/></body>'
    '<body pos="-0.05 0 0"><joint type="hinge" axis="1 0 0"/><geom type="sphere" size="0.03"/></body>'
    + "</body>" * 12 + "</body></worldbody></mujoco>"
)


@pytest.mark.parametrize("scene", ["humanoid_boxes", "forked", "long_trunk"])
def test_grouped_trunk_rows_give_the_row_kernels_bits(scene, device):
    """SimOptions.grouped_stages ("trunk_rows"): the trunk rows of the system matrix by the row kernel's thread
    code in blocks of one group of 32 worlds give the row kernel's bits on the CPU over half a second of the
    humanoid with boxes dropped on the ground, of a torso whose trunk forks three times and of a 42-dof trunk (more
    rows than a block's warps: each takes several in turn), with random torques in their joints; on a GPU the same
    to float32 rounding (NVRTC may fuse a multiply-add differently in another kernel: session 26's H200 run
    differed by <= 2.2e-7 in qpos). An unknown stage is refused."""
    from kernels import factor_grouped, tree

    xml = {"humanoid_boxes": contact_scene_xml(), "forked": FORKED, "long_trunk": LONG_TRUNK}[scene]
    sides = {"rows": ({}, tree.trunk_rows_kernel),
             "grouped": ({"grouped_stages": ("trunk_rows",)}, factor_grouped.trunk_rows_grouped_kernel)}
    out = {}
    for side, (options, kernel) in sides.items():
        model = _model(xml, device, tree_parallel=True, **options)
        launches = {name: k for name, k, *_ in step_launches(model, model.state(), model.control())}
        assert launches["trunk_rows"] is kernel and launches["dof"] is tree.dof_kernel
        if scene == "humanoid_boxes":
            state, control = _dropped(model, seed=4)
        else:
            state, control = model.state(), model.control()
            frc = np.random.default_rng(5).normal(0.0, 2.0, (NWORLD, model.nv)).astype(np.float32)
            frc[:, :6] = 0.0
            control.qfrc_applied.assign(frc)
        wb.step(model, state, control, nstep=60)
        out[side] = (state.qpos.numpy(), state.qvel.numpy(), state.arrays.qLD.numpy())
    if scene == "forked":
        trunk = sorted(model.arrays.trunk_dof.numpy()[: model.ntrunk].tolist())
        # the root, the left arm down to the forearm, the right arm and its hand
        assert trunk == [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 15, 16, 17, 18]
    if scene == "long_trunk":
        assert model.ntrunk == 42 > factor_grouped.ROWS and model.nbranch == 2
    assert np.isfinite(out["rows"][1]).all()
    if scene != "humanoid_boxes":
        assert np.abs(out["rows"][1]).max() > 0.1  # the joints moved
    for a, b in zip(out["rows"], out["grouped"], strict=True):
        if device == "cpu":
            np.testing.assert_array_equal(b, a)
        else:
            np.testing.assert_allclose(b, a, rtol=1e-5, atol=1e-5)
    with pytest.raises(ValueError, match="grouped_stages.*'dof'"):
        _model(xml, device, grouped_stages=("dof", "trunk_rows"))


@pytest.mark.parametrize("scene", ["forked", "long_trunk"])
def test_branch_factor_on_forked_and_long_trunks(scene, device):
    """The branch-parallel factor and solve (SimOptions.branch_factor: branches, their trunk columns, the trunk
    rows, the trunk) against one thread per world walking every dof, on a torso whose trunk forks three times and
    on a 42-dof trunk (their trunk dofs: the grouped trunk rows' test above), with random torques in their joints:
    a quarter of a second gives the same motion to float32 rounding (the two sum in different orders; 5e-7 rad/s
    apart on the CPU). The forked torso's fingers weigh grams: armature keeps them from spinning up under the
    torques."""
    from kernels import pipeline, tree

    soft = '<default><joint armature="0.01" damping="0.1"/></default><worldbody>'
    xml = {"forked": FORKED.replace("<worldbody>", soft, 1), "long_trunk": LONG_TRUNK}[scene]
    torque = {"forked": 0.2, "long_trunk": 2.0}[scene]
    models = {side: _model(xml, device, tree_parallel=True, branch_factor=side == "branch")
              for side in ("branch", "serial")}
    frc = np.random.default_rng(5).normal(0.0, torque, (NWORLD, models["branch"].nv)).astype(np.float32)
    frc[:, :6] = 0.0
    out = {}
    for side, model in models.items():
        launches = {name: k for name, k, *_ in step_launches(model, model.state(), model.control())}
        if side == "branch":
            assert launches["trunk_rows"] is tree.trunk_rows_kernel and "factor_solve" not in launches
        else:
            assert launches["factor_solve"] is pipeline.step_solve_kernel and "trunk_rows" not in launches
        state, control = model.state(), model.control()
        control.qfrc_applied.assign(frc)
        wb.step(model, state, control, nstep=30)
        out[side] = (state.qpos.numpy(), state.qvel.numpy())
    assert np.isfinite(out["branch"][1]).all()
    assert np.abs(out["branch"][1]).max() > 0.1  # the joints moved
    for a, b in zip(out["branch"], out["serial"], strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-5)


def test_block_dim_changes_the_launch_not_the_results(device):
    """SimOptions.block_dim (threads per block of the step's launches) leaves every thread's work as it was: the
    same bits after a second of the humanoid with boxes in the modules' own blocks of 64 and in Warp's 256, which
    the launches ask for; the shared-memory PGS keeps its own 32-thread blocks. A size that is not a multiple of
    a warp is refused."""
    from kernels import pgs_shared, pipeline, tree
    from warp_boxloco.physics import module_block_dim

    assert pipeline.pgs_group_kernel.module.options["block_dim"] == 64
    assert tree.pose_kernel.module.options["block_dim"] == 64
    out = []
    for block in (0, 256):
        model = _model(contact_scene_xml(), device, tree_parallel=True, block_dim=block, pgs_shared=True)
        assert model.block_dim == block
        assert module_block_dim(pipeline.pgs_group_kernel.module, model.block_dim) == (block or 64)
        assert module_block_dim(pgs_shared.pgs_group_shared_kernel.module, model.block_dim) == 32
        state, control = _dropped(model, seed=4)
        wb.step(model, state, control, nstep=120)
        out.append((state.qpos.numpy(), state.qvel.numpy(), state.arrays.group_sweeps.numpy()))
    for a, b in zip(*out, strict=True):
        np.testing.assert_array_equal(b, a)
    with pytest.raises(ValueError, match="block_dim"):
        _model(contact_scene_xml(), device, block_dim=48)
