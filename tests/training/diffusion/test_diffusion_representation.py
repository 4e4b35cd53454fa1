"""Representation of the waypoint diffusion model: rotations, window encoding, the bidirectional blend."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from training.diffusion.data import WindowSampler
from training.diffusion.representation import (
    Layout,
    blend_weights,
    condition_from_waypoints,
    decode_window,
    matrix_to_6d,
    matrix_to_quat,
    matrix_yaw,
    quat_to_matrix,
    sixd_to_matrix,
)
from warp_boxloco.motion import quat as Q


def _random_quats(n: int, seed: int = 0) -> np.ndarray:
    q = np.random.default_rng(seed).normal(size=(n, 4))
    q[:4] = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]  # the 180-degree cases of matrix_to_quat
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def test_quat_matrix_agree_with_motion_quat():
    """quat_to_matrix / matrix_to_quat match the independent numpy implementation in warp_boxloco.motion.quat."""
    q = _random_quats(500)
    m = quat_to_matrix(torch.as_tensor(q))
    np.testing.assert_allclose(m.numpy(), Q.to_matrix(q), atol=1e-12)
    back = matrix_to_quat(m).numpy()
    np.testing.assert_allclose(back, Q.canonical(q), atol=1e-9)


def test_6d_round_trip():
    """6D of a rotation matrix maps back to the same matrix, and noisy 6D becomes a proper rotation."""
    m = quat_to_matrix(torch.as_tensor(_random_quats(500, 1)))
    np.testing.assert_allclose(sixd_to_matrix(matrix_to_6d(m)).numpy(), m.numpy(), atol=1e-12)
    noisy = matrix_to_6d(m) + 0.1 * torch.randn(500, 6, dtype=torch.float64)
    r = sixd_to_matrix(noisy)
    eye = torch.eye(3, dtype=torch.float64).expand(500, 3, 3)
    np.testing.assert_allclose((r.transpose(-1, -2) @ r).numpy(), eye.numpy(), atol=1e-12)
    np.testing.assert_allclose(torch.linalg.det(r).numpy(), 1.0, atol=1e-12)
    # Gram-Schmidt keeps the first column's direction
    a1 = noisy[:, :3] / noisy[:, :3].norm(dim=-1, keepdim=True)
    np.testing.assert_allclose(r[..., 0].numpy(), a1.numpy(), atol=1e-12)


def test_window_shapes_and_round_trip(corpus):
    """Encoded windows have shape (B, 30, 9+9+6M) and decode (both modes) to the clip's motion in its start frame."""
    layout = Layout(19)
    data = WindowSampler(corpus, layout)
    starts = torch.tensor([0, 37, 400])
    x, cond = data.windows(starts)
    assert x.shape == (3, 30, 9 + 9 + 6 * 19) and cond.shape == (3, 18)
    clip = corpus[0]
    for b, s in enumerate(starts.tolist()):
        # independent reference: numpy quaternions, start heading frame from the yaw of frame s
        yaw0 = Q.yaw(clip.root_quat[s])
        qz0 = Q.from_axis_angle(np.array([0.0, 0.0, 1.0]), -yaw0)
        p0 = np.array([*clip.root_pos[s, :2], 0.0])
        fr = np.arange(s + 1, s + 31)
        ref_pos = Q.rotate(qz0, clip.root_pos[fr] - p0)
        ref_rot = Q.to_matrix(Q.mul(qz0, clip.root_quat[fr]))
        for bidirectional in (True, False):
            pos, rot, joints = decode_window(layout, x[b : b + 1], cond[b : b + 1], bidirectional)
            np.testing.assert_allclose(pos[0].numpy(), ref_pos, atol=2e-5)
            np.testing.assert_allclose(rot[0].numpy(), ref_rot, atol=2e-5)
        np.testing.assert_allclose(joints[0].numpy(), Q.to_matrix(clip.joint_quat[fr]), atol=2e-5)
        # the condition's waypoints are the root heading frames at frames s+15 and s+30
        for g, f in ((0, s + 15), (1, s + 30)):
            np.testing.assert_allclose(cond[b, 9 * g : 9 * g + 2].numpy(), ref_pos[f - s - 1, :2], atol=2e-5)
            yaw = float(matrix_yaw(sixd_to_matrix(cond[b, 9 * g + 3 : 9 * g + 9])))
            assert abs(np.angle(np.exp(1j * (yaw - (Q.yaw(clip.root_quat[f]) - yaw0))))) < 1e-5


