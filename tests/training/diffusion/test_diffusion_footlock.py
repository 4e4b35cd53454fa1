"""Foot-contact cleanup of generated motion: stance detection, leg IK, foot locking without pops."""

from __future__ import annotations

import collections
import dataclasses
import math
import os

import numpy as np
import pytest
import torch

from training.diffusion.evaluate import foot_skate, joint_limit_violations
from training.diffusion.footlock import (
    FootLock,
    FootLockConfig,
    Leg,
    correction_schedule,
    detect_stances,
    pivot_into_reach,
    rotvec_to_matrix,
    two_bone_ik,
)
from training.diffusion.longform import MotionGenerator, Normalizer
from training.diffusion.model import DiffusionConfig, MotionDenoiser
from training.diffusion.representation import matrix_to_quat, quat_to_matrix
from warp_boxloco.motion import MotionClip
from warp_boxloco.motion import quat as Q
from warp_boxloco.motion.skeleton import humanoid_skeleton

SKEL = humanoid_skeleton()
LEG = Leg.of(SKEL, "lankle")
F64 = torch.float64
FPS = 30.0


def _leg_frames(root_pos: np.ndarray, jq: np.ndarray, side: str = "l") -> tuple[np.ndarray, ...]:
    """World hip position, ankle position and ankle rotation of one leg, (T, 3), (T, 3), (T, 3, 3)."""
    xpos, xquat = MotionClip(fps=FPS, root_pos=root_pos, root_quat=Q.identity((len(root_pos),)), joint_quat=jq).fk()
    h, a = SKEL.index(side + "hip") + 1, SKEL.index(side + "ankle") + 1
    return xpos[:, h], xpos[:, a], Q.to_matrix(xquat[:, a])


def _sole(xpos_a: np.ndarray, rot_a: np.ndarray) -> np.ndarray:
    """Sole corners (T, 4, 3) of ankle frames."""
    pos, half = SKEL.boxes[SKEL.index("lankle") + 1]
    sx, sy = np.array([1, 1, -1, -1]), np.array([1, -1, 1, -1])
    c = np.stack([pos[0] + sx * half[0], pos[1] + sy * half[1], np.full(4, pos[2] - half[2])], 1)
    return xpos_a[:, None] + np.einsum("tij,cj->tci", rot_a, c)


def _ik_pose(root_pos: np.ndarray, ankle_l: np.ndarray, ankle_r: np.ndarray) -> np.ndarray:
    """Joint rotations (T, 19, 4) whose flat feet have their ankles at the given world positions."""
    t = len(root_pos)
    jq = Q.identity((t, SKEL.njoint))
    bent = Q.from_axis_angle(np.array([0.0, 1.0, 0.0]), 0.4)  # seeds the knees' bend plane
    for side, target in (("l", ankle_l), ("r", ankle_r)):
        leg = Leg.of(SKEL, side + "ankle")
        jq[:, leg.knee] = bent
        hip, _, _ = _leg_frames(root_pos, jq, side)
        eye = torch.eye(3, dtype=F64).expand(t, 3, 3)
        h, k, a = two_bone_ik(leg, eye, torch.as_tensor(hip), quat_to_matrix(torch.as_tensor(jq[:, leg.hip])),
                              quat_to_matrix(torch.as_tensor(jq[:, leg.knee])), torch.as_tensor(target), eye)
        for j, m in ((leg.hip, h), (leg.knee, k), (leg.ankle, a)):
            jq[:, j] = matrix_to_quat(m).numpy()
    return jq


