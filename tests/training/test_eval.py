"""Walk evaluation: the straight-walk error decomposition and the report of a tiny trained policy."""

from __future__ import annotations

import json
import os

import numpy as np
from tiny_run import tiny_walk

from training.eval import main as eval_main
from training.eval import straight_walk_error
from training.run import main as run_main


def test_straight_walk_error_hand_computed():
    """Forward/lateral errors are measured along each reference's own travel direction."""
    start = np.zeros((2, 3))
    res = {
        # reference 1 walks 8 m along +x, reference 2 walks 8 m along +y
        "end_ref_root": np.array([[8.0, 0.0, 0.9], [0.0, 8.0, 0.9]]),
        # character 1 is 0.5 m short and 0.1 m to the left; character 2 is 0.2 m long and 0.3 m to the right
        "final_root": np.array([[7.5, 0.1, 0.9], [0.3, 8.2, 0.9]]),
    }
    e = straight_walk_error(res, start)
    assert np.isclose(e["forward"], 0.5) and np.isclose(e["lateral"], 0.3)
    assert np.isclose(e["forward_mean"], 0.35) and np.isclose(e["lateral_mean"], 0.2)
    # without falls the "not fallen" maxima are the maxima; with character 1 fallen only character 2 counts
    assert e["forward_not_fallen"] == e["forward"] and e["lateral_not_fallen"] == e["lateral"]
    e = straight_walk_error(res | {"fell": np.array([True, False])}, start)
    assert np.isclose(e["forward"], 0.5) and np.isclose(e["forward_not_fallen"], 0.2)
    assert np.isclose(e["lateral_not_fallen"], 0.3)
    assert straight_walk_error(res | {"fell": np.array([True, True])}, start)["forward_not_fallen"] is None
    # character 1 fell at x = 2 m, 1.5 s in, when its reference was at x = 2.1 m: its final error is to where
    # the reference is at the end (8 m), not to where it was at the fall
    fell = res | {"final_root": np.array([[2.0, 0.4, 0.2], [0.3, 8.2, 0.9]]),
                  "final_ref_root": np.array([[2.1, 0.0, 0.9], [0.0, 8.0, 0.9]]),
                  "end_ref_root": np.array([[8.0, 0.0, 0.9], [0.0, 8.0, 0.9]]), "fell": np.array([True, False])}
    e = straight_walk_error(fell, start)
    assert np.isclose(e["forward"], 6.0) and np.isclose(e["lateral"], 0.4)
    assert np.isclose(e["forward_not_fallen"], 0.2) and np.isclose(e["lateral_not_fallen"], 0.3)


def test_reference_root_at_interpolates_and_holds_clip_ends():
    """Fractional frames interpolate the root linearly; a frame at a clip's last frame stays in that clip."""
    from types import SimpleNamespace

    from training.eval import reference_root_at

    qpos = np.zeros((5, 7))
    qpos[:, 0] = [0.0, 1.0, 3.0, 10.0, 20.0]  # clip A: frames 0-2, clip B: frames 3-4
    lib = SimpleNamespace(qpos=qpos, frame_clip_end=np.array([2, 2, 2, 4, 4]), nframe=5)
    got = reference_root_at(lib, np.array([0.0, 0.5, 1.25, 2.0, 3.5, 4.0]))[:, 0]
    np.testing.assert_allclose(got, [0.0, 0.5, 1.5, 3.0, 15.0, 20.0])


def test_track_end_reference_is_the_environments(tmp_path):
    """`track`'s end-of-horizon reference root (from the library) is the environment's own reference at the
    character's last time. The environment's observed reference runs one control step ahead (the next action's
    target), so a horizon one step shorter ends with its reference there; a horizon cut short by its clip ends at
    the clip's last frame either way."""
    from training.eval import _make_env, load_policy, track
    from training.runner import make_library

    out = tmp_path / "r"
    assert run_main([*tiny_walk({"--corpus-minutes": "1.0", "--heldout-every": "2"}), "--iterations", "1", "--out",
                     str(out)]) == 0
    cfg, policy, norm, _ = load_policy(str(out / "policy.pt"), "cpu")
    _, lib = make_library(cfg, generated=False)
    # two starts with 0.3 s of reference ahead and one 3 frames before its clip's end (a 3-step horizon at 30 Hz)
    starts = np.array([lib.clip_start[0] + 10, lib.clip_start[1] + 40, lib.clip_end[0] - 3])
    res = track(_make_env(cfg, lib, 3, "cpu"), policy, norm, starts, 0.3)
    shorter = track(_make_env(cfg, lib, 3, "cpu"), policy, norm, starts, 0.3 - 1.0 / cfg.env.policy_hz)
    up = ~res["fell"] & ~shorter["fell"]
    assert up.sum() >= 2
    np.testing.assert_allclose(res["end_ref_root"][up], shorter["final_ref_root"][up], atol=1e-5)
    np.testing.assert_allclose(res["end_ref_root"][2], lib.qpos[lib.clip_end[0], :3], atol=1e-6)
    # the full horizons' reference moved over that last step (the check above is not a stationary one)
    assert np.linalg.norm(res["final_ref_root"][0] - shorter["final_ref_root"][0]) > 1e-3
    # per-trajectory fall times: finite exactly where a trajectory fell, the sorted list's entries
    for r in (res, shorter):
        np.testing.assert_array_equal(np.isfinite(r["fall_time"]), r["fell"])
        assert sorted(round(float(t), 3) for t in r["fall_time"][r["fell"]]) == r["fall_seconds"]


