"""Training entry point: resume reproduces the schedule, clear errors, subprocess smoke run."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
import torch
from tiny_run import tiny_walk

from training import checkpoint as ckpt
from training.run import main

TINY = tiny_walk()


def _run(args: list[str]) -> None:
    assert main(TINY + args) == 0


def test_resume_continues_bit_for_bit(tmp_path):
    """4 iterations equal 2 iterations plus a resumed 2: weights, optimiser, normaliser and env state."""
    a, b = tmp_path / "a", tmp_path / "b"
    _run(["--iterations", "4", "--out", str(a)])
    _run(["--iterations", "2", "--out", str(b)])
    half = ckpt.load(b / "checkpoint.pt", "walk")
    _run(["--iterations", "2", "--out", str(b), "--resume", str(b / "checkpoint.pt")])
    sa, sb = ckpt.load(a / "checkpoint.pt", "walk"), ckpt.load(b / "checkpoint.pt", "walk")
    assert sa["iteration"] == sb["iteration"] == 4 and half["iteration"] == 2
    for k, v in sa["policy"].items():
        assert torch.equal(v, sb["policy"][k]), k
    assert not torch.equal(sa["policy"]["actor.layers.0.weight"], half["policy"]["actor.layers.0.weight"])
    for k, v in sa["normalizer"].items():
        assert torch.equal(v, sb["normalizer"][k]), k
    wa, wb = ckpt.load(a / "worlds.pt", "walk"), ckpt.load(b / "worlds.pt", "walk")
    assert wa["iteration"] == wb["iteration"] == 4 and "warm.con_prev_lambda" in wa["worlds"][0]
    for k, v in wa["worlds"][0].items():
        assert torch.equal(v, wb["worlds"][0][k]), k
    assert torch.equal(sa["ranks"][0]["env"]["counts"], sb["ranks"][0]["env"]["counts"])
    ea, eb = sa["ppo"]["actor_opt"]["state"], sb["ppo"]["actor_opt"]["state"]
    assert all(torch.equal(ea[i]["exp_avg"], eb[i]["exp_avg"]) for i in ea)
    rows = (b / "log.csv").read_text().strip().splitlines()
    assert len(rows) == 5 and rows[-1].startswith("4,")  # header + 4 iterations, appended on resume


def test_new_run_into_an_earlier_runs_folder_keeps_that_run(tmp_path, capsys):
    """A run without --resume into a folder that holds a run moves that run to <out>.1 untouched (it used to
    overwrite its checkpoint and append rows from iteration 1 to its log), and says so."""
    out = tmp_path / "walk"
    _run(["--iterations", "2", "--out", str(out)])
    log_before = (out / "log.csv").read_text()
    _run(["--iterations", "1", "--out", str(out)])
    assert "held an earlier run" in capsys.readouterr().err
    earlier = tmp_path / "walk.1"
    assert ckpt.load(earlier / "checkpoint.pt", "walk")["iteration"] == 2
    assert (earlier / "log.csv").read_text() == log_before
    assert ckpt.load(out / "checkpoint.pt", "walk")["iteration"] == 1
    rows = (out / "log.csv").read_text().strip().splitlines()
    assert len(rows) == 2 and rows[-1].startswith("1,")
    _run(["--iterations", "1", "--out", str(out)])  # and again: the next free name
    assert (tmp_path / "walk.2" / "checkpoint.pt").exists() and (tmp_path / "walk.1" / "checkpoint.pt").exists()


def test_set_aside_earlier_run_markers_and_working_directory(tmp_path, monkeypatch):
    """Only a folder holding one of the run's files moves (the diffusion trainer's are diffusion.pt,
    train_state.pt, train_log.csv); the working directory itself is refused rather than renamed."""
    out = tmp_path / "diffusion"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    markers = ("diffusion.pt", "train_state.pt", "train_log.csv")
    assert ckpt.set_aside_earlier_run(out, markers) is None and (out / "notes.txt").exists()
    (out / "train_log.csv").write_text("step\n1\n")
    assert ckpt.set_aside_earlier_run(out, markers) == tmp_path / "diffusion.1"
    assert not out.exists() and (tmp_path / "diffusion.1" / "notes.txt").read_text() == "mine"
    monkeypatch.chdir(tmp_path / "diffusion.1")
    with pytest.raises(ckpt.CheckpointError, match="holds an earlier run"):
        ckpt.set_aside_earlier_run(".", markers)


def test_policy_average_follows_its_warm_up_rule_resumes_and_loads(tmp_path, capsys):
    """--policy-ema 0.9: after update n the average is d_n * average + (1 - d_n) * weights with d_n =
    min(0.9, n / (9 + n)) (hand rule), from the initial weights; a resume continues the policy_ema.pt beside its
    checkpoint and one without it starts anew; the log's kl_target column follows the annealed target (0.02 at
    iteration 1, 0.002 from 2 on)."""
    ema = ["--policy-ema", "0.9", "--ppo.desired-kl-final", "0.002", "--ppo.kl-anneal-start", "1",
           "--ppo.kl-anneal-end", "2"]
    out = tmp_path / "r"
    resume = ["--iterations", "1", "--out", str(out), "--resume", str(out / "checkpoint.pt")]
    _run([*ema, "--iterations", "0", "--out", str(out)])
    w0 = ckpt.load(out / "checkpoint.pt", "walk")["policy"]
    _run([*ema, "--iterations", "1", "--out", str(out)])
    w1, e1 = ckpt.load(out / "checkpoint.pt", "walk")["policy"], ckpt.load(out / "policy_ema.pt", "walk")
    _run(resume)
    w2, e2 = ckpt.load(out / "checkpoint.pt", "walk")["policy"], ckpt.load(out / "policy_ema.pt", "walk")
    (out / "policy_ema.pt").unlink()
    _run(resume)
    w3, e3 = ckpt.load(out / "checkpoint.pt", "walk")["policy"], ckpt.load(out / "policy_ema.pt", "walk")
    assert "no policy_ema.pt of iteration 2" in capsys.readouterr().err
    assert [e["ema"] for e in (e1, e2, e3)] == [{"decay": 0.9, "updates": n} for n in (1, 2, 1)]
    assert [e["iteration"] for e in (e1, e2, e3)] == [1, 2, 3]
    d1, d2 = 1.0 / 10.0, 2.0 / 11.0
    for k, v in w0.items():
        a1 = d1 * v.double() + (1 - d1) * w1[k].double()
        a2 = d2 * a1 + (1 - d2) * w2[k].double()
        a3 = d1 * w2[k].double() + (1 - d1) * w3[k].double()  # started anew at the resumed weights
        for avg, e in ((a1, e1), (a2, e2), (a3, e3)):
            torch.testing.assert_close(e["policy"][k].double(), avg, rtol=1e-5, atol=1e-7, msg=k)
    assert not torch.equal(e2["policy"]["actor.layers.0.weight"], w2["actor.layers.0.weight"])
    rows = (out / "log.csv").read_text().strip().splitlines()
    col = rows[0].split(",").index("kl_target")
    assert [float(r.split(",")[col]) for r in rows[1:]] == pytest.approx([0.02, 0.002, 0.002], rel=1e-12)


def test_init_warm_starts_another_world_count(tmp_path, capsys):
    """--init: a new schedule at another world count from a checkpoint's weights, optimisers and sampler;
    settings the command line leaves unset come from the checkpoint; the counters continue."""
    a, b = tmp_path / "a", tmp_path / "b"
    _run(["--iterations", "2", "--out", str(a), "--ppo.lr", "1e-4"])
    src = ckpt.load(a / "checkpoint.pt", "walk")
    # no --ppo.lr here: the checkpoint's 1e-4 must win over the default; 8 worlds instead of 4
    assert main(tiny_walk({"--nworld": "8"}) + ["--iterations", "0",
                "--out", str(b), "--init", str(a / "checkpoint.pt")]) == 0
    warm = ckpt.load(b / "checkpoint.pt", "walk")
    assert warm["config"]["nworld"] == 8 and warm["config"]["ppo"]["lr"] == 1e-4
    assert warm["config"]["init"] == str(a / "checkpoint.pt") and warm["config"]["resume"] is None
    assert warm["iteration"] == 2 and warm["env_steps"] == src["env_steps"]
    for k, v in src["policy"].items():
        assert torch.equal(v, warm["policy"][k]), k
    for k, v in src["normalizer"].items():
        assert torch.equal(v, warm["normalizer"][k]), k
    assert torch.equal(src["ranks"][0]["env"]["counts"], warm["ranks"][0]["env"]["counts"])
    assert warm["ranks"][0]["env"]["nworld"] == 8
    ea, eb = src["ppo"]["actor_opt"]["state"], warm["ppo"]["actor_opt"]["state"]
    assert all(torch.equal(ea[i]["exp_avg"], eb[i]["exp_avg"]) for i in ea)
    # and it trains on from there
    assert main(tiny_walk({"--nworld": "8"}) + ["--iterations", "1",
                "--out", str(tmp_path / "c"), "--init", str(a / "checkpoint.pt")]) == 0
    assert ckpt.load(tmp_path / "c" / "checkpoint.pt", "walk")["iteration"] == 3
    # --init onto another corpus (diffusion-generated clips added): same weights, a fresh sampler
    assert main(TINY + ["--iterations", "1", "--out", str(tmp_path / "d"), "--init", str(a / "checkpoint.pt"),
                "--diffusion-minutes", "0.2"]) == 0
    other = ckpt.load(tmp_path / "d" / "checkpoint.pt", "walk")
    assert other["config"]["diffusion_minutes"] == 0.2 and other["iteration"] == 3
    assert other["ranks"][0]["env"]["counts"].shape != src["ranks"][0]["env"]["counts"].shape
    # --init from a policy file (no optimiser state): fresh optimisers, the actor's rate at the adaptive floor
    assert main(TINY + ["--iterations", "0", "--out", str(tmp_path / "e"), "--init", str(a / "policy.pt")]) == 0
    assert "holds no optimiser state" in capsys.readouterr().err
    fresh = ckpt.load(tmp_path / "e" / "checkpoint.pt", "walk")
    assert float(fresh["ppo"]["actor_opt"]["param_groups"][0]["lr"]) == 1e-5 and not fresh["ppo"]["actor_opt"]["state"]
    assert float(fresh["ppo"]["critic_opt"]["param_groups"][0]["lr"]) == warm["config"]["ppo"]["value_lr"]
    for k, v in torch.load(a / "policy.pt", weights_only=False)["policy"].items():
        assert torch.equal(v, fresh["policy"][k]), k
    # --init with --resume is refused, with a clear message
    with pytest.raises(SystemExit) as exit_info:  # the parser's usage error
        main(TINY + ["--init", str(a / "checkpoint.pt"), "--resume", str(a / "checkpoint.pt")])
    assert exit_info.value.code == 2 and "--init and --resume exclude each other" in capsys.readouterr().err


def test_init_with_lookahead_widens_the_networks_and_keeps_their_outputs(tmp_path, capsys):
    """--init with --env.lookahead-points: the checkpoint's networks, normaliser and optimiser moments grown to
    the wider observation, the new inputs' weights zero, so actor and critic compute what they did; it trains on.
    A resume cannot change the observation."""
    from training.eval import load_policy

    a, b = tmp_path / "a", tmp_path / "b"
    _run(["--iterations", "2", "--out", str(a)])
    assert main(TINY + ["--iterations", "0", "--out", str(b), "--init", str(a / "checkpoint.pt"),
                "--env.lookahead-points", "2"]) == 0
    assert "the new inputs' weights start at zero" in capsys.readouterr().err
    src, warm = ckpt.load(a / "checkpoint.pt", "walk"), ckpt.load(b / "checkpoint.pt", "walk")
    n0, n1 = src["nobs"], warm["nobs"]
    assert n1 == n0 + 8 and warm["config"]["env"]["lookahead_points"] == 2
    w0, w1 = src["policy"]["actor.layers.0.weight"], warm["policy"]["actor.layers.0.weight"]
    assert torch.equal(w1[:, :n0], w0) and not w1[:, n0:].any()
    assert torch.equal(warm["normalizer"]["var"][n0:], torch.ones(8, dtype=torch.float64))
    moments = warm["ppo"]["actor_opt"]["state"]
    assert any(v["exp_avg"].shape[-2:] == w1.shape[-2:] for v in moments.values())
    _, pa, na, _ = load_policy(str(a / "policy.pt"), "cpu")
    _, pb, nb, _ = load_policy(str(b / "policy.pt"), "cpu")
    g = torch.Generator().manual_seed(0)
    x = torch.randn(5, n0, generator=g)
    x1 = torch.cat([x, torch.randn(5, 8, generator=g)], 1)  # anything in the new slots
    with torch.no_grad():
        torch.testing.assert_close(pb.actor(nb(x1)), pa.actor(na(x)), rtol=0, atol=1e-6)
        torch.testing.assert_close(pb.critic(nb(x1)), pa.critic(na(x)), rtol=0, atol=1e-5)
    _run(["--iterations", "1", "--out", str(tmp_path / "c"), "--init", str(a / "checkpoint.pt"),
          "--env.lookahead-points", "2"])
    trained = ckpt.load(tmp_path / "c" / "checkpoint.pt", "walk")
    assert trained["iteration"] == 3 and trained["policy"]["actor.layers.0.weight"][:, n0:].any()
    assert main(TINY + ["--resume", str(a / "checkpoint.pt"), "--env.lookahead-points", "2"]) == 2
    assert "lookahead_points" in capsys.readouterr().err
    # widening fills the observation axis only: a wider network besides is still a clear mismatch
    assert main(tiny_walk({"--net.expert-hidden": "32"}) + ["--iterations", "0", "--out", str(tmp_path / "e"),
                "--init", str(a / "checkpoint.pt"), "--env.lookahead-points", "2"]) == 2
    assert "network does not match the config" in capsys.readouterr().err


def test_bad_checkpoints_and_configs_give_clear_errors(tmp_path, capsys):
    """Corrupt file, foreign task and a conflicting config each end with one clear error line (exit 2)."""
    out = tmp_path / "r"
    _run(["--iterations", "1", "--out", str(out)])
    bad = tmp_path / "corrupt.pt"
    bad.write_bytes(b"not a zip file at all")
    assert main(TINY + ["--resume", str(bad)]) == 2
    assert "corrupt.pt: not a readable checkpoint" in capsys.readouterr().err
    with pytest.raises(ckpt.CheckpointError, match="task 'walk', expected 'diffusion'"):
        ckpt.load(out / "checkpoint.pt", "diffusion")
    assert main([*TINY, "--resume", str(out / "checkpoint.pt"), "--net.num-experts", "3"]) == 2
    err = capsys.readouterr().err
    assert "net.num_experts: checkpoint 2, command line 3" in err
    # a checkpoint whose tensors do not fit the network
    state = ckpt.load(out / "checkpoint.pt", "walk")
    state["policy"]["actor.layers.0.weight"] = state["policy"]["actor.layers.0.weight"][:, :5]
    ckpt.save_atomic({k: v for k, v in state.items() if k != "format"}, tmp_path / "shrunk.pt")
    assert (
        main([*TINY, "--resume", str(tmp_path / "shrunk.pt"), "--iterations", "1", "--out", str(tmp_path / "s")]) == 2
    )
    assert "network does not match the config" in capsys.readouterr().err
    assert not list(out.glob("*.tmp"))


def test_unknown_task_and_missing_cuda(capsys):
    """An unknown task and --device cuda without CUDA are reported as errors, not tracebacks."""
    assert main(["--task", "dance"]) == 2
    assert "unknown task 'dance'" in capsys.readouterr().err
    if not torch.cuda.is_available():
        assert main([*TINY, "--device", "cuda", "--iterations", "1"]) == 2
        assert "CUDA is not available" in capsys.readouterr().err


def test_smoke_subprocess(tmp_path):
    """`python -m training.run` with a tiny budget exits 0, prints JSON last and writes its files."""
    out = tmp_path / "smoke"
    args = tiny_walk(usd=True)
    proc = subprocess.run(
        [sys.executable, "-m", "training.run", *args, "--iterations", "2", "--out", str(out), "--usd-seconds", "0.5"],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=os.path.dirname(os.path.dirname(os.path.dirname(__file__))),
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summary["iterations"] == 2 and summary["env_steps"] == 2 * 4 * 4
    for name in ("checkpoint.pt", "policy.pt", "log.csv", "config.json"):
        assert (out / name).is_file(), name
    assert summary["checkpoint_bytes"] == (out / "checkpoint.pt").stat().st_size


def test_sigterm_stops_after_the_iteration_and_saves(tmp_path):
    """A SIGTERM (a scheduler's, `timeout`'s) mid-run: exit 0 with a checkpoint of the last logged iteration."""
    import signal
    import time

    out = tmp_path / "term"
    proc = subprocess.Popen(
        [sys.executable, "-m", "training.run", *TINY, "--iterations", "100000", "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=os.path.dirname(os.path.dirname(os.path.dirname(__file__))),
    )
    log = out / "log.csv"
    deadline = time.monotonic() + 240
    try:
        while not (log.is_file() and len(log.read_text().splitlines()) >= 3):  # header + 2 iterations
            assert proc.poll() is None and time.monotonic() < deadline, "the run did not start"
            time.sleep(0.2)
        proc.send_signal(signal.SIGTERM)
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode == 0, stderr[-2000:]
    assert "stopped by SIGTERM" in stderr
    summary = json.loads(stdout.strip().splitlines()[-1])
    last = int(log.read_text().strip().splitlines()[-1].split(",")[0])
    saved = ckpt.load(out / "checkpoint.pt", "walk")["iteration"]
    assert summary["iterations"] == saved == last and 2 <= last < 100000


def test_argparse_fallback_parses_like_tyro():
    """Without tyro (the GPU box) the argparse fallback builds the same config tyro does from the same flags."""
    import tyro

    from training.config import RunConfig, _argparse_cli

    args = [
        "--device",
        "cuda",
        "--nworld",
        "4096",
        "--minutes",
        "7.5",
        "--no-usd",
        "--resume",
        "None",
        "--ppo.num-steps",
        "16",
        "--ppo.value-lr",
        "None",
        "--net.expert-hidden",
        "64",
        "64",
        "--net.learn-std",
        "--env.policy-hz",
        "60",
        "--corpus",
        "data/c",
    ]
    assert _argparse_cli(RunConfig, args, "p", "d") == tyro.cli(RunConfig, args=args)
    assert _argparse_cli(RunConfig, [], "p", "d") == RunConfig()


def test_resume_of_a_checkpoint_that_predates_a_field():
    """A config field missing from an older checkpoint takes the command line's value; set fields still conflict."""
    saved = {"nworld": 4, "env": {"k_joint": 3.0}}
    current = {"nworld": 4, "env": {"k_joint": 3.0, "gain_scale": 2.0}}
    defaults = {"nworld": 32, "env": {"k_joint": 3.0, "gain_scale": 2.0}}
    merged = ckpt.check_config("old.pt", saved, current, defaults, frozenset())
    assert merged == {"nworld": 4, "env": {"k_joint": 3.0, "gain_scale": 2.0}}
    with pytest.raises(ckpt.CheckpointError, match="env.k_joint: checkpoint 3.0, command line 2.0"):
        ckpt.check_config("old.pt", saved, {"nworld": 4, "env": {"k_joint": 2.0}}, defaults, frozenset())


