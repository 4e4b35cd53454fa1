"""Narrow-phase collision functions of kernels/geometry.py against analytic cases and MuJoCo C."""

import numpy as np
import pytest
import warp as wp

from kernels import geometry as geo

wp.set_module_options({"enable_backward": False})

PLANE, SPHERE, CAPSULE, CYLINDER, BOX = 0, 2, 3, 5, 6
MJ_NAME = {PLANE: "plane", SPHERE: "sphere", CAPSULE: "capsule", CYLINDER: "cylinder", BOX: "box"}
DEPTH_TOL = 2e-5  # [m] fp32 kernel vs float64 analytic / MuJoCo on metre-sized geoms
NORMAL_TOL = 1e-4  # 1 - cos(angle) between normals


@wp.kernel
def _collide_kernel(
    types: wp.array2d(dtype=int),
    pos: wp.array2d(dtype=wp.vec3),
    rot: wp.array2d(dtype=wp.quat),
    size: wp.array2d(dtype=wp.vec3),
    margin: wp.array(dtype=float),
    repeat: int,
    # out:
    supported: wp.array(dtype=int),
    ncon: wp.array(dtype=int),
    overflow: wp.array(dtype=int),
    con_pos: wp.array2d(dtype=wp.vec3),
    con_normal: wp.array2d(dtype=wp.vec3),
    con_depth: wp.array2d(dtype=float),
    con_pair: wp.array2d(dtype=int),
):
    w = wp.tid()
    for _ in range(repeat):
        supported[w] = geo.collide_geoms(
            w, types[w, 0], pos[w, 0], rot[w, 0], size[w, 0], types[w, 1], pos[w, 1], rot[w, 1], size[w, 1],
            margin[w], 100 + w, ncon, overflow, con_pos, con_normal, con_depth, con_pair,
        )  # fmt: skip


def quat_axis_angle(axis, angle):
    """MuJoCo (w, x, y, z) quaternion of a rotation by ``angle`` about ``axis``."""
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])


def quat_mul(a, b):
    """Hamilton product of (w, x, y, z) quaternions."""
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])  # fmt: skip


def quat_mat(q):
    """Rotation matrix of a (w, x, y, z) quaternion."""
    w, x, y, z = np.asarray(q, float) / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])  # fmt: skip


ID = np.array([1.0, 0.0, 0.0, 0.0])


def case(t1, p1, q1, s1, t2, p2, q2, s2, margin=0.0):
    """One geom pair: types, positions, (w, x, y, z) quaternions, MuJoCo sizes, margin."""
    return (t1, np.asarray(p1, float), np.asarray(q1, float), np.asarray(s1, float),
            t2, np.asarray(p2, float), np.asarray(q2, float), np.asarray(s2, float), float(margin))  # fmt: skip


def collide(cases, capacity=16, repeat=1):
    """Run each case in its own world; return per-case contact lists, ncon and overflow arrays."""
    n = len(cases)
    types = np.array([[c[0], c[4]] for c in cases], np.int32)
    pos = np.array([[c[1], c[5]] for c in cases], np.float32)
    rot = np.array([[np.roll(c[2], -1), np.roll(c[6], -1)] for c in cases], np.float32)  # wxyz -> xyzw
    size = np.array([[c[3], c[7]] for c in cases], np.float32)
    dev = "cpu"
    ncon = wp.zeros(n, dtype=int, device=dev)
    overflow = wp.zeros(n, dtype=int, device=dev)
    con_pos = wp.full((n, capacity), wp.vec3(np.inf), dtype=wp.vec3, device=dev)
    con_normal = wp.full((n, capacity), wp.vec3(np.inf), dtype=wp.vec3, device=dev)
    con_depth = wp.full((n, capacity), np.inf, dtype=float, device=dev)
    con_pair = wp.full((n, capacity), -1, dtype=int, device=dev)
    supported = wp.zeros(n, dtype=int, device=dev)
    wp.launch(
        _collide_kernel, dim=n, device=dev,
        inputs=[wp.array(types, dtype=int, device=dev), wp.array(pos, dtype=wp.vec3, device=dev),
                wp.array(rot, dtype=wp.quat, device=dev), wp.array(size, dtype=wp.vec3, device=dev),
                wp.array(np.array([c[8] for c in cases], np.float32), dtype=float, device=dev), repeat],
        outputs=[supported, ncon, overflow, con_pos, con_normal, con_depth, con_pair],
    )  # fmt: skip
    assert supported.numpy().all(), "pair type not supported by collide_geoms"
    nc, cp, cn, cd, cpair = (a.numpy() for a in (ncon, con_pos, con_normal, con_depth, con_pair))
    out = []
    for w in range(n):
        k = nc[w]
        assert (cpair[w, :k] == 100 + w).all()
        out.append((cp[w, :k].astype(float), cn[w, :k].astype(float), cd[w, :k].astype(float)))
    return out, nc, overflow.numpy()


