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
        "final_ref_root": np.array([[8.0, 0.0, 0.9], [0.0, 8.0, 0.9]]),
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