def _walk(slide: float, frames: int = 90, speed: float = 0.6, sole_height: float = 0.003) -> MotionClip:
    """A synthetic walk: the root moves at `speed`, each foot stands 18 of every 30 frames (flat, its sole
    `sole_height` above the ground) while sliding forward at `slide` [m/s], and swings 12 frames on a 6 cm arc
    (position and velocity continuous); its contacts are the true stance labels."""
    t = np.arange(frames)
    root = np.column_stack([speed * t / FPS, np.zeros(frames), np.full(frames, 0.92)])
    ankle_z = sole_height + 0.075  # the sole is 7.5 cm below the ankle of a flat foot
    out, labels = [], np.zeros((frames, 2), bool)
    for f, (y, phase) in enumerate(((0.09, 0), (-0.09, 15))):
        x, z = np.zeros(frames), np.full(frames, ankle_z)
        for i in t:
            c, u = divmod(i + phase, 30)  # cycle and frame within it; stance is u < 18
            mid = (30 * c + 9 - phase) / FPS * speed  # under the hip at mid-stance
            if u < 18:
                x[i] = mid + slide * (u - 9) / FPS
                labels[i, f] = True
            else:  # cubic Hermite from lift-off to the next touch-down, leaving and landing at the slide speed
                a, b = mid + slide * 9 / FPS, mid + speed - slide * 9 / FPS
                s, m = (u - 17) / 13, slide * 13 / FPS
                x[i] = (2 * s**3 - 3 * s**2 + 1) * a + (s**3 - 2 * s**2 + s) * m + (3 * s**2 - 2 * s**3) * b \
                    + (s**3 - s**2) * m
                z[i] += 0.06 * math.sin(math.pi * s) ** 2
        out.append(np.column_stack([x, np.full(frames, y), z]))
    jq = _ik_pose(root, out[0], out[1])
    return MotionClip(fps=FPS, root_pos=root, root_quat=Q.identity((frames,)), joint_quat=jq, contacts=labels,
                      contact_names=["lankle", "rankle"])


def _clean(clip: MotionClip, cfg: FootLockConfig | None = None):  # noqa: ANN202
    res = FootLock(cfg=cfg)(torch.as_tensor(clip.root_pos)[None], torch.as_tensor(clip.root_quat)[None],
                            torch.as_tensor(clip.joint_quat)[None])
    out = dataclasses.replace(clip, joint_quat=res.joint_quat[0].numpy())
    return out, res


def _joint_change_deg(jq: np.ndarray) -> np.ndarray:
    """(T-1, J) frame-to-frame rotation angle of every joint."""
    return np.degrees(Q.angle(Q.mul(Q.conj(jq[:-1]), jq[1:])))


def _joint_jerk_deg(jq: np.ndarray) -> np.ndarray:
    """(T-2, J) change of every joint's frame-to-frame rotation vector between consecutive frames (a pop's sign)."""
    w = Q.to_rotvec(Q.mul(Q.conj(jq[:-1]), jq[1:]))
    return np.degrees(np.linalg.norm(w[1:] - w[:-1], axis=-1))


# ------------------------------------------------------------------------------------------- IK


def _random_legs(n: int, seed: int) -> tuple[torch.Tensor, ...]:
    g = torch.Generator().manual_seed(seed)
    pelvis = rotvec_to_matrix(0.2 * torch.randn(n, 3, generator=g, dtype=F64))
    hip_pos = torch.randn(n, 3, generator=g, dtype=F64) * 0.2 + torch.tensor([0, 0, 0.9], dtype=F64)
    hip = rotvec_to_matrix(0.3 * torch.randn(n, 3, generator=g, dtype=F64))
    flex = 0.2 + 1.0 * torch.rand(n, generator=g, dtype=F64)
    knee = rotvec_to_matrix(torch.stack([0.1 * torch.randn(n, generator=g, dtype=F64), flex,
                                         0.1 * torch.randn(n, generator=g, dtype=F64)], -1))
    return g, pelvis, hip_pos, hip, knee


def _ankle_world(pelvis, hip_pos, hip, knee, ankle):  # noqa: ANN001, ANN202
    ko, ao = torch.as_tensor(LEG.knee_offset), torch.as_tensor(LEG.ankle_offset)
    hw = pelvis @ hip
    kw = hw @ knee
    return hip_pos + (hw @ ko[:, None])[..., 0] + (kw @ ao[:, None])[..., 0], kw @ ankle, hw, kw


