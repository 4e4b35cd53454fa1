"""Narrow-phase collision functions of kernels/geometry.py against analytic cases and MuJoCo C."""

import numpy as np
import pytest
import warp as wp

from kernels import geometry as geo

wp.set_module_options({"enable_backward": False})

PLANE, SPHERE, CAPSULE, CYLINDER, BOX = 0, 2, 3, 5, 6
MJ_NAME = {PLANE: "plane", SPHERE: "sphere", CAPSULE: "capsule", CYLINDER: "cylinder", BOX: "box"}
DEPTH_TOL = 2e-6  # [m] fp32 kernel vs float64 analytic / MuJoCo on metre-sized geoms (measured max 4e-7)
NORMAL_TOL = 1e-5  # 1 - cos(angle) between normals: 0.26 deg (measured max 0.12 deg)
_DEVICE = ["cpu"]  # set from conftest's --device by the autouse fixture below


@pytest.fixture(autouse=True)
def _warp_device(device):
    """Run every kernel of this module on the --device given to pytest (default cpu)."""
    _DEVICE[0] = device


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
    dev = _DEVICE[0]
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


def _mujoco_model(c):
    """MuJoCo model and data of one case: geom 1 static, geom 2 alone on a mocap body, an explicit pair."""
    import mujoco

    def f(v):
        return " ".join(f"{float(x):.17g}" for x in v)

    t1, p1, q1, s1, t2, p2, q2, s2, margin = c
    xml = (f"<mujoco><worldbody><geom name='a' type='{MJ_NAME[t1]}' pos='{f(p1)}' quat='{f(q1)}' size='{f(s1)}'/>"
           f"<body mocap='true' pos='{f(p2)}' quat='{f(q2)}'><geom name='b' type='{MJ_NAME[t2]}' size='{f(s2)}'/>"
           f"</body></worldbody><contact><pair geom1='a' geom2='b' margin='{margin:.17g}'/></contact></mujoco>")
    m = mujoco.MjModel.from_xml_string(xml)
    return m, mujoco.MjData(m)


def mujoco_contacts(c):
    """MuJoCo C contacts (pos, normal, depth = -dist) of one case."""
    import mujoco

    m, d = _mujoco_model(c)
    mujoco.mj_forward(m, d)
    con = d.contact[: d.ncon]
    return (np.array([x.pos for x in con]).reshape(-1, 3), np.array([x.frame[:3] for x in con]).reshape(-1, 3),
            -np.array([x.dist for x in con]))  # fmt: skip


def place_by_mujoco(c, direction, dist):
    """Bring geom 2 in along ``direction`` until MuJoCo's mj_geomDistance first drops to ``dist``; new case.

    Marches in from 2 m in 5 mm steps, then bisects the last step: MuJoCo's distance is not monotone once
    one geom's core is inside the other, so plain bisection from the centre could land there.
    """
    import mujoco

    m, d = _mujoco_model(c)
    start = np.array(c[5])

    def distance(s):
        d.mocap_pos[0] = start + direction * s
        mujoco.mj_kinematics(m, d)
        return mujoco.mj_geomDistance(m, d, 0, 1, 10.0, None)

    hi = 2.0
    while distance(hi - 0.005) >= dist:
        hi -= 0.005
    lo = hi - 0.005
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        if distance(mid) < dist:
            lo = mid
        else:
            hi = mid
    return c[:5] + (start + direction * hi,) + c[6:]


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
    (sp, sn, sd), (mp, _, md), (np_, _, _) = res[0], res[1], res[2]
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
    sizes = {SPHERE: lambda: [rng.uniform(0.05, 0.3), 0, 0],
             CAPSULE: lambda: [rng.uniform(0.03, 0.1), rng.uniform(0.05, 0.3), 0],
             BOX: lambda: rng.uniform(0.05, 0.4, 3),
             CYLINDER: lambda: [rng.uniform(0.05, 0.3), rng.uniform(0.05, 0.3), 0]}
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
    for c, (p, nrm, d) in zip(cases, res, strict=True):
        mp, mn, md = mujoco_contacts(c)
        assert len(md) > 0 and len(d) > 0, c
        np.testing.assert_allclose(d.max(), md.max(), atol=DEPTH_TOL, err_msg=str(c))
        assert_normals(nrm, mn[0])
        # every MuJoCo contact deeper than ours-minus-tolerance is matched by one of ours at the same point
        for q in mp:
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


