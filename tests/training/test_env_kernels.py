"""Walk-task Warp kernels (reference interpolation, observation, reward, reset) against numpy/scipy."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp
from scipy.spatial.transform import Rotation, Slerp

from kernels.observation import observation_lookahead, observation_walk, reference_frames
from kernels.reset import reset_worlds
from kernels.reward import reward_walk
from training.envs.reference import ReferenceLibrary, Topology
from warp_boxloco.mjcf import load_spec

NW = 6


@pytest.fixture(scope="module")
def topo() -> Topology:
    return Topology.from_spec(load_spec())


def _rot(q_wxyz: np.ndarray) -> Rotation:
    return Rotation.from_quat(np.asarray(q_wxyz)[..., [1, 2, 3, 0]])


def _wxyz(r: Rotation) -> np.ndarray:
    q = r.as_quat()[..., [3, 0, 1, 2]]
    return np.where(q[..., :1] < 0, -q, q)


def _random_qpos(rng: np.random.Generator, topo: Topology, n: int, spread: float) -> np.ndarray:
    q = np.zeros((n, topo.nq))
    q[:, 0:2] = rng.normal(0, 1.0, (n, 2))
    q[:, 2] = rng.uniform(0.5, 1.0, n)
    for adr in topo.quat_qadr:
        q[:, adr : adr + 4] = _wxyz(Rotation.from_rotvec(rng.normal(0, spread, (n, 3))))
    for adr in topo.hinge_qadr:
        q[:, adr] = rng.normal(0, spread, n)
    return q


def _states(topo: Topology, seed: int = 0):
    rng = np.random.default_rng(seed)
    qpos = _random_qpos(rng, topo, NW, 1.0)
    ref = qpos.copy()
    # reference = state perturbed by moderate rotations and shifts (errors of every size class)
    ref[:, 0:3] += rng.normal(0, 0.3, (NW, 3))
    for adr in topo.quat_qadr:
        ref[:, adr : adr + 4] = _wxyz(_rot(qpos[:, adr : adr + 4]) * Rotation.from_rotvec(rng.normal(0, 0.3, (NW, 3))))
    for adr in topo.hinge_qadr:
        ref[:, adr] += rng.normal(0, 0.3, NW)
    qvel = rng.normal(0, 1.0, (NW, topo.nv))
    ref_qvel = rng.normal(0, 1.0, (NW, topo.nv))
    return qpos, qvel, ref, ref_qvel


def _arr(a: np.ndarray, dtype: type = wp.float32) -> wp.array:
    return wp.array(np.ascontiguousarray(a), dtype=dtype, device="cpu")


def _heading(r: Rotation) -> Rotation:
    f = r.apply([1.0, 0.0, 0.0])
    return Rotation.from_euler("z", np.arctan2(f[:, 1], f[:, 0])[:, None])


def _numpy_obs(topo: Topology, qpos, qvel, ref, ref_qvel) -> np.ndarray:
    r = _rot(qpos[:, 3:7])
    hinv = _heading(r).inv()
    rr = _rot(ref[:, 3:7])
    hrinv = _heading(rr).inv()
    parts = [
        qpos[:, 2:3],
        r.inv().apply([0.0, 0.0, 1.0]),
        hinv.apply(qvel[:, 0:3]),
        hinv.apply(r.apply(qvel[:, 3:6])),
        *[_wxyz(_rot(qpos[:, a : a + 4])) for a in topo.ball_qadr],
        qpos[:, topo.hinge_qadr],
        qvel[:, 6:],
        hinv.apply(ref[:, 0:3] - qpos[:, 0:3]),
        _wxyz(r.inv() * rr),
        *[_wxyz(_rot(qpos[:, a : a + 4]).inv() * _rot(ref[:, a : a + 4])) for a in topo.ball_qadr],
        ref[:, topo.hinge_qadr] - qpos[:, topo.hinge_qadr],
        hrinv.apply(ref_qvel[:, 0:3]),
        hrinv.apply(rr.apply(ref_qvel[:, 3:6])),
    ]
    return np.concatenate(parts, axis=1)


def test_observation_matches_numpy(topo):
    """The observation kernel equals a scipy-rotation re-implementation on random states."""
    qpos, qvel, ref, ref_qvel = _states(topo)
    nobs = 23 + 2 * (topo.nq - 7) + topo.nv - 6
    obs = wp.full((NW, nobs), np.inf, dtype=wp.float32, device="cpu")
    wp.launch(
        observation_walk,
        dim=NW,
        device="cpu",
        inputs=[
            _arr(topo.ball_qadr, wp.int32),
            _arr(topo.hinge_qadr, wp.int32),
            _arr(qpos),
            _arr(qvel),
            _arr(ref),
            _arr(ref_qvel),
        ],
        outputs=[obs],
    )
    want = _numpy_obs(topo, qpos, qvel, ref, ref_qvel)
    assert want.shape == (NW, 216)
    np.testing.assert_allclose(obs.numpy(), want, rtol=1e-4, atol=2e-5)


def test_observation_of_diverged_world_is_zero_not_nan(topo):
    """A world with NaN state yields a finite (zero) observation; other worlds are unaffected."""
    qpos, qvel, ref, ref_qvel = _states(topo, seed=3)
    qpos[2, 5] = np.nan
    obs = wp.zeros((NW, 216), dtype=wp.float32, device="cpu")
    wp.launch(
        observation_walk,
        dim=NW,
        device="cpu",
        inputs=[
            _arr(topo.ball_qadr, wp.int32),
            _arr(topo.hinge_qadr, wp.int32),
            _arr(qpos),
            _arr(qvel),
            _arr(ref),
            _arr(ref_qvel),
        ],
        outputs=[obs],
    )
    o = obs.numpy()
    assert np.isfinite(o).all()
    qpos[2, 5] = 0.5
    want = _numpy_obs(topo, qpos, qvel, ref, ref_qvel)
    np.testing.assert_allclose(o[[0, 1, 3]], want[[0, 1, 3]], rtol=1e-4, atol=2e-5)


def _launch_reward(topo, qpos, qvel, ref, act, act_prev, ep_step, ref_time, clip_end, flags=None, **kw):
    p = dict(
        k_joint=3.0,
        k_trans=1.0,
        k_orient=2.0,
        w_smooth=0.5,
        max_root_err=0.6,
        min_root_cos=0.94,
        min_root_height=0.45,
        max_joint_err=3.0,
        qvel_max=200.0,
        max_steps=300,
        frames_per_step=1.0,
    )
    p.update(kw)
    reward = wp.full(NW, np.inf, dtype=wp.float32, device="cpu")
    terms = wp.full((NW, 4), np.inf, dtype=wp.float32, device="cpu")
    done = wp.full(NW, -1, dtype=wp.int32, device="cpu")
    wp.launch(
        reward_walk,
        dim=NW,
        device="cpu",
        inputs=[
            _arr(topo.ball_qadr, wp.int32),
            _arr(topo.hinge_qadr, wp.int32),
            *p.values(),
            _arr(qpos),
            _arr(qvel),
            _arr(np.zeros(NW) if flags is None else flags, wp.int32),
            _arr(ref),
            _arr(act),
            _arr(act_prev),
            _arr(ep_step, wp.int32),
            _arr(ref_time),
            _arr(clip_end, wp.int32),
        ],
        outputs=[reward, terms, done],
    )
    return reward.numpy(), terms.numpy(), done.numpy()


def test_reward_matches_numpy(topo):
    """Reward terms equal the paper's formula re-implemented with scipy rotations; done codes follow."""
    qpos, qvel, ref, _ = _states(topo, seed=1)
    rng = np.random.default_rng(1)
    act, act_prev = rng.uniform(-1, 1, (NW, 53)), rng.uniform(-1, 1, (NW, 53)) * 0.1
    ep_step = np.array([5, 5, 300, 5, 5, 5])
    ref_time = np.array([10.0, 10.0, 10.0, 99.5, 10.0, 10.0])
    clip_end = np.full(NW, 100)
    qpos[4, 2] = 0.3  # fallen
    ref[0, 0:3] = qpos[0, 0:3] + [0.1, -0.2, 0.05]  # world 0 tracks the root well
    qvel[5, 7] = 500.0  # diverging
    ref[1, 0] = qpos[1, 0] + 1.0  # world 1 lost the reference
    flags = np.array([0, 0, 0, 0, 8, 0])  # FLAG_FELL_THROUGH alone is no NaN
    r, t, d = _launch_reward(topo, qpos, qvel, ref, act, act_prev, ep_step, ref_time, clip_end, flags)
    assert (
        _launch_reward(topo, qpos, qvel, ref, act, act_prev, ep_step, ref_time, clip_end, np.array([0, 1, 0, 0, 0, 0]))[
            2
        ][1]
        == 3
    )  # the simulator's FLAG_NAN

    def sin2half(rot: Rotation) -> np.ndarray:
        return np.sin(0.5 * rot.magnitude()) ** 2

    ej = sum(sin2half(_rot(qpos[:, a : a + 4]).inv() * _rot(ref[:, a : a + 4])) for a in topo.ball_qadr)
    ej = ej + (np.sin(0.5 * (ref[:, topo.hinge_qadr] - qpos[:, topo.hinge_qadr])) ** 2).sum(1)
    et = ((ref[:, 0:3] - qpos[:, 0:3]) ** 2).sum(1)
    eo = sin2half(_rot(qpos[:, 3:7]).inv() * _rot(ref[:, 3:7]))
    es = ((act - act_prev) ** 2).sum(1)
    want = np.stack([np.exp(-3 * ej), np.exp(-et), np.exp(-2 * eo), np.exp(-es)], 1)
    ok = [0, 1, 2, 3, 4]
    np.testing.assert_allclose(t[ok], want[ok], rtol=2e-4, atol=1e-7)
    np.testing.assert_allclose(r[ok], want[ok, 0] * want[ok, 1] * want[ok, 2] + 0.5 * want[ok, 3], rtol=2e-4)
    assert r[5] == 0.0 and d[5] == 3
    assert d[4] == 1
    # failure (lost tracking) where errors exceed the limits, else the time-limit codes
    root_cos = np.cos(0.5 * (_rot(qpos[:, 3:7]).inv() * _rot(ref[:, 3:7])).magnitude())
    lost = (np.sqrt(et) > 0.6) | (root_cos < 0.94) | (ej > 3.0)
    assert not lost[0] and lost[1:4].any()  # both branches are exercised
    for w in (0, 1, 2, 3):
        assert d[w] == (1 if lost[w] else (2 if w in (2, 3) else 0)), (w, d[w])