def test_ik_reaches_targets_within_reach_and_keeps_the_bend_plane():
    """Random reachable targets (a knee flexion up to about 90 deg away) are met to < 1 mm (position) and 1e-6
    (orientation) with every joint in range, and the knee's bend plane is the same in the thigh frame before
    and after."""
    n = 500
    g, pelvis, hip_pos, hip, knee = _random_legs(n, 0)
    direction = torch.randn(n, 3, generator=g, dtype=F64) * torch.tensor([0.5, 0.3, 0.2], dtype=F64)
    direction[:, 2] -= 1.0  # below the hip, in front of or behind it
    direction = direction / direction.norm(dim=-1, keepdim=True)
    dist = 0.56 + (LEG.length - 0.561) * torch.rand(n, generator=g, dtype=F64)
    target = hip_pos + dist[:, None] * direction
    a0, _, hw0, kw0 = _ankle_world(pelvis, hip_pos, hip, knee, torch.eye(3, dtype=F64))
    tilt = rotvec_to_matrix(0.3 * torch.randn(n, 3, generator=g, dtype=F64))
    target_rot = pelvis @ tilt  # feet oriented about like the pelvis
    h, k, a = two_bone_ik(LEG, pelvis, hip_pos, hip, knee, target, target_rot)
    got, rot, hw, kw = _ankle_world(pelvis, hip_pos, h, k, a)
    reached = (got - target).norm(dim=-1)
    assert reached.max() < 1e-3 and torch.isfinite(reached).all()
    assert reached.median() < 1e-9
    for m, lim in ((h, LEG.max_angle[0]), (k, LEG.max_angle[1]), (a, LEG.max_angle[2])):
        assert (Q.angle(matrix_to_quat(m).numpy()) <= lim + 1e-9).all()
    need = Q.angle(matrix_to_quat(kw.transpose(-1, -2) @ target_rot).numpy())  # ankle angle from the new shin
    in_range = torch.as_tensor(need < LEG.max_angle[2] - 1e-6)
    assert in_range.float().mean() > 0.3  # the rest would need the ankle beyond its 60 deg range
    err = (rot - target_rot).abs().amax((-1, -2))
    assert err[in_range].max() < 1e-6
    np.testing.assert_allclose(Q.angle(matrix_to_quat(a[~in_range]).numpy()), LEG.max_angle[2], atol=1e-6)

    def plane(hw_, kw_):  # noqa: ANN001, ANN202  bend-plane normal in the thigh frame
        thigh = (hw_ @ torch.as_tensor(LEG.knee_offset)[:, None])[..., 0]
        shin = (kw_ @ torch.as_tensor(LEG.ankle_offset)[:, None])[..., 0]
        nrm = torch.cross(thigh, shin, dim=-1)
        return (hw_.transpose(-1, -2) @ (nrm / nrm.norm(dim=-1, keepdim=True))[..., None])[..., 0]

    bent = (k[..., 0, 0] < math.cos(0.1))  # the new knee is not nearly straight
    assert ((plane(hw, kw) - plane(hw0, kw0)).norm(dim=-1)[bent]).max() < 1e-4


def test_ik_out_of_reach_straightens_the_leg_towards_the_target():
    """Targets beyond the leg's length give a straight leg pointing at them; one at the hip itself, no NaN."""
    n = 50
    g, pelvis, hip_pos, hip, knee = _random_legs(n, 1)
    direction = torch.randn(n, 3, generator=g, dtype=F64)
    direction[:, 2] = -2.0 - direction[:, 2].abs()
    direction = direction / direction.norm(dim=-1, keepdim=True)
    target = hip_pos + 1.5 * LEG.length * direction
    target[0] = hip_pos[0]  # degenerate: no direction at all
    h, k, a = two_bone_ik(LEG, pelvis, hip_pos, hip, knee, target, pelvis)
    got, rot, _, _ = _ankle_world(pelvis, hip_pos, h, k, a)
    assert torch.isfinite(got).all() and torch.isfinite(rot).all()
    d = got - hip_pos
    np.testing.assert_allclose(d[1:].norm(dim=-1).numpy(), LEG.length, atol=1e-6)  # straight
    cos = (d[1:] * direction[1:]).sum(-1) / d[1:].norm(dim=-1)
    assert cos.min() > 1 - 1e-9  # pointing at the target
    # soft reach: the last centimetre before full extension is approached smoothly, never exceeded
    dist = torch.linspace(LEG.length - 0.03, LEG.length + 0.05, n, dtype=F64)
    target = hip_pos + dist[:, None] * direction
    h, k, a = two_bone_ik(LEG, pelvis, hip_pos, hip, knee, target, pelvis, soft=0.01)
    got = _ankle_world(pelvis, hip_pos, h, k, a)[0]
    reach = (got - hip_pos).norm(dim=-1)
    assert (reach < LEG.length).all() and (torch.diff(reach) > 0).all()
    np.testing.assert_allclose(reach[dist < LEG.length - 0.01].numpy(), dist[dist < LEG.length - 0.01].numpy(),
                               atol=1e-9)