def test_bench_compares_the_nproc1_path():
    """training.bench --compare-nproc1 times the plain loop and a one-rank process group side by side."""
    from training.bench import BenchConfig, run

    res = run(
        BenchConfig(nworld=2, iterations=1, env_steps=2, num_steps=4, num_minibatches=2, compare_nproc1=True, repeats=1)
    )
    for k in ("plain_env_steps_per_second", "nproc1_env_steps_per_second", "physics_only_env_steps_per_second"):
        assert res[k] > 0
    # the per-phase breakdown and the op counts of a fused control step (one torch op: the action copy)
    phases = res["phase_ms_per_iteration"]
    assert {"physics", "env_reward_obs_reset", "policy_inference", "gae", "update"} <= set(phases)
    assert sum(phases.values()) <= res["profiled_iteration_ms"] * 1.01
    assert res["ops_per_env_step"]["torch_ops"] == 1 and res["contacts_per_world"] >= 0.0
    ratio = res["nproc1_env_steps_per_second"] / res["plain_env_steps_per_second"]
    assert res["nproc1_ratio"] == pytest.approx(ratio, rel=1e-2)  # the rates are rounded to 0.1
    import torch.distributed as tdist

    assert not tdist.is_initialized()  # the bench cleans up its process group


def test_cpu_profile_fills_only_unset_fields_of_fresh_cpu_runs():
    """The CPU profile applies to a fresh --device cpu run, yields to flags that name its fields, and leaves
    CUDA runs and resumed runs (which take the checkpoint's values) on the plain defaults."""
    from training.config import CPU_PROFILE, RunConfig, apply_cpu_profile
    from training.run import parse_walk

    cfg, _ = parse_walk([])
    assert cfg.ppo.std_lr == CPU_PROFILE["ppo.std_lr"] and cfg.ppo.min_log_std == CPU_PROFILE["ppo.min_log_std"]
    cfg, _ = parse_walk(["--ppo.std-lr", "1e-4", "--ppo.min_log_std=None"])
    assert cfg.ppo.std_lr == 1e-4 and cfg.ppo.min_log_std is None
    cfg, _ = parse_walk(["--device", "cuda"])
    assert cfg.ppo.std_lr is None and cfg.ppo.min_log_std is None
    plain = RunConfig(resume="x.pt")
    assert apply_cpu_profile(plain, []) == plain


def test_trains_on_a_folder_of_the_users_bvh_files(tmp_path):
    """`--corpus DIR` with plain BVH files (no index.json): the run samples them as reference clips."""
    from warp_boxloco.motion.bvh import write_bvh
    from warp_boxloco.motion.synth import synthesize_clip

    clips = tmp_path / "mocap"
    clips.mkdir()
    for i in range(2):
        write_bvh(synthesize_clip(12.0, 40 + i), clips / f"take_{i}.bvh")
    out = tmp_path / "o"
    assert main([*tiny_walk({"--corpus": str(clips)}), "--iterations", "1", "--out", str(out)]) == 0
    state = ckpt.load(out / "checkpoint.pt", "walk")
    assert state["iteration"] == 1 and state["corpus"]["path"] == str(clips)