def test_reward_is_one_plus_smooth_on_perfect_tracking(topo):
    """State == reference and constant action give r = 1 + w_smooth and no termination."""
    qpos, qvel, _, _ = _states(topo, seed=2)
    act = np.full((NW, 53), 0.2)
    r, t, d = _launch_reward(topo, qpos, qvel, qpos, act, act, np.zeros(NW), np.zeros(NW), np.full(NW, 10))
    np.testing.assert_allclose(t, 1.0, atol=1e-6)
    np.testing.assert_allclose(r, 1.5, atol=1e-6)
    assert (d == 0).all()


def test_reference_interpolation_matches_slerp(topo):
    """reference_frames returns exact frames at integer times, slerp/lerp between, clamps at the clip end."""
    rng = np.random.default_rng(4)
    frames = _random_qpos(rng, topo, 1, 1.0).repeat(4, 0)
    for k in range(1, 4):  # small per-frame rotations, like 30 fps mocap
        for adr in topo.quat_qadr:
            frames[k, adr : adr + 4] = _wxyz(
                _rot(frames[k - 1, adr : adr + 4]) * Rotation.from_rotvec(rng.normal(0, 0.08, 3))
            )
        frames[k, topo.hinge_qadr] = frames[k - 1, topo.hinge_qadr] + 0.05
        frames[k, 0:3] += 0.03 * k
    lib = ReferenceLibrary.from_clips([frames], 30.0, topo)
    times = np.array([0.0, 1.0, 1.25, 2.5, 2.9, 2.0])
    offsets_end = np.array([3, 3, 3, 3, 3, 2])  # the last world's clip "ends" at frame 2: clamp
    out = wp.zeros((NW, topo.nq), dtype=wp.float32, device="cpu")
    outv = wp.zeros((NW, topo.nv), dtype=wp.float32, device="cpu")
    wp.launch(
        reference_frames,
        dim=NW,
        device="cpu",
        inputs=[
            _arr(lib.qpos),
            _arr(lib.qvel),
            _arr(topo.quat_qadr, wp.int32),
            _arr(times),
            _arr(offsets_end, wp.int32),
            0.5,
        ],
        outputs=[out, outv],
    )
    o = out.numpy()
    t = np.minimum(times + 0.5, offsets_end)
    for w in range(NW):
        f0 = int(np.floor(t[w]))
        f1 = min(f0 + 1, offsets_end[w])
        a = t[w] - f0
        lin = (1 - a) * frames[f0] + a * frames[f1]
        np.testing.assert_allclose(o[w, 0:3], lin[0:3], atol=1e-5)
        np.testing.assert_allclose(o[w, topo.hinge_qadr], lin[topo.hinge_qadr], atol=1e-5)
        np.testing.assert_allclose(outv.numpy()[w], (1 - a) * lib.qvel[f0] + a * lib.qvel[f1], rtol=1e-5, atol=1e-5)
        for adr in topo.quat_qadr:
            key = Rotation.concatenate([_rot(frames[f0, adr : adr + 4]), _rot(frames[f1, adr : adr + 4])])
            want = _wxyz(Slerp([0.0, 1.0], key)([a]))[0]
            got = o[w, adr : adr + 4] * np.sign(o[w, adr])
            np.testing.assert_allclose(got, want, atol=2e-4)


