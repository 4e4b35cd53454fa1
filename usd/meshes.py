"""Triangle/quad meshes of primitive shapes (numpy only), for USD Mesh prims and pyvista previews."""

from __future__ import annotations

import numpy as np

from warp_boxloco.recording import Shape


def quat_to_mat(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of quaternions (..., 4) in (w, x, y, z) order."""
    q = np.asarray(q, np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def _box(half: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    # 4 own vertices per face so that flat shading stays crisp.
    faces = []
    pts = []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            u, v = (axis + 1) % 3, (axis + 2) % 3
            quad = []
            for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                p = np.zeros(3)
                p[axis], p[u], p[v] = sign, a, b
                quad.append(p)
            if sign < 0:
                quad = quad[::-1]  # outward normals (counter-clockwise seen from outside)
            faces.append(np.arange(len(pts), len(pts) + 4))
            pts.extend(quad)
    points = np.array(pts) * half
    return points, np.full(6, 4), np.concatenate(faces)


def _lathe(profile: np.ndarray, n_around: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Surface of revolution about z of a profile (k, 2) of (radius, z) from bottom to top (poles: radius 0)."""
    ang = np.linspace(0.0, 2 * np.pi, n_around, endpoint=False)
    ring = np.stack([np.cos(ang), np.sin(ang)], axis=1)  # (n, 2)
    pts = np.concatenate([np.column_stack([r * ring, np.full(n_around, z)]) for r, z in profile])
    counts, idx = [], []
    for i in range(len(profile) - 1):
        for j in range(n_around):
            a, b = i * n_around + j, i * n_around + (j + 1) % n_around
            c, d = b + n_around, a + n_around
            counts.append(4)
            idx.extend([a, b, c, d])
    # Caps: close flat ends (radius > 0 at the ends) with a polygon each.
    if profile[0][0] > 0:
        counts.append(n_around)
        idx.extend(range(n_around - 1, -1, -1))
    if profile[-1][0] > 0:
        counts.append(n_around)
        base = (len(profile) - 1) * n_around
        idx.extend(range(base, base + n_around))
    return pts, np.array(counts), np.array(idx)


def shape_mesh(shape: Shape, segments: int = 16) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mesh of a shape in its body frame (the shape's pos/quat applied).

    Args:
        shape: the primitive (MuJoCo sizes).
        segments: resolution around round shapes.

    Returns:
        points (N, 3), face vertex counts (F,), face vertex indices (sum of counts,).
    """
    if shape.kind == "box":
        pts, counts, idx = _box(shape.size)
    else:
        r = float(shape.size[0])
        half = 0.0 if shape.kind == "sphere" else float(shape.size[1])
        if shape.kind == "cylinder":
            profile = np.array([[r, -half], [r, half]])
        else:  # sphere or capsule: hemispheres on a cylinder of length 2 * half
            k = max(2, segments // 4)
            lat = np.linspace(-np.pi / 2, 0.0, k + 1)
            lower = np.column_stack([r * np.cos(lat), -half + r * np.sin(lat)])
            up = -lat[::-1]  # 0 .. pi/2
            upper = np.column_stack([r * np.cos(up), half + r * np.sin(up)])
            profile = np.concatenate([lower, upper[1:] if half == 0 else upper])
            profile[0, 0] = profile[-1, 0] = 0.0
        pts, counts, idx = _lathe(profile, segments)
    pts = pts @ quat_to_mat(shape.quat).T + shape.pos
    return pts, counts, idx