# ----------------------------------------------------------------------------------------------------------
# box-box
# ----------------------------------------------------------------------------------------------------------


def hull_area(points, normal):
    """Area of the convex hull of ``points`` projected on the plane normal to ``normal`` (monotone chain)."""
    t1, t2 = _perp_pair(np.asarray(normal, float) / np.linalg.norm(normal))
    pts = sorted({(round(float(p @ t1), 9), round(float(p @ t2), 9)) for p in points})
    if len(pts) < 3:
        return 0.0

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    hull = []
    for seq in (pts, pts[::-1]):
        half = []
        for p in seq:
            while len(half) >= 2 and cross(half[-2], half[-1], p) <= 0:
                half.pop()
            half.append(p)
        hull += half[:-1]
    x, y = np.array(hull).T
    return 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def sat_separation(p1, r1, s1, p2, r2, s2):
    """Largest separation of two boxes over the 15 SAT axes (numpy, float64); < 0 means overlap."""
    cross = np.cross(r1.T[:, None, :], r2.T[None, :, :]).reshape(9, 3)
    cross = cross[np.linalg.norm(cross, axis=1) > 1e-6]
    axes = np.concatenate([r1.T, r2.T, cross / np.linalg.norm(cross, axis=1)[:, None]])  # (k, 3)
    d = np.asarray(p2) - p1
    return np.max(np.abs(axes @ d) - np.abs(axes @ r1) @ s1 - np.abs(axes @ r2) @ s2)


def place_box(p1, q1, s1, q2, s2, direction, sep):
    """Centre of box 2 along ``direction`` from box 1 at which the SAT separation is ``sep`` (bisection)."""
    r1, r2 = quat_mat(q1), quat_mat(q2)
    lo, hi = 0.0, 2.0 * (np.linalg.norm(s1) + np.linalg.norm(s2))
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        if sat_separation(p1, r1, s1, p1 + direction * mid, r2, s2) < sep:
            lo = mid
        else:
            hi = mid
    return p1 + direction * lo


def test_box_stack_on_platform():
    """Stack 0.4/0.3/0.2 m on a 1 m platform, 1 mm deep: 4 corners of each upper box, +z normals, both orders."""
    plat = ([0.0, 0.0, 0.25], ID, [0.5, 0.5, 0.25])
    cases, tops = [], []
    z, below = 0.5, plat
    for k, (half, yaw) in enumerate([(0.2, 0.3), (0.15, 0.45), (0.1, 0.25)]):  # each fits on the one below
        box = ([0.02 * k, -0.01 * k, z + half - 0.001], quat_axis_angle([0, 0, 1], yaw), [half] * 3)
        cases.append(case(BOX, *below, BOX, *box))
        tops.append(box)
        below, z = box, z + 2 * half - 0.001
    cases.append(case(BOX, *tops[0], BOX, *plat))  # platform as geom 2: normals flip to -z
    res, _, ovf = collide(cases)
    assert not ovf.any()
    for (p, n, d), (bp, bq, bs) in zip(res[:3], tops, strict=True):
        np.testing.assert_allclose(d, [0.001] * 4, atol=DEPTH_TOL)
        assert_normals(n, [0, 0, 1])
        local = (p - bp) @ quat_mat(bq)  # contact points in the upper box's frame: its bottom corners
        np.testing.assert_allclose(np.abs(local[:, :2]), [[bs[0], bs[1]]] * 4, atol=DEPTH_TOL)
        np.testing.assert_allclose(local[:, 2], [-bs[2] + 0.0005] * 4, atol=DEPTH_TOL)
        assert len({tuple(np.sign(x[:2])) for x in local}) == 4
    assert_normals(res[3][1], [0, 0, -1])
    np.testing.assert_allclose(hull_area(res[3][0], [0, 0, 1]), 0.16, rtol=1e-5)


@pytest.mark.parametrize("overhang, com_inside", [(0.4, True), (0.6, False)])
def test_box_overhanging_platform_edge(overhang, com_inside):
    """A 0.4 m box overhanging a platform edge: the support polygon stops at the edge, COM in it iff < 50 %."""
    x = 0.5 - 0.2 + 0.4 * overhang  # platform top spans x in [-0.5, 0.5]; box centre
    c = case(BOX, [0, 0, 0.25], ID, [0.5, 0.5, 0.25], BOX, [x, 0.1, 0.699], ID, [0.2, 0.2, 0.2])
    (p, n, d), = collide([c])[0]
    np.testing.assert_allclose(d, 0.001, atol=DEPTH_TOL)
    assert_normals(n, [0, 0, 1])
    np.testing.assert_allclose([p[:, 0].min(), p[:, 0].max()], [x - 0.2, 0.5], atol=DEPTH_TOL)
    np.testing.assert_allclose([p[:, 1].min(), p[:, 1].max()], [-0.1, 0.3], atol=DEPTH_TOL)
    np.testing.assert_allclose(hull_area(p, n[0]), 0.4 * 0.4 * (1 - overhang), rtol=1e-4)
    assert (p[:, 0].min() < x < p[:, 0].max()) == com_inside


