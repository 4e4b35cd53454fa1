"""Data-parallel diffusion training (issue 8, item 2) on torch.distributed with gloo and 2 CPU processes."""

from __future__ import annotations

import copy
import json
import os

import pytest
import torch
import torch.multiprocessing as mp

from training.diffusion.data import WindowSampler
from training.diffusion.losses import FootContactLoss
from training.diffusion.model import DiffusionConfig, MotionDenoiser
from training.diffusion.schedule import CosineSchedule
from training.diffusion.train import TrainConfig, main, train_step
from training.distributed import Dist, exit_rank, free_port, init_rank, leave

B = 8  # global batch; 4 windows per rank
TINY = ["--corpus-minutes", "0.5", "--d-model", "16", "--n-layer", "1", "--n-head", "2", "--batch-size", "8",
        "--vel-weight", "1", "--contact-weight", "1", "--log-every", "1", "--device", "cpu"]


def _setup(clips: list) -> dict:
    """A tiny model, one fixed batch (windows, conditions, stance labels) and fixed diffusion draws."""
    torch.manual_seed(0)
    mcfg = DiffusionConfig(n_joints=clips[0].joint_quat.shape[1], d_model=16, n_layer=1, n_head=2, cond_drop=0.5)
    data = WindowSampler(clips, mcfg.layout)
    norm = data.normalizer(max_windows=500)
    starts = data.sample_starts(B, torch.Generator().manual_seed(1))
    x, c = data.windows(starts)
    g = torch.Generator().manual_seed(2)
    draws = (torch.randint(0, 1000, (B,), generator=g), torch.randn(B, 2 * mcfg.n_seg, mcfg.layout.dim, generator=g),
             torch.rand(B, generator=g) < 0.5)
    return {"model": MotionDenoiser(mcfg), "norm": norm, "skeleton": clips[0].skeleton,
            "x": norm.normalize(x), "c": (c - norm.c_mean) / norm.c_std, "contacts": data.window_contacts(starts),
            "draws": draws}


def _step(s: dict, rows: slice, reducer: Dist | None = None, steps: int = 2) -> dict[str, torch.Tensor]:
    """`steps` optimiser steps of a copy of the model on batch rows `rows`; returns its parameters."""
    model = copy.deepcopy(s["model"])
    # SGD with momentum: its update is linear in the gradient. (AdamW divides by sqrt(v), which turns the
    # round-off noise of gradients that are exactly zero in theory, e.g. attention key biases, into full steps.)
    opt = torch.optim.SGD(model.parameters(), lr=0.05, momentum=0.9)
    cfg = TrainConfig(vel_weight=1.0, contact_weight=1.0)
    feat_w = torch.ones(model.cfg.layout.dim)
    feat_w[: model.cfg.layout.joints.start] = 3.0
    foot = FootContactLoss(model.cfg.layout, s["norm"], s["skeleton"], "cpu")
    draws = tuple(d[rows] for d in s["draws"])
    for _ in range(steps):
        train_step(model, opt, CosineSchedule(1000), s["x"][rows], s["c"][rows], cfg, feat_w, foot,
                   s["contacts"][rows], draws, reducer)
    return {k: v.detach().clone() for k, v in model.named_parameters()}


def _rank(rank: int, port: int, s: dict, out: str) -> None:
    torch.set_num_threads(1)
    init_rank(rank, 2, port, cuda=False)
    try:
        half = B // 2
        params = _step(s, slice(rank * half, (rank + 1) * half), Dist(rank, 2))
        torch.save(params, os.path.join(out, f"rank{rank}.pt"))
    except BaseException:
        leave(False)
        raise
    exit_rank()