def test_reset_restarts_only_done_worlds(topo):
    """reset_worlds copies the start frame's pose and velocity into done worlds and leaves the rest."""
    rng = np.random.default_rng(5)
    clips = [_random_qpos(rng, topo, 5, 0.5), _random_qpos(rng, topo, 7, 0.5)]
    lib = ReferenceLibrary.from_clips(clips, 30.0, topo)
    qpos0, qvel0 = rng.normal(size=(NW, topo.nq)), rng.normal(size=(NW, topo.nv))
    qpos, qvel = _arr(qpos0), _arr(qvel0)
    flags = _arr(np.full(NW, 1), wp.int32)
    done = np.array([1, 0, 2, 0, 3, 1])
    start = np.array([0, 3, 6, 2, 11, 4])
    tt = _arr(np.full(NW, 7.0))
    ce, es, st = _arr(np.full(NW, -1), wp.int32), _arr(np.full(NW, 9), wp.int32), _arr(np.full(NW, -1), wp.int32)
    act, actp = _arr(np.ones((NW, 53))), _arr(np.ones((NW, 53)))
    wp.launch(
        reset_worlds,
        dim=NW,
        device="cpu",
        inputs=[
            _arr(lib.qpos),
            _arr(lib.qvel),
            _arr(lib.frame_clip_end, wp.int32),
            _arr(done, wp.int32),
            _arr(start, wp.int32),
        ],
        outputs=[qpos, qvel, flags, tt, ce, es, st, act, actp],
    )
    for w in range(NW):
        if done[w]:
            np.testing.assert_array_equal(qpos.numpy()[w], lib.qpos[start[w]])
            np.testing.assert_array_equal(qvel.numpy()[w], lib.qvel[start[w]])
            assert tt.numpy()[w] == start[w] and es.numpy()[w] == 0 and st.numpy()[w] == start[w]
            assert ce.numpy()[w] == (4 if start[w] < 5 else 11)
            assert not act.numpy()[w].any() and flags.numpy()[w] == 0
        else:
            np.testing.assert_array_equal(qpos.numpy()[w], qpos0[w].astype(np.float32))
            assert es.numpy()[w] == 9 and act.numpy()[w].all() and flags.numpy()[w] == 1


