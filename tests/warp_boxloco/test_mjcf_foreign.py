"""MJCF models that installed packages ship, and compiler/option settings that change the dynamics: the same
mass matrix, bias forces and contact-free accelerations as MuJoCo, or a clear error where not simulated."""

from __future__ import annotations

import os

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

import warp_boxloco as wb  # noqa: E402
from warp_boxloco.mjcf import MJCFError, spec_from_string  # noqa: E402

N = 6  # random states, one per world


def _package_models() -> list[str]:
    out = []
    try:
        import gymnasium

        d = os.path.join(os.path.dirname(gymnasium.__file__), "envs/mujoco/assets")
        # half_cheetah: compiler settotalmass; the others: slide/hinge roots, springs, damping, armature
        out += [os.path.join(d, f) for f in ("half_cheetah.xml", "hopper.xml", "walker2d.xml", "ant.xml",
                                             "reacher.xml", "pusher.xml", "inverted_double_pendulum.xml",
                                             "inverted_pendulum.xml", "point.xml")]
    except ImportError:
        pass
    try:
        import dm_control

        d = os.path.join(os.path.dirname(dm_control.__file__), "suite")
        out += [os.path.join(d, f) for f in ("cheetah.xml", "finger.xml", "acrobot.xml", "cartpole.xml")]  # finger:
    except ImportError:  # gravity disabled by an option flag
        pass
    return out


def _compare(path_or_xml: str, tmp_path=None) -> None:
    """`test_dynamics_oracle.assert_matches_mujoco` on a file, or on MJCF text written to tmp_path."""
    from test_dynamics_oracle import assert_matches_mujoco

    path = path_or_xml
    if tmp_path is not None:
        path = str(tmp_path / "m.xml")
        with open(path, "w") as f:
            f.write(path_or_xml)
    assert_matches_mujoco(path, N, seed=3, bias_floor=1e-3)


@pytest.mark.parametrize("path", _package_models(), ids=os.path.basename)
def test_package_models_match_mujoco(path):
    """gymnasium's and dm_control's small models: the same smooth dynamics as MuJoCo."""
    _compare(path)


CHAIN_XML = """<mujoco><compiler {compiler}/><option {option}>{flag}</option>
<worldbody><body pos="0 0 1"><joint name="a" type="hinge" axis="0 1 0" stiffness="20" damping="2" range="-30 30"/>
<geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.03"/>
<body pos="0.3 0 0"><joint type="hinge" axis="1 0 0" damping="1"/>
<inertial pos="0.1 0 0" mass="0.001" diaginertia="{inertia}"/></body>
<body pos="0 0.1 0"><joint type="ball"/><geom type="box" size="0.1 0.02 0.01" mass="0.5"/></body></body>
</worldbody></mujoco>"""


class _Chain:
    """CHAIN_XML with a valid light-body inertia unless `inertia` says otherwise."""

    @staticmethod
    def format(compiler="", option="", flag="", inertia="1e-3 2e-3 2.5e-3"):
        return CHAIN_XML.format(compiler=compiler, option=option, flag=flag, inertia=inertia)


CHAIN = _Chain()
UNBALANCED = "1e-3 1e-3 1e-1"  # A + B < C: MuJoCo refuses it unless balanceinertia


@pytest.mark.parametrize("compiler", ['boundmass="0.2" boundinertia="0.01"', 'balanceinertia="true"',
                                      'settotalmass="7"', 'boundmass="0.3" balanceinertia="true" settotalmass="3"'])
def test_compiler_mass_rules_match_mujoco(compiler, tmp_path):
    """boundmass, boundinertia, balanceinertia (the light body violates the triangle inequality) and
    settotalmass give MuJoCo's masses and principal inertias, and its dynamics."""
    xml = CHAIN.format(compiler=compiler, inertia=UNBALANCED if "balanceinertia" in compiler else "1e-3 2e-3 2.5e-3")
    spec = spec_from_string(xml)
    (tmp_path / "m.xml").write_text(xml)
    mjm = mujoco.MjModel.from_xml_path(str(tmp_path / "m.xml"))
    np.testing.assert_allclose(spec.body_mass, mjm.body_mass, rtol=1e-9)
    ours = np.sort([np.linalg.eigvalsh(i) for i in spec.body_inertia], axis=1)
    np.testing.assert_allclose(ours, np.sort(mjm.body_inertia, axis=1), rtol=1e-9, atol=1e-15)
    _compare(xml, tmp_path)


@pytest.mark.parametrize("attrs", ['springref="10"', 'ref="5"', 'ref="5" springref="-12"'])
def test_springs_rest_at_springref_as_in_mujoco(attrs, tmp_path):
    """A hinge spring rests at springref (default 0), wherever ref puts qpos0: MuJoCo's qpos_spring."""
    xml = CHAIN.format().replace('stiffness="20"', f'stiffness="20" {attrs}')
    _compare(xml, tmp_path)
    spec = spec_from_string(xml)
    want = np.radians(float(attrs.split('springref="')[1].split('"')[0])) if "springref" in attrs else 0.0
    assert spec.qpos_spring[0] == pytest.approx(want)