def test_eval_report_of_tiny_policy(tmp_path):
    """`training.eval --task walk` writes the issue's keys with tracking rewards in [0, 1]."""
    out = tmp_path / "r"
    assert (
        run_main(
            [
                *tiny_walk({"--ppo.num-epochs": None, "--corpus-minutes": "1.0", "--heldout-every": "2"}),
                "--iterations",
                "1",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    report_path = tmp_path / "walk.json"
    assert (
        eval_main(
            [
                "--task",
                "walk",
                "--checkpoint",
                str(out / "policy.pt"),
                "--nworld",
                "3",
                "--seconds",
                "1.0",
                "--falls-trajectories",
                "2",
                "--out",
                str(report_path),
                "--json",
            ]
        )
        == 0
    )
    rep = json.loads(report_path.read_text())
    for key in (
        "held_out_clips",
        "diffusion",
        "motion_matching",
        "falls",
        "straight_walk_error_m",
        "env_steps_per_second",
        "command",
        "commit",
        "device",
    ):
        assert key in rep, key
    for k in ("r_joint", "r_translation", "r_orientation"):
        assert 0.0 <= rep["held_out_clips"][k] <= 1.0
    assert rep["falls"]["trajectories"] == 2 and 0 <= rep["falls"]["falls"] <= 2
    assert len(rep["falls"]["fall_seconds"]) == rep["falls"]["falls"]
    assert all(0.0 < t <= 1.0 for t in rep["falls"]["fall_seconds"])  # inside the 1-s horizon
    assert rep["held_out_clips"]["clips"] == ["clip_0001"] and rep["held_out_clips"]["corpus_minutes"] == 1.0
    assert rep["falls"]["corpus_minutes"] == 1.0  # the corpus the fall trajectories come from
    # a longer synthesized corpus: the same clips first, the same split, so more held-out clips and no trained one
    longer = tmp_path / "walk_longer.json"
    assert eval_main(["--task", "walk", "--checkpoint", str(out / "policy.pt"), "--nworld", "3", "--seconds", "1.0",
                      "--falls-trajectories", "2", "--corpus-minutes", "2.0", "--out", str(longer), "--json"]) == 0
    rep2 = json.loads(longer.read_text())
    assert rep2["held_out_clips"]["clips"] == ["clip_0001", "clip_0003"] and rep2["falls"]["corpus_minutes"] == 2.0
    assert rep2["held_out_clips"]["corpus_minutes"] == 2.0


def test_policy_with_lookahead_evaluates_and_animates(tmp_path):
    """A policy trained with reference lookahead (wider observation) goes through training.eval and
    training.rollout: both build its environment from the checkpoint's config."""
    from training.rollout import main as rollout_main

    out = tmp_path / "r"
    flags = tiny_walk({"--ppo.num-epochs": None, "--corpus-minutes": "1.0", "--heldout-every": "2"})
    assert run_main([*flags, "--env.lookahead-points", "2", "--iterations", "1", "--out", str(out)]) == 0
    report = tmp_path / "walk.json"
    args = ["--task", "walk", "--checkpoint", str(out / "policy.pt"), "--nworld", "2", "--seconds", "0.5",
            "--falls-trajectories", "2", "--out", str(report), "--json"]
    assert eval_main(args) == 0
    rep = json.loads(report.read_text())
    assert 0.0 <= rep["held_out_clips"]["r_joint"] <= 1.0
    assert rollout_main(["--checkpoint", str(out / "policy.pt"), "--out", str(tmp_path / "a.usda"), "--seconds",
                         "0.5", "--json"]) == 0


def test_bad_diffusion_checkpoint_stops_before_any_tracking(tmp_path, capsys, monkeypatch):
    """A missing or unreadable --diffusion-checkpoint is one error line, found before the held-out clips are
    tracked (not a traceback after them)."""
    import training.eval as ev

    def no_tracking(*args, **kwargs):
        raise AssertionError("tracked trajectories before reading the diffusion checkpoint")

    monkeypatch.setattr(ev, "HeldOutTracking", no_tracking)
    policy = os.path.join(os.path.dirname(__file__), "..", "..", "policies", "walk", "policy.pt")
    missing = tmp_path / "none.pt"
    junk = tmp_path / "junk.pt"
    junk.write_text("<mujoco/>\n")
    for path, message in ((missing, f"diffusion checkpoint {missing} not found"),
                          (junk, f"{junk}: not a readable diffusion checkpoint (UnpicklingError")):
        assert eval_main(["--task", "walk", "--checkpoint", policy, "--device", "cpu", "--nworld", "2",
                          "--diffusion-checkpoint", str(path)]) == 2
        err = capsys.readouterr().err
        assert err.startswith(f"error: {message}"), err