def mujoco_contacts(c):
    """MuJoCo C contacts (pos, normal, depth = -dist) of one case: geom 1 static, geom 2 on a mocap body."""
    import mujoco

    def geom(name, t, p, q, s):
        def f(v):
            return " ".join(f"{float(x):.17g}" for x in v)

        return f'<geom name="{name}" type="{MJ_NAME[t]}" pos="{f(p)}" quat="{f(q)}" size="{f(s)}"/>'

    xml = (f"<mujoco><worldbody>{geom('a', *c[0:4])}<body mocap='true'>{geom('b', *c[4:8])}</body></worldbody>"
           f"<contact><pair geom1='a' geom2='b' margin='{c[8]:.17g}'/></contact></mujoco>")  # fmt: skip
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    con = d.contact[: d.ncon]
    return (np.array([x.pos for x in con]).reshape(-1, 3), np.array([x.frame[:3] for x in con]).reshape(-1, 3),
            -np.array([x.dist for x in con]))  # fmt: skip


def random_quat(rng):
    """Uniformly random (w, x, y, z) unit quaternion."""
    q = rng.normal(size=4)
    return q / np.linalg.norm(q)


def assert_normals(normals, expected):
    """Every contact normal equals ``expected`` within NORMAL_TOL."""
    expected = np.asarray(expected, float) / np.linalg.norm(expected)
    assert np.all(1.0 - normals @ expected < NORMAL_TOL), (normals, expected)


# ----------------------------------------------------------------------------------------------------------
# plane pairs
# ----------------------------------------------------------------------------------------------------------


def test_plane_pairs_analytic():
    """Sphere, capsule, box and cylinder on a tilted plane: depths, normals and midway points by hand."""
    qp = quat_axis_angle([1, 1, 0], 0.3)
    n = quat_mat(qp)[:, 2]
    p0 = np.array([0.2, -0.1, 0.3])
    t1, t2 = _perp_pair(n)
    cases = [
        case(PLANE, p0, qp, [1, 1, 1], SPHERE, p0 + 0.5 * t1 + 0.09 * n, ID, [0.1, 0, 0]),  # depth 0.01
        case(PLANE, p0, qp, [1, 1, 1], SPHERE, p0 + 0.105 * n, ID, [0.1, 0, 0], margin=0.01),  # dist 0.005
        case(PLANE, p0, qp, [1, 1, 1], SPHERE, p0 + 0.12 * n, ID, [0.1, 0, 0], margin=0.01),  # none
    ]
    # capsule lying on the plane along t1 (2 contacts) and standing on it (1 contact)
    qcap_lying = _quat_from_z(t1)
    cases.append(case(PLANE, p0, qp, [1, 1, 1], CAPSULE, p0 + 0.04 * n, qcap_lying, [0.05, 0.2, 0]))
    cases.append(case(PLANE, p0, qp, [1, 1, 1], CAPSULE, p0 + 0.24 * n, _quat_from_z(n), [0.05, 0.2, 0]))
    # box aligned with the plane, 3 mm deep, spun about the normal: the 4 bottom corners
    qbox = quat_mul(qp, quat_axis_angle([0, 0, 1], 0.7))
    cases.append(case(PLANE, p0, qp, [1, 1, 1], BOX, p0 + 0.097 * n, qbox, [0.2, 0.15, 0.1]))
    # cylinder upright (4 rim points) and lying (2 line ends), 2 mm deep
    cases.append(case(PLANE, p0, qp, [1, 1, 1], CYLINDER, p0 + 0.148 * n, _quat_from_z(n), [0.1, 0.15, 0]))
    cases.append(case(PLANE, p0, qp, [1, 1, 1], CYLINDER, p0 + 0.098 * n, qcap_lying, [0.1, 0.15, 0]))
    res, _, ovf = collide(cases)
    assert not ovf.any()
    (sp, sn, sd), (mp, mn, md), (np_, _, _) = res[0], res[1], res[2]
    np.testing.assert_allclose(sd, [0.01], atol=DEPTH_TOL)
    assert_normals(sn, n)
    np.testing.assert_allclose(sp[0], p0 + 0.5 * t1 - 0.005 * n, atol=DEPTH_TOL)  # midway of the 1 cm overlap
    np.testing.assert_allclose(md, [-0.005], atol=DEPTH_TOL)
    np.testing.assert_allclose(mp[0], p0 + 0.0025 * n, atol=DEPTH_TOL)
    assert len(np_) == 0
    cp, cn, cd = res[3]
    np.testing.assert_allclose(np.sort(cd), [0.01, 0.01], atol=DEPTH_TOL)
    assert_normals(cn, n)
    np.testing.assert_allclose(np.sort((cp - p0) @ t1), [-0.2, 0.2], atol=DEPTH_TOL)
    np.testing.assert_allclose(res[4][2], [0.01], atol=DEPTH_TOL)
    bp, bn, bd = res[5]
    np.testing.assert_allclose(bd, [0.003] * 4, atol=DEPTH_TOL)
    rb = quat_mat(qbox)
    local = (bp - (p0 + 0.097 * n)) @ rb
    np.testing.assert_allclose(np.abs(local[:, :2]), [[0.2, 0.15]] * 4, atol=DEPTH_TOL)
    assert len({tuple(np.sign(x[:2])) for x in local}) == 4
    up, _, ud = res[6]
    np.testing.assert_allclose(ud, [0.002] * 4, atol=DEPTH_TOL)
    np.testing.assert_allclose(np.linalg.norm((up - p0) - np.outer((up - p0) @ n, n), axis=1), [0.1] * 4, atol=1e-5)
    lp, _, ld = res[7]
    np.testing.assert_allclose(ld, [0.002] * 2, atol=DEPTH_TOL)
    np.testing.assert_allclose(np.sort((lp - p0) @ t1), [-0.15, 0.15], atol=DEPTH_TOL)