@pytest.mark.parametrize("flag", ["gravity", "spring", "damper"])
def test_disable_flags_change_the_dynamics_as_in_mujoco(flag, tmp_path):
    """<flag gravity|spring|damper="disable"/> remove the same terms as in MuJoCo (contact-free qacc)."""
    _compare(CHAIN.format(compiler="", option="", flag=f'<flag {flag}="disable"/>'), tmp_path)


def test_contact_and_limit_flags(tmp_path):
    """contact / limit / constraint disabled: a box on the plane falls through like MuJoCo's, a hinge
    passes its range; enabled flags and inert ones change nothing."""
    box = """<mujoco><option timestep="0.01">{flag}</option><worldbody><geom type="plane" size="5 5 .1"/>
    <body pos="0 0 0.1"><freejoint/><geom type="box" size="0.1 0.1 0.1" mass="1"/></body></worldbody></mujoco>"""
    for flag, falls in (("", False), ('<flag contact="disable"/>', True), ('<flag constraint="disable"/>', True),
                        ('<flag energy="enable" warmstart="disable"/>', False)):
        xml = box.format(flag=flag)
        path = tmp_path / "b.xml"
        path.write_text(xml)
        model = wb.load_model(path, nworld=1)
        state, control = model.state(), model.control()
        for _ in range(10):
            wb.step(model, state, control)
        mjm = mujoco.MjModel.from_xml_path(str(path))
        mjd = mujoco.MjData(mjm)
        for _ in range(10):
            mujoco.mj_step(mjm, mjd)
        z, zm = state.qpos.numpy()[0, 2], mjd.qpos[2]
        assert (z < 0.09) == falls and (zm < 0.09) == falls
        if falls:
            assert z == pytest.approx(zm, abs=1e-4)  # free fall, both integrators semi-implicit Euler
    for flag in ("limit", "constraint"):
        assert not spec_from_string(CHAIN.format(compiler="", option="", flag=f'<flag {flag}="disable"/>')
                                    ).jnt_limited.any()
    assert spec_from_string(CHAIN.format(compiler="", option="", flag="")).jnt_limited[0]


BAD = [
    ("", 'density="1.2"', "", r"m\.xml:1: <option>: attribute 'density' turns on MuJoCo's fluid forces"),
    ("", 'viscosity="0.1"', "", r"attribute 'viscosity' turns on MuJoCo's fluid forces"),
    ("", 'wind="1 0 0"', "", r"attribute 'wind' turns on"),
    ("", "", '<flag gravity="off"/>', r"flag 'gravity' must be enable or disable, got 'off'"),
    ("", "", '<flag levitation="enable"/>', r"unknown flag 'levitation'"),
]


FRAMES_XML = """<mujoco><default><default class="f"><geom type="box" size="0.05 0.03 0.02" density="700"/>
<joint damping="0.2"/></default></default>
<worldbody><frame pos="0 0 0.2" euler="0 10 0"><geom type="box" size="1 1 0.1"/></frame>
<frame name="outer" pos="0.1 0 1" axisangle="0 0 1 40"><frame pos="0 0.2 0" xyaxes="0 1 0 -1 0 1">
<body pos="0.1 0 0" euler="10 0 0"><frame pos="0.05 0 0" quat="0.9 0.1 0.3 0">
<joint type="hinge" axis="0 1 0" pos="0 0 0.03"/><geom type="capsule" fromto="0 0 0 0.3 0.05 0" size="0.03"/></frame>
<frame childclass="f" zaxis="1 1 0"><geom pos="0.1 0 0"/><body pos="0.3 0 0"><joint type="ball" pos="0.01 0 0"/>
<geom pos="0.1 0 0.02"/><frame pos="0 0 0.1" euler="0 0 45">
<inertial pos="0.05 0.02 0" mass="0.7" diaginertia="0.01 0.02 0.025"/></frame></body></frame>
</body></frame></frame></worldbody></mujoco>"""


def test_frames_place_their_contents_like_mujoco(tmp_path):
    """<frame> (nested, in bodies and in the worldbody, with every orientation form and a childclass) moves the
    bodies, joints, geoms and inertials inside it as MuJoCo does: the same body, joint and geom poses and the same
    dynamics."""
    from warp_boxloco.mjcf import quat_to_mat

    path = tmp_path / "frames.xml"
    path.write_text(FRAMES_XML)
    mjm = mujoco.MjModel.from_xml_path(str(path))
    spec = wb.load_spec(path)
    np.testing.assert_allclose(spec.body_pos, mjm.body_pos, atol=1e-12)
    np.testing.assert_allclose(np.abs(np.sum(spec.body_quat * mjm.body_quat, axis=1)), 1.0, atol=1e-12)
    np.testing.assert_allclose(spec.jnt_pos, mjm.jnt_pos, atol=1e-12)
    np.testing.assert_allclose(spec.jnt_axis, mjm.jnt_axis, atol=1e-12)
    np.testing.assert_allclose(spec.geom_pos, mjm.geom_pos, atol=1e-12)
    for g in range(mjm.ngeom):  # a capsule is symmetric about its axis and end to end (MuJoCo's frame differs
        ours, theirs = quat_to_mat(spec.geom_quat[g]), quat_to_mat(mjm.geom_quat[g])  # so): the axis' line
        if mjm.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE:
            assert abs(ours[:, 2] @ theirs[:, 2]) == pytest.approx(1.0, abs=1e-12)
        else:
            np.testing.assert_allclose(ours, theirs, atol=1e-12)
    np.testing.assert_allclose(spec.geom_size, mjm.geom_size, atol=1e-12)
    _compare(FRAMES_XML, tmp_path)


