"""Diffusion-generated training clips (--diffusion-minutes): appended to the corpus, never held out, and
walking where their waypoints say."""

from __future__ import annotations

import numpy as np
import pytest

from training.config import RunConfig
from training.envs.generated import generated_clips, straight_waypoints
from training.runner import make_library


def test_generated_clips_extend_the_training_set_only():
    base = RunConfig(corpus_minutes=1.0, heldout_every=2)
    _, lib0 = make_library(base)
    _, lib = make_library(RunConfig(corpus_minutes=1.0, heldout_every=2, diffusion_minutes=0.5))
    n0 = len(lib0.names)
    assert lib0.heldout.any()
    # the corpus part is the same table, split and all; 0.5 min = 3 trajectories of 10 s, 1 of them straight
    np.testing.assert_array_equal(lib.qpos[: len(lib0.qpos)], lib0.qpos)
    np.testing.assert_array_equal(lib.heldout[:n0], lib0.heldout)
    assert len(lib.names) == n0 + 3 and not lib.heldout[n0:].any()
    assert [n.rsplit("_", 1)[0] for n in lib.names[n0:]] == ["gen_waypoints"] * 2 + ["gen_straight"]
    assert lib.seconds(True) == lib0.seconds(True)
    added = lib.seconds() - lib0.seconds()
    assert 29.0 < added < 31.0  # three 10 s clips at 30 fps
    assert np.isfinite(lib.qpos).all() and np.isfinite(lib.qvel).all()
    # evaluation's library (generated=False) of the same run is the corpus alone
    _, lib_eval = make_library(RunConfig(corpus_minutes=1.0, heldout_every=2, diffusion_minutes=0.5), generated=False)
    assert lib_eval.names == lib0.names
    np.testing.assert_array_equal(lib_eval.qpos, lib0.qpos)
    np.testing.assert_array_equal(lib_eval.heldout, lib0.heldout)
    # --diffusion-straight-share 1: every generated trajectory a straight walk from standing; out of range refused
    _, lib_s = make_library(RunConfig(corpus_minutes=1.0, heldout_every=2, diffusion_minutes=0.5,
                                      diffusion_straight_share=1.0))
    assert [n.rsplit("_", 1)[0] for n in lib_s.names[n0:]] == ["gen_straight"] * 3
    with pytest.raises(ValueError, match="diffusion-straight-share"):
        RunConfig(diffusion_straight_share=1.5)


def test_diffusion_seed_redraws_the_generated_walks_alone():
    cfg = dict(corpus_minutes=1.0, heldout_every=2, diffusion_minutes=0.2, corpus_seed=3)
    _, lib = make_library(RunConfig(**cfg))
    _, same = make_library(RunConfig(**cfg, diffusion_seed=3))  # the default is the corpus seed
    _, other = make_library(RunConfig(**cfg, diffusion_seed=4))
    np.testing.assert_array_equal(same.qpos, lib.qpos)
    n0 = int(lib.clip_end[-3])  # 0.2 min: two generated trajectories after the corpus clips
    assert lib.names == other.names and lib.names[-2].startswith("gen_")
    np.testing.assert_array_equal(other.qpos[:n0], lib.qpos[:n0])
    np.testing.assert_array_equal(other.heldout, lib.heldout)
    gen_lib, gen_other = lib.qpos[n0:], other.qpos[n0:]
    assert gen_lib.shape == gen_other.shape
    assert np.abs(gen_lib[:, :2] - gen_other[:, :2]).max() > 0.1  # other waypoints: the roots go elsewhere


def test_straight_walks_go_where_their_waypoints_say():
    from warp_boxloco.motion.corpus import synthesize_corpus

    clips = synthesize_corpus(0.5, seed=0)
    rng = np.random.default_rng(3)
    start, wps = straight_waypoints(4, 20, rng)
    # the waypoint layout itself: a repeated start, then equal steps along the heading
    np.testing.assert_allclose(wps[:, 0, :2], 0.0)
    steps = np.linalg.norm(np.diff(wps[:, :, :2], axis=1), axis=2)
    np.testing.assert_allclose(steps, np.broadcast_to(steps[:, :1], steps.shape), rtol=1e-12)
    assert ((steps >= 0.25) & (steps <= 0.6)).all()
    names, tracks = generated_clips(clips, 0.1, seed=5)  # 0.1 min: 1 trajectory, a random-waypoint one
    assert names == ["gen_waypoints_0000"] and tracks[0].shape == (300, 77)
    # a straight walk of the model: the root ends near the last waypoint and stays near the line
    import torch

    from training.diffusion.longform import MotionGenerator

    gen = MotionGenerator.load(device="cpu")  # the shipped checkpoint
    start, wps = straight_waypoints(2, 20, np.random.default_rng(0))
    wps[:, :, :2] *= (0.4 / np.linalg.norm(wps[:, 1, :2], axis=1))[:, None, None]  # 0.8 m/s: not clamped
    out = gen.generate(start, wps, generator=torch.Generator().manual_seed(0))
    for i in range(2):
        root = out.clip(i).root_pos[:, :2]
        heading = np.array([np.cos(wps[i, 1, 2]), np.sin(wps[i, 1, 2])])
        lateral = root @ np.array([-heading[1], heading[0]])
        assert np.linalg.norm(root[-1] - wps[i, -1, :2]) < 0.1
        assert np.abs(lateral).max() < 0.15


def test_a_missing_diffusion_checkpoint_is_named(tmp_path):
    missing = tmp_path / "nope.pt"
    with pytest.raises(ValueError, match="nope.pt: motion-diffusion checkpoint not found"):
        make_library(RunConfig(corpus_minutes=0.5, diffusion_minutes=0.5, diffusion_checkpoint=str(missing)))
