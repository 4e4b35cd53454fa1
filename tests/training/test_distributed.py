"""Data-parallel PPO on torch.distributed (gloo, 2 CPU processes)."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys

import pytest
import torch
import torch.multiprocessing as mp
from tiny_run import tiny_walk

from training import checkpoint as ckpt
from training.distributed import Dist, exit_rank, free_port
from training.moe import ActorCritic, MoEConfig
from training.ppo import PPO, PPOConfig
from training.run import main

T, N, NOBS, NACT = 4, 8, 6, 3
PCFG = PPOConfig(num_steps=T, num_epochs=1, num_minibatches=1, normalize_advantages=False, schedule="fixed", lr=1e-2)


def _data() -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(123)
    return {
        "obs": torch.randn(T, N, NOBS, generator=g),
        "actions": torch.rand(T, N, NACT, generator=g) * 2 - 1,
        "rewards": torch.randn(T, N, generator=g),
        "dones": (torch.rand(T, N, generator=g) < 0.2).float(),
        "last": torch.randn(N, NOBS, generator=g),
    }


def _update(ppo: PPO, d: dict[str, torch.Tensor], cols: slice) -> None:
    s = ppo.storage
    with torch.no_grad():
        for t in range(T):
            obs = d["obs"][t, cols]
            mean, value = ppo.policy(obs)
            s.add(
                obs,
                mean,
                d["actions"][t, cols],
                ppo.policy.log_prob(mean, d["actions"][t, cols]) + 0.05,
                value,
                d["rewards"][t, cols],
                d["dones"][t, cols],
            )
    ppo.compute_returns(d["last"][cols])
    ppo.update()


def _policy() -> ActorCritic:
    torch.manual_seed(0)
    return ActorCritic(NOBS, NACT, MoEConfig(num_experts=2, expert_hidden=(8,), gate_hidden=(8,), init_log_std=-1.0))


def _rank(rank: int, port: int, path: str, cfg: PPOConfig) -> None:
    import torch.distributed as tdist

    tdist.init_process_group("gloo", init_method=f"tcp://127.0.0.1:{port}", rank=rank, world_size=2)
    dist = Dist(rank, 2)
    ppo = PPO(_policy(), cfg, nworld=N // 2, device="cpu")
    ppo.grad_reduce, ppo.world_size = dist.average_grads, 2
    _update(ppo, _data(), slice(rank * N // 2, (rank + 1) * N // 2))
    if rank == 0:
        torch.save({"policy": ppo.policy.state_dict(), "lr": ppo.lr}, path)
    exit_rank()


# the adaptive schedule: the KL rides along with the gradients; the rank mean equals the full-batch KL
ADAPTIVE = dataclasses.replace(PCFG, schedule="adaptive", num_epochs=3, desired_kl=1e-4)


@pytest.mark.parametrize("cfg", [PCFG, ADAPTIVE], ids=["fixed", "adaptive"])
def test_averaged_update_equals_single_process_update(tmp_path, cfg):
    """Two ranks with half the batch each and averaged gradients give the full-batch single-process update
    (with the adaptive schedule also the same learning-rate decisions)."""
    path = str(tmp_path / "rank0.pt")
    mp.spawn(_rank, args=(free_port(), path, cfg), nprocs=2, join=True)
    single = PPO(_policy(), cfg, nworld=N, device="cpu")
    _update(single, _data(), slice(0, N))
    two = torch.load(path)
    start = _policy().state_dict()
    for k, v in single.policy.state_dict().items():
        torch.testing.assert_close(two["policy"][k], v, rtol=1e-5, atol=1e-6)
    assert not torch.allclose(start["actor.layers.0.weight"], two["policy"]["actor.layers.0.weight"])
    assert two["lr"] == pytest.approx(single.lr)
    if cfg.schedule == "adaptive":
        assert single.lr < cfg.lr  # the schedule acted (KL above its target), identically on both paths


TINY = tiny_walk({"--ppo.num-epochs": "1"})


def test_two_rank_checkpoint_resumes_on_one_rank(tmp_path):
    """A 2-rank run's checkpoint (both ranks' env states) continues on 1 rank with the same statistics."""
    out = tmp_path / "d"
    assert main([*TINY, "--nworld", "8", "--nproc", "2", "--iterations", "1", "--out", str(out)]) == 0
    two = ckpt.load(out / "checkpoint.pt", "walk")
    assert two["world_size"] == 2 and len(two["ranks"]) == 2 and two["env_steps"] == 8 * 4
    # the normaliser saw both ranks' samples (reduced), not only rank 0's
    assert two["normalizer"]["count"].item() == 8 * 4
    assert (
        main([*TINY, "--nworld", "8", "--iterations", "1", "--out", str(out), "--resume", str(out / "checkpoint.pt")])
        == 0
    )
    one = ckpt.load(out / "checkpoint.pt", "walk")
    assert one["iteration"] == 2 and one["env_steps"] == 2 * 8 * 4 and one["world_size"] == 1
    assert one["normalizer"]["count"].item() == 2 * 8 * 4
    assert all(torch.isfinite(v).all() for v in one["policy"].values())
    assert not torch.equal(one["policy"]["actor.layers.0.weight"], two["policy"]["actor.layers.0.weight"])


def test_dead_rank_stops_the_job(tmp_path):
    """When a rank dies mid-run the job ends with a clear error naming it instead of hanging."""
    env = dict(os.environ, WARP_BOXLOCO_DIE_AT="1:1")
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "training.run",
            *TINY,
            "--nworld",
            "4",
            "--nproc",
            "2",
            "--iterations",
            "3",
            "--out",
            str(tmp_path / "x"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
        cwd=os.path.dirname(os.path.dirname(os.path.dirname(__file__))),
    )
    assert proc.returncode == 3, proc.stderr[-2000:]
    assert "rank 1 of 2 died (exit code 17)" in proc.stderr



def test_bad_input_on_two_ranks_is_the_same_clear_error(tmp_path, capsys):
    """A rank's ValueError (here a corpus folder that is not there) is reported as the launcher's own error, exit
    status 2, as on one process: not as a failed rank."""
    missing = tmp_path / "no_corpus"
    rc = main([*TINY, "--corpus", str(missing), "--nworld", "4", "--nproc", "2", "--iterations", "1",
               "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err
    assert rc == 2
    assert f"error: {missing}/index.json: no corpus folder here" in err, err
    assert "of 2 failed" not in err and "Terminating process" not in err, err

LAUNCHER = '''
from training.distributed import spawn


def bar(rank):
    from tqdm import tqdm

    for _ in tqdm(range(3), disable=rank != 0):
        pass
    return {"rank": rank}


if __name__ == "__main__":
    print(spawn(bar, (), 2, False, "."))
'''


def test_ranks_leave_no_semaphores(tmp_path):
    """Ranks that draw a tqdm bar and leave by os._exit leave the launcher no leaked semaphores to warn about
    (tqdm's default lock is a multiprocessing one; a rank never unlinks it)."""
    script = tmp_path / "launch.py"
    script.write_text(LAUNCHER)
    root = os.path.dirname(os.path.dirname(os.path.dirname(__file__)))
    proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120,
                          env=dict(os.environ, PYTHONPATH=root), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "{'rank': 0}" in proc.stdout
    assert "leaked semaphore" not in proc.stderr, proc.stderr