def test_pivot_rolls_the_foot_over_its_toe_edge_into_reach():
    """A flat foot behind the hip and out of reach raises its heel; its toe edge keeps its place."""
    corners = torch.as_tensor([[0.145, 0.045, -0.075], [0.145, -0.045, -0.075],
                               [-0.055, 0.045, -0.075], [-0.055, -0.045, -0.075]], dtype=F64)
    hip = torch.tensor([[0.0, 0.0, 0.85]], dtype=F64)
    ankle = torch.tensor([[-0.35, 0.0, 0.075]], dtype=F64)  # 0.85 m away, 4 cm beyond reach
    rot = torch.eye(3, dtype=F64)[None]
    a, r = pivot_into_reach(hip, ankle, rot, corners, LEG.length - 0.005)
    assert (a - hip).norm() == pytest.approx(LEG.length - 0.005, abs=1e-4)
    toe_before = ankle + (rot @ corners[:2, :, None])[..., 0]
    toe_after = a + (r @ corners[:2, :, None])[..., 0]
    torch.testing.assert_close(toe_after, toe_before, atol=1e-9, rtol=0)
    heel = a + (r @ corners[2:, :, None])[..., 0]
    assert (heel[..., 2] > 0.02).all()  # heel up
    a2, r2 = pivot_into_reach(hip, torch.tensor([[0.1, 0.0, 0.1]], dtype=F64), rot, corners, LEG.length)
    torch.testing.assert_close(a2, torch.tensor([[0.1, 0.0, 0.1]], dtype=F64))  # within reach: unchanged


# ------------------------------------------------------------------------------------ detection


def test_stance_detection_hysteresis_and_flickers():
    """Hysteresis holds a stance through small bumps; flickers too short to be stances never lock; short gaps close."""
    cfg = FootLockConfig(enter_height=0.015, exit_height=0.025, min_stance=4, min_gap=3)
    h = np.full((1, 40), 0.10)
    h[0, 5:15] = 0.005
    h[0, 9] = 0.02  # a bump below exit_height: still stance
    h[0, 20:22] = 0.005  # a 2-frame flicker: no stance
    h[0, 25:30] = 0.005
    h[0, 30:32] = 0.05  # a 2-frame gap: closed
    h[0, 32:36] = 0.005
    st = detect_stances(h, np.zeros_like(h), cfg)[0]
    assert st[5:15].all() and not st[15:25].any() and st[25:36].all() and not st[36:].any()
    fast = detect_stances(h, np.full_like(h, 2.0), cfg)[0]  # a low foot moving at 2 m/s is no stance
    assert not fast.any()


# --------------------------------------------------------------------------------------- locking


def test_sliding_walk_gets_locked_without_pops():
    """A walk whose stance feet slide at 0.2 m/s: after the cleanup its stance feet stand still (the project's
    skate metric on the true stance frames below 0.5 cm/s; on all frames, where the low frames of lift-offs
    and touch-downs count too, a quarter of the raw walk's), the stance soles stay at their height, the root
    and the upper body are untouched, and the legs show no pop at stance boundaries."""
    clip = _walk(slide=0.2)
    assert foot_skate([clip], use_labels=True) > 15.0  # the raw walk skates at the slide speed
    clean, res = _clean(clip)
    assert foot_skate([clean], use_labels=True) < 0.5
    assert foot_skate([clean]) < 0.25 * foot_skate([clip])
    st = res.contacts[0].numpy()
    assert st[:, 0].mean() == pytest.approx(0.6, abs=0.1)  # 18 of 30 frames
    # soles keep their height (3 mm) in stance, and so does the first frame of a lift-off that the hysteresis
    # still counts as stance; nothing is NaN; joints stay in range
    for side, col in (("l", 0), ("r", 1)):
        z = _sole(*_leg_frames(clean.root_pos, clean.joint_quat, side)[1:])[..., 2].min(1)
        z0 = _sole(*_leg_frames(clip.root_pos, clip.joint_quat, side)[1:])[..., 2].min(1)
        np.testing.assert_allclose(z[st[:, col]], z0[st[:, col]], atol=1e-6)
        assert np.mean(np.abs(z0[st[:, col]] - 0.003) < 1e-6) > 0.9
    assert np.isfinite(clean.joint_quat).all()
    assert joint_limit_violations([clean])["count"] == 0
    legs = [SKEL.index(n) for n in ("lhip", "lknee", "lankle", "rhip", "rknee", "rankle")]
    others = [j for j in range(SKEL.njoint) if j not in legs]
    np.testing.assert_array_equal(clean.joint_quat[:, others], clip.joint_quat[:, others])
    # no pops: across each leg's stance boundaries (the interval before, at and after each) its joints move at
    # most 2.5 deg per frame more than in the raw walk, and their frame-to-frame change changes little
    ch, ch0 = _joint_change_deg(clean.joint_quat)[:, legs], _joint_change_deg(clip.joint_quat)[:, legs]
    jerk, jerk0 = _joint_jerk_deg(clean.joint_quat)[:, legs], _joint_jerk_deg(clip.joint_quat)[:, legs]
    for col in range(2):
        edges = np.zeros(len(ch), bool)
        for b in np.flatnonzero(np.diff(st[:, col].astype(int))):
            edges[max(b - 1, 0) : b + 2] = True
        assert edges.sum() >= 12
        j = slice(3 * col, 3 * col + 3)
        assert (ch[edges, j] - ch0[edges, j]).max() < 2.5
    assert jerk.max() < min(10.0, 3 * jerk0.max())
    assert ch.max() < 1.6 * ch0.max()  # the swing covers more ground (the slide), a little faster