def test_box_tilted_and_edge_edge():
    """A box balanced on an edge gives 2 points; crossed edges give 1 point at the crossing; margin rules."""
    q45x, q45y = quat_axis_angle([1, 0, 0], np.pi / 4), quat_axis_angle([0, 1, 0], np.pi / 4)
    e = 0.2 * np.sqrt(2)  # centre-to-edge distance of a 0.4 m cube turned 45 deg
    ground = ([0, 0, -0.5], ID, [2, 2, 0.5])
    cases = [
        case(BOX, *ground, BOX, [0.1, 0.2, e - 0.002], q45x, [0.3, 0.2, 0.2]),  # on its edge along x
        case(BOX, [0, 0, 0], q45x, [0.2] * 3, BOX, [0.01, -0.02, 2 * e - 0.01], q45y, [0.2] * 3),  # crossed edges
        case(BOX, [0, 0, 0], q45x, [0.2] * 3, BOX, [0.0, 0.0, 2 * e + 0.004], q45y, [0.2] * 3, margin=0.005),
        case(BOX, [0, 0, 0], q45x, [0.2] * 3, BOX, [0.0, 0.0, 2 * e + 0.006], q45y, [0.2] * 3, margin=0.005),
    ]
    res, _, _ = collide(cases)
    p, n, d = res[0]
    np.testing.assert_allclose(d, [0.002] * 2, atol=DEPTH_TOL)
    assert_normals(n, [0, 0, 1])
    np.testing.assert_allclose(np.sort(p[:, 0]), [-0.2, 0.4], atol=DEPTH_TOL)
    np.testing.assert_allclose(p[:, 1:], [[0.2, -0.001]] * 2, atol=DEPTH_TOL)
    p, n, d = res[1]
    np.testing.assert_allclose(d, [0.01], atol=DEPTH_TOL)
    assert_normals(n, [0, 0, 1])
    np.testing.assert_allclose(p[0], [0.01, 0.0, e - 0.005], atol=DEPTH_TOL)  # A's edge along x meets B's along y
    np.testing.assert_allclose(res[2][2], [-0.004], atol=DEPTH_TOL)
    assert len(res[3][2]) == 0


def test_box_box_vs_mujoco():
    """Random box pairs up to 2 cm deep: deepest depth, normal and support-polygon area agree with MuJoCo."""
    rng = np.random.default_rng(3)
    cases = []
    for i in range(120):
        s1, s2 = rng.uniform(0.05, 0.5, 3), rng.uniform(0.05, 0.5, 3)
        q1 = random_quat(rng)
        # half the pairs share a face direction (stacking-like), half are generic
        q2 = quat_mul(q1, quat_axis_angle([0, 0, 1], rng.uniform(0, 2 * np.pi))) if i % 2 else random_quat(rng)
        u = rng.normal(size=3)
        p1 = rng.uniform(-1, 1, 3)
        margin = 0.01 if i % 3 == 0 else 0.0  # with a margin, also pairs up to 8 mm apart
        p2 = place_box(p1, q1, s1, q2, s2, u / np.linalg.norm(u), rng.uniform(-0.02, 0.8 * margin))
        cases.append(case(BOX, p1, q1, s1, BOX, p2, q2, s2, margin))
    res, nc, ovf = collide(cases)
    assert not ovf.any() and nc.max() <= 8
    for c, (p, n, d) in zip(cases, res, strict=True):
        mp, mn, md = mujoco_contacts(c)
        assert len(d) > 0 and len(md) > 0, c
        np.testing.assert_allclose(d.max(), md.max(), atol=DEPTH_TOL, err_msg=str(c))
        assert_normals(n, mn[0])
        np.testing.assert_allclose(hull_area(p, n[0]), hull_area(mp, mn[0]), atol=1e-4, err_msg=str(c))