def test_finite_difference_velocity_of_constant_spin(topo):
    """Reference qvel of a clip spinning at constant rates equals those rates (root, balls, hinges)."""
    fps, n = 30.0, 6
    omega = np.array([0.3, -0.5, 1.2])
    base = _random_qpos(np.random.default_rng(6), topo, 1, 0.5)[0]
    frames = np.repeat(base[None], n, 0)
    for k in range(n):
        t = k / fps
        frames[k, 0:3] = base[0:3] + np.array([0.8, -0.1, 0.0]) * t
        for adr in topo.quat_qadr:  # q(t) = q0 * exp(omega t): body-frame angular velocity omega
            frames[k, adr : adr + 4] = _wxyz(_rot(base[adr : adr + 4]) * Rotation.from_rotvec(omega * t))
        frames[k, topo.hinge_qadr] = base[topo.hinge_qadr] + 0.7 * t
    lib = ReferenceLibrary.from_clips([frames], fps, topo)
    np.testing.assert_allclose(lib.qvel[:, 0:3], np.tile([0.8, -0.1, 0.0], (n, 1)), atol=1e-5)
    for da in [3, *topo.ball_dadr]:
        np.testing.assert_allclose(lib.qvel[:, da : da + 3], np.tile(omega, (n, 1)), atol=1e-4)
    np.testing.assert_allclose(lib.qvel[:, topo.hinge_dadr], 0.7, atol=1e-4)


