"""Held-out evaluation inside training.run: log columns, policy_best.pt, resume, no effect on training."""

from __future__ import annotations

import csv
import json

import pytest
import torch
from tiny_run import tiny_walk

from training import checkpoint as ckpt
from training.eval import main as eval_main
from training.run import main as run_main

TINY = tiny_walk({"--corpus-minutes": "1.0", "--heldout-every": "2", "--eval-nworld": "3", "--eval-seconds": "1.0"})
EVAL = ["--nworld", "3", "--seconds", "1.0", "--falls-trajectories", "1"]


def _rows(path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _held_out(path, out) -> dict:
    """training.eval's held_out_clips of a policy file, computed afresh in its own environment."""
    assert eval_main(["--task", "walk", "--checkpoint", str(path), *EVAL, "--out", str(out), "--json"]) == 0
    return json.loads(out.read_text())


def test_periodic_evaluation_logs_keeps_the_best_and_leaves_training_alone(tmp_path):
    """Evaluating every iteration fills the eval_* columns and writes policy_best.pt, whose recorded score is
    what training.eval computes for it; the run trains exactly as one without evaluations."""
    a, b = tmp_path / "a", tmp_path / "b"
    assert run_main([*TINY, "--iterations", "3", "--out", str(a), "--eval-iterations", "1"]) == 0
    assert run_main([*TINY, "--iterations", "3", "--out", str(b)]) == 0
    sa, sb = ckpt.load(a / "checkpoint.pt", "walk"), ckpt.load(b / "checkpoint.pt", "walk")
    for k, v in sa["policy"].items():
        assert torch.equal(v, sb["policy"][k]), k
    for k, v in sa["normalizer"].items():
        assert torch.equal(v, sb["normalizer"][k]), k
    assert torch.equal(sa["ranks"][0]["generator"], sb["ranks"][0]["generator"])
    assert torch.equal(sa["ranks"][0]["torch_rng"], sb["ranks"][0]["torch_rng"])
    wa, wb = ckpt.load(a / "worlds.pt", "walk"), ckpt.load(b / "worlds.pt", "walk")
    for k, v in wa["worlds"][0].items():
        assert torch.equal(v, wb["worlds"][0][k]), k
    assert not (b / "policy_best.pt").exists() and all(r["eval_score"] == "" for r in _rows(b / "log.csv"))

    rows = _rows(a / "log.csv")
    assert [int(r["iteration"]) for r in rows] == [1, 2, 3]
    scores = [float(r["eval_score"]) for r in rows]
    best = sa["best_held_out"]
    assert best["score"] == max(scores) and best["iteration"] == 1 + scores.index(max(scores))
    held = ckpt.load(a / "policy_best.pt", "walk")
    assert held["iteration"] == best["iteration"] and held["held_out_eval"] == best

    # independent recomputation: a fresh training.eval of policy_best.pt, and the score rule by hand
    rep = _held_out(a / "policy_best.pt", tmp_path / "best.json")["held_out_clips"]
    for k in ("r_joint", "r_translation", "r_orientation", "falls", "trajectories", "score"):
        assert rep[k] == best[k], k
    assert rep["score"] == pytest.approx(
        rep["r_joint"] * rep["r_translation"] * rep["r_orientation"] * (1 - rep["falls"] / rep["trajectories"] / 2)
    )
    # the third evaluation (an environment reused twice before) equals a fresh one of the final policy
    last = _held_out(a / "policy.pt", tmp_path / "last.json")["held_out_clips"]
    assert last["r_joint"] == float(rows[-1]["eval_r_joint"]) and last["score"] == scores[-1]
    assert int(rows[-1]["eval_falls"]) == last["falls"]


def test_resume_keeps_the_best_across_calls(tmp_path):
    """A resumed call keeps the checkpoint's best (a better one only replaces it when it scores higher) and
    brings policy_best.pt along into a new --out."""
    a, c = tmp_path / "a", tmp_path / "c"
    assert run_main([*TINY, "--iterations", "2", "--out", str(a), "--eval-iterations", "1"]) == 0
    first = ckpt.load(a / "checkpoint.pt", "walk")["best_held_out"]
    # resume into another folder, with a best that no later evaluation can beat
    state = ckpt.load(a / "checkpoint.pt", "walk")
    state["best_held_out"] = dict(first, score=2.0)
    ckpt.save_atomic({k: v for k, v in state.items() if k != "format"}, a / "checkpoint.pt")
    held = ckpt.load(a / "policy_best.pt", "walk")
    held["held_out_eval"] = dict(first, score=2.0)
    ckpt.save_atomic({k: v for k, v in held.items() if k != "format"}, a / "policy_best.pt")
    resume = ["--iterations", "2", "--eval-iterations", "1", "--resume"]
    assert run_main([*TINY, "--out", str(c), *resume, str(a / "checkpoint.pt")]) == 0
    sc = ckpt.load(c / "checkpoint.pt", "walk")
    assert [r["eval_score"] != "" for r in _rows(c / "log.csv")] == [True] * 2  # evaluated, never better
    assert sc["iteration"] == 4 and sc["best_held_out"]["score"] == 2.0
    assert sc["best_held_out"]["iteration"] == first["iteration"]
    assert ckpt.load(c / "policy_best.pt", "walk")["iteration"] == first["iteration"]
    # a plain resume in place: the best is the highest score logged over both calls
    b = tmp_path / "b"
    assert run_main([*TINY, "--iterations", "2", "--out", str(b), "--eval-iterations", "1"]) == 0
    assert run_main([*TINY, "--out", str(b), *resume, str(b / "checkpoint.pt")]) == 0
    rows = _rows(b / "log.csv")
    scores = {int(r["iteration"]): float(r["eval_score"]) for r in rows if r["eval_score"]}
    assert sorted(scores) == [1, 2, 3, 4]
    best = ckpt.load(b / "checkpoint.pt", "walk")["best_held_out"]
    assert best["score"] == max(scores.values()) and scores[best["iteration"]] == best["score"]
    assert ckpt.load(b / "policy_best.pt", "walk")["iteration"] == best["iteration"]


def test_log_of_an_older_version_gets_the_new_columns(tmp_path):
    """Appending to a log.csv written before the eval_* columns rewrites its header; training.curve reads both."""
    from training.curve import read_log, summary
    from training.runner import EVAL_FIELDS, LOG_FIELDS, _log_writer

    old_fields = [k for k in LOG_FIELDS if k not in EVAL_FIELDS]
    path = tmp_path / "log.csv"
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=old_fields)
        w.writeheader()
        w.writerow({k: i + 1 for i, k in enumerate(old_fields)})
    assert summary(read_log(path))["iterations"] == 1
    f, w = _log_writer(path)
    w.writerow({k: 2 for k in LOG_FIELDS})
    f.close()
    rows = _rows(path)
    assert list(rows[0]) == LOG_FIELDS and rows[0]["eval_score"] == "" and rows[0]["reward"] == "5"
    assert rows[1]["eval_score"] == "2"
    assert summary(read_log(path))["iterations"] == 2


