"""Training run and evaluation entry points: checkpoints, resume, CSV log, metadata, report keys, plot."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys

import pytest
import torch

from training.diffusion import evaluate
from training.diffusion.longform import MotionGenerator
from training.diffusion.train import TrainConfig, parse_args, train

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))


def test_train_checkpoint_resume_and_log(corpus, tmp_path):
    """Training writes an atomic checkpoint with command/corpus metadata, resumes its step count and appends the log."""
    cfg = TrainConfig(max_steps=12, minutes=2.0, batch_size=8, d_model=32, n_layer=1, n_head=2, out=str(tmp_path),
                      log_every=4, corpus_seed=3, corpus_minutes=1.0)
    s1 = train(cfg, corpus, "python -m training.run --task diffusion --max-steps 12")
    assert s1["step"] == 12
    ck = torch.load(tmp_path / "diffusion.pt", weights_only=False)
    assert ck["meta"]["command"].endswith("--max-steps 12") and ck["meta"]["corpus_seed"] == 3
    assert ck["meta"]["step"] == 12 and os.path.getsize(tmp_path / "diffusion.pt") < 16 * 2**20
    assert not [f for f in os.listdir(tmp_path) if ".tmp" in f]  # temporaries were renamed away
    cfg.resume, cfg.max_steps = True, 20
    s2 = train(cfg, corpus, "resume")
    assert s2["step"] == 20 and s2["steps_this_run"] == 8
    hist = torch.load(tmp_path / "diffusion.pt", weights_only=False)["meta"]["history"]
    assert hist == ["python -m training.run --task diffusion --max-steps 12", "resume"]  # every invocation kept
    with open(tmp_path / "train_log.csv") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["step"]) for r in rows] == [4, 8, 12, 16, 20]
    gen = MotionGenerator.load(str(tmp_path / "diffusion.pt"))
    assert gen.cfg.d_model == 32 and gen.limits.dx_max > 0.5  # limits come from the corpus, which walks > 1 m/s


def test_parse_args_flags():
    """Flags are the kebab-case field names, booleans get --no- forms."""
    cfg = parse_args(["--device", "cpu", "--minutes", "0.5", "--no-mirror", "--resume", "--d-model", "64"])
    assert cfg.minutes == 0.5 and not cfg.mirror and cfg.resume and cfg.d_model == 64 and cfg.bidirectional


NO_WARP = """
import sys, importlib.abc
class NoWarp(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path, target=None):
        if name == "warp" or name.startswith("warp."):
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
sys.meta_path.insert(0, NoWarp())
from training.run import main as run_main
from training.diffusion.evaluate import main as eval_main
n = sys.argv.index("--eval")
rc = run_main(sys.argv[1:n])
print("EVAL", flush=True)
sys.exit(rc or eval_main(sys.argv[n + 1:]))
"""


def test_cli_train_then_evaluate_without_warp(tmp_path):
    """`training.run --task diffusion` then the evaluation run with warp unimportable (as on the GPU box) and
    write diffusion.json with exactly the issue's keys plus the Fig. 11 plot."""
    out, rep_dir = tmp_path / "run", tmp_path / "reports"
    train_args = ["--task", "diffusion", "--max-steps", "5", "--minutes", "1", "--batch-size", "8", "--d-model", "32",
                  "--n-layer", "1", "--n-head", "2", "--corpus-minutes", "0.5", "--out", str(out)]
    eval_args = ["--checkpoint", str(out / "diffusion.pt"), "--n", "3", "--steps", "2", "--no-extras",
                 "--ref-minutes", "0.5", "--device", "cpu", "--out-dir", str(rep_dir), "--json"]
    env = dict(os.environ, PYTHONPATH=ROOT, OMP_NUM_THREADS="1")
    res = subprocess.run([sys.executable, "-c", NO_WARP, *train_args, "--eval", *eval_args], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    lines = res.stdout.strip().splitlines()
    assert json.loads(lines[lines.index("EVAL") - 1])["step"] == 5
    assert "warp" not in json.loads(lines[-1])["device"]
    rep = json.loads((rep_dir / "diffusion.json").read_text())
    assert set(rep) == {"waypoint_error_m", "heading_error_deg", "foot_skate_cm_s", "joint_limit_violations",
                        "seconds_per_10s_motion", "command", "commit", "device"}
    for key in ("waypoint_error_m", "heading_error_deg"):
        assert set(rep[key]) == {"bidirectional", "egocentric"}
        assert all(set(v) == {"mean", "p95"} for v in rep[key].values())
    assert set(rep["seconds_per_10s_motion"]) == {"cpu", "cuda"} and rep["seconds_per_10s_motion"]["cpu"] > 0
    assert (rep_dir / "diffusion_fig11.png").stat().st_size > 10_000
    extra = json.loads((rep_dir / "diffusion_extra.json").read_text())  # the raw model's numbers beside the cleaned
    for key in ("foot_skate_raw_cm_s", "foot_skate_weighted_raw_2p5cm_cm_s", "seams_joint", "seams_joint_raw",
                "joint_limit_violations_raw", "foot_cleanup", "cpu_seconds_raw_model"):
        assert extra[key] is not None, key
    assert evaluate.main(["--checkpoint", str(tmp_path / "missing.pt")]) == 2


def test_egocentric_only_model_evaluates_against_bidirectional(corpus, tmp_path):
    """An egocentric-only model (--no-bidirectional) has no goal-centric features and is evaluated as the ablation."""
    common = dict(max_steps=3, minutes=1.0, batch_size=8, d_model=32, n_layer=1, n_head=2, log_every=100)
    train(TrainConfig(out=str(tmp_path / "bi"), **common), corpus, "bi")
    train(TrainConfig(out=str(tmp_path / "ego"), bidirectional=False, **common), corpus, "ego")
    bi, ego = (MotionGenerator.load(str(tmp_path / n / "diffusion.pt")) for n in ("bi", "ego"))
    assert ego.layout.dim == bi.layout.dim - 9
    rep, extra, per = evaluate.evaluate(bi, corpus, n=2, steps=2, ego_gen=ego, extras=False)
    assert set(per) == {"bidirectional", "egocentric"} and len(per["egocentric"]["pos_m"]) == 2
    assert extra["waypoints_per_trajectory"] == 20


def test_load_rejects_missing_and_foreign_checkpoints(tmp_path):
    """Loading a missing file or a checkpoint of something else fails with an error naming the file."""
    import pytest

    with pytest.raises(FileNotFoundError, match="nope.pt"):
        MotionGenerator.load(str(tmp_path / "nope.pt"))
    torch.save({"actor": {}}, tmp_path / "policy.pt")
    with pytest.raises(ValueError, match="policy.pt: not a diffusion checkpoint"):
        MotionGenerator.load(str(tmp_path / "policy.pt"))
    # a text file torch.load misreads as a legacy tar/zip (it raises a bare ValueError of its own)
    (tmp_path / "notes.pt").write_text("garbage\n")
    with pytest.raises(ValueError, match=r"notes\.pt: not a readable diffusion checkpoint"):
        MotionGenerator.load(str(tmp_path / "notes.pt"))
    # the right entries, another model's weights: named, not a state_dict traceback
    from training.diffusion.longform import DEFAULT_CHECKPOINT

    ckpt = torch.load(DEFAULT_CHECKPOINT, map_location="cpu", weights_only=False)
    ckpt["model"] = {k: v[..., :1] if v.ndim else v for k, v in ckpt["model"].items()}
    torch.save(ckpt, tmp_path / "other.pt")
    with pytest.raises(ValueError, match=r"other\.pt: diffusion checkpoint does not match this model \(RuntimeError"):
        MotionGenerator.load(str(tmp_path / "other.pt"))


def test_cli_reports_bad_corpus_and_documents_flags(tmp_path, capsys):
    """A missing corpus folder gives exit code 2 and a one-line error naming it; --help shows the field docs."""
    import pytest

    from training.diffusion.train import main

    assert main(["--corpus-dir", str(tmp_path / "none"), "--max-steps", "1", "--out", str(tmp_path)]) == 2
    assert str(tmp_path / "none") in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--help"])
    assert "Weight of the foot-contact loss" in capsys.readouterr().out


def test_weighted_foot_skate_of_a_sliding_flat_foot():
    """A flat foot sliding at 0.3 m/s scores 30 cm/s on the ground, 30 (2 - sqrt 2) at half of 2.5 cm, 0 above."""
    import numpy as np

    from training.diffusion.motion_data import motion

    t, v, sole = 12, 0.3, 0.045  # sole 4.5 cm below the ankle bodies' frames at the rest pose with root z = 1
    clip = motion().MotionClip
    jq = np.tile([1.0, 0.0, 0.0, 0.0], (t, 19, 1))
    rq = np.tile([1.0, 0.0, 0.0, 0.0], (t, 1))

    def at(h: float):
        pos = np.column_stack([v * np.arange(t) / 30.0, np.zeros(t), np.full(t, 1.0 - sole + h)])
        return clip(fps=30.0, root_pos=pos, root_quat=rq, joint_quat=jq)

    xpos, _ = at(0.0).fk()
    b = at(0.0).skeleton.index("lankle") + 1
    pos, half = at(0.0).skeleton.boxes[b]
    assert abs(xpos[0, b, 2] + pos[2] - half[2]) < 1e-9  # the sole really is on the ground at h = 0
    assert evaluate.foot_skate_weighted([at(0.0)]) == pytest.approx(30.0, rel=1e-6)
    assert evaluate.foot_skate_weighted([at(0.0125)]) == pytest.approx(30.0 * (2 - 2**0.5), rel=1e-6)
    assert evaluate.foot_skate_weighted([at(0.03)]) == 0.0
    # the project metric counts only corners within 1 cm: all of them at 0.5 cm, at full speed
    assert evaluate.foot_skate([at(0.005)]) == pytest.approx(30.0, rel=1e-6)
