"""Collision narrow phase: one ``@wp.func`` per geom-type pair, writing contacts into per-world buffers.

Conventions shared by every ``collide_*`` function (see docs/collision.md for the algorithms and every
approximation):

* Geom 1 is the geom of lower MuJoCo type (plane 0 < sphere 2 < capsule 3 < cylinder 5 < box 6), so
  ``collide_plane_box`` takes the plane as geom 1 and the box as geom 2, exactly MuJoCo's pair order.
* Poses are a world position ``wp.vec3`` and a Warp quaternion ``wp.quat`` (x, y, z, w). Sizes follow
  MuJoCo's geom ``size``: sphere (r), capsule (r, half-length along local z), cylinder (r, half-height
  along local z), box (half-extents). A plane is infinite, its normal is its local +z, its size is unused.
* ``con_normal`` points from geom 1 to geom 2 (geom 2 is pushed along +normal), ``con_pos`` lies midway
  between the two surfaces, ``con_depth > 0`` is penetration; pairs closer than ``margin`` are reported
  with ``-margin < con_depth <= 0``. ``con_pair`` receives ``pairid``.
* Each contact reserves a slot with ``wp.atomic_add(ncon, worldid, 1)``. A slot at or past the capacity
  ``con_pos.shape[1]`` is given back and counted in ``overflow[worldid]`` instead of being written, so
  after a launch ``ncon[w] <= capacity`` and ``ncon[w] + overflow[w]`` is the number of contacts found.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})

# MuJoCo geom type ids (mjtGeom), used by collide_geoms and the SDF dispatch.
GEOM_PLANE = wp.constant(0)
GEOM_SPHERE = wp.constant(2)
GEOM_CAPSULE = wp.constant(3)
GEOM_CYLINDER = wp.constant(5)
GEOM_BOX = wp.constant(6)

# Most contacts one call of each supported pair (MuJoCo type ids, type1 <= type2) can write, for sizing buffers.
PAIR_MAX_CONTACTS = {
    (0, 2): 1, (0, 3): 2, (0, 5): 8, (0, 6): 8,
    (2, 2): 1, (2, 3): 1, (2, 5): 1, (2, 6): 1,
    (3, 3): 2, (3, 5): 2, (3, 6): 2,
    (5, 6): 8, (6, 6): 8,
}  # fmt: skip

# Golden-section iterations for segment-vs-convex minimisation: 0.618^32 * 1 m = 2e-7 m.
_GOLDEN_ITERS = wp.constant(32)
_INVPHI = wp.constant(0.6180339887)
# Slope [m/m] of the tilt used to find both ends of a flat (parallel) contact region of a segment.
_FLAT_SLOPE = wp.constant(1.0e-3)
# Two segment contacts closer than this [m] are merged into one.
_MERGE_DIST = wp.constant(1.0e-3)
# Box-box SAT: a B face axis replaces an A face axis, and an edge axis a face axis, only when its
# overlap is smaller by this much [m] (+ a relative part), so resting contacts keep one reference face.
_SAT_FACE_TOL = wp.constant(1.0e-5)
_SAT_EDGE_TOL = wp.constant(1.0e-4)
_SAT_EDGE_REL = wp.constant(0.05)
# [m] tolerance of the reference-face side planes in box-box clipping
_CLIP_TOL = wp.constant(1.0e-6)

_vec8 = wp.types.vector(length=8, dtype=wp.float32)
# up to 8 polygon vertices (x, y, z) in a reference-face frame, for Sutherland-Hodgman clipping
_poly8 = wp.types.matrix(shape=(8, 3), dtype=wp.float32)


# ----------------------------------------------------------------------------------------------------------
# private helpers
# ----------------------------------------------------------------------------------------------------------


@wp.func
def _emit(
    worldid: int,
    pos: wp.vec3,
    normal: wp.vec3,
    depth: float,
    pairid: int,
    # out:
    ncon: wp.array(dtype=int), overflow: wp.array(dtype=int), con_pos: wp.array2d(dtype=wp.vec3),
    con_normal: wp.array2d(dtype=wp.vec3), con_depth: wp.array2d(dtype=float), con_pair: wp.array2d(dtype=int),
):
    """Reserve a slot and write one contact; count it in ``overflow`` when the buffer is full."""
    idx = wp.atomic_add(ncon, worldid, 1)
    if idx >= con_pos.shape[1]:
        # give the slot back: ncon only ever drops to >= capacity here, so no valid slot is handed twice
        wp.atomic_sub(ncon, worldid, 1)
        wp.atomic_add(overflow, worldid, 1)
        return 0
    con_pos[worldid, idx] = pos
    con_normal[worldid, idx] = normal
    con_depth[worldid, idx] = depth
    con_pair[worldid, idx] = pairid
    return 1


@wp.func
def _perp(a: wp.vec3):
    """A unit vector perpendicular to the unit vector ``a`` (deterministic)."""
    if wp.abs(a[0]) < 0.6:
        return wp.normalize(wp.cross(a, wp.vec3(1.0, 0.0, 0.0)))
    return wp.normalize(wp.cross(a, wp.vec3(0.0, 1.0, 0.0)))


@wp.func
def _tangent_toward(a: wp.vec3, w: wp.vec3):
    """Unit vector of ``w`` projected on the plane normal to unit ``a``; any perpendicular if degenerate."""
    u = w - a * wp.dot(w, a)
    n = wp.length(u)
    if n < 1.0e-6:
        return _perp(a)
    return u / n


@wp.func
def _rbound(gtype: int, size: wp.vec3):
    """Radius of the bounding sphere about the geom origin."""
    if gtype == GEOM_SPHERE:
        return size[0]
    if gtype == GEOM_CAPSULE:
        return size[0] + size[1]
    if gtype == GEOM_CYLINDER:
        return wp.sqrt(size[0] * size[0] + size[1] * size[1])
    return wp.length(size)


@wp.func
def _far(type1: int, pos1: wp.vec3, size1: wp.vec3, type2: int, pos2: wp.vec3, size2: wp.vec3, margin: float):
    """Bounding spheres farther apart than margin: nothing to do (the cheap early-out of every pair)."""
    return wp.length(pos2 - pos1) > _rbound(type1, size1) + _rbound(type2, size2) + margin


# ----------------------------------------------------------------------------------------------------------
# plane pairs (plane = geom 1)
# ----------------------------------------------------------------------------------------------------------


@wp.func
def _plane_point(
    worldid: int,
    ppos: wp.vec3,
    n: wp.vec3,
    p: wp.vec3,
    radius: float,
    margin: float,
    pairid: int,
    # out:
    ncon: wp.array(dtype=int), overflow: wp.array(dtype=int), con_pos: wp.array2d(dtype=wp.vec3),
    con_normal: wp.array2d(dtype=wp.vec3), con_depth: wp.array2d(dtype=float), con_pair: wp.array2d(dtype=int),
):
    """Contact of a sphere of ``radius`` (0 for a point) centred at ``p`` with the plane (ppos, n)."""
    dist = wp.dot(p - ppos, n) - radius
    if dist < margin:
        _emit(worldid, p - n * (radius + 0.5 * dist), n, -dist, pairid,
              ncon, overflow, con_pos, con_normal, con_depth, con_pair)  # fmt: skip
        return 1
    return 0


@wp.func
def collide_plane_sphere(
    worldid: int, pos1: wp.vec3, rot1: wp.quat, size1: wp.vec3, pos2: wp.vec3, rot2: wp.quat, size2: wp.vec3,
    margin: float, pairid: int,
    # out:
    ncon: wp.array(dtype=int), overflow: wp.array(dtype=int), con_pos: wp.array2d(dtype=wp.vec3),
    con_normal: wp.array2d(dtype=wp.vec3), con_depth: wp.array2d(dtype=float), con_pair: wp.array2d(dtype=int),
):
    """Plane (geom 1) vs sphere (geom 2): one contact, exact."""
    n = wp.quat_rotate(rot1, wp.vec3(0.0, 0.0, 1.0))
    if wp.dot(pos2 - pos1, n) > _rbound(GEOM_SPHERE, size2) + margin:
        return
    _plane_point(worldid, pos1, n, pos2, size2[0], margin, pairid,
                 ncon, overflow, con_pos, con_normal, con_depth, con_pair)  # fmt: skip


@wp.func
def collide_plane_capsule(
    worldid: int, pos1: wp.vec3, rot1: wp.quat, size1: wp.vec3, pos2: wp.vec3, rot2: wp.quat, size2: wp.vec3,
    margin: float, pairid: int,
    # out:
    ncon: wp.array(dtype=int), overflow: wp.array(dtype=int), con_pos: wp.array2d(dtype=wp.vec3),
    con_normal: wp.array2d(dtype=wp.vec3), con_depth: wp.array2d(dtype=float), con_pair: wp.array2d(dtype=int),
):
    """Plane (geom 1) vs capsule (geom 2): up to 2 contacts, one per end sphere, exact."""
    n = wp.quat_rotate(rot1, wp.vec3(0.0, 0.0, 1.0))
    if wp.dot(pos2 - pos1, n) > _rbound(GEOM_CAPSULE, size2) + margin:
        return
    axis = wp.quat_rotate(rot2, wp.vec3(0.0, 0.0, size2[1]))
    _plane_point(worldid, pos1, n, pos2 + axis, size2[0], margin, pairid,
                 ncon, overflow, con_pos, con_normal, con_depth, con_pair)  # fmt: skip
    _plane_point(worldid, pos1, n, pos2 - axis, size2[0], margin, pairid,
                 ncon, overflow, con_pos, con_normal, con_depth, con_pair)  # fmt: skip


@wp.func
def collide_plane_box(
    worldid: int, pos1: wp.vec3, rot1: wp.quat, size1: wp.vec3, pos2: wp.vec3, rot2: wp.quat, size2: wp.vec3,
    margin: float, pairid: int,
    # out:
    ncon: wp.array(dtype=int), overflow: wp.array(dtype=int), con_pos: wp.array2d(dtype=wp.vec3),
    con_normal: wp.array2d(dtype=wp.vec3), con_depth: wp.array2d(dtype=float), con_pair: wp.array2d(dtype=int),
):
    """Plane (geom 1) vs box (geom 2): every corner closer than margin, up to 8 contacts, exact."""
    n = wp.quat_rotate(rot1, wp.vec3(0.0, 0.0, 1.0))
    if wp.dot(pos2 - pos1, n) > _rbound(GEOM_BOX, size2) + margin:
        return
    for i in range(8):
        corner = wp.vec3(
            size2[0] * float((i & 1) * 2 - 1),
            size2[1] * float(((i >> 1) & 1) * 2 - 1),
            size2[2] * float(((i >> 2) & 1) * 2 - 1),
        )
        _plane_point(worldid, pos1, n, pos2 + wp.quat_rotate(rot2, corner), 0.0, margin, pairid,
                     ncon, overflow, con_pos, con_normal, con_depth, con_pair)  # fmt: skip


@wp.func
def collide_plane_cylinder(
    worldid: int, pos1: wp.vec3, rot1: wp.quat, size1: wp.vec3, pos2: wp.vec3, rot2: wp.quat, size2: wp.vec3,
    margin: float, pairid: int,
    # out:
    ncon: wp.array(dtype=int), overflow: wp.array(dtype=int), con_pos: wp.array2d(dtype=wp.vec3),
    con_normal: wp.array2d(dtype=wp.vec3), con_depth: wp.array2d(dtype=float), con_pair: wp.array2d(dtype=int),
):
    """Plane (geom 1) vs cylinder (geom 2): 4 rim points per cap, up to 8 contacts.

    The rim square of each cap is turned so that one corner is the rim point deepest below the plane, so
    the deepest point (and the line contact of a lying cylinder) is exact; an upright cylinder is supported
    by the inscribed square of its rim (area 2 r^2 instead of pi r^2).
    """
    n = wp.quat_rotate(rot1, wp.vec3(0.0, 0.0, 1.0))
    if wp.dot(pos2 - pos1, n) > _rbound(GEOM_CYLINDER, size2) + margin:
        return
    a = wp.quat_rotate(rot2, wp.vec3(0.0, 0.0, 1.0))
    u = _tangent_toward(a, -n)
    v = wp.cross(a, u)
    r = size2[0]
    for s in range(2):
        cap = pos2 + a * (size2[1] * float(2 * s - 1))
        _plane_point(worldid, pos1, n, cap + u * r, 0.0, margin, pairid,
                     ncon, overflow, con_pos, con_normal, con_depth, con_pair)  # fmt: skip
        _plane_point(worldid, pos1, n, cap + v * r, 0.0, margin, pairid,
                     ncon, overflow, con_pos, con_normal, con_depth, con_pair)  # fmt: skip
        _plane_point(worldid, pos1, n, cap - v * r, 0.0, margin, pairid,
                     ncon, overflow, con_pos, con_normal, con_depth, con_pair)  # fmt: skip
        _plane_point(worldid, pos1, n, cap - u * r, 0.0, margin, pairid,
                     ncon, overflow, con_pos, con_normal, con_depth, con_pair)  # fmt: skip




# ----------------------------------------------------------------------------------------------------------
# signed distance functions in a geom's local frame: (distance, outward unit gradient)
# ----------------------------------------------------------------------------------------------------------


@wp.func
def _sgn(x: float):
    if x < 0.0:
        return -1.0
    return 1.0


@wp.func
def _sdf_sphere(p: wp.vec3, r: float):
    ln = wp.length(p)
    if ln < 1.0e-12:
        return -r, wp.vec3(0.0, 0.0, 1.0)
    return ln - r, p / ln


@wp.func
def _sdf_capsule(p: wp.vec3, r: float, hl: float):
    d = p - wp.vec3(0.0, 0.0, wp.clamp(p[2], -hl, hl))
    ln = wp.length(d)
    if ln < 1.0e-12:
        return -r, wp.vec3(1.0, 0.0, 0.0)
    return ln - r, d / ln


@wp.func
def _sdf_cylinder(p: wp.vec3, r: float, hh: float):
    rho = wp.sqrt(p[0] * p[0] + p[1] * p[1])
    radial = wp.vec3(1.0, 0.0, 0.0)
    if rho > 1.0e-12:
        radial = wp.vec3(p[0] / rho, p[1] / rho, 0.0)
    axial = wp.vec3(0.0, 0.0, _sgn(p[2]))
    dx = rho - r
    dz = wp.abs(p[2]) - hh
    if dx > 0.0 and dz > 0.0:
        ln = wp.sqrt(dx * dx + dz * dz)
        return ln, (radial * dx + axial * dz) / ln
    if dx > dz:
        return dx, radial
    return dz, axial


@wp.func
def _sdf_box(p: wp.vec3, h: wp.vec3):
    q = wp.vec3(wp.abs(p[0]) - h[0], wp.abs(p[1]) - h[1], wp.abs(p[2]) - h[2])
    o = wp.vec3(wp.max(q[0], 0.0), wp.max(q[1], 0.0), wp.max(q[2], 0.0))
    ln = wp.length(o)
    if ln > 0.0:
        return ln, wp.vec3(_sgn(p[0]) * o[0], _sgn(p[1]) * o[1], _sgn(p[2]) * o[2]) / ln
    # inside: the face of least penetration
    k = int(0)
    if q[1] > q[k]:
        k = 1
    if q[2] > q[k]:
        k = 2
    g = wp.vec3(0.0)
    g[k] = _sgn(p[k])
    return q[k], g


@wp.func
def _sdf(gtype: int, p: wp.vec3, size: wp.vec3):
    """Signed distance and outward gradient of a sphere, capsule, cylinder or box at local point ``p``."""
    if gtype == GEOM_SPHERE:
        return _sdf_sphere(p, size[0])
    if gtype == GEOM_CAPSULE:
        return _sdf_capsule(p, size[0], size[1])
    if gtype == GEOM_CYLINDER:
        return _sdf_cylinder(p, size[0], size[1])
    return _sdf_box(p, size)


@wp.func
def _point_convex(
    worldid: int,
    p: wp.vec3,
    radius: float,
    gtype: int,
    pos2: wp.vec3,
    rot2: wp.quat,
    size2: wp.vec3,
    margin: float,
    pairid: int,
    # out:
    ncon: wp.array(dtype=int), overflow: wp.array(dtype=int), con_pos: wp.array2d(dtype=wp.vec3),
    con_normal: wp.array2d(dtype=wp.vec3), con_depth: wp.array2d(dtype=float), con_pair: wp.array2d(dtype=int),
):
    """Sphere of ``radius`` (0: a point) at world ``p`` as geom 1 vs convex geom 2; 1 if in contact."""
    d, g = _sdf(gtype, wp.quat_rotate_inv(rot2, p - pos2), size2)
    dist = d - radius
    if dist < margin:
        gw = wp.quat_rotate(rot2, g)
        _emit(worldid, p - gw * (0.5 * (radius + d)), -gw, -dist, pairid, ncon, overflow, con_pos, con_normal, con_depth, con_pair)
        return 1
    return 0


@wp.func
def _seg_sdf(gtype: int, size: wp.vec3, a: wp.vec3, b: wp.vec3, t: float, tilt: float):
    d, g = _sdf(gtype, a + (b - a) * t, size)
    return d + tilt * t


@wp.func
def _seg_argmin(gtype: int, size: wp.vec3, a: wp.vec3, b: wp.vec3, tilt: float):
    """Golden-section minimum over t in [0, 1] of sdf(a + (b - a) t) + tilt t (convex in t)."""
    lo = float(0.0)
    hi = float(1.0)
    x1 = float(1.0 - _INVPHI)
    x2 = float(_INVPHI)
    f1 = _seg_sdf(gtype, size, a, b, x1, tilt)
    f2 = _seg_sdf(gtype, size, a, b, x2, tilt)
    for _ in range(_GOLDEN_ITERS):
        if f1 <= f2:
            hi = x2
            x2 = x1
            f2 = f1
            x1 = hi - _INVPHI * (hi - lo)
            f1 = _seg_sdf(gtype, size, a, b, x1, tilt)
        else:
            lo = x1
            x1 = x2
            f1 = f2
            x2 = lo + _INVPHI * (hi - lo)
            f2 = _seg_sdf(gtype, size, a, b, x2, tilt)
    t = 0.5 * (lo + hi)
    # the search never samples the ends themselves: snap to an end that is at least as good
    ft = _seg_sdf(gtype, size, a, b, t, tilt)
    f0 = _seg_sdf(gtype, size, a, b, 0.0, tilt)
    fe = _seg_sdf(gtype, size, a, b, 1.0, tilt)
    if f0 <= ft and f0 <= fe:
        return 0.0
    if fe <= ft:
        return 1.0
    return t


@wp.func
def _segment_params(gtype: int, size: wp.vec3, a: wp.vec3, b: wp.vec3):
    """Segment parameters (t1, t2, use t2) of the contact points of segment a-b (local to the geom)."""
    seglen = wp.length(b - a)
    tilt = _FLAT_SLOPE * seglen
    tl = _seg_argmin(gtype, size, a, b, tilt)
    tr = _seg_argmin(gtype, size, a, b, -tilt)
    t2 = tr
    if (tr - tl) * seglen <= _MERGE_DIST:
        # no flat region: the far end, which reports itself only when within margin
        t2 = 1.0
        if tl > 0.5:
            t2 = 0.0
    return tl, t2, wp.abs(t2 - tl) * seglen > _MERGE_DIST


@wp.func
def _segment_convex(
    worldid: int,
    p0: wp.vec3,
    p1: wp.vec3,
    radius: float,
    gtype: int,
    pos2: wp.vec3,
    rot2: wp.quat,
    size2: wp.vec3,
    margin: float,
    pairid: int,
    # out:
    ncon: wp.array(dtype=int), overflow: wp.array(dtype=int), con_pos: wp.array2d(dtype=wp.vec3),
    con_normal: wp.array2d(dtype=wp.vec3), con_depth: wp.array2d(dtype=float), con_pair: wp.array2d(dtype=int),
):
    """Swept sphere on the world segment p0-p1 (geom 1) vs convex geom 2: up to 2 contacts; returns the count.

    The distance along the segment is convex, so its minimum is found by golden section. Minimising it
    with a small added slope of either sign gives both ends of a flat (parallel) minimum region, e.g. a
    capsule lying on a face, which become two contacts; otherwise the minimum and the far end (when
    within margin) are the contacts, as for a capsule on a plane.
    """
    a = wp.quat_rotate_inv(rot2, p0 - pos2)
    b = wp.quat_rotate_inv(rot2, p1 - pos2)
    t1, t2, two = _segment_params(gtype, size2, a, b)
    found = _point_convex(worldid, p0 + (p1 - p0) * t1, radius, gtype, pos2, rot2, size2, margin, pairid,
                          ncon, overflow, con_pos, con_normal, con_depth, con_pair)  # fmt: skip
    if two:
        found += _point_convex(worldid, p0 + (p1 - p0) * t2, radius, gtype, pos2, rot2, size2, margin, pairid,
                               ncon, overflow, con_pos, con_normal, con_depth, con_pair)  # fmt: skip
    return found


# ----------------------------------------------------------------------------------------------------------
# sphere and capsule as geom 1 vs sphere, capsule, cylinder, box
# ----------------------------------------------------------------------------------------------------------


@wp.func
def collide_sphere_sphere(
    worldid: int, pos1: wp.vec3, rot1: wp.quat, size1: wp.vec3, pos2: wp.vec3, rot2: wp.quat, size2: wp.vec3,
    margin: float, pairid: int,
    # out:
    ncon: wp.array(dtype=int), overflow: wp.array(dtype=int), con_pos: wp.array2d(dtype=wp.vec3),
    con_normal: wp.array2d(dtype=wp.vec3), con_depth: wp.array2d(dtype=float), con_pair: wp.array2d(dtype=int),
):
    """Sphere (geom 1) vs sphere (geom 2): one contact, exact (signed distance of the sphere at the centre)."""
    if _far(GEOM_SPHERE, pos1, size1, GEOM_SPHERE, pos2, size2, margin):
        return
    _point_convex(worldid, pos1, size1[0], GEOM_SPHERE, pos2, rot2, size2, margin, pairid, ncon, overflow, con_pos, con_normal, con_depth, con_pair)


@wp.func
def collide_sphere_capsule(
    worldid: int, pos1: wp.vec3, rot1: wp.quat, size1: wp.vec3, pos2: wp.vec3, rot2: wp.quat, size2: wp.vec3,
    margin: float, pairid: int,
    # out:
    ncon: wp.array(dtype=int), overflow: wp.array(dtype=int), con_pos: wp.array2d(dtype=wp.vec3),
    con_normal: wp.array2d(dtype=wp.vec3), con_depth: wp.array2d(dtype=float), con_pair: wp.array2d(dtype=int),
):
    """Sphere (geom 1) vs capsule (geom 2): one contact, exact (signed distance of the capsule at the centre)."""
    if _far(GEOM_SPHERE, pos1, size1, GEOM_CAPSULE, pos2, size2, margin):
        return
    _point_convex(worldid, pos1, size1[0], GEOM_CAPSULE, pos2, rot2, size2, margin, pairid, ncon, overflow, con_pos, con_normal, con_depth, con_pair)


@wp.func
def collide_sphere_cylinder(
    worldid: int, pos1: wp.vec3, rot1: wp.quat, size1: wp.vec3, pos2: wp.vec3, rot2: wp.quat, size2: wp.vec3,
    margin: float, pairid: int,
    # out:
    ncon: wp.array(dtype=int), overflow: wp.array(dtype=int), con_pos: wp.array2d(dtype=wp.vec3),
    con_normal: wp.array2d(dtype=wp.vec3), con_depth: wp.array2d(dtype=float), con_pair: wp.array2d(dtype=int),
):
    """Sphere (geom 1) vs cylinder (geom 2): one contact, exact (signed distance of the cylinder at the centre)."""
    if _far(GEOM_SPHERE, pos1, size1, GEOM_CYLINDER, pos2, size2, margin):
        return
    _point_convex(worldid, pos1, size1[0], GEOM_CYLINDER, pos2, rot2, size2, margin, pairid, ncon, overflow, con_pos, con_normal, con_depth, con_pair)


@wp.func
def collide_sphere_box(
    worldid: int, pos1: wp.vec3, rot1: wp.quat, size1: wp.vec3, pos2: wp.vec3, rot2: wp.quat, size2: wp.vec3,
    margin: float, pairid: int,
    # out:
    ncon: wp.array(dtype=int), overflow: wp.array(dtype=int), con_pos: wp.array2d(dtype=wp.vec3),
    con_normal: wp.array2d(dtype=wp.vec3), con_depth: wp.array2d(dtype=float), con_pair: wp.array2d(dtype=int),
):
    """Sphere (geom 1) vs box (geom 2): one contact, exact (signed distance of the box at the centre)."""
    if _far(GEOM_SPHERE, pos1, size1, GEOM_BOX, pos2, size2, margin):
        return
    _point_convex(worldid, pos1, size1[0], GEOM_BOX, pos2, rot2, size2, margin, pairid, ncon, overflow, con_pos, con_normal, con_depth, con_pair)


@wp.func
def collide_capsule_capsule(
    worldid: int, pos1: wp.vec3, rot1: wp.quat, size1: wp.vec3, pos2: wp.vec3, rot2: wp.quat, size2: wp.vec3,
    margin: float, pairid: int,
    # out:
    ncon: wp.array(dtype=int), overflow: wp.array(dtype=int), con_pos: wp.array2d(dtype=wp.vec3),
    con_normal: wp.array2d(dtype=wp.vec3), con_depth: wp.array2d(dtype=float), con_pair: wp.array2d(dtype=int),
):
    """Capsule (geom 1) vs capsule (geom 2): up to 2 contacts (exact distance; 2 points for parallel axes)."""
    if _far(GEOM_CAPSULE, pos1, size1, GEOM_CAPSULE, pos2, size2, margin):
        return
    axis = wp.quat_rotate(rot1, wp.vec3(0.0, 0.0, size1[1]))
    _segment_convex(worldid, pos1 - axis, pos1 + axis, size1[0], GEOM_CAPSULE, pos2, rot2, size2, margin, pairid,
                    ncon, overflow, con_pos, con_normal, con_depth, con_pair)  # fmt: skip


@wp.func
def collide_capsule_cylinder(
    worldid: int, pos1: wp.vec3, rot1: wp.quat, size1: wp.vec3, pos2: wp.vec3, rot2: wp.quat, size2: wp.vec3,
    margin: float, pairid: int,
    # out:
    ncon: wp.array(dtype=int), overflow: wp.array(dtype=int), con_pos: wp.array2d(dtype=wp.vec3),
    con_normal: wp.array2d(dtype=wp.vec3), con_depth: wp.array2d(dtype=float), con_pair: wp.array2d(dtype=int),
):
    """Capsule (geom 1) vs cylinder (geom 2): up to 2 contacts (approximation: the capsule axis against the cylinder's signed distance)."""
    if _far(GEOM_CAPSULE, pos1, size1, GEOM_CYLINDER, pos2, size2, margin):
        return
    axis = wp.quat_rotate(rot1, wp.vec3(0.0, 0.0, size1[1]))
    _segment_convex(worldid, pos1 - axis, pos1 + axis, size1[0], GEOM_CYLINDER, pos2, rot2, size2, margin, pairid,
                    ncon, overflow, con_pos, con_normal, con_depth, con_pair)  # fmt: skip


@wp.func
def collide_capsule_box(
    worldid: int, pos1: wp.vec3, rot1: wp.quat, size1: wp.vec3, pos2: wp.vec3, rot2: wp.quat, size2: wp.vec3,
    margin: float, pairid: int,
    # out:
    ncon: wp.array(dtype=int), overflow: wp.array(dtype=int), con_pos: wp.array2d(dtype=wp.vec3),
    con_normal: wp.array2d(dtype=wp.vec3), con_depth: wp.array2d(dtype=float), con_pair: wp.array2d(dtype=int),
):
    """Capsule (geom 1) vs box (geom 2): up to 2 contacts (exact distance; the 2 ends of the supported part of a capsule lying on a face)."""
    if _far(GEOM_CAPSULE, pos1, size1, GEOM_BOX, pos2, size2, margin):
        return
    axis = wp.quat_rotate(rot1, wp.vec3(0.0, 0.0, size1[1]))
    _segment_convex(worldid, pos1 - axis, pos1 + axis, size1[0], GEOM_BOX, pos2, rot2, size2, margin, pairid,
                    ncon, overflow, con_pos, con_normal, con_depth, con_pair)  # fmt: skip


# ----------------------------------------------------------------------------------------------------------
# cylinder-box: overlap minimisation for the depth, sampled features for the manifold (docs/collision.md)
# ----------------------------------------------------------------------------------------------------------


@wp.func
def _cyl_box_overlap(n: wp.vec3, c: wp.vec3, a: wp.vec3, r: float, hh: float, hb: wp.vec3):
    """Overlap of cylinder (centre c, axis a) and box (origin, half-extents hb) along n, box frame."""
    na = wp.dot(n, a)
    # |n x a|, not sqrt(1 - na^2): the latter is 0 in fp32 for directions within ~3e-4 rad of the axis
    hc = r * wp.length(wp.cross(n, a)) + hh * wp.abs(na)
    return hc + hb[0] * wp.abs(n[0]) + hb[1] * wp.abs(n[1]) + hb[2] * wp.abs(n[2]) + wp.dot(n, c)


@wp.func
def _circle_dir(e1: wp.vec3, e2: wp.vec3, t: float):
    return e1 * wp.cos(t) + e2 * wp.sin(t)


@wp.func
def _circle_min(e1: wp.vec3, e2: wp.vec3, c: wp.vec3, a: wp.vec3, r: float, hh: float, hb: wp.vec3):
    """Smallest overlap over unit directions in span(e1, e2): 24-sample scan, then golden section."""
    best = float(1.0e30)
    th = float(0.0)
    step = 6.283185307 / 24.0
    cs = wp.cos(step)
    sn = wp.sin(step)
    cur = e1
    ort = e2
    for i in range(24):
        o = _cyl_box_overlap(cur, c, a, r, hh, hb)
        if o < best:
            best = o
            th = step * float(i)
        # rotate (cur, ort) by one step without trigonometry
        nxt = cur * cs + ort * sn
        ort = ort * cs - cur * sn
        cur = nxt
    lo = th - step
    hi = th + step
    m1 = float(hi - _INVPHI * (hi - lo))
    m2 = float(lo + _INVPHI * (hi - lo))
    f1 = _cyl_box_overlap(_circle_dir(e1, e2, m1), c, a, r, hh, hb)
    f2 = _cyl_box_overlap(_circle_dir(e1, e2, m2), c, a, r, hh, hb)
    for _ in range(20):
        if f1 <= f2:
            hi = m2
            m2 = m1
            f2 = f1
            m1 = hi - _INVPHI * (hi - lo)
            f1 = _cyl_box_overlap(_circle_dir(e1, e2, m1), c, a, r, hh, hb)
        else:
            lo = m1
            m1 = m2
            f1 = f2
            m2 = lo + _INVPHI * (hi - lo)
            f2 = _cyl_box_overlap(_circle_dir(e1, e2, m2), c, a, r, hh, hb)
    if f1 <= f2:
        return f1, _circle_dir(e1, e2, m1)
    return f2, _circle_dir(e1, e2, m2)


@wp.func
def _cyl_box_axis(c: wp.vec3, a: wp.vec3, r: float, hh: float, hb: wp.vec3, margin: float):
    """Direction (cylinder to box, box frame) of least overlap and that overlap: the penetration depth.

    Minimises the support-function overlap over the sphere of directions: exact candidates (box faces,
    cylinder axis, side line x box edge), the great circles normal to each box edge and to the cylinder
    axis (rim or side against an edge or corner), box-corner directions, then a shrinking pattern search
    (rim against corner). Any direction's overlap bounds the depth from above, so the search stops early
    once the pair is provably farther apart than ``margin``.
    """
    best = float(1.0e30)
    n = wp.vec3(0.0, 0.0, 1.0)
    for k in range(3):
        e = wp.vec3(0.0)
        e[k] = 1.0
        for sgn in range(2):
            cand = e * float(2 * sgn - 1)
            o = _cyl_box_overlap(cand, c, a, r, hh, hb)
            if o < best:
                best = o
                n = cand
            cand = a * float(2 * sgn - 1)
            o = _cyl_box_overlap(cand, c, a, r, hh, hb)
            if o < best:
                best = o
                n = cand
            x = wp.cross(a, e)
            if wp.length(x) > 1.0e-6:
                cand = wp.normalize(x) * float(2 * sgn - 1)
                o = _cyl_box_overlap(cand, c, a, r, hh, hb)
                if o < best:
                    best = o
                    n = cand
    if best < -margin:
        return best, n
    for k in range(3):
        e1 = wp.vec3(0.0)
        e1[(k + 1) % 3] = 1.0
        e2 = wp.vec3(0.0)
        e2[(k + 2) % 3] = 1.0
        o, cand = _circle_min(e1, e2, c, a, r, hh, hb)
        if o < best:
            best = o
            n = cand
    pa = _perp(a)
    o, cand = _circle_min(pa, wp.cross(a, pa), c, a, r, hh, hb)
    if o < best:
        best = o
        n = cand
    # box corners: the cylinder's signed-distance gradient and the closest point of each rim circle
    for i in range(8):
        q = wp.vec3(
            hb[0] * float((i & 1) * 2 - 1),
            hb[1] * float(((i >> 1) & 1) * 2 - 1),
            hb[2] * float(((i >> 2) & 1) * 2 - 1),
        ) - c
        z = wp.dot(q, a)
        radial = _tangent_toward(a, q)
        for j in range(3):
            cand = wp.vec3(0.0)
            if j == 0:
                d, g = _sdf_cylinder(wp.vec3(wp.length(q - a * z), 0.0, z), r, hh)
                cand = radial * g[0] + a * g[2]
            else:
                cand = q - a * (hh * float(2 * j - 3)) - radial * r
                if wp.length(cand) < 1.0e-9:
                    cand = radial
                cand = wp.normalize(cand)
            o = _cyl_box_overlap(cand, c, a, r, hh, hb)
            if o < best:
                best = o
                n = cand
    t1 = _perp(n)
    t2 = wp.cross(n, t1)
    delta = float(0.05)
    for _ in range(16):  # 0.05 rad / 2^16 < 1e-6 rad when it only shrinks
        moved = int(0)
        for j in range(8):
            ang = 0.7853981634 * float(j)
            cand = wp.normalize(n + (t1 * wp.cos(ang) + t2 * wp.sin(ang)) * delta)
            o = _cyl_box_overlap(cand, c, a, r, hh, hb)
            if o < best and moved == 0:
                best = o
                n = cand
                moved = 1
        if moved == 0:
            delta = delta * 0.5
        else:
            t1 = _perp(n)
            t2 = wp.cross(n, t1)
    return best, n


@wp.func
def _cyl_box_point(n: wp.vec3, depth: float, c: wp.vec3, a: wp.vec3, r: float, hh: float, hb: wp.vec3):
    """Midway contact point (box frame) of the features that support the cylinder and box along n."""
    sb = wp.vec3(0.0)
    nflat = int(0)
    kflat = int(0)
    for k in range(3):
        if wp.abs(n[k]) > 1.0e-4:
            sb[k] = -_sgn(n[k]) * hb[k]
        else:
            nflat += 1
            kflat = k
    na = wp.dot(n, a)
    side = wp.abs(na) < 1.0e-4
    cap = wp.length(wp.cross(n, a)) < 1.0e-4
    sc = c
    if not side:
        sc = sc + a * (hh * _sgn(na))
    if not cap:
        sc = sc + _tangent_toward(a, n) * r
    if nflat == 0 and not side and not cap:
        return 0.5 * (sb + sc)
    if nflat == 0:
        return sb + n * (0.5 * depth)
    if not side and not cap:
        return sc - n * (0.5 * depth)
    if nflat == 1 and side:
        # box edge (along axis kflat) against the cylinder side line: closest points of the two lines
        e = wp.vec3(0.0)
        e[kflat] = 1.0
        w = sc - sb
        b = wp.dot(a, e)
        den = wp.max(1.0 - b * b, 1.0e-12)
        s = (b * wp.dot(e, w) - wp.dot(a, w)) / den
        s = wp.clamp(s, -hh, hh)
        t = wp.clamp(wp.dot(e, w) + s * b, -hb[kflat], hb[kflat])
        return 0.5 * (sc + a * s + sb + e * t)
    # face, cap or side line against a box face or edge: the cylinder feature's centre when it lies over
    # the box feature, else the box feature's centre moved onto the cylinder feature, both then clamped
    # into the box feature (a point of the overlap of the two features in the common cases)
    inside = int(1)
    for k in range(3):
        if wp.abs(n[k]) <= 1.0e-4 and wp.abs(sc[k]) > hb[k]:
            inside = 0
    p = sc
    if inside == 0:
        q = sb - sc
        z = wp.dot(q, a)
        if cap:
            rad = q - a * z
            ln = wp.length(rad)
            if ln > r:
                rad = rad * (r / ln)
            p = sc + rad
        else:
            p = sc + a * wp.clamp(z, -hh, hh)
    for k in range(3):
        if wp.abs(n[k]) <= 1.0e-4:
            p[k] = wp.clamp(p[k], -hb[k], hb[k])
        else:
            p[k] = sb[k]
    return p + n * (0.5 * depth)


@wp.func
def collide_cylinder_box(
    worldid: int, pos1: wp.vec3, rot1: wp.quat, size1: wp.vec3, pos2: wp.vec3, rot2: wp.quat, size2: wp.vec3,
    margin: float, pairid: int,
    # out:
    ncon: wp.array(dtype=int), overflow: wp.array(dtype=int), con_pos: wp.array2d(dtype=wp.vec3),
    con_normal: wp.array2d(dtype=wp.vec3), con_depth: wp.array2d(dtype=float), con_pair: wp.array2d(dtype=int),
):
    """Cylinder (geom 1) vs box (geom 2), approximate manifold with an exact deepest point: up to 8 contacts.

    The penetration depth and normal come from minimising the support-function overlap over directions
    (``_cyl_box_axis``); the first contact sits midway between the features supporting that overlap.
    Further contacts, in order until 8 and skipping duplicates of the first: the cylinder side line
    facing the box along that normal (2 points when it lies flat on a face), 3 more rim points per cap (a
    rim square turned toward the box), box corners inside the cylinder; their normals are the signed-
    distance gradients of the other geom.
    """
    if _far(GEOM_CYLINDER, pos1, size1, GEOM_BOX, pos2, size2, margin):
        return
    r = size1[0]
    hh = size1[1]
    c = wp.quat_rotate_inv(rot2, pos1 - pos2)  # cylinder centre and axis in the box frame
    a = wp.quat_rotate_inv(rot2, wp.quat_rotate(rot1, wp.vec3(0.0, 0.0, 1.0)))
    depth, n = _cyl_box_axis(c, a, r, hh, size2, margin)
    if depth < -margin:
        return
    u = _tangent_toward(a, n)
    v = wp.cross(a, u)
    cpos = _poly8()
    cnrm = _poly8()
    cdep = _vec8()
    # the overlap contact first: it carries the exact depth and normal
    psat = _cyl_box_point(n, depth, c, a, r, hh, size2)
    cpos[0] = psat
    cnrm[0] = n
    cdep[0] = depth
    count = int(1)
    # side line facing the box
    pa = c - a * hh + u * r
    pb = c + a * hh + u * r
    t1, t2, two = _segment_params(GEOM_BOX, size2, pa, pb)
    for j in range(2):
        if j == 0 or two:
            tj = t1
            if j == 1:
                tj = t2
            p = pa + (pb - pa) * tj
            d, g = _sdf_box(p, size2)
            if d < margin and wp.length(p - g * (0.5 * d) - psat) > _MERGE_DIST:
                cpos[count] = p - g * (0.5 * d)
                cnrm[count] = -g
                cdep[count] = -d
                count += 1
    # rim squares
    for s in range(2):
        capc = c + a * (hh * float(2 * s - 1))
        for j in range(3):
            p = capc - u * r
            if j == 1:
                p = capc + v * r
            if j == 2:
                p = capc - v * r
            d, g = _sdf_box(p, size2)
            if d < margin and count < 8 and wp.length(p - g * (0.5 * d) - psat) > _MERGE_DIST:
                cpos[count] = p - g * (0.5 * d)
                cnrm[count] = -g
                cdep[count] = -d
                count += 1
    # box corners inside the cylinder
    for i in range(8):
        p = wp.vec3(
            size2[0] * float((i & 1) * 2 - 1),
            size2[1] * float(((i >> 1) & 1) * 2 - 1),
            size2[2] * float(((i >> 2) & 1) * 2 - 1),
        )
        q = p - c
        z = wp.dot(q, a)
        d, g = _sdf_cylinder(wp.vec3(wp.dot(q, u), wp.dot(q, v), z), r, hh)
        gb = u * g[0] + v * g[1] + a * g[2]
        if d < margin and count < 8 and wp.length(p - gb * (0.5 * d) - psat) > _MERGE_DIST:
            cpos[count] = p - gb * (0.5 * d)
            cnrm[count] = gb
            cdep[count] = -d
            count += 1
    for i in range(count):
        _emit(worldid, pos2 + wp.quat_rotate(rot2, cpos[i]), wp.quat_rotate(rot2, cnrm[i]), cdep[i], pairid,
              ncon, overflow, con_pos, con_normal, con_depth, con_pair)  # fmt: skip


# ----------------------------------------------------------------------------------------------------------
# box-box: separating-axis test + reference-face clipping
# ----------------------------------------------------------------------------------------------------------


@wp.func
def _col(m: wp.mat33, k: int):
    return wp.vec3(m[0, k], m[1, k], m[2, k])


@wp.func
def _clip_poly(poly: _poly8, n: int, axis: int, sgn: float, lim: float):
    """Sutherland-Hodgman: keep the part of polygon ``poly[:n]`` with ``sgn * x[axis] <= lim``."""
    out = _poly8()
    m = int(0)
    for i in range(n):
        p = poly[i]
        j = i + 1
        if j == n:
            j = 0
        q = poly[j]
        dp = sgn * p[axis] - lim
        dq = sgn * q[axis] - lim
        if dp <= 0.0 and m < 8:
            out[m] = p
            m += 1
        if ((dp <= 0.0 and dq > 0.0) or (dp > 0.0 and dq <= 0.0)) and m < 8:
            out[m] = p + (q - p) * (dp / (dp - dq))
            m += 1
    return out, m


@wp.func
def _box_face_contacts(
    worldid: int,
    pref: wp.vec3,
    rref: wp.mat33,
    href: wp.vec3,
    iref: int,
    pinc: wp.vec3,
    rinc: wp.mat33,
    hinc: wp.vec3,
    flip: float,
    margin: float,
    pairid: int,
    # out:
    ncon: wp.array(dtype=int), overflow: wp.array(dtype=int), con_pos: wp.array2d(dtype=wp.vec3),
    con_normal: wp.array2d(dtype=wp.vec3), con_depth: wp.array2d(dtype=float), con_pair: wp.array2d(dtype=int),
):
    """Clip the incident face of box ``inc`` against face ``iref`` of box ``ref``; emit up to 8 points."""
    n = _col(rref, iref)
    if wp.dot(pinc - pref, n) < 0.0:
        n = -n
    # incident face: the face of inc whose outward normal is most anti-parallel to n
    dots = wp.transpose(rinc) @ n
    k = int(0)
    if wp.abs(dots[1]) > wp.abs(dots[k]):
        k = 1
    if wp.abs(dots[2]) > wp.abs(dots[k]):
        k = 2
    side = -wp.sign(dots[k])
    if side == 0.0:
        side = -1.0
    fc = pinc + _col(rinc, k) * (side * hinc[k])
    k1 = (k + 1) % 3
    k2 = (k + 2) % 3
    e1 = _col(rinc, k1) * hinc[k1]
    e2 = _col(rinc, k2) * hinc[k2]
    # reference face frame: origin at the face centre, (u, v) in the face, n out of it
    i1 = (iref + 1) % 3
    i2 = (iref + 2) % 3
    u = _col(rref, i1)
    v = _col(rref, i2)
    rc = pref + n * href[iref]
    poly = _poly8()
    for c in range(4):
        # corners in cyclic order (+,+), (-,+), (-,-), (+,-)
        s1 = 1.0
        if c == 1 or c == 2:
            s1 = -1.0
        s2 = 1.0
        if c >= 2:
            s2 = -1.0
        p = fc + e1 * s1 + e2 * s2 - rc
        poly[c] = wp.vec3(wp.dot(p, u), wp.dot(p, v), wp.dot(p, n))
    npoly = int(4)
    # clip slightly outside the face: an incident vertex on the face boundary up to fp32 noise stays one
    # vertex instead of spawning an ill-conditioned intersection somewhere along its edge
    poly, npoly = _clip_poly(poly, npoly, 0, 1.0, href[i1] + _CLIP_TOL)
    poly, npoly = _clip_poly(poly, npoly, 0, -1.0, href[i1] + _CLIP_TOL)
    poly, npoly = _clip_poly(poly, npoly, 1, 1.0, href[i2] + _CLIP_TOL)
    poly, npoly = _clip_poly(poly, npoly, 1, -1.0, href[i2] + _CLIP_TOL)
    found = int(0)
    for c in range(npoly):
        q = poly[c]
        if q[2] < margin:
            _emit(worldid, rc + u * q[0] + v * q[1] + n * (0.5 * q[2]), n * flip, -q[2], pairid,
                  ncon, overflow, con_pos, con_normal, con_depth, con_pair)  # fmt: skip
            found += 1
    return found


@wp.func
def collide_box_box(
    worldid: int, pos1: wp.vec3, rot1: wp.quat, size1: wp.vec3, pos2: wp.vec3, rot2: wp.quat, size2: wp.vec3,
    margin: float, pairid: int,
    # out:
    ncon: wp.array(dtype=int), overflow: wp.array(dtype=int), con_pos: wp.array2d(dtype=wp.vec3),
    con_normal: wp.array2d(dtype=wp.vec3), con_depth: wp.array2d(dtype=float), con_pair: wp.array2d(dtype=int),
):
    """Box (geom 1) vs box (geom 2): SAT over 15 axes, then a face manifold (up to 8) or one edge-edge point.

    Face axes are preferred over edge axes, and box 1's faces over box 2's, unless the other overlap is
    smaller by a tolerance, so a resting box keeps one reference face from step to step.
    """
    if _far(GEOM_BOX, pos1, size1, GEOM_BOX, pos2, size2, margin):
        return
    r1 = wp.quat_to_matrix(rot1)
    r2 = wp.quat_to_matrix(rot2)
    d = pos2 - pos1
    c = wp.transpose(r1) @ r2  # c[i, j] = a_i . b_j
    da = wp.transpose(r1) @ d
    db = wp.transpose(r2) @ d
    best_a = float(1.0e30)
    ia = int(0)
    best_b = float(1.0e30)
    ib = int(0)
    for i in range(3):
        ov = size1[i] + wp.abs(c[i, 0]) * size2[0] + wp.abs(c[i, 1]) * size2[1] + wp.abs(c[i, 2]) * size2[2]
        ov = ov - wp.abs(da[i])
        if ov < best_a:
            best_a = ov
            ia = i
        ov = size2[i] + wp.abs(c[0, i]) * size1[0] + wp.abs(c[1, i]) * size1[1] + wp.abs(c[2, i]) * size1[2]
        ov = ov - wp.abs(db[i])
        if ov < best_b:
            best_b = ov
            ib = i
    use_b = best_b < best_a - _SAT_FACE_TOL
    best = best_a
    if use_b:
        best = best_b
    # edge axes a_i x b_j, expressed in box 1's frame
    best_e = float(1.0e30)
    ei = int(-1)
    ej = int(-1)
    for i in range(3):
        for j in range(3):
            bj = wp.vec3(c[0, j], c[1, j], c[2, j])
            ax = wp.cross(wp.vec3(float(i == 0), float(i == 1), float(i == 2)), bj)
            ln = wp.length(ax)
            if ln > 1.0e-2:  # near-parallel edges: their contact is a face contact
                ax = ax / ln
                axb = wp.transpose(c) @ ax
                ra = wp.abs(ax[0]) * size1[0] + wp.abs(ax[1]) * size1[1] + wp.abs(ax[2]) * size1[2]
                rb = wp.abs(axb[0]) * size2[0] + wp.abs(axb[1]) * size2[1] + wp.abs(axb[2]) * size2[2]
                ov = ra + rb - wp.abs(wp.dot(da, ax))
                if ov < best_e:
                    best_e = ov
                    ei = i
                    ej = j
    use_edge = ei >= 0 and best_e < best - (_SAT_EDGE_TOL + _SAT_EDGE_REL * wp.abs(best))
    if use_edge:
        best = best_e
    if best < -margin:
        return
    if not use_edge:
        found = int(0)
        if use_b:
            found = _box_face_contacts(worldid, pos2, r2, size2, ib, pos1, r1, size1, -1.0, margin, pairid,
                                       ncon, overflow, con_pos, con_normal, con_depth, con_pair)  # fmt: skip
        else:
            found = _box_face_contacts(worldid, pos1, r1, size1, ia, pos2, r2, size2, 1.0, margin, pairid,
                                       ncon, overflow, con_pos, con_normal, con_depth, con_pair)  # fmt: skip
        # a face axis preferred over a slightly smaller edge axis can leave an edge crossing outside the
        # reference face with no clipped point: fall back to the edge-edge contact then
        if found > 0 or ei < 0 or best_e < -margin:
            return
        best = best_e
    # edge-edge: closest points of the two supporting edges
    ua = _col(r1, ei)
    ub = _col(r2, ej)
    n = wp.normalize(wp.cross(ua, ub))
    if wp.dot(n, d) < 0.0:
        n = -n
    pa = pos1
    pb = pos2
    for k in range(3):
        if k != ei:
            ak = _col(r1, k)
            pa = pa + ak * (size1[k] * wp.sign(wp.dot(ak, n)))
        if k != ej:
            bk = _col(r2, k)
            pb = pb - bk * (size2[k] * wp.sign(wp.dot(bk, n)))
    w = pa - pb
    b = wp.dot(ua, ub)
    s = (b * wp.dot(ub, w) - wp.dot(ua, w)) / wp.max(1.0 - b * b, 1.0e-12)
    s = wp.clamp(s, -size1[ei], size1[ei])
    t = wp.clamp(wp.dot(ub, w) + s * b, -size2[ej], size2[ej])
    _emit(worldid, 0.5 * (pa + ua * s + pb + ub * t), n, best, pairid,
          ncon, overflow, con_pos, con_normal, con_depth, con_pair)  # fmt: skip

# ----------------------------------------------------------------------------------------------------------
# dispatch by MuJoCo geom type
# ----------------------------------------------------------------------------------------------------------


@wp.func
def collide_geoms(
    worldid: int,
    type1: int,
    pos1: wp.vec3,
    rot1: wp.quat,
    size1: wp.vec3,
    type2: int,
    pos2: wp.vec3,
    rot2: wp.quat,
    size2: wp.vec3,
    margin: float,
    pairid: int,
    # out:
    ncon: wp.array(dtype=int), overflow: wp.array(dtype=int), con_pos: wp.array2d(dtype=wp.vec3),
    con_normal: wp.array2d(dtype=wp.vec3), con_depth: wp.array2d(dtype=float), con_pair: wp.array2d(dtype=int),
):
    """Call the ``collide_*`` function of a pair given by MuJoCo geom types, ``type1 <= type2``.

    Returns 1 when the pair is supported and 0 otherwise (nothing written).
    """
    if type1 == GEOM_PLANE:
        if type2 == GEOM_SPHERE:
            collide_plane_sphere(worldid, pos1, rot1, size1, pos2, rot2, size2, margin, pairid,
                                 ncon, overflow, con_pos, con_normal, con_depth, con_pair)  # fmt: skip
            return 1
        if type2 == GEOM_CAPSULE:
            collide_plane_capsule(worldid, pos1, rot1, size1, pos2, rot2, size2, margin, pairid,
                                  ncon, overflow, con_pos, con_normal, con_depth, con_pair)  # fmt: skip
            return 1
        if type2 == GEOM_CYLINDER:
            collide_plane_cylinder(worldid, pos1, rot1, size1, pos2, rot2, size2, margin, pairid,
                                   ncon, overflow, con_pos, con_normal, con_depth, con_pair)  # fmt: skip
            return 1
        if type2 == GEOM_BOX:
            collide_plane_box(worldid, pos1, rot1, size1, pos2, rot2, size2, margin, pairid,
                              ncon, overflow, con_pos, con_normal, con_depth, con_pair)  # fmt: skip
            return 1
    if type1 == GEOM_SPHERE:
        if type2 == GEOM_SPHERE:
            collide_sphere_sphere(worldid, pos1, rot1, size1, pos2, rot2, size2, margin, pairid,
                                  ncon, overflow, con_pos, con_normal, con_depth, con_pair)  # fmt: skip
            return 1
        if type2 == GEOM_CAPSULE:
            collide_sphere_capsule(worldid, pos1, rot1, size1, pos2, rot2, size2, margin, pairid,
                                   ncon, overflow, con_pos, con_normal, con_depth, con_pair)  # fmt: skip
            return 1
        if type2 == GEOM_CYLINDER:
            collide_sphere_cylinder(worldid, pos1, rot1, size1, pos2, rot2, size2, margin, pairid,
                                    ncon, overflow, con_pos, con_normal, con_depth, con_pair)  # fmt: skip
            return 1
        if type2 == GEOM_BOX:
            collide_sphere_box(worldid, pos1, rot1, size1, pos2, rot2, size2, margin, pairid,
                               ncon, overflow, con_pos, con_normal, con_depth, con_pair)  # fmt: skip
            return 1
    if type1 == GEOM_CAPSULE:
        if type2 == GEOM_CAPSULE:
            collide_capsule_capsule(worldid, pos1, rot1, size1, pos2, rot2, size2, margin, pairid,
                                    ncon, overflow, con_pos, con_normal, con_depth, con_pair)  # fmt: skip
            return 1
        if type2 == GEOM_CYLINDER:
            collide_capsule_cylinder(worldid, pos1, rot1, size1, pos2, rot2, size2, margin, pairid,
                                     ncon, overflow, con_pos, con_normal, con_depth, con_pair)  # fmt: skip
            return 1
        if type2 == GEOM_BOX:
            collide_capsule_box(worldid, pos1, rot1, size1, pos2, rot2, size2, margin, pairid,
                                ncon, overflow, con_pos, con_normal, con_depth, con_pair)  # fmt: skip
            return 1
    if type1 == GEOM_CYLINDER:
        if type2 == GEOM_BOX:
            collide_cylinder_box(worldid, pos1, rot1, size1, pos2, rot2, size2, margin, pairid,
                                 ncon, overflow, con_pos, con_normal, con_depth, con_pair)  # fmt: skip
            return 1
    if type1 == GEOM_BOX and type2 == GEOM_BOX:
        collide_box_box(worldid, pos1, rot1, size1, pos2, rot2, size2, margin, pairid,
                        ncon, overflow, con_pos, con_normal, con_depth, con_pair)  # fmt: skip
        return 1
    return 0