def test_package_model_with_fluid_forces_is_a_clear_error():
    """gymnasium's swimmer swims through MuJoCo's fluid model (option density/viscosity): refused up front with
    its file and line rather than simulated without the forces that move it."""
    gymnasium = pytest.importorskip("gymnasium")
    path = os.path.join(os.path.dirname(gymnasium.__file__), "envs/mujoco/assets/swimmer.xml")
    with pytest.raises(MJCFError, match=r"swimmer\.xml:\d+: <option>: attribute '(density|viscosity)' turns on"):
        wb.load_spec(path)


def test_unbalanced_inertia_is_refused_like_mujoco(tmp_path):
    """A principal inertia violating A + B >= C is an error (MuJoCo's too) unless balanceinertia is on."""
    path = tmp_path / "u.xml"
    path.write_text(CHAIN.format(inertia=UNBALANCED))
    with pytest.raises(MJCFError, match=r"u\.xml:5: <inertial>: principal inertia .* violates A \+ B >= C"):
        wb.load_spec(path)
    with pytest.raises(ValueError, match=r"A \+ B >= C"):
        mujoco.MjModel.from_xml_path(str(path))


@pytest.mark.parametrize("compiler,option,flag,pattern", BAD)
def test_unsimulated_settings_are_clear_errors(compiler, option, flag, pattern, tmp_path):
    """Fluid forces and malformed or unknown flags raise MJCFError naming file, line and setting."""
    path = tmp_path / "m.xml"
    path.write_text(CHAIN.format(compiler=compiler, option=option, flag=flag).replace("\n", " "))
    with pytest.raises(MJCFError, match=pattern):
        wb.load_spec(path)


@pytest.mark.parametrize("old,new,pattern", [
    ('damping="2"', 'damping="nan"', r"j\.xml:2: <joint>: attribute 'damping' has a non-finite value 'nan'"),
    ('damping="2"', 'damping="lots"', r"<joint>: attribute 'damping' must be numbers, got 'lots'"),
    ('stiffness="20"', 'stiffness="inf"', r"attribute 'stiffness' has a non-finite value"),
    ('mass="0.5"', 'mass="nan"', r"<geom>: attribute 'mass' has a non-finite value 'nan'"),
    ('mass="0.5"', 'density="inf"', r"<geom>: attribute 'density' has a non-finite value 'inf'"),
    ('mass="0.5"', 'mass="0.5" contype="one"', r"<geom>: attribute 'contype' must be an integer, got 'one'"),
])
def test_bad_scalar_attributes_are_clear_errors(old, new, pattern):
    """Single-number attributes are checked like the vector ones: NaN, infinity or text name the attribute (a NaN
    damping or mass used to load and poison the dynamics)."""
    xml = CHAIN.format().replace(old, new)
    assert new in xml
    with pytest.raises(MJCFError, match=pattern):
        spec_from_string(xml, "j.xml")


def test_unsimulated_joint_and_body_attributes(tmp_path):
    """gravcomp and springdamper are errors; frictionloss warns."""
    base = CHAIN.format(compiler="", option="", flag="")
    cases = [
        (base.replace('<body pos="0.3 0 0">', '<body pos="0.3 0 0" gravcomp="1">'), "'gravcomp'"),
        (base.replace('damping="1"/>', 'damping="1" springdamper="0.1 1"/>'), "'springdamper' is not supported"),
    ]
    for xml, pattern in cases:
        with pytest.raises(MJCFError, match=pattern):
            spec_from_string(xml, "j.xml")
    with pytest.warns(UserWarning, match="frictionloss .* not simulated"):
        spec_from_string(base.replace('damping="1"/>', 'damping="1" frictionloss="0.2"/>'))


@pytest.mark.parametrize("path", _package_models(), ids=os.path.basename)
def test_package_models_simulate_with_contacts(path):
    """Each package model, kicked with random joint velocities, runs 1 s with contacts and limits on: finite,
    no world flagged (NaN, overflow, fell through), no blow-up."""
    model = wb.load_model(path, nworld=4, device="cpu")
    state, control = model.state(), model.control()
    state.qvel.assign((np.random.default_rng(0).normal(size=(4, model.nv)) * 0.5).astype(np.float32))
    wb.step(model, state, control, nstep=int(round(1.0 / model.dt)))
    qpos, qvel = state.qpos.numpy(), state.qvel.numpy()
    assert np.isfinite(qpos).all() and np.isfinite(qvel).all()
    assert not state.flags.numpy().any() and np.abs(qvel).max() < 50.0
