"""Shared fixtures of the USD tests: a recording of the humanoid made with MuJoCo's forward kinematics."""

from __future__ import annotations

import numpy as np
import pytest

from warp_boxloco.recording import Recording, Shape, shapes_from_spec

T = 24
FPS = 30.0


def _qmul(a, b):
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )


def _rotate(q, v):
    return _qmul(_qmul(q, np.array([0.0, *v])), q * np.array([1, -1, -1, -1]))[1:]


@pytest.fixture(scope="session")
def rec() -> Recording:
    """T frames of the humanoid walking through random smooth poses (MuJoCo FK) and two moving boxes."""
    mujoco = pytest.importorskip("mujoco")
    from warp_boxloco.mjcf import load_spec

    spec = load_spec()
    m = mujoco.MjModel.from_xml_path(spec.path)
    d = mujoco.MjData(m)
    rng = np.random.default_rng(0)
    a0, a1 = rng.normal(size=m.nv), rng.normal(size=m.nv)
    pos, quat = [], []
    for f in range(T):
        s = f / (T - 1)
        d.qpos[:] = m.qpos0
        d.qpos[:3] = [0.7 * s, 0.2 * s, 0.95]
        dq = 0.6 * ((1 - s) * a0 + s * a1)
        mujoco.mj_integratePos(m, d.qpos, dq, 1.0)  # a genuine rotation of every ball joint and the root
        mujoco.mj_kinematics(m, d)
        pos.append(d.xpos[1:].copy())
        quat.append(d.xquat[1:].copy())
    names, parents, shapes = shapes_from_spec(spec)
    t = np.linspace(0, 1, T)[:, None]
    opos = np.stack(
        [
            np.column_stack([1 + t[:, 0], 0 * t[:, 0], 0.2 + 0 * t[:, 0]]),
            np.column_stack([-1 + 0 * t[:, 0], t[:, 0], 0.7 + 0.1 * t[:, 0]]),
        ],
        axis=1,
    )
    oq = np.zeros((T, 2, 4))
    oq[:, :, 0] = np.cos(0.5 * t)
    oq[:, :, 3] = np.sin(0.5 * t)
    return Recording(
        FPS,
        names,
        parents,
        np.array(pos),
        np.array(quat),
        shapes,
        ["box_a", "cyl_b"],
        opos,
        oq,
        [Shape("box", [0.2, 0.2, 0.2]), Shape("cylinder", [0.2, 0.1, 0])],
        [("platform_0", Shape("box", [0.25, 0.25, 0.25], [-1.0, 0.0, 0.25]))],
        [np.array([[0, 0, 0.01], [1, 0.5, 0.01], [2, 0, 0.01]])],
        "test",
    )