def test_lookahead_matches_numpy(topo):
    """observation_lookahead: the reference root k spacings ahead (lerp / slerp between frames, clamped at the
    clip end) as an xy offset in the character's heading frame and the cos / sin of the relative heading."""
    rng = np.random.default_rng(7)
    nf = 40
    frames = _random_qpos(rng, topo, 1, 0.3).repeat(nf, 0)
    yaw = np.cumsum(rng.normal(0.0, 0.05, nf))  # a winding walk: ~3 deg per frame
    tilt = Rotation.from_rotvec(0.15 * np.sin(np.arange(nf)[:, None] * 0.2 + rng.uniform(0, 6, 3)))  # sways, as mocap
    frames[:, 3:7] = _wxyz(Rotation.from_euler("z", yaw[:, None]) * tilt)
    frames[:, 0] = np.cumsum(0.03 * np.cos(yaw))
    frames[:, 1] = np.cumsum(0.03 * np.sin(yaw))
    lib = ReferenceLibrary.from_clips([frames], 30.0, topo)
    qpos = _random_qpos(rng, topo, NW, 1.0)
    times = np.array([0.0, 3.25, 10.5, 20.0, 30.7, 36.0])
    clip_end = np.array([39, 39, 39, 25, 39, 39])  # world 3's clip "ends" at 25: its far points clamp
    offset, spacing, npoints, first = 0.5, 7.5, 3, 2
    obs = wp.full((NW, first + 4 * npoints + 1), np.inf, dtype=wp.float32, device="cpu")
    wp.launch(
        observation_lookahead,
        dim=NW,
        device="cpu",
        inputs=[_arr(lib.qpos), _arr(times), _arr(clip_end, wp.int32), _arr(qpos), offset, spacing, npoints, first],
        outputs=[obs],
    )
    o = obs.numpy()
    assert np.isinf(o[:, :first]).all() and np.isinf(o[:, -1]).all()  # writes its own slots only
    hc = _heading(_rot(qpos[:, 3:7]))
    yaw_c = hc.as_euler("zyx")[:, 0]
    for w in range(NW):
        for k in range(npoints):
            t = min(times[w] + offset + (k + 1) * spacing, clip_end[w])
            f0 = int(np.floor(t))
            f1 = min(f0 + 1, clip_end[w])
            a = t - f0
            p = (1 - a) * frames[f0, :2] + a * frames[f1, :2]
            key = Rotation.concatenate([_rot(frames[f0, 3:7]), _rot(frames[f1, 3:7])])
            fr = Slerp([0.0, 1.0], key)([a]).apply([1.0, 0.0, 0.0])[0]
            dyaw = np.arctan2(fr[1], fr[0]) - yaw_c[w]
            d = hc[w].inv().apply([*(p - qpos[w, :2]), 0.0])
            want = [d[0], d[1], np.cos(dyaw), np.sin(dyaw)]
            np.testing.assert_allclose(o[w, first + 4 * k : first + 4 * k + 4], want, atol=2e-4)
    # the clamp: world 3's second and third points are both the clip's last frame
    np.testing.assert_array_equal(o[3, first + 4 : first + 8], o[3, first + 8 : first + 12])
