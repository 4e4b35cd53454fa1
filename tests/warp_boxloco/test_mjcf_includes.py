"""MJCF `<include>` expansion and deep body trees, checked against MuJoCo's own compiler."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

import warp_boxloco as wb
from warp_boxloco.mjcf import MJCFError


def _chain(n: int) -> str:
    """A free root with an n-link hinge chain nested n deep (deeper than any include limit)."""
    body = ""
    for i in reversed(range(n)):
        axis = "0 1 0" if i % 2 else "1 0 0"
        body = (f'<body name="l{i}" pos="0 0 -0.1"><joint name="j{i}" type="hinge" axis="{axis}"/>'
                f'<geom type="capsule" fromto="0 0 0 0 0 -0.1" size="0.02"/>{body}</body>')
    return f'<body name="root" pos="0 0 5"><freejoint/><geom type="box" size="0.1 0.1 0.1"/>{body}</body>'


def test_deep_body_tree_loads_like_mujoco(tmp_path):
    """Forty nested links (dm_control's dog tail is about as deep) compile to MuJoCo's tree and masses."""
    path = tmp_path / "chain.xml"
    path.write_text(f"<mujoco><worldbody>{_chain(40)}</worldbody></mujoco>")
    spec = wb.load_spec(path)
    ref = mujoco.MjModel.from_xml_path(str(path))
    assert (spec.nbody, spec.nq, spec.nv) == (ref.nbody, ref.nq, ref.nv) == (42, 47, 46)
    np.testing.assert_array_equal(spec.body_parentid[1:], ref.body_parentid[1:])  # world: -1 here, 0 in MuJoCo
    np.testing.assert_allclose(spec.body_mass, ref.body_mass, rtol=1e-6)


def test_nested_includes_expand_in_place(tmp_path):
    """main -> parts/defaults.xml (default classes) and parts/body.xml -> parts/arm.xml (relative to the
    including file): the same model as MuJoCo compiles."""
    parts = tmp_path / "parts"
    parts.mkdir()
    (parts / "defaults.xml").write_text('<mujoco><default><geom density="500"/></default></mujoco>')
    (parts / "arm.xml").write_text(
        '<mujoco><body name="arm" pos="0.2 0 0"><joint type="ball"/><geom size="0.05"/></body></mujoco>')
    (parts / "body.xml").write_text(
        '<mujoco><body name="torso" pos="0 0 1"><freejoint/><geom type="box" size="0.1 0.2 0.3"/>'
        '<include file="arm.xml"/></body></mujoco>')
    main = tmp_path / "main.xml"
    main.write_text('<mujoco><include file="parts/defaults.xml"/><worldbody><include file="parts/body.xml"/>'
                    "</worldbody></mujoco>")
    spec = wb.load_spec(main)
    ref = mujoco.MjModel.from_xml_path(str(main))
    assert spec.body_name[1:] == ["torso", "arm"] and (spec.nq, spec.nv) == (ref.nq, ref.nv) == (11, 9)
    np.testing.assert_allclose(spec.body_mass, ref.body_mass, rtol=1e-6)  # density 500 from the included default


def test_include_cycle_is_named(tmp_path):
    """a.xml -> b.xml -> a.xml is an error naming the including file, its line and the cycle."""
    (tmp_path / "a.xml").write_text('<mujoco><worldbody>\n<include file="b.xml"/></worldbody></mujoco>')
    (tmp_path / "b.xml").write_text('<mujoco>\n\n<include file="a.xml"/></mujoco>')
    with pytest.raises(MJCFError, match=r"b\.xml:3: <include>: include cycle: .*a\.xml -> .*b\.xml -> .*a\.xml"):
        wb.load_spec(tmp_path / "a.xml")
