"""training.branch: a branch into a new KL schedule is the state a from-scratch run of that schedule reaches."""

from __future__ import annotations

import pytest
import torch
from tiny_run import tiny_walk

from training import checkpoint as ckpt
from training.branch import branch
from training.branch import main as branch_main
from training.ppo import PPOConfig
from training.run import main as run_main

ANNEAL = ["--ppo.desired-kl", "0.02", "--ppo.desired-kl-final", "0.002", "--ppo.kl-anneal-start", "1",
          "--ppo.kl-anneal-end", "5", "--policy-ema", "0.9"]


def _run(args: list[str]) -> None:
    assert run_main(tiny_walk() + args) == 0


def test_held_branch_equals_a_run_of_the_held_schedule_from_scratch(tmp_path, capsys):
    """Anneal 0.02 -> 0.002 over iterations 1-5, trained to 3, branched with --hold and resumed for 2 equals
    a from-scratch run annealing over 1-3 to iteration 3's target and holding it: the same weights, weights'
    average and log's KL targets, bit for bit; targets of iterations 4-5 are iteration 3's, not the anneal's."""
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    _run([*ANNEAL, "--iterations", "3", "--out", str(a)])
    assert branch_main([str(a / "checkpoint.pt"), "--out", str(b), "--hold"]) == 0
    _run(["--iterations", "2", "--out", str(b), "--resume", str(b / "checkpoint.pt")])
    held = PPOConfig(desired_kl_final=0.002, kl_anneal_start=1, kl_anneal_end=5).desired_kl_at(3)
    scratch = [*ANNEAL[:2], "--ppo.desired-kl-final", repr(held), "--ppo.kl-anneal-start", "1",
               "--ppo.kl-anneal-end", "3", *ANNEAL[-2:]]
    _run([*scratch, "--iterations", "5", "--out", str(c)])
    sb, sc = ckpt.load(b / "checkpoint.pt", "walk"), ckpt.load(c / "checkpoint.pt", "walk")
    assert sb["iteration"] == sc["iteration"] == 5
    assert sb["config"]["ppo"] == sc["config"]["ppo"]
    assert sb["branches"] == [{"iteration": 3, "source": str(a / "checkpoint.pt"),
                               "changes": {"desired_kl_final": [0.002, held], "kl_anneal_end": [5, 3]}}]
    eb, ec = ckpt.load(b / "policy_ema.pt", "walk"), ckpt.load(c / "policy_ema.pt", "walk")
    assert eb["ema"] == ec["ema"] == {"decay": 0.9, "updates": 5}
    for k, v in sc["policy"].items():
        assert torch.equal(v, sb["policy"][k]), k
        assert torch.equal(ec["policy"][k], eb["policy"][k]), k
    kl = []
    for d in (b, c):
        rows = (d / "log.csv").read_text().strip().splitlines()
        col = rows[0].split(",").index("kl_target")
        kl.append([float(r.split(",")[col]) for r in rows[1:]])
    assert kl[0] == kl[1] and len(kl[0]) == 5
    assert kl[0][3] == kl[0][4] == kl[0][2] == held < kl[0][1] < kl[0][0] == 0.02
    # the anneal would have gone on falling: 4 and 5 are the branch's own
    assert PPOConfig(desired_kl_final=0.002, kl_anneal_start=1, kl_anneal_end=5).desired_kl_at(4) < held


def test_a_branch_that_would_change_the_past_or_other_fields_is_refused(tmp_path, capsys):
    """Clear errors, and no checkpoint written, for a branch whose schedule changes a trained iteration's
    target, a field outside the KL schedule, the source's own folder, no change, a missing checkpoint."""
    a = tmp_path / "a"
    _run([*ANNEAL, "--iterations", "2", "--out", str(a)])
    src = str(a / "checkpoint.pt")
    capsys.readouterr()
    # a later end changes iteration 2's target, which the run has trained
    assert branch_main([src, "--out", str(tmp_path / "b"), "--ppo.kl-anneal-end", "9"]) == 2
    err = capsys.readouterr().err
    assert "changes iteration 2's target" in err and src in err
    assert not (tmp_path / "b" / "checkpoint.pt").exists()
    # so does a new final target (the slope from iteration 1 on), and a new first target
    assert branch_main([src, "--out", str(tmp_path / "c"), "--ppo.desired-kl-final", "0.001"]) == 2
    assert "changes iteration 2's target" in capsys.readouterr().err
    assert branch_main([src, "--out", str(tmp_path / "d"), "--ppo.desired-kl", "0.03"]) == 2
    assert "iteration 1's target" in capsys.readouterr().err
    assert branch_main([src, "--out", str(a), "--hold"]) == 2
    assert "folder of its own" in capsys.readouterr().err
    assert branch_main([src, "--out", str(tmp_path / "e")]) == 2
    assert "nothing to change" in capsys.readouterr().err
    assert branch_main([str(tmp_path / "missing.pt"), "--out", str(tmp_path / "f"), "--hold"]) == 2
    assert "no such checkpoint file" in capsys.readouterr().err
    with pytest.raises(ValueError, match="may change only .*; not lr"):
        branch(src, tmp_path / "g", {"lr": 1e-4})


def test_the_past_check_by_hand():
    """check_same_past on hand cases: an anneal added from the checkpoint's iteration on keeps the past (the
    target is desired_kl up to its start); one starting a step earlier, or a new first target, does not."""
    from training.branch import check_same_past

    plain = PPOConfig(desired_kl=0.02)
    check_same_past(plain, PPOConfig(desired_kl=0.02, desired_kl_final=0.002, kl_anneal_start=100,
                                     kl_anneal_end=200), 100)
    with pytest.raises(ValueError, match="iteration 100's target"):
        check_same_past(plain, PPOConfig(desired_kl=0.02, desired_kl_final=0.002, kl_anneal_start=99,
                                         kl_anneal_end=200), 100)
    with pytest.raises(ValueError, match="iteration 1's target"):
        check_same_past(plain, PPOConfig(desired_kl=0.03), 100)
    check_same_past(plain, PPOConfig(desired_kl=0.03), 0)  # nothing trained yet: any schedule