# ----------------------------------------------------------------------------------------------------------
# sphere and capsule pairs
# ----------------------------------------------------------------------------------------------------------


def test_sphere_pairs_analytic():
    """Sphere against sphere, box (face, edge, centre inside), capsule and cylinder (cap, side, rim) by hand."""
    n = np.array([1.0, 2.0, 2.0]) / 3.0
    c0 = np.array([0.1, 0.2, 0.3])
    qb = quat_axis_angle([0, 0, 1], 0.4)
    rb = quat_mat(qb)
    cases = [
        case(SPHERE, c0, ID, [0.1, 0, 0], SPHERE, c0 + 0.25 * n, ID, [0.2, 0, 0]),  # depth 0.05
        case(SPHERE, c0 + rb @ [0.0, 0.0, 0.28], ID, [0.1, 0, 0], BOX, c0, qb, [0.3, 0.2, 0.2]),  # face
        case(SPHERE, c0 + rb @ [0.35, 0.0, 0.25], ID, [0.1, 0, 0], BOX, c0, qb, [0.3, 0.2, 0.2]),  # edge
        case(SPHERE, c0 + rb @ [0.25, 0.0, 0.0], ID, [0.1, 0, 0], BOX, c0, qb, [0.3, 0.2, 0.2]),  # inside
        case(SPHERE, c0 + rb @ [0.12, 0.0, 0.0], ID, [0.05, 0, 0], CAPSULE, c0, qb, [0.1, 0.3, 0]),  # side
        case(SPHERE, c0 + rb @ [0.0, 0.0, 0.34], ID, [0.05, 0, 0], CYLINDER, c0, qb, [0.1, 0.3, 0]),  # cap
        case(SPHERE, c0 + rb @ [0.0, 0.14, 0.1], ID, [0.05, 0, 0], CYLINDER, c0, qb, [0.1, 0.3, 0]),  # side
        case(SPHERE, c0 + rb @ [0.13, 0.0, 0.34], ID, [0.05, 0, 0], CYLINDER, c0, qb, [0.1, 0.3, 0]),  # rim
    ]
    res, _, _ = collide(cases)
    expect = [  # (depth, normal from sphere to geom 2 in the box/cylinder frame or world, point)
        (0.05, n, c0 + 0.075 * n),
        (0.02, rb @ [0, 0, -1], c0 + rb @ [0, 0, 0.19]),
        (0.1 - np.hypot(0.05, 0.05), rb @ -np.array([1, 0, 1]) / np.sqrt(2), None),
        (0.15, rb @ [-1, 0, 0], c0 + rb @ [0.225, 0, 0]),  # between x = 0.15 (sphere) and 0.3 (face)
        (0.03, rb @ [-1, 0, 0], c0 + rb @ [0.085, 0, 0]),
        (0.01, rb @ [0, 0, -1], c0 + rb @ [0, 0, 0.295]),
        (0.01, rb @ [0, -1, 0], c0 + rb @ [0, 0.095, 0.1]),
        (0.05 - np.hypot(0.03, 0.04), rb @ -np.array([0.6, 0, 0.8]), None),
    ]
    for (p, nn, d), (de, ne, pe) in zip(res, expect, strict=True):
        np.testing.assert_allclose(d, [de], atol=DEPTH_TOL)
        assert_normals(nn, ne)
        if pe is not None:
            np.testing.assert_allclose(p[0], pe, atol=DEPTH_TOL)


