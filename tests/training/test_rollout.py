"""`python -m training.rollout`: the shipped walk policy animated as USD, read back with pxr."""

from __future__ import annotations

import json
import pathlib

import numpy as np
import pytest

pytest.importorskip("pxr")

from training.rollout import main as rollout_main  # noqa: E402

SHIPPED = pathlib.Path(__file__).resolve().parents[2] / "policies" / "walk" / "policy.pt"


def test_shipped_policy_rollout_reads_back_and_tracks_its_clip(tmp_path, capsys):
    """2 s of the first held-out clip: the stage holds every control step (one frame each at the policy's rate,
    60 Hz for the shipped one) and plays at that rate; frame 0 is the reference's start pose (the episode starts
    on the reference) and the pelvis ends near the reference root (the policy tracks it)."""
    from pxr import Usd

    from training.eval import load_policy
    from training.runner import make_library
    from usd.animation import read_animation
    from warp_boxloco.recording import Recording

    cfg, _, _, _ = load_policy(str(SHIPPED), "cpu")
    hz = cfg.env.policy_hz
    frames = int(round(2 * hz)) + 1
    out = tmp_path / "walk.usda"
    args = ["--checkpoint", str(SHIPPED), "--out", str(out), "--seconds", "2", "--start", "3", "--json"]
    assert rollout_main(args) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["failed"] is False and summary["frames"] == frames and "held out" in summary["reference"]

    names, pos, _ = read_animation(str(out))
    rec = Recording.load(str(out.with_suffix(".npz")))
    assert names == rec.body_names and pos.shape[0] == frames
    assert np.abs(pos - rec.body_pos).max() < 1e-6
    stage = Usd.Stage.Open(str(out))
    assert stage.GetTimeCodesPerSecond() == hz and stage.GetEndTimeCode() - stage.GetStartTimeCode() == frames - 1

    _, lib = make_library(cfg, generated=False)
    clip = int(np.nonzero(lib.heldout)[0][0])
    frame = int(lib.clip_start[clip]) + 3 * 30
    pelvis = names.index("pelvis")
    assert np.abs(pos[0, pelvis] - lib.qpos[frame, :3]).max() < 1e-5
    ref_end = lib.qpos[frame + 60, :3]
    assert np.linalg.norm(ref_end[:2] - lib.qpos[frame, :2]) > 0.2  # the reference walks 0.34 m in these 2 s
    assert np.linalg.norm(pos[-1, pelvis, :2] - ref_end[:2]) < 0.15  # 0.011 m with the shipped policy (iteration 3665)


def test_bad_clip_and_missing_checkpoint_are_clear_errors(tmp_path, capsys):
    out = tmp_path / "x.usda"
    assert rollout_main(["--checkpoint", str(SHIPPED), "--out", str(out), "--clip", "no_such_clip"]) == 2
    err = capsys.readouterr().err
    assert "no_such_clip" in err and "clip_0000" in err and not out.exists()
    assert rollout_main(["--checkpoint", str(tmp_path / "missing.pt"), "--out", str(out)]) == 2
    assert "missing.pt" in capsys.readouterr().err


def test_diffusion_walk_rollout_tracks_the_evaluations_walk(tmp_path, capsys):
    """--diffusion-walk SEED:INDEX animates walk INDEX of the evaluation's straight set for that seed: frame 0 is
    that walk's first pose and the pelvis follows it (2 s of the shipped policy on walk 3 of seed 0)."""
    from training.diffusion.longform import MotionGenerator
    from training.eval import straight_walk_clips
    from usd.animation import read_animation

    out = tmp_path / "dwalk.usda"
    args = ["--checkpoint", str(SHIPPED), "--out", str(out), "--seconds", "2", "--diffusion-walk", "0:3", "--json"]
    assert rollout_main(args) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["reference"].startswith("diffusion straight walk 3 of seed 0") and summary["failed"] is False
    walk = straight_walk_clips(MotionGenerator.load(device="cpu"), 32, 10.0, 0)[3].to_qpos()
    names, pos, _ = read_animation(str(out))
    pelvis = names.index("pelvis")
    np.testing.assert_allclose(pos[0, pelvis], walk[0, :3], atol=1e-5)
    assert walk[60, 0] - walk[0, 0] > 1.0  # 2 s of the reference at 30 fps: it walks 1.2 m
    assert np.linalg.norm(pos[-1, pelvis, :2] - walk[60, :2]) < 0.3  # the policy follows it (lags ~0.1 m)


def test_diffusion_walk_bad_input_is_a_clear_error(tmp_path, capsys):
    out = tmp_path / "x.usda"
    for bad, says in (("11", "SEED:INDEX"), ("0:32", "0..31"), ("a:b", "SEED:INDEX")):
        assert rollout_main(["--checkpoint", str(SHIPPED), "--out", str(out), "--diffusion-walk", bad]) == 2
        assert says in capsys.readouterr().err
    assert rollout_main(["--checkpoint", str(SHIPPED), "--out", str(out), "--diffusion-walk", "0:1",
                         "--diffusion-checkpoint", str(tmp_path / "none.pt")]) == 2
    assert "none.pt" in capsys.readouterr().err
    assert rollout_main(["--checkpoint", str(SHIPPED), "--out", str(out), "--diffusion-walk", "0:1", "--straight"]) == 2
    assert "pass one of them" in capsys.readouterr().err and not out.exists()