def test_planted_walk_is_left_alone():
    """A walk whose feet do not slide is almost unchanged (its feet are where the lock puts them)."""
    clip = _walk(slide=0.0)
    clean, _ = _clean(clip)
    assert foot_skate([clean], use_labels=True) < 0.05
    assert foot_skate([clean]) <= foot_skate([clip]) + 0.05
    assert np.degrees(Q.angle(Q.mul(Q.conj(clip.joint_quat), clean.joint_quat))).max() < 0.5


def test_feet_in_the_ground_are_lifted_out():
    """A walk whose soles stand 8 mm in the ground: after the cleanup no sole corner is below it on any frame,
    the stance soles stand on it, and the swings carry the stance's 8 mm lift (no more)."""
    clip = _walk(slide=0.2, sole_height=-0.008)
    clean, res = _clean(clip)
    for side, col in (("l", 0), ("r", 1)):
        z = _sole(*_leg_frames(clean.root_pos, clean.joint_quat, side)[1:])[..., 2].min(1)
        z0 = _sole(*_leg_frames(clip.root_pos, clip.joint_quat, side)[1:])[..., 2].min(1)
        assert z0.min() < -0.0079 and z.min() > -1e-6
        st = res.contacts[0, :, col].numpy()
        np.testing.assert_allclose(z[st], 0.0, atol=1e-6)
        assert (z >= z0 - 1e-6).all() and (z <= np.maximum(z0 + 0.008, 0.0) + 1e-6).all()


def test_flat_sliding_foot_is_levelled_and_pinned():
    """A whole clip of feet sliding flat 5 mm above the ground, slightly tilted: pinned (project metric below
    0.1 cm/s), levelled exactly flat, at their height."""
    frames = 30
    root = np.column_stack([0.2 * np.arange(frames) / FPS, np.zeros(frames), np.full(frames, 0.90)])
    ankles = [root + np.array([0.0, y, -0.90 + 0.005 + 0.075]) for y in (0.09, -0.09)]
    jq = _ik_pose(root, *ankles)
    jq[:, SKEL.index("lankle")] = Q.mul(jq[:, SKEL.index("lankle")],
                                        Q.from_axis_angle(np.array([0.0, 1.0, 0.0]), math.radians(1.0)))
    clip = MotionClip(fps=FPS, root_pos=root, root_quat=Q.identity((frames,)), joint_quat=jq)
    assert foot_skate([clip]) > 15.0
    clean, res = _clean(clip)
    assert res.contacts.all()
    assert foot_skate([clean]) < 0.1
    _, a, r = _leg_frames(clean.root_pos, clean.joint_quat, "l")
    np.testing.assert_allclose(r[:, 2, 2], 1.0, atol=1e-9)  # level
    z = _sole(a, r)[..., 2]
    np.testing.assert_allclose(z.min(1), z.max(1), atol=1e-6)
    # the 1 deg tilted foot had its lowest corner at 5 mm: it stays there, now with the whole sole
    _, a0, r0 = _leg_frames(clip.root_pos, clip.joint_quat, "l")
    np.testing.assert_allclose(z.min(1), _sole(a0, r0)[..., 2].min(1), atol=1e-6)