def test_capsule_pairs_analytic():
    """Capsules lying on, overhanging, tilted on a box; parallel and crossed capsules; a capsule on a cylinder."""
    box = ([0, 0, 0], ID, [0.3, 0.2, 0.1])
    qx = _quat_from_z([1, 0, 0])  # capsule axis along world x
    tilt = _quat_from_z([np.cos(0.01), 0, np.sin(0.01)])  # raised 10 mrad: far end 4 mm up
    cases = [
        case(CAPSULE, [0.05, 0, 0.148], qx, [0.05, 0.2, 0], BOX, *box),  # lying on top: 2 ends, 2 mm
        case(CAPSULE, [0.3, 0, 0.148], qx, [0.05, 0.2, 0], BOX, *box),  # half overhanging: end + box edge
        case(CAPSULE, [0.0, 0, 0.148 + 0.2 * np.sin(0.01)], tilt, [0.05, 0.2, 0], BOX, *box, 0.005),
        case(CAPSULE, [0.0, 0, 0.148 + 0.2 * np.sin(0.01)], tilt, [0.05, 0.2, 0], BOX, *box, 0.0015),
        case(CAPSULE, [0.0, 0, 0], qx, [0.05, 0.2, 0], CAPSULE, [0.1, 0.09, 0], qx, [0.05, 0.2, 0]),  # parallel
        case(CAPSULE, [0.0, 0, 0], qx, [0.05, 0.2, 0], CAPSULE, [0.1, 0.02, 0.09], _quat_from_z([0, 1, 0]),
             [0.05, 0.2, 0]),  # crossed
        case(CAPSULE, [0.0, 0, 0.148], qx, [0.05, 0.2, 0], CYLINDER, [0.05, 0, 0], ID, [0.2, 0.1, 0]),  # on a cap
    ]
    res, _, _ = collide(cases)
    p, n, d = res[0]
    np.testing.assert_allclose(d, [0.002] * 2, atol=DEPTH_TOL)
    assert_normals(n, [0, 0, -1])
    np.testing.assert_allclose(np.sort(p[:, 0]), [-0.15, 0.25], atol=1e-4)
    np.testing.assert_allclose(p[:, 2], [0.099] * 2, atol=DEPTH_TOL)
    p, n, d = res[1]
    np.testing.assert_allclose(d, [0.002] * 2, atol=DEPTH_TOL)
    np.testing.assert_allclose(np.sort(p[:, 0]), [0.1, 0.3], atol=1e-3)  # the box edge at x = 0.3
    # tilted: the low end 2 mm deep; the high end 2 mm apart is reported with a 5 mm margin, not with 1.5 mm
    np.testing.assert_allclose(np.sort(res[2][2]), [-0.002, 0.002], atol=3e-5)
    np.testing.assert_allclose(res[3][2], [0.002], atol=3e-5)
    p, n, d = res[4]
    np.testing.assert_allclose(d, [0.01] * 2, atol=DEPTH_TOL)
    assert_normals(n, [0, 1, 0])
    np.testing.assert_allclose(np.sort(p[:, 0]), [-0.1, 0.2], atol=1e-3)  # ends of the overlap
    p, n, d = res[5]
    np.testing.assert_allclose(d, [0.01], atol=DEPTH_TOL)
    assert_normals(n, [0, 0, 1])
    np.testing.assert_allclose(p[0], [0.1, 0.0, 0.045], atol=1e-4)
    p, n, d = res[6]
    np.testing.assert_allclose(d, [0.002] * 2, atol=DEPTH_TOL)
    assert_normals(n, [0, 0, -1])
    np.testing.assert_allclose(np.sort(p[:, 0]), [-0.15, 0.2], atol=1e-3)  # the cap ends at x = 0.25


SIZES = {
    SPHERE: lambda rng: [rng.uniform(0.03, 0.3), 0, 0],
    CAPSULE: lambda rng: [rng.uniform(0.03, 0.1), rng.uniform(0.05, 0.3), 0],
    CYLINDER: lambda rng: [rng.uniform(0.05, 0.3), rng.uniform(0.05, 0.3), 0],
    BOX: lambda rng: rng.uniform(0.05, 0.4, 3),
}


def random_pair_cases(rng, t1, t2, n, deepest=0.02):
    """Random poses and sizes of a pair, geom 2 moved until MuJoCo's distance is in [-deepest, 0.8 margin]."""
    cases = []
    for i in range(n):
        c = case(t1, rng.uniform(-1, 1, 3), random_quat(rng), SIZES[t1](rng), t2, np.zeros(3), random_quat(rng),
                 SIZES[t2](rng), 0.01 if i % 3 == 0 else 0.0)  # fmt: skip
        c = c[:5] + (c[1],) + c[6:]  # start geom 2 at geom 1's centre
        u = rng.normal(size=3)
        cases.append(place_by_mujoco(c, u / np.linalg.norm(u), rng.uniform(-deepest, 0.8 * c[8])))
    return cases


@pytest.mark.parametrize("t1, t2", [(SPHERE, SPHERE), (SPHERE, CAPSULE), (SPHERE, CYLINDER), (SPHERE, BOX),
                                    (CAPSULE, CAPSULE), (CAPSULE, CYLINDER), (CAPSULE, BOX)])  # fmt: skip