def test_averaged_update_equals_single_process_update_on_concatenated_batch(corpus: list, tmp_path) -> None:
    """Two gloo ranks on halves of a batch (with the contact term) step exactly as one process on all of it."""
    s = _setup(corpus)
    assert 0 < int(FootContactLoss.stance_count(s["contacts"][:4])) != int(FootContactLoss.stance_count(
        s["contacts"][4:]))  # unequal stance counts: a per-rank normaliser would break the equality
    mp.spawn(_rank, args=(free_port(), s, str(tmp_path)), nprocs=2, join=True)
    r0, r1 = (torch.load(tmp_path / f"rank{r}.pt") for r in (0, 1))
    full = _step(s, slice(0, B))
    half = _step(s, slice(0, B // 2))  # what one rank would do alone: must differ
    before = {k: v.detach() for k, v in s["model"].named_parameters()}
    for k in full:
        assert torch.equal(r0[k], r1[k]), k  # the ranks stay identical
        torch.testing.assert_close(r0[k], full[k], rtol=1e-5, atol=2e-6)
    moved = sum(float((full[k] - before[k]).abs().sum()) for k in full)
    off = sum(float((half[k] - full[k]).abs().sum()) for k in full)
    assert moved > 1e-2 and off > 1e-3 * moved  # the steps did something, and half a batch is not the same


def test_two_rank_checkpoint_resumes_on_one_rank(tmp_path, capsys) -> None:
    """A 2-rank run's checkpoint (written by rank 0 alone) continues on 1 rank from the same step and state."""
    out = str(tmp_path / "run")
    assert main([*TINY, "--nproc", "2", "--max-steps", "4", "--out", out]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["step"] == 4 and summary["nproc"] == 2
    st = torch.load(os.path.join(out, "train_state.pt"), weights_only=False)
    assert st["step"] == 4 and st["meta"]["nproc"] == 2
    assert not [f for f in os.listdir(out) if ".tmp" in f]  # atomic writes, one writer
    with open(os.path.join(out, "train_log.csv")) as f:
        assert [ln.split(",")[0] for ln in f.read().splitlines()[1:]] == ["1", "2", "3", "4"]  # rank 0 logs once
    assert main([*TINY, "--nproc", "1", "--max-steps", "6", "--resume", "--out", out]) == 0
    st2 = torch.load(os.path.join(out, "train_state.pt"), weights_only=False)
    assert st2["step"] == 6 and st2["meta"]["nproc"] == 1 and len(st2["meta"]["history"]) == 2
    # the optimiser state came along: AdamW has counted all 6 steps of both invocations
    assert {int(v["step"]) for v in st2["opt"]["state"].values()} == {6}
    # and the weights continued from the 2-rank ones (two small steps away, not a fresh initialisation)
    drift = max(float((st2["model"][k] - st["model"][k]).abs().max()) for k in st["model"])
    fresh = MotionDenoiser(DiffusionConfig(**st["config"])).state_dict()
    assert drift < 0.5 * max(float((fresh[k] - st["model"][k]).abs().max()) for k in st["model"])


def test_a_dying_rank_stops_the_job_with_an_error(tmp_path, monkeypatch, capsys) -> None:
    """Rank 1 exiting abruptly after step 2 ends the whole run with exit code 3 and a message naming it."""
    monkeypatch.setenv("WARP_BOXLOCO_DIE_AT", "1:2")
    out = str(tmp_path / "run")
    assert main([*TINY, "--nproc", "2", "--max-steps", "50", "--out", out]) == 3
    assert "rank 1 of 2 died (exit code 17)" in capsys.readouterr().err


def test_nproc_must_divide_the_batch(capsys) -> None:
    """--batch-size not divisible by --nproc is an error before any process starts."""
    assert main([*TINY, "--nproc", "3", "--max-steps", "1", "--out", "/nonexistent/x"]) == 2
    assert "not divisible" in capsys.readouterr().err


@pytest.mark.parametrize("nproc", [0])
def test_nproc_must_be_positive(nproc: int, capsys) -> None:
    """--nproc 0 is rejected with a message."""
    assert main([*TINY, "--nproc", str(nproc)]) == 2
    assert "--nproc" in capsys.readouterr().err
