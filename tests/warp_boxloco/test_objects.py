"""Boxes, platforms, stacks, friction grasps and projectiles in one contact solve (issue 3)."""

from __future__ import annotations

import numpy as np
import pytest

import warp_boxloco as wb
from warp_boxloco.builder import finalize
from warp_boxloco.mjcf import spec_from_string
from warp_boxloco.objects import Box, Platform, free_joint_adr, park, scene_xml, spawn

DT = 1.0 / 120.0
STEPS_PER_S = 120


def _model(xml: str, nworld: int = 1, device: str = "cpu") -> wb.Model:
    return finalize(spec_from_string(xml), nworld=nworld, device=device)


def _penetration(state: wb.State) -> float:
    n = state.ncon.numpy()
    d = state.con_depth.numpy()
    return max((d[w, : n[w]].max() if n[w] else 0.0) for w in range(len(n)))


def _energy(model: wb.Model, state: wb.State) -> float:
    """Kinetic + potential energy of world 0 (free bodies only)."""
    spec = model.spec
    wb.kinematics(model, state)
    full = wb.mass_matrix(model, state).numpy()[0]
    v = state.qvel.numpy()[0]
    com = state.arrays.xipos.numpy()[:, 0]
    return float(0.5 * v @ full @ v + 9.81 * np.sum(spec.body_mass * com[:, 2]))


def test_dropped_box_comes_to_rest(device):
    """A 0.3 m box dropped from 0.3 m rests within 1 s, then moves < 1 mm/s, penetrating <= 5 mm."""
    m = _model(scene_xml([Box("box", (0.3, 0.3, 0.3), (0, 0, 0.45), yaw_deg=20)], humanoid=False), device=device)
    s, c = m.state(), m.control()
    wb.step(m, s, c, nstep=STEPS_PER_S)
    worst = 0.0
    for _ in range(STEPS_PER_S):
        wb.step(m, s, c)
        worst = max(worst, np.linalg.norm(s.qvel.numpy()[0, :3]))
    assert worst < 1e-3
    assert _penetration(s) <= 0.005
    assert s.qpos.numpy()[0, 2] == pytest.approx(0.15, abs=0.005)


STACK = [Box("b1", (0.4, 0.4, 0.4), (0, 0, 0.5 + 0.2 + 0.001)), Box("b2", (0.3, 0.3, 0.3), (0, 0, 0.9 + 0.15 + 0.002)),
         Box("b3", (0.2, 0.2, 0.2), (0, 0, 1.2 + 0.1 + 0.003))]
PLATFORM = Platform("platform", (1.0, 1.0, 0.5), (0, 0, 0.25))