def test_sphere_capsule_pairs_vs_mujoco(t1, t2):
    """Random sphere/capsule pairs up to 2 cm deep or within margin: deepest depth and normal match MuJoCo."""
    rng = np.random.default_rng(11 + 7 * t1 + t2)
    cases = random_pair_cases(rng, t1, t2, 24)
    res, _, _ = collide(cases)
    for c, (p, n, d) in zip(cases, res, strict=True):
        mp, mn, md = mujoco_contacts(c)
        assert len(d) > 0 and len(md) > 0, c
        np.testing.assert_allclose(d.max(), md.max(), atol=DEPTH_TOL, err_msg=str(c))
        assert_normals(n[[np.argmax(d)]], mn[np.argmax(md)])
        i, j = np.argmax(d), np.argmax(md)
        np.testing.assert_allclose(p[i], mp[j], atol=2e-3 if t1 == CAPSULE else 1e-4, err_msg=str(c))


# ----------------------------------------------------------------------------------------------------------
# cylinder-box
# ----------------------------------------------------------------------------------------------------------


def cylinder_box_overlap(normals, c):
    """Support-function overlap of a cylinder (geom 1) and a box (geom 2) along unit ``normals`` (k, 3)."""
    _, p1, q1, s1, _, p2, q2, s2, _ = c
    a = quat_mat(q1)[:, 2]
    na = normals @ a
    h_cyl = s1[0] * np.linalg.norm(np.cross(normals, a), axis=1) + s1[1] * np.abs(na)
    return h_cyl + np.abs(normals @ quat_mat(q2)) @ s2 - normals @ (np.asarray(p2) - p1)


def brute_penetration(c, rng):
    """Penetration depth (negative: distance) and normal by float64 minimisation of the overlap over directions."""
    from scipy.optimize import minimize

    dirs = rng.normal(size=(20000, 3))
    dirs /= np.linalg.norm(dirs, axis=1)[:, None]
    vals = cylinder_box_overlap(dirs, c)

    def f(x):
        return cylinder_box_overlap((x / np.linalg.norm(x))[None], c)[0]

    best = min((minimize(f, dirs[i], method="Nelder-Mead", options={"xatol": 1e-8, "fatol": 1e-11})
                for i in np.argsort(vals)[:2]), key=lambda r: r.fun)  # fmt: skip
    return best.fun, best.x / np.linalg.norm(best.x)


def test_cylinder_box_vs_brute_force_and_mujoco():
    """Random cylinder-box pairs: depth and normal equal a float64 overlap minimisation, and MuJoCo where exact."""
    rng = np.random.default_rng(5)
    cases = random_pair_cases(rng, CYLINDER, BOX, 40, deepest=0.01)
    res, nc, _ = collide(cases)
    assert nc.max() <= 8
    n_mj = 0
    for c, (_, n, d) in zip(cases, res, strict=True):
        assert len(d) > 0, c
        i = np.argmax(d)
        depth, normal = brute_penetration(c, rng)
        np.testing.assert_allclose(d[i], depth, atol=DEPTH_TOL, err_msg=str(c))
        assert_normals(n[[i]], normal)
        mp, mn, md = mujoco_contacts(c)
        j = np.argmax(md)
        # MuJoCo's convex solver is exact when its depth equals the overlap along its own normal
        if abs(cylinder_box_overlap(mn[[j]], c)[0] - md[j]) < 1e-6:
            n_mj += 1
            np.testing.assert_allclose(d[i], md[j], atol=DEPTH_TOL, err_msg=str(c))
            assert_normals(n[[i]], mn[j])
    assert n_mj >= 30  # most MuJoCo results are exact; the comparison must not be vacuous