def test_condition_from_waypoints_matches_encoding(corpus):
    """Conditions built from (x, y, yaw) waypoints equal those encoded from the motion at frames s, s+15, s+30."""
    data = WindowSampler(corpus, Layout(19))
    clip = corpus[1]
    s = 120
    _, cond = data.windows(torch.tensor([corpus[0].num_frames + s]))
    fr = [s, s + 15, s + 30]
    wps = np.column_stack([clip.root_pos[fr, :2], Q.yaw(clip.root_quat[fr])])
    c2 = condition_from_waypoints(torch.as_tensor(wps, dtype=torch.float32))
    np.testing.assert_allclose(c2[0].numpy(), cond[0].numpy(), atol=2e-5)


def test_lambda_blend_hand_computed():
    """The decoded root is lambda*ego + (1-lambda)*goal, lambda = 1 - k/15 in each segment (pure goal at waypoints)."""
    layout = Layout(2)
    lam = blend_weights(15)
    np.testing.assert_allclose(lam.numpy(), [1 - k / 15 for k in range(1, 16)], atol=1e-7)
    x = torch.zeros(1, 30, layout.dim)
    ident = torch.tensor([1.0, 0, 0, 0, 1, 0])
    x[..., 3:9] = x[..., 12:18] = ident  # identity orientations in both root parts
    x[..., layout.joints] = ident.repeat(2)
    x[..., 0:3] = torch.tensor([1.0, 2.0, 0.9])  # egocentric position in the start-anchor frame
    x[..., 9:12] = torch.tensor([-0.5, 0.0, 0.9])  # goal-centric position in the goal-anchor frame
    # waypoint 1 at (1, 0) facing +y (yaw 90 deg); waypoint 2 at (1, 1) facing +y
    c = torch.tensor([[1.0, 0, 0, 0, 1, 0, -1, 0, 0, 1.0, 1, 0, 0, 1, 0, -1, 0, 0]])
    pos, _, _ = decode_window(layout, x, c, True)
    ego1, goal1 = np.array([1.0, 2.0, 0.9]), np.array([1.0, 0, 0]) + np.array([0.0, -0.5, 0.9])
    ego2, goal2 = np.array([1.0, 0, 0]) + np.array([-2.0, 1.0, 0.9]), np.array([1.0, 1, 0]) + np.array([0.0, -0.5, 0.9])
    for i in range(30):
        k, (e, g) = i % 15 + 1, ((ego1, goal1) if i < 15 else (ego2, goal2))
        want = (1 - k / 15) * e + (k / 15) * g
        np.testing.assert_allclose(pos[0, i].numpy(), want, atol=1e-6, err_msg=f"frame {i + 1}")
    ego_only, _, _ = decode_window(layout, x, c, False)
    np.testing.assert_allclose(ego_only[0, 14].numpy(), ego1, atol=1e-6)


def test_consecutive_windows_share_overlap_features_and_decode_long_form(corpus):
    """Windows 15 frames apart have identical features on their overlap; their segments decode to the whole motion."""
    from training.diffusion.representation import decode_segments, waypoint_pose

    layout = Layout(19)
    clip, f0, k = corpus[0], 100, 6
    x, _ = WindowSampler(corpus, layout).windows(torch.tensor([f0 + 15 * j for j in range(k - 1)]))  # (K-1, 30, D)
    torch.testing.assert_close(x[1:, :15], x[:-1, 15:], rtol=0, atol=0)
    seg = torch.cat([x[:, :15], x[-1:, 15:]], 0)[None]  # (1, K, 15, D)
    fr = f0 + 15 * np.arange(k + 1)
    wps = torch.as_tensor(np.column_stack([clip.root_pos[fr, :2], Q.yaw(clip.root_quat[fr])]), dtype=torch.float32)
    ap, ar = waypoint_pose(wps[None])
    for bidirectional, chain in ((True, False), (True, True), (False, False)):
        pos, rot, _ = decode_segments(layout, seg, ap, ar, bidirectional, chain)
        np.testing.assert_allclose(pos[0].numpy(), clip.root_pos[f0 + 1 : f0 + 1 + 15 * k], atol=2e-5)
        np.testing.assert_allclose(rot[0].numpy(), Q.to_matrix(clip.root_quat[f0 + 1 : f0 + 1 + 15 * k]), atol=2e-5)