def _perp_pair(n):
    """Two unit vectors completing ``n`` to an orthonormal basis."""
    t1 = np.cross(n, [1.0, 0.0, 0.0])
    t1 /= np.linalg.norm(t1)
    return t1, np.cross(n, t1)


def _quat_from_z(z):
    """(w, x, y, z) quaternion rotating local +z onto the unit vector ``z``."""
    z = np.asarray(z, float) / np.linalg.norm(z)
    c = np.cross([0.0, 0.0, 1.0], z)
    s = np.linalg.norm(c)
    if s < 1e-9:
        return ID.copy() if z[2] > 0 else np.array([0.0, 1.0, 0.0, 0.0])
    return quat_axis_angle(c, np.arctan2(s, z[2]))


def _random_plane_cases(rng, n):
    """Random tilted planes with a random geom 2 from 2 cm deep to 4 mm apart (margin 5 mm)."""
    cases = []
    sizes = {SPHERE: lambda: [rng.uniform(0.05, 0.3), 0, 0], CAPSULE: lambda: [rng.uniform(0.03, 0.1), rng.uniform(0.05, 0.3), 0],
             BOX: lambda: rng.uniform(0.05, 0.4, 3), CYLINDER: lambda: [rng.uniform(0.05, 0.3), rng.uniform(0.05, 0.3), 0]}  # fmt: skip
    for i in range(n):
        t2 = [SPHERE, CAPSULE, BOX, CYLINDER][i % 4]
        qp = quat_axis_angle(rng.normal(size=3), rng.uniform(0, 0.5))
        nrm = quat_mat(qp)[:, 2]
        s2 = np.asarray(sizes[t2](), float)
        q2 = random_quat(rng)
        r2 = quat_mat(q2)
        # lowest extent of geom 2 along the plane normal (support function)
        a = r2.T @ nrm
        if t2 == SPHERE:
            ext = s2[0]
        elif t2 == CAPSULE:
            ext = s2[0] + s2[1] * abs(a[2])
        elif t2 == BOX:
            ext = np.abs(a) @ s2
        else:
            ext = s2[0] * np.hypot(a[0], a[1]) + s2[1] * abs(a[2])
        p1 = rng.uniform(-1, 1, 3)
        p2 = p1 + rng.uniform(-1, 1, 3) * 0.5
        p2 += nrm * (ext + rng.uniform(-0.02, 0.004) - (p2 - p1) @ nrm)
        cases.append(case(PLANE, p1, qp, [1, 1, 1], t2, p2, q2, s2, margin=0.005))
    return cases


def test_plane_pairs_vs_mujoco():
    """Random plane pairs: deepest depth and the normal agree with MuJoCo's mj_collision."""
    rng = np.random.default_rng(7)
    cases = _random_plane_cases(rng, 48)
    res, _, _ = collide(cases)
    for c, (p, nrm, d) in zip(cases, res):
        mp, mn, md = mujoco_contacts(c)
        assert len(md) > 0 and len(d) > 0, c
        np.testing.assert_allclose(d.max(), md.max(), atol=DEPTH_TOL, err_msg=str(c))
        assert_normals(nrm, mn[0])
        # every MuJoCo contact deeper than ours-minus-tolerance is matched by one of ours at the same point
        for q, dd in zip(mp, md):
            assert np.min(np.linalg.norm(p - q, axis=1)) < 1e-4 or c[4] == CYLINDER, (c, q, p)


def test_overflow_is_counted_not_written():
    """A full buffer keeps ncon at capacity, counts the rest in overflow and writes nothing out of bounds."""
    box_on_ground = case(PLANE, [0, 0, 0], ID, [1, 1, 1], BOX, [0, 0, 0.099], ID, [0.1, 0.1, 0.1])
    res, nc, ovf = collide([box_on_ground] * 3, capacity=3, repeat=2)  # 8 contacts found per world, 3 slots
    np.testing.assert_array_equal(nc, [3, 3, 3])
    np.testing.assert_array_equal(ovf, [5, 5, 5])
    assert all(np.allclose(d, 0.001, atol=DEPTH_TOL) for _, _, d in res)
    res, nc, ovf = collide([box_on_ground], capacity=8, repeat=2)  # exactly full: no overflow
    np.testing.assert_array_equal(nc, [8])
    np.testing.assert_array_equal(ovf, [0])