# ---------------------------------------------------------------------------------- generation


def test_generation_cleans_feet_by_default_and_never_moves_the_root():
    """`generate` cleans up by default (raw joints kept), `foot_lock=False` gives the raw output; the root, the
    features and the non-leg joints are identical either way, and the clip carries the stance labels."""
    cfg = DiffusionConfig(n_joints=19, d_model=32, n_layer=1, n_head=2)
    torch.manual_seed(0)
    d = cfg.layout.dim
    gen = MotionGenerator(MotionDenoiser(cfg), Normalizer(torch.zeros(d), torch.ones(d), torch.zeros(18),
                                                          torch.ones(18)))
    wps = np.column_stack([0.5 * np.arange(1, 5), np.zeros(4), np.zeros(4)])
    noise = torch.randn((1, 4, 15, d), generator=torch.Generator().manual_seed(1))
    raw = gen.generate(np.zeros(3), wps, steps=2, noise=noise, foot_lock=False)
    out = gen.generate(np.zeros(3), wps, steps=2, noise=noise)
    assert raw.joint_quat_raw is None and raw.contacts is None
    for f in ("root_pos", "root_quat", "segments"):
        torch.testing.assert_close(getattr(out, f), getattr(raw, f), rtol=0, atol=0)
    torch.testing.assert_close(out.joint_quat_raw, raw.joint_quat, rtol=0, atol=0)
    legs = [SKEL.index(n) for n in ("lhip", "lknee", "lankle", "rhip", "rknee", "rankle")]
    others = [j for j in range(SKEL.njoint) if j not in legs]
    torch.testing.assert_close(out.joint_quat[:, :, others], raw.joint_quat[:, :, others], rtol=0, atol=0)
    assert torch.isfinite(out.joint_quat).all()
    clip = out.clip(0)
    assert clip.contact_names == ["lankle", "rankle"] and clip.contacts.shape == (60, 2)
    assert out.raw.joint_quat is raw.joint_quat or torch.equal(out.raw.joint_quat, raw.joint_quat)


# ------------------------------------------------------------------ vectorised cleanup = the loop version

REFERENCE = os.path.join(os.path.dirname(__file__), "data", "footlock_reference.npz")


def _reference_batch() -> tuple[dict, torch.Tensor]:
    """The stored inputs (3 clips of 300 frames: the shipped model's raw output) with identity non-leg joints
    (the cleanup reads only the root and the legs), and the full joint tensor."""
    ref = dict(np.load(REFERENCE))
    b, t = ref["root_pos"].shape[:2]
    jq = torch.zeros(b, t, SKEL.njoint, 4)
    jq[..., 0] = 1.0
    jq[:, :, ref["leg_joints"]] = torch.as_tensor(ref["in_leg_quat"])
    return ref, jq


def test_cleanup_reproduces_the_loop_implementation():
    """On the shipped model's raw output for the bench's 10 s S-walk and two evaluation trajectories, the
    vectorised, sync-free cleanup gives the outputs of the per-leg, per-run implementation it replaced
    (stored in data/footlock_reference.npz from running that code, commit 5cee18c), all in one batch."""
    ref, jq = _reference_batch()
    res = FootLock()(torch.as_tensor(ref["root_pos"]), torch.as_tensor(ref["root_quat"]), jq)
    legs = ref["leg_joints"]
    torch.testing.assert_close(res.joint_quat[:, :, legs], torch.as_tensor(ref["out_leg_quat"]), atol=1e-6, rtol=0)
    others = [j for j in range(SKEL.njoint) if j not in legs]
    assert torch.equal(res.joint_quat[:, :, others], jq[:, :, others])
    assert torch.equal(res.contacts, torch.as_tensor(ref["out_contacts"]))
    torch.testing.assert_close(res.weight, torch.as_tensor(ref["out_weight"]), atol=1e-6, rtol=0)
    assert res.contacts.float().mean() > 0.5  # a real workload: most (frame, foot) pairs in stance


