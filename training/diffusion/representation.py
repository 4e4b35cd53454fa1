"""Motion representation of the waypoint diffusion model (paper section 4.1.2), in torch.

A *window* is 2N frames (N = 15, 30 fps) that follow a start frame 0. Three heading frames anchor it:
F0 at the start, F1 at frame N (first waypoint) and F2 at frame 2N (second waypoint). A heading frame
is the root projected on the ground (z = 0) with the root's yaw only. Per generated frame i = 1..2N:

- egocentric root: root position (3) and orientation (6D) relative to the segment's *start* anchor
  (F0 for frames 1..N, F1 for frames N+1..2N);
- goal-centric root: the same relative to the segment's *goal* anchor (F1, then F2);
- joints: the local rotation of every joint as 6D (first two matrix columns, Zhou et al. 2019).

The condition is c = (F1, F2) expressed in F0: position (3, z = 0) and yaw as 6D, 18 numbers.
Because window k's second segment and window k+1's first segment use the same two anchors, their
features mean the same thing and can be averaged directly during long-form generation.

Quaternions are (w, x, y, z) throughout, like MuJoCo and `warp_boxloco.motion.MotionClip`.
"""

from __future__ import annotations

import dataclasses

import torch

N_SEG = 15  # frames per segment: waypoints 0.5 s apart at 30 fps
FPS = 30.0
ROOT_DIM = 9  # position 3 + 6D orientation
COND_DIM = 18  # two waypoints: position 3 + 6D heading each


# ----------------------------------------------------------------------------------- rotations


def quat_to_matrix(q: torch.Tensor) -> torch.Tensor:
    """Rotation matrices of unit quaternions.

    Args:
        q: (..., 4) quaternions (w, x, y, z); normalised here.

    Returns:
        (..., 3, 3) rotation matrices.
    """
    q = q / q.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    w, x, y, z = q.unbind(-1)
    rows = (
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    )  # fmt: skip
    return torch.stack(rows, dim=-1).reshape(q.shape[:-1] + (3, 3))


def matrix_to_quat(m: torch.Tensor) -> torch.Tensor:
    """Unit quaternions (w >= 0) of rotation matrices, stable for every rotation angle.

    Args:
        m: (..., 3, 3) rotation matrices.

    Returns:
        (..., 4) quaternions (w, x, y, z).
    """
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    # Four candidate solutions; take, per matrix, the one with the largest (best-conditioned) divisor.
    cand_sq = torch.stack([1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], -1)
    r = torch.sqrt(cand_sq.clamp_min(1e-12))  # (..., 4) = 2|w|, 2|x|, 2|y|, 2|z| of each candidate
    d21, d02, d10 = m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]
    s21, s02, s10 = m[..., 2, 1] + m[..., 1, 2], m[..., 0, 2] + m[..., 2, 0], m[..., 1, 0] + m[..., 0, 1]
    cands = torch.stack(
        [
            torch.stack([r[..., 0] ** 2, d21, d02, d10], -1) / (2 * r[..., 0:1]),
            torch.stack([d21, r[..., 1] ** 2, s10, s02], -1) / (2 * r[..., 1:2]),
            torch.stack([d02, s10, r[..., 2] ** 2, s21], -1) / (2 * r[..., 2:3]),
            torch.stack([d10, s02, s21, r[..., 3] ** 2], -1) / (2 * r[..., 3:4]),
        ],
        -2,
    )  # (..., 4 candidates, 4)
    best = cand_sq.argmax(-1)  # (...)
    q = torch.gather(cands, -2, best[..., None, None].expand(best.shape + (1, 4))).squeeze(-2)
    q = q / q.norm(dim=-1, keepdim=True)
    return torch.where(q[..., :1] < 0, -q, q)


def matrix_to_6d(m: torch.Tensor) -> torch.Tensor:
    """The 6D representation: first two columns of the matrix, concatenated.

    Args:
        m: (..., 3, 3) rotation matrices.

    Returns:
        (..., 6) = (column 0, column 1).
    """
    return torch.cat([m[..., :, 0], m[..., :, 1]], dim=-1)


