"""Quaternion and spatial-algebra device functions.

Conventions: Warp quaternions are (x, y, z, w); qpos stores MuJoCo's (w, x, y, z), converted at the
boundary by `quat_from_qpos`. Spatial vectors are (angular, linear) as in MuJoCo, expressed in the
world orientation at a per-tree reference point (the tree root's subtree centre of mass).
"""

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.func
def quat_from_qpos(qw: float, qx: float, qy: float, qz: float) -> wp.quat:
    return wp.normalize(wp.quat(qx, qy, qz, qw))


@wp.func
def quat_exp(omega: wp.vec3, h: float) -> wp.quat:
    """Rotation by angular velocity `omega` held for time h (exact, not first order)."""
    n = wp.length(omega)
    if n < 1.0e-12:
        return wp.quat_identity()
    return wp.quat_from_axis_angle(omega / n, n * h)


@wp.func
def quat_log(q: wp.quat) -> wp.vec3:
    """Rotation vector (axis * angle, shortest way) of a unit quaternion."""
    v = wp.vec3(q[0], q[1], q[2])
    w = q[3]
    if w < 0.0:
        v = -v
        w = -w
    s = wp.length(v)
    if s < 1.0e-9:
        return 2.0 * v
    return v * (2.0 * wp.atan2(s, w) / s)


@wp.func
def rotvec_rate(u: wp.vec3, omega: wp.vec3) -> wp.vec3:
    """Rate of the rotation vector u of q(t) = q0 exp(u(t)) under the body angular velocity omega:
    du/dt = dexp^-1_{-u}(omega) = omega + u x omega / 2 + c u x (u x omega), c = (1 - (t/2) cot(t/2)) / t^2
    for t = |u| (its series below t = 0.5, where the closed form cancels in float32)."""
    t2 = wp.dot(u, u)
    c = float(0.0)
    if t2 < 0.25:
        c = 1.0 / 12.0 + t2 * (1.0 / 720.0 + t2 / 30240.0)
    else:
        t = wp.sqrt(t2)
        c = (1.0 - 0.5 * t * wp.cos(0.5 * t) / wp.sin(0.5 * t)) / t2
    uw = wp.cross(u, omega)
    return omega + 0.5 * uw + c * wp.cross(u, uw)


@wp.func
def quat_angle(q: wp.quat) -> float:
    """Rotation angle in [0, pi] of a unit quaternion."""
    s = wp.length(wp.vec3(q[0], q[1], q[2]))
    return 2.0 * wp.atan2(s, wp.abs(q[3]))


@wp.func
def motion_cross(v: wp.spatial_vector, u: wp.spatial_vector) -> wp.spatial_vector:
    """Spatial motion cross product v x u (MuJoCo's crossMotion)."""
    w = wp.spatial_top(v)
    vl = wp.spatial_bottom(v)
    uw = wp.spatial_top(u)
    ul = wp.spatial_bottom(u)
    return wp.spatial_vector(wp.cross(w, uw), wp.cross(w, ul) + wp.cross(vl, uw))


@wp.func
def force_cross(v: wp.spatial_vector, f: wp.spatial_vector) -> wp.spatial_vector:
    """Spatial force cross product v x* f (MuJoCo's crossForce)."""
    w = wp.spatial_top(v)
    vl = wp.spatial_bottom(v)
    fa = wp.spatial_top(f)
    fl = wp.spatial_bottom(f)
    return wp.spatial_vector(wp.cross(w, fa) + wp.cross(vl, fl), wp.cross(w, fl))


@wp.func
def inertia_mul(m: float, h: wp.vec3, inertia: wp.mat33, v: wp.spatial_vector) -> wp.spatial_vector:
    """Spatial inertia (mass m, first moment h = m c, rotational inertia about the reference point) times motion v."""
    w = wp.spatial_top(v)
    lin = wp.spatial_bottom(v)
    return wp.spatial_vector(inertia * w + wp.cross(h, lin), m * lin - wp.cross(h, w))


@wp.func
def spatial_dot(a: wp.spatial_vector, b: wp.spatial_vector) -> float:
    return wp.dot(wp.spatial_top(a), wp.spatial_top(b)) + wp.dot(wp.spatial_bottom(a), wp.spatial_bottom(b))


@wp.func
def point_velocity_column(cdof: wp.spatial_vector, p: wp.vec3, ref: wp.vec3) -> wp.vec3:
    """Velocity of world point p per unit velocity of a dof whose motion axis is cdof (given at ref)."""
    return wp.spatial_bottom(cdof) + wp.cross(wp.spatial_top(cdof), p - ref)


@wp.func
def orthonormal_tangents(n: wp.vec3) -> wp.mat33:
    """Rows: n, t1, t2 — a right-handed contact frame with normal n."""
    a = wp.vec3(1.0, 0.0, 0.0)
    if wp.abs(n[0]) > 0.57735:
        a = wp.vec3(0.0, 1.0, 0.0)
    t1 = wp.normalize(wp.cross(n, a))
    t2 = wp.cross(n, t1)
    return wp.mat33(n[0], n[1], n[2], t1[0], t1[1], t1[2], t2[0], t2[1], t2[2])