class _OpCount(torch.utils._python_dispatch.TorchDispatchMode):
    """Counts the ATen ops that would launch work (views excluded) and those that wait for the device."""

    VIEWS = frozenset({"view", "select", "slice", "unsqueeze", "squeeze", "expand", "as_strided", "transpose",
                       "permute", "t", "unbind", "alias", "_unsafe_view", "detach", "split", "diagonal", "lift_fresh"})
    SYNCS = frozenset({"_local_scalar_dense", "item", "is_nonzero", "nonzero", "masked_select", "unique"})

    def __init__(self) -> None:
        super().__init__()
        self.ops, self.syncs = 0, collections.Counter()

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):  # noqa: ANN001, ANN204
        name = func.__name__.split(".")[0]
        self.ops += name not in self.VIEWS
        if name in self.SYNCS:
            self.syncs[name] += 1
        return func(*args, **(kwargs or {}))


def test_cleanup_has_no_host_syncs_or_host_round_trips(monkeypatch):
    """No `.item()` / `bool(tensor)` / boolean-mask indexing / numpy round trip in a call (each would stall a
    GPU; the loop version had 92 syncs and 48 host copies per 10 s clip), and a bounded number of ops (the
    loop version: 3,332 for one clip, now about 1,790: both legs in one pass)."""
    ref, jq = _reference_batch()
    fl = FootLock()
    args = (torch.as_tensor(ref["root_pos"][:1]), torch.as_tensor(ref["root_quat"][:1]), jq[:1])
    fl(*args)  # constants built on the first call
    copies = collections.Counter()
    numpy, as_tensor = torch.Tensor.numpy, torch.as_tensor

    def counted_numpy(x: torch.Tensor, *a, **k):  # noqa: ANN002, ANN003, ANN202
        copies["numpy"] += 1
        return numpy(x, *a, **k)

    def counted_as_tensor(x: object, *a, **k):  # noqa: ANN002, ANN003, ANN202
        if not isinstance(x, torch.Tensor):
            copies["as_tensor"] += 1
        return as_tensor(x, *a, **k)

    monkeypatch.setattr(torch.Tensor, "numpy", counted_numpy)
    monkeypatch.setattr(torch, "as_tensor", counted_as_tensor)
    with _OpCount() as count:
        fl(*args)
    assert not count.syncs and not copies, (count.syncs, copies)
    assert count.ops < 2000


def test_leg_without_any_stance_is_left_exactly_as_generated():
    """Feet that never come near the ground (the root 1 m higher) get no stance and no change at all."""
    ref, jq = _reference_batch()
    rp = torch.as_tensor(ref["root_pos"]) + torch.tensor([0.0, 0.0, 1.0])
    res = FootLock()(rp, torch.as_tensor(ref["root_quat"]), jq)
    assert not res.contacts.any() and not res.weight.any()
    assert torch.equal(res.joint_quat, jq)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist(), strict=True))


def _stances_loop(height: np.ndarray, speed: np.ndarray, rise: np.ndarray, cfg: FootLockConfig) -> np.ndarray:
    """The frame-by-frame, run-by-run detection that `detect_stances` replaced (verbatim but for layout)."""
    r, t = height.shape
    enter = (height < cfg.enter_height) & (speed < cfg.enter_speed) & (np.abs(rise) < cfg.exit_rise)
    stay = (height < cfg.exit_height) & (speed < cfg.exit_speed) & (rise < cfg.exit_rise)
    on, state = np.zeros((r, t), bool), np.zeros(r, bool)
    for i in range(t):
        state = np.where(state, stay[:, i], enter[:, i])
        on[:, i] = state
    out = np.zeros_like(on)
    for k in range(r):
        merged: list[list[int]] = []
        for s, e in _runs(on[k]):
            if merged and s - merged[-1][1] < cfg.min_gap:
                merged[-1][1] = e
            else:
                merged.append([s, e])
        for s, e in merged:
            if e - s >= cfg.min_stance:
                out[k, s:e] = True
    return out


