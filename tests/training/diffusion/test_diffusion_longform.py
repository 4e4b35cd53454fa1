"""Long-form generation: overlap consistency at every step, seam metric, waypoint checking, qpos output."""

from __future__ import annotations

import copy
import math
import warnings

import numpy as np
import pytest
import torch

from training.diffusion import longform
from training.diffusion.evaluate import seam_continuity
from training.diffusion.longform import (
    Generated,
    MotionGenerator,
    Normalizer,
    WaypointError,
    WaypointLimits,
    WaypointWarning,
    check_waypoints,
    seam_repair,
    segments_to_windows,
    windows_to_segments,
)
from training.diffusion.model import DiffusionConfig, MotionDenoiser

CFG = DiffusionConfig(n_joints=19, d_model=32, n_layer=1, n_head=2)


def _generator(seed: int = 0) -> MotionGenerator:
    torch.manual_seed(seed)
    model = MotionDenoiser(CFG)
    with torch.no_grad():  # make the condition matter so windows really differ
        for blk in model.blocks:
            blk.film1.proj.weight.normal_(0, 0.2)
    d = CFG.layout.dim
    return MotionGenerator(model, Normalizer(torch.zeros(d), torch.ones(d), torch.zeros(18), torch.ones(18)))


def _straight(k: int, step: float = 0.5) -> np.ndarray:
    return np.column_stack([step * np.arange(1, k + 1), np.zeros(k), np.zeros(k)])


def test_windows_segments_hand_computed():
    """Segments gather into overlapping windows; merging back blends the two windows of each inner segment."""
    seg = torch.arange(4 * 2 * 1, dtype=torch.float32).reshape(1, 4, 2, 1)  # K = 4 segments of N = 2 frames
    win = segments_to_windows(seg)
    assert win.shape == (1, 3, 4, 1)
    np.testing.assert_array_equal(win[0, 1, :, 0].numpy(), [2, 3, 4, 5])
    w = torch.zeros(1, 3, 4, 1)
    w[0, 0, :, 0] = torch.tensor([1.0, 1, 3, 3])
    w[0, 1, :, 0] = torch.tensor([5.0, 5, 7, 7])
    w[0, 2, :, 0] = torch.tensor([9.0, 9, 11, 11])
    back = windows_to_segments(w, "mean")[0, :, :, 0].numpy()
    np.testing.assert_array_equal(back, [[1, 1], [4, 4], [8, 8], [11, 11]])
    # ramp: later window weighs (i + 1/2) / N = 1/4, 3/4 on the frames of an inner segment
    back = windows_to_segments(w, "ramp")[0, :, :, 0].numpy()
    np.testing.assert_allclose(back, [[1, 1], [0.75 * 3 + 0.25 * 5, 0.25 * 3 + 0.75 * 5],
                                      [0.75 * 7 + 0.25 * 9, 0.25 * 7 + 0.75 * 9], [11, 11]])
    for mode in ("mean", "ramp"):
        torch.testing.assert_close(windows_to_segments(segments_to_windows(seg), mode), seg)


def test_longform_overlaps_agree_at_every_step():
    """At every denoising step the batch of K-1 windows shares identical frames on each overlap, inputs and outputs."""
    gen = _generator()
    seen_in, seen_out = [], []
    inner = gen.model.forward

    def spy(z: torch.Tensor, t: torch.Tensor, c: torch.Tensor, drop: torch.Tensor | None = None) -> torch.Tensor:
        out = inner(z, t, c, drop)
        seen_in.append(z.reshape(1, 5, 30, -1).clone())
        seen_out.append(out.reshape(1, 5, 30, -1).clone())
        return out

    gen.model.forward = spy
    # guidance 1: one network pass per step on the K-1 windows (guidance 2 doubles the batch with null waypoints)
    out = gen.generate(np.zeros(3), _straight(6), steps=6, guidance=1.0, generator=torch.Generator().manual_seed(1))
    assert len(seen_in) == 6 and out.root_pos.shape == (1, 90, 3) and out.joint_quat.shape == (1, 90, 19, 4)
    for z, x in zip(seen_in, seen_out, strict=True):
        torch.testing.assert_close(z[:, 1:, :15], z[:, :-1, 15:], rtol=0, atol=0)  # consistent state fed in
        assert (x[:, 1:, :15] - x[:, :-1, 15:]).abs().max() > 1e-3  # raw window predictions do disagree...
    # ...and the final state is the blend of the last raw predictions on overlaps, its seams repaired
    last = windows_to_segments(seen_out[-1])
    torch.testing.assert_close(out.segments, gen.repair_seams(gen.norm.denormalize(last), 4))


