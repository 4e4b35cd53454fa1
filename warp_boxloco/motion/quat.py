"""Quaternion maths on numpy arrays, (w, x, y, z) order, broadcasting over leading axes.

All functions take and return float64 arrays of shape (..., 4) for quaternions, (..., 3) for vectors and
(..., 3, 3) for rotation matrices. Quaternions are not assumed to share a hemisphere; `canonical` picks
w >= 0 where a unique representative is needed.
"""

from __future__ import annotations

import numpy as np

_EPS = 1e-12


def identity(shape: tuple[int, ...] = ()) -> np.ndarray:
    """Identity quaternions of the given leading shape, (*shape, 4)."""
    q = np.zeros((*shape, 4))
    q[..., 0] = 1.0
    return q


def normalize(q: np.ndarray) -> np.ndarray:
    """Unit quaternions (or vectors) along the last axis."""
    q = np.asarray(q, dtype=np.float64)
    return q / np.maximum(np.linalg.norm(q, axis=-1, keepdims=True), _EPS)


def canonical(q: np.ndarray) -> np.ndarray:
    """The representative with w >= 0 (q and -q are the same rotation)."""
    q = np.asarray(q, dtype=np.float64)
    return np.where(q[..., :1] < 0.0, -q, q)


def conj(q: np.ndarray) -> np.ndarray:
    """Conjugate (the inverse of a unit quaternion)."""
    q = np.asarray(q, dtype=np.float64)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b (apply b first, then a)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors v (..., 3) by unit quaternions q (..., 4)."""
    q = np.asarray(q, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def from_axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Quaternion of a rotation by `angle` (...) [rad] about unit `axis` (..., 3)."""
    axis = np.asarray(axis, dtype=np.float64)
    half = 0.5 * np.asarray(angle, dtype=np.float64)[..., None]
    return np.concatenate([np.cos(half) * np.ones_like(axis[..., :1]), np.sin(half) * axis], axis=-1)


def from_rotvec(r: np.ndarray) -> np.ndarray:
    """Quaternion of a rotation vector (axis * angle) (..., 3)."""
    r = np.asarray(r, dtype=np.float64)
    angle = np.linalg.norm(r, axis=-1, keepdims=True)
    half = 0.5 * angle
    # sin(x/2)/x -> 1/2 as x -> 0; the series keeps small rotations exact to float precision
    small = angle < 1e-8
    k = np.where(small, 0.5 - angle**2 / 48.0, np.sin(half) / np.where(small, 1.0, angle))
    return np.concatenate([np.cos(half), k * r], axis=-1)


def to_rotvec(q: np.ndarray) -> np.ndarray:
    """Rotation vector (axis * angle, angle in [0, pi]) of quaternions (..., 4)."""
    q = canonical(normalize(q))
    s = np.linalg.norm(q[..., 1:], axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, q[..., :1])
    small = s < 1e-8
    k = np.where(small, 2.0 / np.maximum(q[..., :1], _EPS), angle / np.where(small, 1.0, s))
    return k * q[..., 1:]


def angle(q: np.ndarray) -> np.ndarray:
    """Rotation angle in [0, pi] of quaternions (..., 4); MuJoCo's ball-joint limit measures this."""
    q = normalize(q)
    return 2.0 * np.arctan2(np.linalg.norm(q[..., 1:], axis=-1), np.abs(q[..., 0]))


def slerp(a: np.ndarray, b: np.ndarray, t: np.ndarray | float) -> np.ndarray:
    """Spherical interpolation from a to b along the shorter arc; t (...) broadcasts over a[..., 0]."""
    a = normalize(a)
    b = normalize(b)
    t = np.asarray(t, dtype=np.float64)
    d = np.sum(a * b, axis=-1, keepdims=True)
    b = np.where(d < 0.0, -b, b)
    d = np.abs(d)
    theta = np.arccos(np.clip(d, -1.0, 1.0))
    sin_t = np.sin(theta)
    near = sin_t < 1e-6
    t = t[..., None]  # t broadcasts against the quaternions' leading axes
    wa = np.where(near, 1.0 - t, np.sin((1.0 - t) * theta) / np.where(near, 1.0, sin_t))
    wb = np.where(near, t, np.sin(t * theta) / np.where(near, 1.0, sin_t))
    return normalize(wa * a + wb * b)


