"""Analytic physics, stable PD versus explicit PD, resting ground contact, friction on slopes, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

import warp_boxloco as wb
from warp_boxloco.builder import finalize
from warp_boxloco.demo import run_standing
from warp_boxloco.mjcf import MJCFError, spec_from_string

DT = 1.0 / 120.0

FREE_BOX = """
<mujoco><option timestep="{dt}" gravity="{g}"/>
  <worldbody>{floor}
    <body name="box" pos="0 0 {z}" {orient}><freejoint/>
      <geom type="box" size="{size}" mass="{mass}" friction="{mu}"/></body>
  </worldbody></mujoco>"""


def _model(xml: str, nworld: int = 1, device: str = "cpu", **opts) -> wb.Model:
    return finalize(spec_from_string(xml), nworld=nworld, device=device, options=wb.SimOptions(**opts))


def test_free_fall_follows_g_t2(device):
    """A body in free fall: z_n = z0 - g dt^2 n (n + 1) / 2 exactly (semi-implicit Euler), within g dt t of
    g t^2 / 2."""
    m = _model(FREE_BOX.format(dt=DT, g="0 0 -9.81", floor="", z=10, orient="", size="0.1 0.1 0.1", mass=1, mu=1),
               device=device)
    s, c = m.state(), m.control()
    n = 120
    wb.step(m, s, c, nstep=n)
    z = s.qpos.numpy()[0, 2]
    assert z == pytest.approx(10 - 9.81 * DT**2 * n * (n + 1) / 2, abs=2e-5)
    t = n * DT
    assert abs(z - (10 - 9.81 * t * t / 2)) <= 9.81 * DT * t


def test_free_fall_is_exact_under_rk4(device):
    """RK4 integrates a constant acceleration exactly: z = z0 - g t^2 / 2 after 1 s (float32 round-off only)."""
    m = _model(FREE_BOX.format(dt=DT, g="0 0 -9.81", floor="", z=10, orient="", size="0.1 0.1 0.1", mass=1, mu=1),
               device=device, integrator="RK4")
    s, c = m.state(), m.control()
    wb.step(m, s, c, nstep=120)
    assert s.qpos.numpy()[0, 2] == pytest.approx(10 - 9.81 / 2, abs=2e-5)
    assert s.qvel.numpy()[0, 2] == pytest.approx(-9.81, abs=2e-5)


def _spin_drift(dt: float, device: str) -> float:
    m = _model(FREE_BOX.format(dt=dt, g="0 0 0", floor="", z=0, orient='euler="20 30 40"', size="0.3 0.2 0.05",
                               mass=2, mu=1), device=device)
    s, c = m.state(), m.control()
    s.qvel.assign(np.array([[0, 0, 0, 1.0, 0.2, 3.0]], dtype=np.float32))
    inertia = m.spec.body_inertia[1]

    def momentum() -> np.ndarray:
        w, x, y, z = s.qpos.numpy()[0, 3:7]
        r = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                      [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                      [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
        return r @ inertia @ s.qvel.numpy()[0, 3:]

    l0 = momentum()
    drift = 0.0
    steps = int(round(1.0 / dt))
    for _ in range(10):
        wb.step(m, s, c, nstep=steps)
        drift = max(drift, np.linalg.norm(momentum() - l0) / np.linalg.norm(l0))
    return drift


def test_free_spinning_body_conserves_angular_momentum(device):
    """A torque-free asymmetric body spun about a non-principal axis keeps its world angular momentum over 10 s.

    Semi-implicit Euler treats the gyroscopic term explicitly (as MuJoCo's Euler does), so the drift is
    first order in dt: < 2 % at dt = 1/120 and at least 40 % smaller at dt = 1/240.
    """
    coarse = _spin_drift(DT, device)
    fine = _spin_drift(DT / 2, device)
    assert coarse < 0.02
    assert fine < 0.6 * coarse


CHAIN = """
<mujoco><option timestep="{dt}"/>
  <worldbody><body name="a" pos="0 0 3"><joint type="hinge" axis="0 1 0"/>
    <geom type="capsule" fromto="0 0 0 0 0 -1.0" size="0.04" mass="1"/>
    <body name="b" pos="0 0 -1.0"><joint type="hinge" axis="0 1 0"/>
      <geom type="capsule" fromto="0 0 0 0 0 -0.8" size="0.03" mass="0.6"/></body></body>
  </worldbody></mujoco>"""


def _chain_energy_error(dt: float, device: str, integrator: str = "Euler") -> float:
    m = _model(CHAIN.format(dt=dt), device=device, integrator=integrator)
    s, c = m.state(), m.control()
    mass = m.spec.body_mass[1:]

    def energy() -> float:
        wb.kinematics(m, s)
        com = s.arrays.xipos.numpy()[1:, 0]
        full = wb.mass_matrix(m, s).numpy()[0]
        v = s.qvel.numpy()[0]
        return float(0.5 * v @ full @ v + 9.81 * np.sum(mass * com[:, 2]))

    e_min = energy()  # hanging straight down at rest: the energy floor of the motion
    s.qpos.assign(np.array([[0.5, 0.3]], dtype=np.float32))
    e0 = energy()
    worst = 0.0
    every = int(round(0.1 / dt))
    for _ in range(100):  # 10 s
        wb.step(m, s, c, nstep=every)
        worst = max(worst, abs(energy() - e0))
    return worst / (e0 - e_min)


def test_passive_chain_energy(device):
    """An undamped double pendulum (1 m + 0.8 m) keeps its mechanical energy over 10 s.

    Semi-implicit Euler bounds the energy error at O(omega dt): 2.27 % at dt = 1/120 (MuJoCo's Euler: 2.27 %)
    and 0.56 % at dt = 1/480, first-order convergence. RK4 keeps it at 3e-6 at dt = 1/120 (MuJoCo's RK4 in
    float64: 8e-9; ours is at the float32 round-off floor, 3e-6 at 1/480 as well). Asserted: Euler < 3 % and
    < 1 % at 1/480, RK4 < 1 % at 1/120 (issue 2) with a 0.1 % margin check.
    """
    assert _chain_energy_error(DT, device) < 0.03
    assert _chain_energy_error(DT / 4, device) < 0.01
    rk4 = _chain_energy_error(DT, device, "RK4")
    assert rk4 < 0.01
    assert rk4 < 0.001


def test_contact_free_trajectory_matches_mujoco_euler(device):
    """Two seconds of the double pendulum agree with mj_step (Euler integrator) to 1e-4 rad."""
    mujoco = pytest.importorskip("mujoco")
    xml = CHAIN.format(dt=DT)
    m = _model(xml, device=device)
    s, c = m.state(), m.control()
    s.qpos.assign(np.array([[0.6, 0.3]], dtype=np.float32))
    mjm = mujoco.MjModel.from_xml_string(xml)
    mjm.opt.integrator = mujoco.mjtIntegrator.mjINT_EULER
    mjd = mujoco.MjData(mjm)
    mjd.qpos[:] = [0.6, 0.3]
    for _ in range(240):
        wb.step(m, s, c)
        mujoco.mj_step(mjm, mjd)
    np.testing.assert_allclose(s.qpos.numpy()[0], mjd.qpos, atol=1e-4)


BALL_FREE = """
<mujoco><option timestep="{dt}" integrator="RK4"/>
  <default><geom contype="0" conaffinity="0"/></default>
  <worldbody>
    <body name="p" pos="0 0 3"><joint type="ball"/>
      <geom type="capsule" fromto="0 0 0 0.2 0 -0.6" size="0.04" mass="1"/>
      <body name="q" pos="0.2 0 -0.6"><joint type="hinge" axis="1 1 0"/>
        <geom type="box" pos="0 0 -0.2" size="0.05 0.1 0.2" mass="0.5"/></body></body>
    <body name="f" pos="2 0 3" euler="20 30 40"><freejoint/>
      <geom type="box" size="0.3 0.2 0.05" mass="2"/>
      <body name="g" pos="0.3 0 0"><joint type="ball"/>
        <geom type="capsule" fromto="0 0 0 0.4 0 0" size="0.03" mass="0.3"/></body></body>
  </worldbody></mujoco>"""


@pytest.mark.parametrize("tree_parallel", [False, True], ids=["per_world", "tree_parallel"])
@pytest.mark.parametrize("which", ["chain", "ball_free"])
def test_contact_free_trajectory_matches_mujoco_rk4(which, tree_parallel, device):
    """Two seconds under RK4 agree with mj_step (integrator RK4) to 1e-4 in qpos: the double pendulum, and a
    swinging ball-joint pendulum with a hinge child next to a tumbling free body with a ball-jointed arm
    (quaternion stages: 1e-5 here, while summing the body angular velocities without MuJoCo's dexp^-1 map
    drifts to 4e-4)."""
    mujoco = pytest.importorskip("mujoco")
    xml = CHAIN.format(dt=DT) if which == "chain" else BALL_FREE.format(dt=DT)
    m = _model(xml, device=device, integrator="RK4", tree_parallel=tree_parallel)
    mjm = mujoco.MjModel.from_xml_string(xml)
    mjm.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
    mjd = mujoco.MjData(mjm)
    if which == "chain":
        mjd.qpos[:] = [0.6, 0.3]
    else:
        mjd.qvel[:] = [1.0, -0.5, 0.8, 2.0, 0.5, 1.0, 0.3, 0.2, -0.4, 3.0, -1.0, 2.0, 0.5]
    # both start from the float32-rounded state we simulate
    mjd.qpos[:] = mjd.qpos.astype(np.float32)
    mjd.qvel[:] = mjd.qvel.astype(np.float32)
    s, c = m.state(), m.control()
    s.qpos.assign(mjd.qpos[None].astype(np.float32))
    s.qvel.assign(mjd.qvel[None].astype(np.float32))
    for _ in range(240):
        wb.step(m, s, c)
        mujoco.mj_step(mjm, mjd)
    np.testing.assert_allclose(s.qpos.numpy()[0], mjd.qpos, atol=1e-4)


def test_mjcf_integrator_option(tmp_path):
    """<option integrator>: Euler and RK4 load as such, implicitfast as Euler, SimOptions.integrator overrides;
    implicit and unknown names raise MJCFError naming file, line and attribute."""
    def xml(value: str) -> str:
        return f'<mujoco>\n<option timestep="0.01" integrator="{value}"/>\n<worldbody/></mujoco>'

    for value, expect in (("Euler", "Euler"), ("RK4", "RK4"), ("implicitfast", "Euler")):
        assert _model(xml(value)).integrator == expect
    assert _model(CHAIN.format(dt=DT)).integrator == "Euler"  # MuJoCo's default
    assert _model(xml("RK4"), integrator="Euler").integrator == "Euler"
    assert _model(CHAIN.format(dt=DT), integrator="RK4").integrator == "RK4"
    with pytest.raises(ValueError, match="SimOptions.integrator"):
        _model(CHAIN.format(dt=DT), integrator="rk4")
    for value, pattern in (("implicit", r"opt\.xml:2: <option>: attribute 'integrator': 'implicit' is not supported"),
                           ("Verlet", r"opt\.xml:2: <option>: attribute 'integrator' must be")):
        path = tmp_path / "opt.xml"
        path.write_text(xml(value))
        with pytest.raises(MJCFError, match=pattern):
            wb.load_spec(path)


def test_implicitfast_mjcf_matches_mujoco_implicitfast(device):
    """A damped, sprung hinge + ball chain with a motor, integrator="implicitfast": our Euler step (damping
    implicit) follows MuJoCo's implicitfast to 1e-5 over 2 s (1.6e-7 measured)."""
    mujoco = pytest.importorskip("mujoco")
    xml = f"""
<mujoco><option timestep="{DT}" integrator="implicitfast"/>
  <worldbody><body name="a" pos="0 0 3"><joint name="a" type="hinge" axis="0 1 0" damping="2" stiffness="5"/>
    <geom type="capsule" fromto="0 0 0 0 0 -1.0" size="0.04" mass="1"/>
    <body name="b" pos="0 0 -1.0"><joint type="ball" damping="1"/>
      <geom type="capsule" fromto="0 0 0 0.1 0 -0.8" size="0.03" mass="0.6"/></body></body>
  </worldbody>
  <actuator><motor joint="a" gear="2" ctrlrange="-1 1"/></actuator></mujoco>"""
    m = _model(xml, device=device)
    mjm = mujoco.MjModel.from_xml_string(xml)
    assert m.integrator == "Euler" and mjm.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    mjd = mujoco.MjData(mjm)
    mjd.qpos[0] = 0.6
    mjd.qvel[:] = [1.0, 0.5, -0.3, 0.8]
    mjd.ctrl[:] = 0.7
    s, c = m.state(), m.control()
    s.qpos.assign(mjd.qpos[None].astype(np.float32))
    s.qvel.assign(mjd.qvel[None].astype(np.float32))
    c.ctrl.assign(np.array([[0.7]], dtype=np.float32))
    for _ in range(240):
        wb.step(m, s, c)
        mujoco.mj_step(mjm, mjd)
    np.testing.assert_allclose(s.qpos.numpy()[0], mjd.qpos, atol=1e-5)


FIXED_HUMANOID = open(wb.HUMANOID_PATH).read().replace('<freejoint name="root"/>', "").replace(
    '<geom name="floor" class="ground" size="50 50 0.1"/>', "")


def _sinusoid_targets(spec, t: float) -> np.ndarray:
    q = spec.qpos0.copy()
    for j in range(spec.njnt):
        a = spec.jnt_qposadr[j]
        ang = 0.4 * math.sin(2 * math.pi * t)
        if spec.jnt_type[j] == wb.spec.JointType.BALL:
            axis = np.array([1.0, 0.5, 0.3]) / np.linalg.norm([1.0, 0.5, 0.3])
            q[a : a + 4] = [math.cos(ang / 2), *(math.sin(ang / 2) * axis)]
        else:
            q[a] = ang
    return q


def _pose_error(spec, q: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Per-joint rotation angle [rad] between two poses (ball: angle of the relative rotation)."""
    out = []
    for j in range(1 if spec.jnt_type[0] == wb.spec.JointType.FREE else 0, spec.njnt):
        a = spec.jnt_qposadr[j]
        if spec.jnt_type[j] == wb.spec.JointType.BALL:
            out.append(2 * math.acos(min(1.0, abs(float(q[a : a + 4] @ target[a : a + 4])))))
        else:
            out.append(abs(q[a] - target[a]))
    return np.array(out)


@pytest.mark.parametrize("integrator", ["Euler", "RK4"])
def test_stable_pd_tracks_where_explicit_pd_diverges(integrator, device):
    """Root fixed, 1 Hz sinusoid on every joint with the paper's gains at dt = 1/120: SPD tracks (also as the
    RK4 step's split-off PD kick), explicit PD (semi-implicit Euler) blows up."""
    spd = _model(FIXED_HUMANOID, device=device, integrator=integrator)
    explicit = _model(FIXED_HUMANOID, device=device)
    explicit.set_per_world("dof_kp", np.zeros((1, explicit.nv)))
    explicit.set_per_world("dof_kd", np.zeros((1, explicit.nv)))
    spec = spd.spec
    kp, kd = spec.dof_kp, spec.dof_kd
    s1, c1 = spd.state(), spd.control()
    s2, c2 = explicit.state(), explicit.control()
    errors = []
    exploded = False
    for i in range(240):
        t = i * DT
        target = _sinusoid_targets(spec, t)
        c1.pd_target.assign(target[None].astype(np.float32))
        wb.step(spd, s1, c1)
        # explicit PD: tau = kp (target - q) - kd qdot from the current state, applied as a force
        q2, v2 = s2.qpos.numpy()[0], s2.qvel.numpy()[0]
        tau = np.zeros(spec.nv)
        for j in range(spec.njnt):
            a, d = spec.jnt_qposadr[j], spec.jnt_dofadr[j]
            if spec.jnt_type[j] == wb.spec.JointType.BALL:
                qc, qt = q2[a : a + 4], target[a : a + 4]
                # relative rotation conj(q) * target, as a rotation vector in the child frame
                w = qc[0] * qt[0] + qc[1:] @ qt[1:]
                vec = qc[0] * qt[1:] - qt[0] * qc[1:] - np.cross(qc[1:], qt[1:])
                ang = 2 * math.atan2(np.linalg.norm(vec), abs(w)) * np.sign(w if w != 0 else 1)
                err = vec / max(np.linalg.norm(vec), 1e-12) * ang
                tau[d : d + 3] = kp[d : d + 3] * err - kd[d : d + 3] * v2[d : d + 3]
            else:
                tau[d] = kp[d] * (target[a] - q2[a]) - kd[d] * v2[d]
        c2.qfrc_applied.assign(np.nan_to_num(tau, nan=0.0, posinf=0.0, neginf=0.0)[None].astype(np.float32))
        wb.step(explicit, s2, c2)
        if (s2.flags.numpy()[0] & wb.FLAG_NAN) or np.abs(s2.qvel.numpy()).max() > 1e3:
            exploded = True
        q1 = s1.qpos.numpy()[0]
        assert np.isfinite(q1).all() and s1.flags.numpy()[0] == 0
        if i > 60:
            errors.append(_pose_error(spec, q1, target))
    per_joint = np.array(errors).max(axis=0)
    # bounded everywhere; light joints track closely. The spine carries ~27 kg of upper body at 1 Hz with
    # kp 150 N m/rad, so its lag (~1 rad) is the gains' limit, not instability.
    assert per_joint.max() < 0.5 * math.pi
    assert np.median(per_joint) < 0.3
    assert exploded


@pytest.mark.parametrize("integrator", ["Euler", "RK4"])
def test_humanoid_stands_like_a_statue(integrator, device):
    """Dropped from 2 cm in its standing pose: feet penetrate <= 5 mm, root drift <= 1 cm, speed < 1 cm/s after 1 s.

    Under RK4 the contact impulse acts over the whole landing step, so the feet sink ~dt v / 2 (2.4 mm) before
    the penetration is pushed back out; Euler lands them exactly (0.002 mm)."""
    out = run_standing(nworld=2, seconds=10.0, device=device, integrator=integrator)
    assert not out["fell"] and out["flags"] == 0
    assert out["foot_penetration_max_m"] <= 0.005
    assert out["root_drift_after_1s_m"] <= 0.01
    assert out["root_speed_max_after_1s_m_s"] < 0.01


SLOPE = FREE_BOX.format(dt=DT, g="{g}", floor='<geom type="plane" size="10 10 0.1" friction="0.5"/>', z=0.1,
                        orient="", size="0.1 0.1 0.1", mass=1, mu=0.5)


@pytest.mark.parametrize("integrator", ["Euler", "RK4"])
@pytest.mark.parametrize("deg, slides", [(20.0, False), (35.0, True)])
def test_box_on_slope_coulomb(deg, slides, integrator, device):
    """mu = 0.5: a box stays at 20 deg and slides at 35 deg with deceleration g (sin - mu cos) within 5 %
    (with RK4 the contact and friction impulses are split off the smooth stages: the same answers)."""
    th = math.radians(deg)
    g = f"{9.81 * math.sin(th)} 0 {-9.81 * math.cos(th)}"  # tilted gravity = tilted plane
    m = _model(SLOPE.replace("{g}", g), device=device, integrator=integrator)
    s, c = m.state(), m.control()
    wb.step(m, s, c, nstep=60)  # settle
    x0, v0 = s.qpos.numpy()[0, 0], s.qvel.numpy()[0, 0]
    wb.step(m, s, c, nstep=120)
    x1, v1 = s.qpos.numpy()[0, 0], s.qvel.numpy()[0, 0]
    if slides:
        acc = (v1 - v0) / (120 * DT)
        assert acc == pytest.approx(9.81 * (math.sin(th) - 0.5 * math.cos(th)), rel=0.05)
    else:
        assert abs(x1 - x0) < 1e-3 and abs(v1) < 1e-3


BAD_MJCF = [  # (file, text, what the error must say)
    ("broken.xml", "<mujoco>\n<worldbody>\n<body>\n</worldbody></mujoco>", r"broken\.xml:4"),
    ("joint.xml", '<mujoco><worldbody>\n<body><joint type="spring"/><geom size="0.1"/></body>\n</worldbody></mujoco>',
     r"joint\.xml:2.*unknown joint type 'spring'"),
    ("elem.xml", '<mujoco><worldbody/>\n<equality><weld body1="a"/></equality></mujoco>',
     r"elem\.xml:2.*<equality>.*unsupported element"),
    ("attr.xml", '<mujoco><worldbody>\n<body wobble="1"><geom size="0.1"/></body></worldbody></mujoco>',
     r"attr\.xml:2.*unsupported attribute 'wobble'"),
    ("dflt.xml", '<mujoco><default>\n<joint wobble="1"/></default><worldbody/></mujoco>',
     r"dflt\.xml:2.*<joint>.*unsupported attribute 'wobble'"),
]


def test_malformed_mjcf_names_file_and_line(tmp_path):
    """Broken XML, an unknown joint type, unsupported elements/attributes (also in defaults) and a missing
    file each raise MJCFError naming file and line."""
    for name, text, pattern in BAD_MJCF:
        path = tmp_path / name
        path.write_text(text)
        with pytest.raises(MJCFError, match=pattern):
            wb.load_spec(path)
    with pytest.raises(MJCFError, match="cannot read"):
        wb.load_spec(tmp_path / "missing.xml")


@pytest.mark.parametrize("integrator", ["Euler", "RK4"])
def test_nan_state_is_rejected_and_flagged_per_world(integrator, device):
    """NaN in qpos (position or quaternion): validate_state names it; step flags those worlds and no other."""
    m = _model(FREE_BOX.format(dt=DT, g="0 0 -9.81", floor='<geom type="plane" size="10 10 0.1"/>', z=0.1, orient="",
                               size="0.1 0.1 0.1", mass=1, mu=1), nworld=3, device=device, integrator=integrator)
    s, c = m.state(), m.control()
    q = s.qpos.numpy()
    q[1, 2] = np.nan
    q[2, 4] = np.nan  # inside the root quaternion: normalising must not hide it
    s.qpos.assign(q)
    with pytest.raises(wb.StateError, match=r"qpos\[1, 2\]"):
        wb.validate_state(m, s)
    wb.step(m, s, c, nstep=30)
    flags = s.flags.numpy()
    assert flags[1] & wb.FLAG_NAN and flags[2] & wb.FLAG_NAN and flags[0] == 0
    qp = s.qpos.numpy()
    assert np.isfinite(qp).all()
    np.testing.assert_allclose(qp[1], qp[2])  # both bad worlds parked at qpos0 and stepped identically since
    assert abs(qp[0, 2] - 0.1) < 0.01  # the healthy world rests on the floor, untouched