def test_cylinder_box_resting_cases():
    """Cylinder upright, lying and tilted on a platform, and a small box on a cylinder's cap, by hand."""
    plat = ([0.0, 0.0, 0.25], ID, [0.5, 0.5, 0.25])  # top face at z = 0.5
    r, hh, th = 0.1, 0.15, 0.3
    qx = _quat_from_z([1, 0, 0])
    tilt = quat_axis_angle([0, 1, 0], th)
    low = hh * np.cos(th) + r * np.sin(th)  # centre height above the lowest rim point
    cases = [
        case(CYLINDER, [0.3, -0.2, 0.5 + hh - 0.002], ID, [r, hh, 0], BOX, *plat),
        case(CYLINDER, [0.1, 0.2, 0.5 + r - 0.002], qx, [r, hh, 0], BOX, *plat),
        case(CYLINDER, [0.0, 0.1, 0.5 + low - 0.002], tilt, [r, hh, 0], BOX, *plat),
        case(CYLINDER, [0.0, 0.0, 0.0], ID, [0.2, hh, 0], BOX, [0.05, 0.02, hh + 0.05 - 0.002],
             quat_axis_angle([0, 0, 1], 0.5), [0.05, 0.05, 0.05]),  # fmt: skip
    ]
    res, _, _ = collide(cases)
    # upright: the overlap point at the cap centre plus the 4 rim points, all 2 mm deep, pushing the box down
    p, n, d = res[0]
    np.testing.assert_allclose(d, [0.002] * 5, atol=DEPTH_TOL)
    assert_normals(n, [0, 0, -1])
    rim = np.linalg.norm(p[:, :2] - [0.3, -0.2], axis=1)
    np.testing.assert_allclose(np.sort(rim), [0, r, r, r, r], atol=1e-5)
    np.testing.assert_allclose(p[:, 2], [0.499] * 5, atol=DEPTH_TOL)
    # lying along x: the side line's two ends and its middle
    p, n, d = res[1]
    np.testing.assert_allclose(d, [0.002] * 3, atol=DEPTH_TOL)
    assert_normals(n, [0, 0, -1])
    np.testing.assert_allclose(np.sort(p[:, 0]), [0.1 - hh, 0.1, 0.1 + hh], atol=1e-4)
    np.testing.assert_allclose(p[:, 1:], [[0.2, 0.499]] * 3, atol=DEPTH_TOL)
    # tilted about y: one point, the lowest rim point
    p, n, d = res[2]
    np.testing.assert_allclose(d, [0.002], atol=DEPTH_TOL)
    assert_normals(n, [0, 0, -1])
    lowest = np.array([0.0, 0.1, 0.5 + low - 0.002]) + quat_mat(tilt) @ [r, 0, -hh]
    np.testing.assert_allclose(p[0], lowest + [0, 0, 0.001], atol=DEPTH_TOL)
    # small box on the cap: the overlap point under the box centre and its 4 bottom corners, pushed up
    p, n, d = res[3]
    np.testing.assert_allclose(d, [0.002] * 5, atol=DEPTH_TOL)
    assert_normals(n, [0, 0, 1])
    local = (p - [0.05, 0.02, 0]) @ quat_mat(quat_axis_angle([0, 0, 1], 0.5))
    np.testing.assert_allclose(np.sort(np.abs(local[:, 0])), [0, 0.05, 0.05, 0.05, 0.05], atol=1e-5)
    np.testing.assert_allclose(p[:, 2], [hh - 0.001] * 5, atol=DEPTH_TOL)


# ----------------------------------------------------------------------------------------------------------
# robustness
# ----------------------------------------------------------------------------------------------------------

ALL_PAIRS = sorted(geo.PAIR_MAX_CONTACTS)


def test_degenerate_configurations_stay_finite():
    """Coincident, half-overlapping and touching axis-aligned geoms: finite unit normals, at most the declared count."""
    size = {PLANE: [1, 1, 1], SPHERE: [0.1, 0, 0], CAPSULE: [0.1, 0.2, 0], CYLINDER: [0.1, 0.2, 0],
            BOX: [0.1, 0.2, 0.3]}
    cases = []
    for t1, t2 in ALL_PAIRS:
        for offset in ([0, 0, 0], [0, 0, 0.2], [0, 0, 0.4], [0.2, 0, 0]):  # inside, half, touching, sideways
            for q2 in (ID, quat_axis_angle([1, 0, 0], np.pi / 2)):
                cases.append(case(t1, [0, 0, 0], ID, size[t1], t2, offset, q2, size[t1 if t1 == t2 else t2], 0.01))
    res, nc, ovf = collide(cases)
    assert not ovf.any()
    assert all(k <= geo.PAIR_MAX_CONTACTS[(c[0], c[4])] for k, c in zip(nc, cases, strict=True))
    assert (nc[0::8] > 0).all() and (nc[1::8] > 0).all()  # coincident centres always overlap
    for c, (p, n, d) in zip(cases, res, strict=True):
        assert np.isfinite(p).all() and np.isfinite(d).all(), c
        np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-5, err_msg=str(c))