def test_longform_batch_matches_single_and_is_frame_invariant():
    """A batch equals its trajectories generated alone, and a rigidly moved path gives the rigidly moved motion."""
    gen = _generator(2)
    c, s_ = math.cos(0.7), math.sin(0.7)
    wp0 = np.column_stack([0.4 * np.arange(1, 5), 0.1 * np.arange(1, 5) ** 1.5, 0.1 * np.arange(1, 5)])
    moved = np.column_stack([1.0 + c * wp0[:, 0] - s_ * wp0[:, 1], -2.0 + s_ * wp0[:, 0] + c * wp0[:, 1],
                             wp0[:, 2] + 0.7])  # wp0 rotated by 0.7 rad about z, then moved by (1, -2)
    starts = np.array([[0.0, 0, 0], [1.0, -2.0, 0.7]])
    noise = torch.randn((2, 4, 15, CFG.layout.dim), generator=torch.Generator().manual_seed(3))
    both = gen.generate(starts, np.stack([wp0, moved]), steps=3, noise=noise)
    for i, w in enumerate((wp0, moved)):
        one = gen.generate(starts[i], w, steps=3, noise=noise[i : i + 1])
        torch.testing.assert_close(one.root_pos[0], both.root_pos[i], atol=1e-5, rtol=0)
    both = gen.generate(starts, np.stack([wp0, moved]), steps=3, noise=noise[[0, 0]])  # same noise for both
    p0, p1 = both.root_pos[0].double(), both.root_pos[1].double()
    rot = torch.tensor([[c, -s_, 0], [s_, c, 0], [0, 0, 1]], dtype=torch.float64)
    torch.testing.assert_close(p1, p0 @ rot.T + torch.tensor([1.0, -2.0, 0], dtype=torch.float64), atol=1e-4, rtol=0)
    # float32 round-off of the conditions (computed in two different world frames) is the only difference
    torch.testing.assert_close(both.joint_quat[0], both.joint_quat[1], atol=1e-4, rtol=0)


def test_output_converts_to_humanoid_qpos():
    """A generated trajectory becomes a MotionClip whose qpos has the humanoid's 77 coordinates, unit quaternions."""
    gen = _generator()
    out = gen.generate(np.zeros(3), _straight(3), steps=2)
    assert isinstance(out, Generated)
    qpos = out.clip(0).to_qpos()
    assert qpos.shape == (45, 77)
    np.testing.assert_allclose(np.linalg.norm(qpos[:, 3:7], axis=1), 1.0, atol=1e-6)


def test_seam_metric_detects_a_jump():
    """The seam metric stays at the within-window level for smooth motion and flags an injected joint jump at a seam."""
    f = 60
    ang = np.linspace(0, 1.0, f)  # smooth rotation about x
    q = np.stack([np.cos(ang / 2), np.sin(ang / 2), 0 * ang, 0 * ang], -1)
    jq = torch.as_tensor(np.broadcast_to(q[None, :, None], (1, f, 19, 4)).copy())
    smooth = seam_continuity(Generated(torch.zeros(1, f, 3), torch.zeros(1, f, 4), jq, torch.zeros(1), torch.zeros(1)))
    assert smooth["seam_max_deg"] <= smooth["inside_p99_deg"] + 1e-3
    jq2 = jq.clone()
    jq2[:, 30:] = torch.as_tensor(np.array([np.cos(0.2), 0, np.sin(0.2), 0]))  # 23 deg jump between frames 30 and 31
    jumpy = seam_continuity(Generated(torch.zeros(1, f, 3), torch.zeros(1, f, 4), jq2, torch.zeros(1), torch.zeros(1)))
    assert jumpy["seam_max_deg"] > 20 and jumpy["seam_max_deg"] > 5 * jumpy["inside_p99_deg"]