def _schedule_loop(stance: np.ndarray, blend: int, bridge: int) -> tuple[np.ndarray, ...]:
    """The run-by-run `correction_schedule` that the vectorised one replaced (verbatim but for layout)."""
    def hermite(tau: np.ndarray) -> tuple[np.ndarray, ...]:
        t2, t3 = tau * tau, tau * tau * tau
        return 2 * t3 - 3 * t2 + 1, t3 - 2 * t2 + tau, 3 * t2 - 2 * t3, t3 - t2

    r, t = stance.shape
    sa, sb = np.full((r, t), -1, np.int64), np.full((r, t), -1, np.int64)
    wa, va, wb, vb = (np.zeros((r, t)) for _ in range(4))
    for k in range(r):
        runs = _runs(stance[k])
        for i, (s, e) in enumerate(runs):
            sa[k, s:e], wa[k, s:e] = np.arange(s, e), 1.0
            nxt = runs[i + 1][0] if i + 1 < len(runs) else None
            prv = runs[i - 1][1] if i > 0 else None
            g = (nxt - e) if nxt is not None else None
            if g is not None and g <= bridge:
                span, tt = g + 1, np.arange(e, nxt)
                h00, h10, h01, h11 = hermite((tt - e + 1) / span)
                sa[k, tt], wa[k, tt], va[k, tt] = e - 1, h00, h10 * span
                sb[k, tt], wb[k, tt], vb[k, tt] = nxt, h01, h11 * span
            else:
                n = blend if g is None else min(blend, g // 2)
                j = np.arange(n)
                j = j[e + j < t]
                h00, h10, _, _ = hermite((j + 1) / (n + 1))
                sa[k, e + j], wa[k, e + j], va[k, e + j] = e - 1, h00, h10 * (n + 1)
            if prv is None or s - prv > bridge:
                n = blend if prv is None else min(blend, (s - prv) // 2)
                j = np.arange(1, n + 1)
                j = j[s - j >= 0]
                _, _, h01, h11 = hermite((n + 1 - j) / (n + 1))
                sb[k, s - j], wb[k, s - j], vb[k, s - j] = s, h01, h11 * (n + 1)
    return sa, wa, va, sb, wb, vb


@pytest.mark.parametrize("cfg", [FootLockConfig(), FootLockConfig(min_stance=1, min_gap=1),
                                 FootLockConfig(enter_height=0.03, exit_height=0.02, enter_speed=1.5, min_gap=5)])
def test_detection_and_schedule_match_the_loops_on_random_tracks(cfg: FootLockConfig):
    """Closed-form hysteresis, gap closing, stance dropping and blend schedule equal the loops on random foot
    tracks, including a config whose enter thresholds exceed its exit ones (frames that toggle the state)."""
    rng = np.random.default_rng(0)
    h = np.abs(rng.normal(0.0, 0.02, (16, 120))).cumsum(1) % 0.05  # wandering heights across the thresholds
    v, rise = rng.uniform(0.0, 1.3, h.shape), rng.normal(0.0, 0.08, h.shape)
    st = detect_stances(h, v, cfg, rise)
    np.testing.assert_array_equal(st, _stances_loop(h, v, rise, cfg))
    st_t = detect_stances(torch.as_tensor(h), torch.as_tensor(v), cfg, torch.as_tensor(rise))
    assert isinstance(st_t, torch.Tensor) and np.array_equal(st_t.numpy(), st)
    assert 0.05 < st.mean() < 0.95 and np.abs(np.diff(st.astype(int), axis=1)).sum() > 40  # many runs
    for blend, bridge in ((10, 45), (3, 4), (0, 0)):
        got = dataclasses.astuple(correction_schedule(st, blend, bridge))
        for g_, w_ in zip(got, _schedule_loop(st, blend, bridge), strict=True):
            np.testing.assert_array_equal(g_, w_)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_cleanup_graph_and_eager_match_the_reference():
    """On CUDA the captured graph and the eager path give the stored reference outputs (float64 inside; the
    GPU's index_add order may differ in the last bits), and replaying the graph on new inputs is not stale."""
    ref, jq = _reference_batch()
    args = [torch.as_tensor(ref["root_pos"]), torch.as_tensor(ref["root_quat"]), jq]
    cuda = [x.cuda() for x in args]
    legs = ref["leg_joints"]
    for fl in (FootLock(cuda_graph=True), FootLock(cuda_graph=False)):
        for _ in range(2):  # the graph path: capture, then replay
            res = fl(*cuda)
            torch.testing.assert_close(res.joint_quat[:, :, legs].cpu(), torch.as_tensor(ref["out_leg_quat"]),
                                       atol=1e-5, rtol=0)
            assert torch.equal(res.contacts.cpu(), torch.as_tensor(ref["out_contacts"]))
        if fl.cuda_graph:
            assert fl._graphs._graphs, "the graph was not captured"
            high = fl(cuda[0] + torch.tensor([0.0, 0.0, 1.0], device="cuda"), cuda[1], cuda[2])
            assert not high.contacts.any()