def sixd_to_matrix(d6: torch.Tensor) -> torch.Tensor:
    """Rotation matrices from (possibly non-orthonormal) 6D vectors by Gram-Schmidt.

    Args:
        d6: (..., 6) two 3-vectors.

    Returns:
        (..., 3, 3) rotation matrices whose first column is parallel to the first vector.
    """
    a1, a2 = d6[..., :3], d6[..., 3:]
    b1 = a1 / a1.norm(dim=-1, keepdim=True).clamp_min(1e-8)
    a2 = a2 - (b1 * a2).sum(-1, keepdim=True) * b1
    b2 = a2 / a2.norm(dim=-1, keepdim=True).clamp_min(1e-8)
    b3 = torch.cross(b1, b2, dim=-1)
    return torch.stack([b1, b2, b3], dim=-1)


def yaw_matrix(yaw: torch.Tensor) -> torch.Tensor:
    """Rotations about +z.

    Args:
        yaw: (...) angles [rad].

    Returns:
        (..., 3, 3).
    """
    c, s = torch.cos(yaw), torch.sin(yaw)
    o, z = torch.ones_like(yaw), torch.zeros_like(yaw)
    return torch.stack([c, -s, z, s, c, z, z, z, o], -1).reshape(yaw.shape + (3, 3))


def matrix_yaw(m: torch.Tensor) -> torch.Tensor:
    """Heading of a rotation: the yaw of its x axis projected on the ground [rad], shape (...)."""
    return torch.atan2(m[..., 1, 0], m[..., 0, 0])


def wrap_angle(a: torch.Tensor) -> torch.Tensor:
    """Angles wrapped to [-pi, pi)."""
    return torch.remainder(a + torch.pi, 2 * torch.pi) - torch.pi


# --------------------------------------------------------------------------------- rigid frames