def test_chained_decoding_starts_each_segment_where_the_previous_one_ended():
    """A goal-centric miss e at a waypoint frame: nominal anchors jump back by e, chained anchors continue from it."""
    from training.diffusion.representation import decode_segments, waypoint_pose

    layout = Layout(1)
    n, e = 15, torch.tensor([0.03, -0.02, 0.0])
    x = torch.zeros(1, 2, n, layout.dim)
    x[..., 3], x[..., 7], x[..., 12], x[..., 16] = 1.0, 1.0, 1.0, 1.0  # identity 6D of ego, goal (and joints)
    x[..., layout.joints.start], x[..., layout.joints.start + 4] = 1.0, 1.0
    x[0, 0, -1, 9:12] = e  # segment 0 ends 3 cm forward, 2 cm right of waypoint 1 (goal-centric)
    ap, ar = waypoint_pose(torch.tensor([[[0.0, 0.0, 0.0], [0.5, 0.0, 0.0], [1.0, 0.0, 0.0]]]))
    # every other frame sits exactly on its anchors (ego = goal = 0), so the seam step is
    # frame N+1 (14/15 ego + 1/15 goal of segment 1) minus frame N (waypoint 1 + e)
    nominal, _, _ = decode_segments(layout, x, ap, ar, True, chain=False)
    chained, _, _ = decode_segments(layout, x, ap, ar, True, chain=True)
    w1, w2 = torch.tensor([0.5, 0.0, 0.0]), torch.tensor([1.0, 0.0, 0.0])
    torch.testing.assert_close(nominal[0, n - 1], w1 + e)
    torch.testing.assert_close(chained[0, n - 1], w1 + e)  # the waypoint error itself is unchanged
    lam = 1 - 1 / n
    torch.testing.assert_close(nominal[0, n], lam * w1 + (1 - lam) * w2)  # jumped back by ~e
    torch.testing.assert_close(chained[0, n], lam * (w1 + e) + (1 - lam) * w2)  # continues from w1 + e
    torch.testing.assert_close(chained[0, -1], w2)  # and still ends on waypoint 2


def test_per_frame_normalizer_is_the_same_for_windows_and_segments(corpus):
    """Per-segment-frame statistics (N, D) normalise a window exactly as its two segments; the round trip is exact."""
    data = WindowSampler(corpus, Layout(19))
    norm = data.normalizer(max_windows=2000)
    assert norm.x_mean.shape == (15, data.layout.dim)
    x, _ = data.windows(torch.arange(0, 600, 7))
    xn = norm.normalize(x)  # (B, 30, D)
    torch.testing.assert_close(norm.normalize(x.reshape(-1, 2, 15, x.shape[-1])), xn.reshape(-1, 2, 15, x.shape[-1]))
    torch.testing.assert_close(norm.denormalize(xn), x, atol=1e-5, rtol=1e-5)
    # the goal-centric x at each segment's last (waypoint) frame is ~0 in the data: its std hits the 1 cm floor
    assert float(norm.x_std[14, 9]) == pytest.approx(1e-2) and float(norm.x_std[0, 9]) > 0.2
    flat = data.normalizer(max_windows=2000, per_frame=False)
    assert flat.x_mean.shape == (data.layout.dim,)
    torch.testing.assert_close(flat.denormalize(flat.normalize(x)), x, atol=1e-5, rtol=1e-5)