def to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of unit quaternions (..., 4)."""
    q = normalize(q)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def from_matrix(m: np.ndarray) -> np.ndarray:
    """Unit quaternions (w >= 0) of rotation matrices (..., 3, 3) (Shepperd's method, branch per element)."""
    m = np.asarray(m, dtype=np.float64)
    shape = m.shape[:-2]
    m = m.reshape(-1, 3, 3)
    tr = np.trace(m, axis1=1, axis2=2)
    cand = np.stack([tr, m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]], axis=1)
    k = np.argmax(cand, axis=1)
    q = np.empty((m.shape[0], 4))
    for i in range(4):
        sel = k == i
        if not np.any(sel):
            continue
        r = m[sel]
        if i == 0:
            s = np.sqrt(1.0 + tr[sel]) * 2.0
            q[sel] = np.stack([0.25 * s, (r[:, 2, 1] - r[:, 1, 2]) / s, (r[:, 0, 2] - r[:, 2, 0]) / s,
                               (r[:, 1, 0] - r[:, 0, 1]) / s], 1)
        else:
            a, b, c = (i - 1), i % 3, (i + 1) % 3
            s = np.sqrt(1.0 + r[:, a, a] - r[:, b, b] - r[:, c, c]) * 2.0
            out = np.empty((r.shape[0], 4))
            out[:, 0] = (r[:, c, b] - r[:, b, c]) / s
            out[:, 1 + a] = 0.25 * s
            out[:, 1 + b] = (r[:, b, a] + r[:, a, b]) / s
            out[:, 1 + c] = (r[:, c, a] + r[:, a, c]) / s
            q[sel] = out
    return canonical(q).reshape(*shape, 4)


_AXES = {"x": np.array([1.0, 0, 0]), "y": np.array([0, 1.0, 0]), "z": np.array([0, 0, 1.0])}


def from_euler(angles: np.ndarray, order: str) -> np.ndarray:
    """Quaternion of intrinsic rotations: `order` "ZXY" means R = Rz(a0) Rx(a1) Ry(a2) (BVH convention).

    Args:
        angles: (..., len(order)) radians.
        order: axis letters, e.g. "ZXY" or "xyz" (case-insensitive).
    """
    angles = np.asarray(angles, dtype=np.float64)
    q = identity(angles.shape[:-1])
    for i, ax in enumerate(order.lower()):
        q = mul(q, from_axis_angle(_AXES[ax], angles[..., i]))
    return q


def to_euler(q: np.ndarray, order: str) -> np.ndarray:
    """Inverse of `from_euler` for a three-axis order of distinct axes, (..., 3) radians."""
    order = order.lower()
    if len(order) != 3 or len(set(order)) != 3:
        raise ValueError(f"euler order must name three distinct axes, got {order!r}")
    i, j, k = ("xyz".index(c) for c in order)
    # parity of the permutation decides the sign pattern of the off-diagonal terms
    sign = 1.0 if (j - i) % 3 == 1 else -1.0
    m = to_matrix(q)
    a1 = np.arcsin(np.clip(sign * m[..., i, k], -1.0, 1.0))
    a0 = np.arctan2(-sign * m[..., j, k], m[..., k, k])
    a2 = np.arctan2(-sign * m[..., i, j], m[..., i, i])
    # gimbal lock: put the whole first/last rotation into a0
    lock = np.abs(sign * m[..., i, k]) > 1.0 - 1e-12
    if np.any(lock):
        a2 = np.where(lock, 0.0, a2)
        a0 = np.where(lock, np.arctan2(sign * m[..., k, j], m[..., j, j]), a0)
    return np.stack([a0, a1, a2], axis=-1)


def yaw(q: np.ndarray) -> np.ndarray:
    """Heading angle about world z of the body x axis, (...) radians."""
    fwd = rotate(q, np.array([1.0, 0.0, 0.0]))
    return np.arctan2(fwd[..., 1], fwd[..., 0])


def swing_twist(q: np.ndarray, axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split q = swing * twist, twist about unit `axis` (3,); returns (swing, twist angle in (-pi, pi])."""
    q = normalize(q)
    p = np.sum(q[..., 1:] * axis, axis=-1)
    twist_angle = 2.0 * np.arctan2(p, q[..., 0])
    twist_angle = (twist_angle + np.pi) % (2.0 * np.pi) - np.pi
    twist = from_axis_angle(axis, twist_angle)
    return mul(q, conj(twist)), twist_angle