LIM = WaypointLimits(dx_min=-0.3, dx_max=0.8, dy_max=0.3, dstep_max=0.3, dyaw_max=math.radians(45))


def test_admissible_waypoints_pass_unchanged():
    """A feasible curved walk passes without warnings and unchanged."""
    yaw = np.linspace(0.1, 1.0, 6)
    xy = np.cumsum(0.5 * np.column_stack([np.cos(yaw), np.sin(yaw)]), 0)
    wps = np.column_stack([xy, yaw])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = check_waypoints(np.zeros(3), wps, LIM)
    np.testing.assert_allclose(out, wps, atol=1e-12)


def test_too_far_waypoint_is_clamped_with_warning_or_rejected():
    """A 2 m step in 0.5 s is clamped to the longest step (warning naming the waypoint) or rejected."""
    wps = np.array([[0.5, 0, 0], [2.5, 0, 0], [1.8, 0, 0]])
    with pytest.warns(WaypointWarning, match="waypoint 1: forward step 2.00 m"):
        out = check_waypoints(np.zeros(3), wps, LIM)
    assert out[1, 0] == pytest.approx(0.5 + 0.8)
    np.testing.assert_allclose(out[2], wps[2])  # later waypoints keep their requested position
    with pytest.raises(WaypointError, match="waypoint 1"):
        check_waypoints(np.zeros(3), wps, LIM, on_bad="raise")


def test_too_close_waypoint_abrupt_stop_is_reported():
    """Stopping dead from a 0.7 m step (closer than the corpus can stop) is reported and clamped to the fastest stop."""
    wps = np.array([[0.7, 0, 0], [1.4, 0, 0], [1.4, 0, 0]])
    with pytest.warns(WaypointWarning, match="waypoint 2: stops too abruptly"):
        out = check_waypoints(np.zeros(3), wps, LIM)
    assert out[2, 0] - out[1, 0] == pytest.approx(0.7 - 0.3)


def test_fast_turn_sideways_and_malformed_waypoints():
    """Turns beyond the limit are clamped; sideways steps too; NaN, wrong shapes and a single waypoint are rejected."""
    with pytest.warns(WaypointWarning, match="turn 90 deg"):
        out = check_waypoints(np.zeros(3), np.array([[0.5, 0, math.pi / 2], [1.0, 0, math.pi / 2]]), LIM)
    assert out[0, 2] == pytest.approx(math.radians(45))
    with pytest.warns(WaypointWarning, match="sideways"):
        out = check_waypoints(np.zeros(3), np.array([[0.2, 0.6, 0], [0.4, 0.9, 0]]), LIM)
    assert out[0, 1] == pytest.approx(0.3)
    for bad in (np.array([[np.nan, 0, 0], [1, 0, 0]]), np.zeros((3, 2)), np.zeros((1, 3))):
        with pytest.raises(WaypointError):
            check_waypoints(np.zeros(3), bad, LIM)
    gen = _generator()
    with pytest.raises(WaypointError, match="waypoint 0"):
        gen.generate(np.zeros(3), np.array([[5.0, 0, 0], [5.5, 0, 0]]), steps=1, on_bad="raise")