def test_two_ranks_evaluate_on_rank_0_without_hanging(tmp_path):
    """In a data-parallel run rank 0 evaluates (by iteration count and by its clock) while rank 1 waits at the
    next collective; the log and policy_best.pt are rank 0's, and its score is training.eval's."""
    out = tmp_path / "d"
    args = [*TINY, "--nworld", "8", "--nproc", "2", "--iterations", "2", "--out", str(out)]
    assert run_main([*args, "--eval-iterations", "2", "--eval-minutes", "0.0001"]) == 0
    rows = _rows(out / "log.csv")
    assert [int(r["iteration"]) for r in rows] == [1, 2] and all(r["eval_score"] for r in rows)
    best = ckpt.load(out / "checkpoint.pt", "walk")["best_held_out"]
    assert ckpt.load(out / "checkpoint.pt", "walk")["world_size"] == 2
    rep = _held_out(out / "policy_best.pt", tmp_path / "best.json")["held_out_clips"]
    assert rep["score"] == best["score"] == max(float(r["eval_score"]) for r in rows)


def test_report_sets_in_training_match_training_eval_and_keep_the_fewest_falls(tmp_path):
    """--eval-report tracks the report's sets at each evaluation (live weights and their average) without
    changing training; policy_report.pt holds the best by (fewest falls over held-out, straight and fall sets,
    then held-out score), and its recorded report is what a fresh training.eval computes for that file."""
    a, b = tmp_path / "a", tmp_path / "b"
    extra = ["--iterations", "2", "--eval-iterations", "1", "--policy-ema", "0.9"]
    report = ["--eval-report", "--eval-corpus-minutes", "2.0"]
    assert run_main([*TINY, *extra, *report, "--out", str(a)]) == 0
    assert run_main([*TINY, *extra, "--out", str(b)]) == 0
    sa, sb = ckpt.load(a / "checkpoint.pt", "walk"), ckpt.load(b / "checkpoint.pt", "walk")
    for k, v in sa["policy"].items():
        assert torch.equal(v, sb["policy"][k]), k
    assert torch.equal(sa["ranks"][0]["torch_rng"], sb["ranks"][0]["torch_rng"])
    rows = _rows(a / "log.csv")
    falls = [int(r[c]) for r in rows for c in ("report_falls", "report_ema_falls")]
    assert len(falls) == 4 and all(r["report_falls"] == "" for r in _rows(b / "log.csv"))
    kept = ckpt.load(a / "policy_report.pt", "walk")
    rep = kept["report"]
    assert rep["falls_total"] == min(falls) and rep["weights"] in ("live", "average")
    assert ("ema" in kept) == (rep["weights"] == "average")
    out = tmp_path / "rep.json"
    args = ["--task", "walk", "--checkpoint", str(a / "policy_report.pt"), "--nworld", "3", "--seconds", "1.0",
            "--corpus-minutes", "2.0", "--diffusion-checkpoint", "training/diffusion/checkpoints/diffusion.pt",
            "--out", str(out), "--json"]
    assert eval_main(args) == 0
    fresh = json.loads(out.read_text())
    for key in ("held_out_clips", "diffusion", "falls", "straight_walk_error_m"):
        assert fresh[key] == rep[key], key
    assert rep["falls_total"] == sum(fresh[k]["falls"] for k in ("held_out_clips", "diffusion", "falls"))
    assert fresh["diffusion"]["trajectories"] == 3 and fresh["falls"]["trajectories"] == 10


def test_report_sets_in_training_refuse_a_missing_model_or_held_out_set(tmp_path, capsys):
    base = [*TINY, "--iterations", "1", "--eval-iterations", "1", "--eval-report"]
    missing = tmp_path / "none.pt"
    assert run_main([*base, "--diffusion-checkpoint", str(missing), "--out", str(tmp_path / "a")]) == 2
    assert f"no motion-diffusion checkpoint {missing}" in capsys.readouterr().err
    assert run_main([*base, "--eval-corpus-minutes", "0.5", "--out", str(tmp_path / "b")]) == 2
    assert "has no held-out clips" in capsys.readouterr().err
    assert not (tmp_path / "b" / "checkpoint.pt").exists()
    with pytest.raises(SystemExit):  # the config parser's error
        run_main([*base, "--eval-corpus-minutes", "0", "--out", str(tmp_path / "c")])
    assert "--eval-corpus-minutes must be > 0" in capsys.readouterr().err