def test_resting_box_keeps_reference_face_under_small_tilts():
    """A 0.4 m box tilted up to 2 mrad on a platform keeps the platform normal and 4 corners (5 mm margin)."""
    rng = np.random.default_rng(2)
    plat = ([0.0, 0.0, 0.25], ID, [0.5, 0.5, 0.25])
    cases, tilts = [], []
    for _ in range(32):
        axis = np.array([*rng.normal(size=2), 0.0])
        tilt = rng.uniform(0, 2e-3)
        q = quat_mul(quat_axis_angle(axis, tilt), quat_axis_angle([0, 0, 1], rng.uniform(0, np.pi)))
        low = np.abs(quat_mat(q)[2]) @ [0.2, 0.2, 0.2]  # centre height above the lowest corner
        cases.append(case(BOX, *plat, BOX, [*rng.uniform(-0.2, 0.2, 2), 0.5 + low - 0.001], q, [0.2] * 3, 0.005))
        tilts.append(tilt)
    res, _, _ = collide(cases)
    for (_, n, d), tilt in zip(res, tilts, strict=True):
        assert len(d) == 4
        assert_normals(n, [0, 0, 1])
        np.testing.assert_allclose(d.max(), 0.001, atol=DEPTH_TOL)
        assert d.min() >= 0.001 - 0.4 * np.sqrt(2) * tilt - DEPTH_TOL  # the highest corner, a diagonal away


def test_overlapping_boxes_always_give_a_contact():
    """Every random box pair that SAT says overlaps (0-5 cm) gets a contact, no deeper than the face bias allows."""
    rng = np.random.default_rng(13)
    cases, seps = [], []
    for _ in range(200):
        s1, s2 = rng.uniform(0.02, 0.5, 3), rng.uniform(0.02, 0.5, 3)
        q1, q2 = random_quat(rng), random_quat(rng)
        u = rng.normal(size=3)
        seps.append(-rng.uniform(0.0, 0.05))
        cases.append(case(BOX, [0, 0, 0], q1, s1, BOX, place_box(np.zeros(3), q1, s1, q2, s2, u / np.linalg.norm(u),
                                                                 seps[-1]), q2, s2))  # fmt: skip
    res, nc, _ = collide(cases)
    assert (nc > 0).all()
    for (_, _, d), sep in zip(res, seps, strict=True):
        # a face axis is kept over an edge axis up to 1e-4 m + 5 % smaller (collide_box_box's hysteresis)
        assert d.max() <= -sep * 1.05 + 1e-4 + DEPTH_TOL


def test_identical_boxes_stacked_give_their_four_corners():
    """Equal boxes stacked face to face, any common yaw: exactly the 4 shared corners, no edge duplicates."""
    rng = np.random.default_rng(4)
    cases = []
    for yaw in rng.uniform(0, 2 * np.pi, 16):
        q = quat_axis_angle([0, 0, 1], yaw)
        s = rng.uniform(0.1, 0.4, 3)
        cases.append(case(BOX, [0.1, 0.2, s[2]], q, s, BOX, [0.1, 0.2, 3 * s[2] - 0.001], q, s))
    res, _, _ = collide(cases)
    for c, (p, _, d) in zip(cases, res, strict=True):
        assert len(d) == 4, (c, p)
        np.testing.assert_allclose(d, [0.001] * 4, atol=DEPTH_TOL)
        np.testing.assert_allclose(hull_area(p, [0, 0, 1]), 4 * c[3][0] * c[3][1], rtol=1e-5)


def test_capsule_cylinder_vs_dense_sampling():
    """Capsule-cylinder up to 3 cm deep: depth = r - (float64 SDF minimum over 200001 axis points)."""

    def cyl_sdf(p, r, hh):
        dx, dz = np.hypot(p[:, 0], p[:, 1]) - r, np.abs(p[:, 2]) - hh
        outside = np.hypot(np.maximum(dx, 0), np.maximum(dz, 0))
        return np.where((dx > 0) | (dz > 0), outside, np.maximum(dx, dz))

    rng = np.random.default_rng(1287)
    cases = random_pair_cases(rng, CAPSULE, CYLINDER, 40, deepest=0.03)
    res, _, _ = collide(cases)
    t = np.linspace(-1.0, 1.0, 200001)[:, None]
    for c, (_, _, d) in zip(cases, res, strict=True):
        axis = c[1] + t * quat_mat(c[2])[:, 2] * c[3][1]  # (200001, 3) world points on the capsule axis
        depth = c[3][0] - cyl_sdf((axis - c[5]) @ quat_mat(c[6]), c[7][0], c[7][1]).min()
        np.testing.assert_allclose(d.max(), depth, atol=DEPTH_TOL, err_msg=str(c))