def test_stack_of_three_on_platform_stays_still(device):
    """Boxes 0.4/0.3/0.2 m stacked on a 0.5 m platform stay within 1 cm of where they settled for 10 s,
    penetrate <= 5 mm, and their energy never grows by more than 1 %."""
    m = _model(scene_xml(STACK, [PLATFORM], humanoid=False), device=device)
    s, c = m.state(), m.control()
    wb.check_overlaps(m, s)
    wb.step(m, s, c, nstep=STEPS_PER_S)
    q0 = s.qpos.numpy()[0].copy()
    e0 = _energy(m, s)
    worst_move, worst_gain, worst_pen = 0.0, 0.0, 0.0
    for _ in range(20):
        wb.step(m, s, c, nstep=STEPS_PER_S // 2)
        q = s.qpos.numpy()[0]
        for name in ("b1", "b2", "b3"):
            qa, _ = free_joint_adr(m, name)
            worst_move = max(worst_move, np.linalg.norm(q[qa : qa + 3] - q0[qa : qa + 3]))
        worst_gain = max(worst_gain, (_energy(m, s) - e0) / abs(e0))
        worst_pen = max(worst_pen, _penetration(s))
    assert worst_move < 0.01
    assert worst_pen <= 0.005
    assert worst_gain < 0.01


@pytest.mark.parametrize("overhang, tips", [(0.4, False), (0.6, True)])
def test_box_on_platform_edge(overhang, tips, device):
    """A 0.4 m box overhanging a platform edge by 40 % stays; by 60 % it tips off."""
    x = 0.5 + 0.4 * (overhang - 0.5)  # platform edge at x = 0.5; box centre past it by (overhang - 0.5) * width
    m = _model(scene_xml([Box("box", (0.4, 0.4, 0.4), (x, 0, 0.5 + 0.2 + 0.001))], [PLATFORM], humanoid=False),
               device=device)
    s, c = m.state(), m.control()
    wb.step(m, s, c, nstep=2 * STEPS_PER_S)
    z = s.qpos.numpy()[0, 2]
    if tips:
        assert z < 0.5  # fell off the platform
    else:
        assert z == pytest.approx(0.7, abs=0.005)


def test_projectile_momentum_conserved(device):
    """A 0.5 kg sphere at 3 m/s hits a free 1 kg box (no gravity): total momentum changes < 2 %."""
    xml = scene_xml([Box("box", (0.3, 0.3, 0.3), (0, 0, 1.0))], humanoid=False, projectiles=1, gravity="0 0 0")
    m = _model(xml, device=device)
    s, c = m.state(), m.control()
    park(m, s, ["projectile0"])
    spawn(m, s, "projectile0", [0], pos=np.array([-0.6, 0.0, 1.0]), vel=np.array([3.0, 0.0, 0.0]))
    spec = m.spec
    masses = {n: spec.body_mass[spec.body_id(n)] for n in ("box", "projectile0")}

    def momentum() -> np.ndarray:
        v = s.qvel.numpy()[0]
        return sum(masses[n] * v[free_joint_adr(m, n)[1] : free_joint_adr(m, n)[1] + 3] for n in masses)

    p0 = momentum()
    wb.step(m, s, c, nstep=STEPS_PER_S // 2)
    v_box = s.qvel.numpy()[0, free_joint_adr(m, "box")[1]]
    assert v_box > 0.5  # the hit happened
    assert np.linalg.norm(momentum() - p0) / np.linalg.norm(p0) < 0.02


GRIPPER = """
<mujoco><option timestep="{dt}"/>
  <worldbody><geom type="plane" size="10 10 0.1"/>
    <body name="left" pos="0 0.25 1"><joint name="lslide" type="slide" axis="0 1 0" damping="0"/>
      <geom type="box" size="0.15 0.025 0.15" mass="2" friction="{mu}"/></body>
    <body name="right" pos="0 -0.25 1"><joint name="rslide" type="slide" axis="0 1 0"/>
      <geom type="box" size="0.15 0.025 0.15" mass="2" friction="{mu}"/></body>
    {boxes}
  </worldbody>
  <custom><numeric name="pd_lslide" data="{kp} {kd} 1000"/><numeric name="pd_rslide" data="{kp} {kd} 1000"/></custom>
</mujoco>"""


def _grasp(force: float, nbox: int, device: str) -> float:
    """Squeeze the bottom box of a stack of `nbox` 1 kg boxes (0.4 m wide) between two PD-driven plates with
    `force` [N] per plate (PD target 5 cm inside the box); return how far the bottom box slid down in 10 s."""
    kp = force / 0.05
    boxes = "".join(f'<body name="box{k}" pos="0 0 {1.0 + 0.2 * k + 0.001 * k}"><freejoint/><geom type="box" '
                    f'size="0.1 0.2 0.1" mass="1" friction="0.5"/></body>' for k in range(nbox))
    m = _model(GRIPPER.format(dt=DT, mu=0.5, kp=kp, kd=0.2 * kp ** 0.5 * 2, boxes=boxes), device=device)
    s, c = m.state(), m.control()
    target = m.spec.qpos0.copy()
    target[0] = -0.025 - 0.05  # plate surfaces 5 cm inside the box faces
    target[1] = 0.025 + 0.05
    c.pd_target.assign(target[None].astype(np.float32))
    wb.step(m, s, c, nstep=STEPS_PER_S // 2)  # close the grip
    qa = free_joint_adr(m, "box0")[0]
    z0 = s.qpos.numpy()[0, qa + 2]
    wb.step(m, s, c, nstep=10 * STEPS_PER_S)
    return float(z0 - s.qpos.numpy()[0, qa + 2])


@pytest.mark.parametrize("nbox", [1, 3])
def test_friction_grasp_holds_above_mg_over_2mu(nbox, device):
    """Squeeze above n m g / (2 mu) holds the stack with < 1 cm slip for 10 s; well below it the box slides down."""
    threshold = nbox * 1.0 * 9.81 / (2 * 0.5)
    assert _grasp(1.6 * threshold, nbox, device) < 0.01
    assert _grasp(0.5 * threshold, nbox, device) > 0.05


def test_worlds_with_different_objects_do_not_interact(device):
    """Worlds with different object counts, sizes and masses step together exactly as they step alone."""
    boxes = [Box("a", (0.3, 0.3, 0.3), (0, 0, 0.16)), Box("b", (0.3, 0.3, 0.3), (0, 0, 0.47)),
             Box("c", (0.3, 0.3, 0.3), (0.6, 0, 0.16))]
    xml = scene_xml(boxes, humanoid=False)
    batch = _model(xml, nworld=3, device=device)
    sizes = np.broadcast_to(batch.arrays.geom_size.numpy(), (3, batch.ngeom, 3)).copy()
    masses = np.broadcast_to(batch.arrays.body_mass.numpy(), (3, batch.spec.nbody)).copy()
    sizes[2, 1] = [0.1, 0.1, 0.1]  # world 2: box 'a' is smaller ...
    masses[2, 1] = 3.0  # ... and heavier (inertia kept; what matters here is independence)
    batch.set_per_world("geom_size", sizes)
    batch.set_per_world("body_mass", masses)
    s, c = batch.state(), batch.control()
    park(batch, s, ["c"], worlds=[0])
    park(batch, s, ["b", "c"], worlds=[1])
    start = s.qpos.numpy().copy()
    wb.step(batch, s, c, nstep=STEPS_PER_S)
    together = s.qpos.numpy()
    for w in range(3):
        alone = _model(xml, nworld=1, device=device)
        alone.set_per_world("geom_size", sizes[w : w + 1])
        alone.set_per_world("body_mass", masses[w : w + 1])
        alone.set_objects_active(["a", "b", "c"], batch_active(batch, w))
        s1, c1 = alone.state(), alone.control()
        s1.qpos.assign(start[w : w + 1])
        wb.step(alone, s1, c1, nstep=STEPS_PER_S)
        np.testing.assert_allclose(together[w], s1.qpos.numpy()[0], atol=1e-6)
    assert s.flags.numpy().max() == 0


def batch_active(model: wb.Model, w: int) -> np.ndarray:
    frozen = np.broadcast_to(model.arrays.body_frozen.numpy(), (model.nworld, model.spec.nbody))
    return ~frozen[w : w + 1, [model.spec.body_id(n) for n in ("a", "b", "c")]].astype(bool)


def test_rest_heights_and_sliding_match_mujoco(device):
    """Against MuJoCo on the same MJCF: stack rest heights within 5 mm; a shoved box slides the same distance (10 %)."""
    mujoco = pytest.importorskip("mujoco")
    xml = scene_xml(STACK, [PLATFORM], humanoid=False)
    m = _model(xml, device=device)
    s, c = m.state(), m.control()
    wb.step(m, s, c, nstep=2 * STEPS_PER_S)
    mjm = mujoco.MjModel.from_xml_string(xml)
    mjd = mujoco.MjData(mjm)
    for _ in range(2 * STEPS_PER_S):
        mujoco.mj_step(mjm, mjd)
    for name in ("b1", "b2", "b3"):
        qa, _ = free_joint_adr(m, name)
        assert s.qpos.numpy()[0, qa + 2] == pytest.approx(mjd.qpos[qa + 2], abs=0.005)
    slide = scene_xml([Box("box", (0.3, 0.3, 0.3), (0, 0, 0.15), friction=0.5)], humanoid=False, floor_friction=0.5)
    m = _model(slide, device=device)
    s, c = m.state(), m.control()
    wb.step(m, s, c, nstep=12)
    v = s.qvel.numpy()
    v[0, 0] = 2.0
    s.qvel.assign(v)
    mjm = mujoco.MjModel.from_xml_string(slide)
    mjm.opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    mjd = mujoco.MjData(mjm)
    for _ in range(12):
        mujoco.mj_step(mjm, mjd)
    mjd.qvel[0] = 2.0
    x0, mx0 = s.qpos.numpy()[0, 0], mjd.qpos[0]
    wb.step(m, s, c, nstep=STEPS_PER_S)
    for _ in range(STEPS_PER_S):
        mujoco.mj_step(mjm, mjd)
    ours, theirs = s.qpos.numpy()[0, 0] - x0, mjd.qpos[0] - mx0
    analytic = 2.0**2 / (2 * 0.5 * 9.81)
    assert ours == pytest.approx(theirs, rel=0.10)
    assert ours == pytest.approx(analytic, rel=0.05)


def test_overlap_and_fall_through_are_reported(device):
    """Overlapping initial boxes raise an error naming both bodies; a box below the floor is flagged as fallen."""
    xml = scene_xml([Box("first", (0.4, 0.4, 0.4), (0, 0, 0.2)), Box("second", (0.4, 0.4, 0.4), (0.1, 0, 0.3))],
                    humanoid=False)
    m = _model(xml, device=device)
    s = m.state()
    with pytest.raises(wb.StateError, match="'first' and 'second' overlap"):
        wb.check_overlaps(m, s)
    # no floor: a platform only; world 0's box starts beside it and falls, world 1's rests on it
    xml = ('<mujoco><option timestep="0.008333"/><worldbody><geom type="box" size="0.5 0.5 0.1"/>'
           '<body name="sinker" pos="2 0 0.3"><freejoint/><geom type="box" size="0.1 0.1 0.1" mass="1"/></body>'
           "</worldbody></mujoco>")
    m = finalize(spec_from_string(xml), nworld=2, device=device, options=wb.SimOptions(fall_height=-2.0))
    s, c = m.state(), m.control()
    q = s.qpos.numpy()
    q[1, 0] = 0.0  # world 1 starts on the platform
    q[1, 2] = 0.2
    s.qpos.assign(q)
    wb.step(m, s, c, nstep=STEPS_PER_S)
    flags = s.flags.numpy()
    assert flags[0] & wb.FLAG_FELL_THROUGH and not flags[1] & wb.FLAG_FELL_THROUGH


def test_humanoid_and_boxes_share_one_solve(device):
    """The humanoid standing next to resting boxes (stack of 3 on a platform, one on the ground): all settle."""
    boxes = [Box("b1", (0.4, 0.4, 0.4), (1.0, 0, 0.5 + 0.201)), Box("b2", (0.3, 0.3, 0.3), (1.0, 0, 0.9 + 0.152)),
             Box("b3", (0.2, 0.2, 0.2), (1.0, 0, 1.2 + 0.103)), Box("g", (0.3, 0.3, 0.3), (0, 0.8, 0.151))]
    xml = scene_xml(boxes, [Platform("platform", (0.6, 0.6, 0.5), (1.0, 0, 0.25))])
    m = _model(xml, nworld=2, device=device)
    s, c = m.state(), m.control()
    wb.check_overlaps(m, s)
    wb.step(m, s, c, nstep=STEPS_PER_S)
    assert s.flags.numpy().max() == 0
    assert _penetration(s) <= 0.005
    v = s.qvel.numpy()[0]
    for name in ("b1", "b2", "b3", "g"):
        _, da = free_joint_adr(m, name)
        assert np.linalg.norm(v[da : da + 3]) < 0.01


@pytest.mark.parametrize("lying", [False, True])
def test_cylinder_rests_on_ground_and_box(lying, device):
    """A cylinder (r 0.1, h 0.3) rests upright at h/2 or on its side at r, on the floor and on a box, still after
    1 s."""
    roll = 'quat="0.7071068 0.7071068 0 0"' if lying else ""
    xml = ('<mujoco><option timestep="0.008333333333333333"/><worldbody>'
           '<geom type="plane" size="10 10 0.1"/><geom type="box" size="0.3 0.3 0.1" pos="2 0 0.1"/>'
           f'<body name="c1" pos="0 0 0.4" {roll}><freejoint/><geom type="cylinder" size="0.1 0.15" mass="1"/></body>'
           f'<body name="c2" pos="2 0 0.6" {roll}><freejoint/><geom type="cylinder" size="0.1 0.15" mass="1"/></body>'
           "</worldbody></mujoco>")
    m = _model(xml, device=device)
    s, c = m.state(), m.control()
    wb.step(m, s, c, nstep=2 * STEPS_PER_S)
    rest = 0.1 if lying else 0.15
    q, v = s.qpos.numpy()[0], s.qvel.numpy()[0]
    assert q[2] == pytest.approx(rest, abs=0.005)
    assert q[9] == pytest.approx(0.2 + rest, abs=0.005)
    assert np.abs(v).max() < 0.01