def test_seam_repair_removes_a_jump_and_keeps_smooth_motion():
    """A step at every seam becomes the neighbourhood's motion; cubic motion and frames far from seams are unchanged."""
    k, n = 4, 15
    t = torch.arange(k * n, dtype=torch.float64)
    smooth = (0.02 * t + 1e-3 * t**2 - 2e-5 * t**3)[None, :, None].repeat(1, 1, 3)  # (1, KN, 3), cubic
    for span in (1, 2):
        torch.testing.assert_close(seam_repair(smooth.reshape(1, k, n, 3), slice(0, 3), 4, span).reshape(1, -1, 3),
                                   smooth, atol=1e-9, rtol=0)
    jumpy = smooth + 0.5 * (t // n)[None, :, None]  # 0.5 up at every seam (after frames 14, 29, 44)
    fixed = seam_repair(jumpy.reshape(1, k, n, 3), slice(0, 2), 4, 1).reshape(1, -1, 3)
    step = (fixed[0, 1:] - fixed[0, :-1]).abs()
    seam = torch.zeros(k * n - 1, dtype=torch.bool)
    seam[n - 1 :: n] = True
    assert step[seam, :2].max() <= 1.5 * step[~seam, :2].max()  # no jump left at the seams...
    assert (step[seam, 2] > 0.45).all()  # ...of the repaired features only
    far = (torch.arange(k * n) % n >= 6) & (torch.arange(k * n) % n <= 8)  # more than span + width from seams
    torch.testing.assert_close(fixed[0, far], jumpy[0, far], atol=0, rtol=0)
    # the level of the motion is kept: the mean of the repaired signal over each segment barely moves
    assert (fixed - jumpy)[0, :, :2].sum(0).abs().max() < 1e-9


def test_generate_bounds_a_models_mid_window_jump_at_seams():
    """A model whose x0 jumps in the middle of every window (where the seams are) yields no seam jump after repair."""
    gen = _generator(4)
    lay = CFG.layout
    j = lay.joints
    id6 = torch.tensor([1.0, 0, 0, 0, 1, 0])

    def jumpy(z: torch.Tensor, t: torch.Tensor, c: torch.Tensor, drop: torch.Tensor | None = None) -> torch.Tensor:
        out = torch.zeros_like(z)  # standing still at the identity pose...
        out[..., 3:9] = out[..., 12:18] = id6
        out[..., j] = id6.repeat(lay.n_joints)
        out[:, 15:, j.start + 1 :: 6] += 0.3  # ...except that every joint turns 17 deg between the window's halves
        return out

    gen.model.forward = jumpy
    noise = torch.randn((1, 6, 15, CFG.layout.dim), generator=torch.Generator().manual_seed(5))
    stats, outs = {}, {}
    for w, when in ((0, "all"), (4, "all"), (4, "final")):
        outs[w, when] = gen.generate(np.zeros(3), _straight(6), steps=4, guidance=1.0, noise=noise, seam_width=w,
                                     seam_steps=when, foot_lock=False)
        stats[w, when] = seam_continuity(outs[w, when])
    # ramp merging turns it into a slow drift inside segments and a jump of (1 - 1/15) of it at every seam...
    assert stats[0, "all"]["seam_p99_deg"] > 10 * stats[0, "all"]["inside_p99_deg"] > 5
    for when in ("all", "final"):  # ...which the repair removes
        assert stats[4, when]["seam_max_deg"] <= stats[4, when]["inside_max_deg"]
        assert stats[4, when]["seam_max_deg"] < 0.1 * stats[0, "all"]["seam_max_deg"]
    # repairing only the output leaves the root features exactly as the model made them
    torch.testing.assert_close(outs[4, "final"].segments[..., : j.start], outs[0, "all"].segments[..., : j.start],
                               atol=0, rtol=0)


def _seam_repair_loops(seg: torch.Tensor, feats: slice | torch.Tensor, width: int = 5, span: int = 1) -> torch.Tensor:
    """`seam_repair` as it was written before session 5: loops over the repaired changes and the fade."""
    b, k, n, d = seg.shape
    if k < 2 or width <= 0:
        return seg
    if not (1 <= span and span + 1 + width <= n // 2 + 1 and width >= 1):
        raise ValueError(f"seam span {span} + width {width} too wide for segments of {n} frames")
    x = seg.reshape(b, k * n, d)
    f = x[..., feats]
    v = f[:, 1:] - f[:, :-1]  # (B, KN-1, F): v[i] is the change from frame i to i+1
    c = torch.arange(1, k, device=seg.device) * n - 1  # the change across each seam
    nodes = [-(span + 1), -span, span, span + 1]
    dv = []  # new minus old change on each repaired transition, from c - span + 1 to c + span - 1
    for r in range(-span + 1, span):
        w = longform._lagrange(nodes, r)
        expect = sum(wi * v[:, c + o] for wi, o in zip(w, nodes, strict=True))
        dv.append(expect - v[:, c + r])
    total = sum(dv)
    corr = torch.zeros_like(f)
    left = c - span + 1  # first frame of the repaired zone; its last is c + span
    acc = -0.5 * total
    corr[:, left] += acc
    for r, d_ in enumerate(dv):
        acc = acc + d_
        corr[:, left + r + 1] += acc
    u = torch.arange(1, width + 1, dtype=seg.dtype, device=seg.device) / (width + 1)
    fade = 1 - u * u * (3 - 2 * u)  # smoothstep from 1 (next to the zone) down to 0
    for i in range(width):
        corr[:, left - 1 - i] += -0.5 * total * fade[i]
        corr[:, c + span + 1 + i] += 0.5 * total * fade[i]
    out = x.clone()
    out[..., feats] = f + corr
    return out.reshape(b, k, n, d)



@pytest.mark.parametrize(("span", "width"), [(1, 4), (2, 4), (3, 3), (1, 1)])
def test_seam_repair_matrix_form_equals_the_loops(span: int, width: int):
    """The one-matmul `seam_repair` gives the loop version's result (float32 rounding apart), for index and
    slice feature selections."""
    g = torch.Generator().manual_seed(span * 10 + width)
    seg = torch.randn((3, 6, 15, 20), generator=g).cumsum(2)
    feats = torch.tensor([0, 3, 4, 7, 8, 19])
    for sel in (feats, slice(2, 11)):
        torch.testing.assert_close(seam_repair(seg, sel, width, span), _seam_repair_loops(seg, sel, width, span),
                                   atol=2e-5, rtol=1e-5)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_sampler_graph_matches_eager_and_is_not_stale():
    """On CUDA the captured sampler gives the eager sampler's motion (first call captures, later calls
    replay), for new noise and new waypoints too; and both match the CPU result to float32 round-off."""
    # the cache captures a shape on its second call: trials 0 (eager), 1 (capture) and 2 (replay)
    wps = np.column_stack([0.45 * np.arange(1, 6), 0.05 * np.arange(1, 6) ** 2, 0.08 * np.arange(1, 6)])
    noise = torch.randn((1, 5, 15, CFG.layout.dim), generator=torch.Generator().manual_seed(5))
    base = _generator(4)
    cpu = base.generate(np.zeros(3), wps, steps=4, noise=noise, foot_lock=False)
    graphed, eager = (MotionGenerator(copy.deepcopy(base.model), base.norm, device="cuda", cuda_graph=on)
                      for on in (True, False))
    for trial in range(3):
        nz = noise if trial < 2 else noise.flip(-1)
        w = wps if trial < 2 else wps * 0.9
        a = graphed.generate(np.zeros(3), w, steps=4, noise=nz, foot_lock=False)
        b = eager.generate(np.zeros(3), w, steps=4, noise=nz, foot_lock=False)
        torch.testing.assert_close(a.joint_quat.cpu(), b.joint_quat.cpu(), atol=1e-5, rtol=0)
        torch.testing.assert_close(a.root_pos.cpu(), b.root_pos.cpu(), atol=1e-5, rtol=0)
        if trial < 2:
            torch.testing.assert_close(a.root_pos.cpu(), cpu.root_pos, atol=1e-4, rtol=0)
    assert graphed._sampler_graphs.enabled and graphed._sampler_graphs._graphs