def relative(p_a: torch.Tensor, r_a: torch.Tensor, p_x: torch.Tensor, r_x: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """Pose X expressed in frame A: (R_a^T (p_x - p_a), R_a^T R_x). Shapes (..., 3) and (..., 3, 3)."""
    r_at = r_a.transpose(-1, -2)
    return (r_at @ (p_x - p_a)[..., None])[..., 0], r_at @ r_x


def compose(p_a: torch.Tensor, r_a: torch.Tensor, p_rel: torch.Tensor, r_rel: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """Pose given in frame A mapped to the parent frame: (p_a + R_a p_rel, R_a R_rel)."""
    return p_a + (r_a @ p_rel[..., None])[..., 0], r_a @ r_rel


def heading_frame(root_pos: torch.Tensor, root_rot: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The ground-projected, yaw-only frame of root poses.

    Args:
        root_pos: (..., 3) root positions.
        root_rot: (..., 3, 3) root orientations.

    Returns:
        (..., 3) positions with z = 0 and (..., 3, 3) yaw rotations.
    """
    p = torch.cat([root_pos[..., :2], torch.zeros_like(root_pos[..., 2:])], -1)
    return p, yaw_matrix(matrix_yaw(root_rot))


def waypoint_pose(xyyaw: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Heading frames of (x, y, yaw) waypoints: (..., 3) -> positions (..., 3) and rotations (..., 3, 3)."""
    p = torch.cat([xyyaw[..., :2], torch.zeros_like(xyyaw[..., :1])], -1)
    return p, yaw_matrix(xyyaw[..., 2])


# ------------------------------------------------------------------------------------- layout


@dataclasses.dataclass(frozen=True)
class Layout:
    """Where each part of a frame's feature vector lives.

    Attributes:
        n_joints: M, the number of joints with a 6D rotation.
        bidirectional: whether the goal-centric root is part of the features (False: egocentric only).
        n_seg: N, frames per segment; a window has 2N.
    """

    n_joints: int
    bidirectional: bool = True
    n_seg: int = N_SEG

    @property
    def dim(self) -> int:
        """Feature size per frame."""
        return ROOT_DIM * (2 if self.bidirectional else 1) + 6 * self.n_joints

    @property
    def ego(self) -> slice:
        """Egocentric root: position 3 then 6D."""
        return slice(0, ROOT_DIM)

    @property
    def goal(self) -> slice:
        """Goal-centric root (empty slice when egocentric only)."""
        return slice(ROOT_DIM, 2 * ROOT_DIM) if self.bidirectional else slice(ROOT_DIM, ROOT_DIM)

    @property
    def joints(self) -> slice:
        """Joint 6D rotations, M * 6 numbers in joint order."""
        start = ROOT_DIM * (2 if self.bidirectional else 1)
        return slice(start, start + 6 * self.n_joints)


def blend_weights(n_seg: int, device: torch.device | str | None = None) -> torch.Tensor:
    """Bidirectional weight lambda of the egocentric root for frames 1..N of a segment.

    lambda falls linearly from 1 (at the segment's start anchor, frame 0) to 0 at the goal (frame N),
    so the last frame of each segment is purely goal-centric.

    Returns:
        (n_seg,) = 1 - k / N for k = 1..N.
    """
    k = torch.arange(1, n_seg + 1, dtype=torch.float32, device=device)
    return 1.0 - k / n_seg


# ------------------------------------------------------------------------------------ encoding


def encode_windows(
    layout: Layout, root_pos: torch.Tensor, root_rot: torch.Tensor, joint_rot: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Features and waypoint condition of windows cut from motion.

    Args:
        layout: feature layout (N and M must match the inputs).
        root_pos: (B, 2N+1, 3) root positions, frame 0 the start state.
        root_rot: (B, 2N+1, 3, 3) root orientations.
        joint_rot: (B, 2N+1, M, 3, 3) local joint rotations.

    Returns:
        x: (B, 2N, D) features of frames 1..2N; cond: (B, 18) = (F1, F2) in F0.
    """
    n = layout.n_seg
    hp, hr = heading_frame(root_pos[:, [0, n, 2 * n]], root_rot[:, [0, n, 2 * n]])  # (B, 3, 3), (B, 3, 3, 3)
    seg = torch.arange(2 * n, device=root_pos.device) // n  # (2N,) 0 for frames 1..N, 1 for N+1..2N
    p, r = root_pos[:, 1:], root_rot[:, 1:]  # (B, 2N, 3), (B, 2N, 3, 3)
    parts = []
    ep, er = relative(hp[:, seg], hr[:, seg], p, r)
    parts += [ep, matrix_to_6d(er)]
    if layout.bidirectional:
        gp, gr = relative(hp[:, seg + 1], hr[:, seg + 1], p, r)
        parts += [gp, matrix_to_6d(gr)]
    parts.append(matrix_to_6d(joint_rot[:, 1:]).flatten(-2))  # (B, 2N, 6M)
    x = torch.cat(parts, -1)
    cp, cr = relative(hp[:, :1], hr[:, :1], hp[:, 1:], hr[:, 1:])  # (B, 2, 3), (B, 2, 3, 3)
    cond = torch.cat([cp, matrix_to_6d(cr)], -1).flatten(1)  # (B, 18)
    return x, cond


def condition_from_waypoints(xyyaw: torch.Tensor) -> torch.Tensor:
    """Window conditions of consecutive (x, y, yaw) waypoints.

    Args:
        xyyaw: (..., K+1, 3) start pose then K waypoints, in any common world frame.

    Returns:
        (..., K-1, 18): window j is anchored at waypoint j with goals j+1 and j+2.
    """
    p, r = waypoint_pose(xyyaw)  # (..., K+1, 3), (..., K+1, 3, 3)
    p0, r0 = p[..., :-2, :], r[..., :-2, :, :]  # (..., K-1, ...) window anchors
    p1, r1 = relative(p0, r0, p[..., 1:-1, :], r[..., 1:-1, :, :])
    p2, r2 = relative(p0, r0, p[..., 2:, :], r[..., 2:, :, :])
    return torch.cat([p1, matrix_to_6d(r1), p2, matrix_to_6d(r2)], -1)


# ------------------------------------------------------------------------------------ decoding


def decode_segments(
    layout: Layout,
    x: torch.Tensor,
    anchor_pos: torch.Tensor,
    anchor_rot: torch.Tensor,
    bidirectional: bool = True,
    chain: bool = False,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """World root trajectory and joint rotations of consecutive segments.

    Args:
        layout: feature layout.
        x: (B, K, N, D) features of K segments (un-normalised).
        anchor_pos: (B, K+1, 3) heading-frame positions of the start and the K waypoints.
        anchor_rot: (B, K+1, 3, 3) their yaw rotations.
        bidirectional: blend egocentric and goal-centric roots with lambda; False uses the egocentric root
            only (the paper's ablation). Needs a bidirectional layout when True.
        chain: (bidirectional only) anchor each segment's egocentric root at the character's generated
            pose where the previous segment ended (its heading frame) instead of at the nominal waypoint.
            That is what the egocentric root means in the data (relative to the actual start state), and it
            removes the root jump at seams that the waypoint error of the previous segment's last,
            purely goal-centric frame would otherwise leave. The goal-centric root still pulls every
            segment onto its waypoint, so waypoint errors are unchanged.

    Returns:
        root_pos (B, K*N, 3), root_rot (B, K*N, 3, 3), joint_rot (B, K*N, M, 3, 3).
    """
    b, k, n, _ = x.shape
    ego = x[..., layout.ego]  # (B, K, N, 9)
    if bidirectional:
        if not layout.bidirectional:
            raise ValueError("bidirectional decoding needs a model trained with the goal-centric root")
        goal = x[..., layout.goal]
        gp_a, gr_a = anchor_pos[:, 1:, None].expand(b, k, n, 3), anchor_rot[:, 1:, None].expand(b, k, n, 3, 3)
        gp, gr = compose(gp_a, gr_a, goal[..., :3], sixd_to_matrix(goal[..., 3:]))
        if chain:  # segment s > 0 starts where segment s-1 ended: its last frame is purely goal-centric
            hp, hr = heading_frame(gp[:, :-1, -1], gr[:, :-1, -1])  # (B, K-1, 3), (B, K-1, 3, 3)
            anchor_pos = torch.cat([anchor_pos[:, :1], hp, anchor_pos[:, -1:]], 1)
            anchor_rot = torch.cat([anchor_rot[:, :1], hr, anchor_rot[:, -1:]], 1)
    sp, sr = anchor_pos[:, :-1, None].expand(b, k, n, 3), anchor_rot[:, :-1, None].expand(b, k, n, 3, 3)
    ep, er = compose(sp, sr, ego[..., :3], sixd_to_matrix(ego[..., 3:]))
    if bidirectional:
        lam = blend_weights(n, x.device)[:, None]  # (N, 1)
        pos = lam * ep + (1 - lam) * gp
        rot = sixd_to_matrix(lam * matrix_to_6d(er) + (1 - lam) * matrix_to_6d(gr))
    else:
        pos, rot = ep, er
    joints = sixd_to_matrix(x[..., layout.joints].reshape(b, k, n, layout.n_joints, 6))
    return pos.reshape(b, k * n, 3), rot.reshape(b, k * n, 3, 3), joints.reshape(b, k * n, layout.n_joints, 3, 3)


def decode_window(
    layout: Layout, x: torch.Tensor, cond: torch.Tensor, bidirectional: bool = True, chain: bool = False
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Root trajectory (in the start heading frame F0) and joints of single windows.

    Args:
        layout: feature layout.
        x: (B, 2N, D) un-normalised features.
        cond: (B, 18) the window's waypoints in F0.
        bidirectional, chain: see `decode_segments`.

    Returns:
        root_pos (B, 2N, 3), root_rot (B, 2N, 3, 3), joint_rot (B, 2N, M, 3, 3), all in F0.
    """
    b = x.shape[0]
    c = cond.reshape(b, 2, 9)
    eye = torch.eye(3, device=x.device, dtype=x.dtype).expand(b, 1, 3, 3)
    anchor_pos = torch.cat([torch.zeros(b, 1, 3, device=x.device, dtype=x.dtype), c[..., :3]], 1)  # (B, 3, 3)
    anchor_rot = torch.cat([eye, sixd_to_matrix(c[..., 3:])], 1)  # (B, 3, 3, 3)
    return decode_segments(layout, x.reshape(b, 2, layout.n_seg, -1), anchor_pos, anchor_rot, bidirectional, chain)
