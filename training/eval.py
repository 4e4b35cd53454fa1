"""Evaluate a policy: ``python -m training.eval --task walk --checkpoint PATH [--json]``.

``--task diffusion`` hands the remaining arguments to `training.diffusion.evaluate`. For the walk
policy it writes ``reports/walk.json`` with the paper's tracking metrics (Table 3: mean r_joint,
r_translation, r_orientation) on

* ``held_out_clips``: corpus clips never used for training, 10 s from evenly spaced start frames
  (`HeldOutTracking`; training.run evaluates the same set while it trains and keeps the best policy
  as ``policy_best.pt``), with ``score`` = r_joint * r_translation * r_orientation * (1 - falls / (2 n));
* ``diffusion``: trajectories of the motion-diffusion model (``--diffusion-checkpoint``), walking
  straight at 0.8 m/s for 10 s (first two waypoints equal, then 0.4 m apart, as paper 7.4);
* ``motion_matching``: the motion-matching baseline, when `warp_boxloco.motion` provides one;

then ``falls`` over 10 random 10-s trajectories (paper 7.3: diffusion trajectories from random
waypoints when a diffusion model is given, else held-out corpus segments),
``straight_walk_error_m`` (final root error after 10 s of straight walking, paper 7.6),
``env_steps_per_second`` of the evaluation rollouts, and the command, commit and device. `ReportSets` holds
these sets; ``training.run --eval-report`` tracks them while it trains and keeps the best as ``policy_report.pt``.

Tracking metrics average over each trajectory's full horizon; after a fall the remaining steps
count as zero, so falls are not hidden by averaging only the steps that were still standing.
A fall is a failure termination for root height (< 0.45 m), root tilt/heading away from the
reference (> ~40 deg) or a diverged state; drifting away from the reference root is not a fall here.
"""

from __future__ import annotations

import dataclasses
import pathlib
import subprocess
import sys
import time
from typing import Any

import numpy as np
import torch


@dataclasses.dataclass(frozen=True)
class EvalConfig:
    """Walk-policy evaluation settings."""

    checkpoint: str
    """policy.pt, policy_best.pt or checkpoint.pt of a walk run."""
    device: str = "cpu"
    """cpu, cuda or cuda:N."""
    out: str = "reports/walk.json"
    """Report file (JSON)."""
    json: bool = False
    """Print only the JSON line."""
    nworld: int = 32
    """Trajectories tracked in parallel per set."""
    seconds: float = 10.0
    """Horizon of every tracked trajectory [s]."""
    diffusion_checkpoint: str | None = None
    """Motion-diffusion checkpoint (training.diffusion) for the diffusion set, falls and straight walk."""
    falls_trajectories: int = 10
    """Random trajectories of the fall test (paper: 10)."""
    seed: int = 0
    """Seed of the random trajectory choices."""
    corpus_minutes: float | None = None
    """Evaluate on a synthesized corpus of this length instead of the checkpoint's (same seed and split; None: the
    checkpoint's). A longer synthesized corpus extends a shorter one clip for clip, so its held-out clips are
    the checkpoint's plus clips it never trained on, and none of its training clips is held out."""


def load_policy(path: str, device: str) -> tuple[Any, Any, Any, dict]:
    """Config, policy (eval mode), normaliser and the raw state of a walk checkpoint or policy file."""
    from training import checkpoint as ckpt
    from training.moe import ActorCritic
    from training.ppo import EmpiricalNormalizer
    from training.runner import config_from_dict

    state = ckpt.load(path, task="walk", map_location=device)
    cfg = config_from_dict(state["config"])
    policy = ActorCritic(state["nobs"], state["nact"], cfg.net).to(device)
    try:
        policy.load_state_dict(state["policy"])
    except RuntimeError as exc:
        raise ckpt.CheckpointError(f"{path}: network does not match its config: {str(exc).splitlines()[0]}") from None
    norm = EmpiricalNormalizer(state["nobs"]).to(device)
    norm.load_state_dict(state["normalizer"])
    return cfg, policy.eval(), norm, state


@torch.no_grad()
def track(env: Any, policy: Any, norm: Any, starts: np.ndarray, seconds: float) -> dict[str, Any]:
    """Track the references from `starts` (N,) frames with the policy mean for up to `seconds`.

    Returns:
        Mean r_joint, r_translation, r_orientation over the horizons, the fall count, final root
        positions of character and reference (N, 3), and the env-steps/s of the rollout.
    """
    n = env.nworld
    lib = env.library
    left = (lib.frame_clip_end[starts] - starts) / env.frames_per_step  # control steps of reference left
    horizon = torch.tensor(np.minimum(np.floor(left), round(seconds * env.cfg.policy_hz)), device=env.obs.device)
    obs = env.reset(torch.tensor(starts, device=env.obs.device))
    alive = torch.ones(n, dtype=torch.bool, device=obs.device)
    fell = torch.zeros(n, dtype=torch.bool, device=obs.device)
    fall_step = torch.full((n,), -1, dtype=torch.long, device=obs.device)
    sums = torch.zeros(3, dtype=torch.float64, device=obs.device)
    final = torch.zeros(n, 3, device=obs.device)
    final_ref = torch.zeros(n, 3, device=obs.device)
    import warp as wp

    qpos = wp.to_torch(env.state.qpos)  # (N, nq) view
    steps = int(horizon.max().item())
    t0 = time.perf_counter()
    for t in range(steps):
        obs, _, done, extras = env.step(policy.actor(norm(obs)), auto_reset=False)
        active = alive & (t < horizon)
        sums += (extras["terms"][:, :3] * active[:, None]).sum(0).double()
        code = extras["code"]
        falls_now = active & ((code == 1) | (code == 3))
        fall_step = torch.where(falls_now & ~fell, t + 1, fall_step)
        fell |= falls_now
        keep = active & ((t == horizon - 1) | done)
        final = torch.where(keep[:, None], qpos[:, 0:3], final)
        final_ref = torch.where(keep[:, None], env.ref_next_t[:, 0:3], final_ref)
        alive &= ~done
    if env.obs.is_cuda:
        torch.cuda.synchronize()
    fps = steps * n / max(time.perf_counter() - t0, 1e-9)
    fall_step = fall_step.cpu().numpy()
    end_ref = reference_root_at(lib, starts + horizon.cpu().numpy() * env.frames_per_step)
    total = float(horizon.sum())
    r = (sums / total).tolist()
    return {
        "r_joint": r[0],
        "r_translation": r[1],
        "r_orientation": r[2],
        "falls": int(fell.sum()),
        "fell": fell.cpu().numpy(),
        # seconds into each trajectory that fell, in order
        "fall_seconds": sorted(round(k / env.cfg.policy_hz, 3) for k in fall_step.tolist() if k >= 0),
        # per trajectory: seconds to its fall, NaN where it stayed up
        "fall_time": np.where(fall_step >= 0, fall_step / env.cfg.policy_hz, np.nan),
        "trajectories": n,
        "final_root": final.cpu().numpy(),
        "final_ref_root": final_ref.cpu().numpy(),
        # where each reference is at the end of its horizon, fallen or not
        "end_ref_root": end_ref,
        "env_steps_per_second": fps,
    }


def straight_walk_clips(gen: Any, n: int, seconds: float, seed: int) -> list:
    """The evaluation's straight walks (paper 7.4): `n` diffusion walks from a standing start along +x at 0.8 m/s
    for `seconds` (the first two waypoints equal, then 0.4 m apart every 0.5 s), sampler noise from `seed`."""
    k = int(round(seconds / 0.5))
    wps = np.zeros((n, k + 1, 3))
    wps[:, 1:, 0] = 0.4 * np.arange(1, k + 1)
    g = gen.generate(np.zeros((n, 3)), wps, generator=torch.Generator().manual_seed(seed))
    return [g.clip(i) for i in range(n)]


def reference_root_at(lib: Any, frames: np.ndarray) -> np.ndarray:
    """(N, 3) reference root positions at fractional library frames (linear between frames, held at each
    frame's clip end), as the environment reads its reference."""
    frames = np.asarray(frames, dtype=np.float64)
    f0 = np.floor(frames).astype(np.int64)
    f1 = np.minimum(f0 + 1, lib.frame_clip_end[np.minimum(f0, lib.nframe - 1)])
    f0 = np.minimum(f0, f1)
    a = (frames - f0)[:, None]
    root = lib.qpos[:, 0:3].astype(np.float64)
    return (1.0 - a) * root[f0] + a * root[f1]


def _eval_env_config(cfg: Any) -> Any:
    # drifting from the reference root is measured, not terminated; falls still end a trajectory
    return dataclasses.replace(cfg.env, max_root_err=1e9, max_joint_err=1e9, episode_seconds=1e6)


def _make_env(cfg: Any, library: Any, nworld: int, device: str) -> Any:
    from training.envs.walk import WalkEnv

    return WalkEnv(_eval_env_config(cfg), library, nworld, device, seed=cfg.seed, train=False)


def held_out_score(res: dict[str, Any]) -> float:
    """Scalar held-out tracking score: r_joint * r_translation * r_orientation * (1 - falls / (2 * trajectories)).

    The three means already count the steps after a fall as zero; the factor penalises falls once more, so
    that a policy falling in a few clips does not outrank one that tracks all of them a bit worse. It halves
    the score when every trajectory falls rather than zeroing it, so that early policies still rank.
    """
    n = res["trajectories"]
    return float(res["r_joint"] * res["r_translation"] * res["r_orientation"] * (1.0 - 0.5 * res["falls"] / n))


class HeldOutTracking:
    """The fixed held-out clip set of a run, tracked by a policy's mean actions (report key ``held_out_clips``).

    `nworld` start frames evenly spaced over the held-out clips' valid starts (those with `seconds` of
    reference left where there are enough of them), one environment of `nworld` worlds built once.
    Every call restores that environment's state as built (including the simulator's contact warm-start
    memory), so repeated calls, e.g. from inside a training run, give exactly what a fresh
    ``python -m training.eval`` computes for the same policy, device and sizes.

    Raises:
        ValueError: the library has no held-out clips.
    """

    def __init__(self, cfg: Any, library: Any, nworld: int, seconds: float, device: str) -> None:
        if not library.heldout.any():
            raise ValueError("the run's corpus has no held-out clips (--heldout-every 0?)")
        self.nworld, self.seconds = nworld, seconds
        valid = np.nonzero(library.start_mask(heldout=True))[0]
        full = valid[library.frame_clip_end[valid] - valid >= seconds * library.fps]
        self.pool = full if len(full) >= nworld else valid  # (P,) candidate start frames
        self.starts = self.pool[np.linspace(0, len(self.pool) - 1, nworld).round().astype(int)]  # (nworld,)
        self.env = _make_env(cfg, library, nworld, device)
        self._fresh = self.env.state_dict()

    def __call__(self, policy: Any, norm: Any) -> dict[str, Any]:
        """`track` output of the policy mean on the fixed starts, with ``score`` (`held_out_score`) added."""
        self.env.load_state_dict(self._fresh)
        res = track(self.env, policy, norm, self.starts, self.seconds)
        return res | {"score": held_out_score(res)}


def held_out_clips(res: dict[str, Any]) -> dict[str, Any]:
    """The report entry (JSON-ready) of a `HeldOutTracking` result."""
    keys = ("r_joint", "r_translation", "r_orientation", "falls", "trajectories", "score")
    return {k: res[k] for k in keys}


class ReportSets:
    """The report's trajectory sets of a run, built once: the held-out clips (`HeldOutTracking`), the 10 fall
    trajectories (diffusion walks from random waypoints of the corpus with a diffusion model, else held-out
    corpus segments), the diffusion straight walks and the motion-matching walk. Each call tracks a policy's
    mean on every set from its environments' as-built states, so it returns what `evaluate_walk` reports for
    that policy (the keys ``held_out_clips`` ... ``env_steps_per_second``), also from inside a training run.
    `motion_matching` False leaves that set out (its key None; its straight walk is the fallback without `gen`).

    Args:
        cfg: the run's RunConfig (its corpus, with ``corpus_minutes`` as the report should read it).
        gen: a `MotionGenerator`, or None (no diffusion sets).
    """

    def __init__(self, cfg: Any, device: str, *, nworld: int = 32, seconds: float = 10.0,
                 falls_trajectories: int = 10, seed: int = 0, gen: Any = None, motion_matching: bool = True) -> None:
        from training.runner import make_library

        self.cfg = cfg
        topo, lib = make_library(cfg, generated=False)  # the corpus clips: held-out set and fall segments
        rng = np.random.default_rng(seed)
        self.held = HeldOutTracking(cfg, lib, nworld, seconds, device) if lib.heldout.any() else None
        self.heldout_names = [lib.names[i] for i in np.nonzero(lib.heldout)[0]]
        self.sets: dict[str, tuple[Any, np.ndarray, float, dict]] = {}  # name: env, starts, seconds, fresh state

        def add(name: str, env: Any, starts: np.ndarray, horizon: float) -> None:
            self.sets[name] = (env, starts, horizon, env.state_dict())

        self.falls_source = None
        if self.held is not None and gen is None:  # with a model the fall set is its walks (below)
            pool = self.held.pool
            starts = rng.choice(pool, size=falls_trajectories, replace=len(pool) < falls_trajectories)
            add("falls", _make_env(cfg, lib, falls_trajectories, device), starts, seconds)
            self.falls_source = "held-out corpus segments"
        self.straight_start = None
        if gen is not None:
            from training.diffusion.evaluate import reference_trajectories

            clips = straight_walk_clips(gen, nworld, seconds, seed)
            env = _make_env(cfg, _library_from_clips(clips, topo), nworld, device)
            add("diffusion", env, env.library.clip_start.copy(), seconds)
            self.straight_start = np.stack([c.root_pos[0] for c in clips])
            # falls on random waypoints taken from held-out (or all) corpus clips
            k = int(round(seconds / 0.5))
            st, wp_, _ = reference_trajectories(_all_corpus_clips(cfg), falls_trajectories, k=k, seed=seed)
            g2 = gen.generate(st, wp_, generator=torch.Generator().manual_seed(seed + 1))
            env2 = _make_env(cfg, _library_from_clips([g2.clip(i) for i in range(falls_trajectories)], topo),
                             falls_trajectories, device)
            add("falls", env2, env2.library.clip_start.copy(), seconds)
            self.falls_source = "diffusion trajectories from random waypoints"
        self.mm_start = None
        if motion_matching or gen is None:
            mm = motion_matching_straight_walk(cfg, seconds)
            env = _make_env(cfg, _library_from_clips([mm], topo), 1, device)
            add("motion_matching", env, env.library.clip_start.copy(), seconds + 1.0)
            self.mm_start = mm.root_pos[:1]
        self.motion_matching = motion_matching

    def _track(self, name: str, policy: Any, norm: Any) -> dict[str, Any]:
        env, starts, horizon, fresh = self.sets[name]
        env.load_state_dict(fresh)
        return track(env, policy, norm, starts, horizon)

    def __call__(self, policy: Any, norm: Any) -> dict[str, Any]:
        cfg, keys = self.cfg, ("r_joint", "r_translation", "r_orientation")
        report: dict[str, Any] = {"held_out_clips": None}
        fps = None
        if self.held is not None:
            res = self.held(policy, norm)
            report["held_out_clips"] = held_out_clips(res) | {
                "clips": self.heldout_names,
                "corpus_minutes": cfg.corpus_minutes if cfg.corpus is None else None,
            }
            fps = res["env_steps_per_second"]
        report["diffusion"], straight = None, None
        if "diffusion" in self.sets:
            res = self._track("diffusion", policy, norm)
            report["diffusion"] = {k: res[k] for k in keys} | {
                "falls": res["falls"],
                "trajectories": res["trajectories"],
                "fall_seconds": res["fall_seconds"],
            }
            straight = straight_walk_error(res, self.straight_start) | {"falls": res["falls"], "source": "diffusion"}
        falls = self._track("falls", policy, norm) if "falls" in self.sets else None
        report["motion_matching"] = None
        if "motion_matching" in self.sets:
            res = self._track("motion_matching", policy, norm)
            if self.motion_matching:
                report["motion_matching"] = {k: res[k] for k in keys} | {"falls": res["falls"], "trajectories": 1}
            if straight is None:
                straight = straight_walk_error(res, self.mm_start) | {
                    "source": "motion matching (no diffusion model given)",
                    "falls": res["falls"],
                }
        report["falls"] = (
            None
            if falls is None
            else {"falls": falls["falls"], "trajectories": falls["trajectories"], "source": self.falls_source,
                  "fall_seconds": falls["fall_seconds"],
                  # the trajectories are drawn from this corpus, so reports of policies trained on different
                  # corpora compare only when evaluated with the same --corpus-minutes
                  "corpus_minutes": cfg.corpus_minutes if cfg.corpus is None else None}
        )
        report["straight_walk_error_m"] = straight
        report["env_steps_per_second"] = fps
        return report


def report_falls(report: dict[str, Any]) -> int:
    """Falls over a report's held-out clips, diffusion straight walks and fall trajectories (its sets that
    issue 7 asks to stay up)."""
    sets = (report.get("held_out_clips"), report.get("diffusion"), report.get("falls"))
    return int(sum(s["falls"] for s in sets if s is not None))


def _library_from_clips(clips: list, topo: Any) -> Any:
    from training.envs.reference import ReferenceLibrary

    lib = ReferenceLibrary.from_clips([c.to_qpos() for c in clips], 30.0, topo, names=[c.name for c in clips])
    lib.heldout[:] = True  # every clip is an evaluation clip
    return lib


def straight_walk_error(res: dict[str, Any], start: np.ndarray) -> dict[str, float | None]:
    """Forward/lateral final root error (max over trajectories) along each reference's travel direction.

    The error is to where the reference is at the end of the horizon (``end_ref_root``). A fallen character
    stays where it fell (`track` keeps its root there), so a fall counts with the whole distance it did not
    walk: the max is dominated by falls when there are any.
    ``*_not_fallen`` give the max over the trajectories that stayed up for the whole horizon (None when every
    one fell), the paper's 7.6 figure for a walk that completes."""
    ref = res["end_ref_root"][:, :2]
    d = ref - start[:, :2]  # (N, 2) travel of the reference
    fwd = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
    lat = np.stack([-fwd[:, 1], fwd[:, 0]], 1)
    e = res["final_root"][:, :2] - ref
    ef, el = np.abs((e * fwd).sum(1)), np.abs((e * lat).sum(1))
    up = ~np.asarray(res.get("fell", np.zeros(len(ef), dtype=bool)), dtype=bool)
    return {
        "forward": float(ef.max()),
        "lateral": float(el.max()),
        "forward_mean": float(ef.mean()),
        "lateral_mean": float(el.mean()),
        "forward_not_fallen": float(ef[up].max()) if up.any() else None,
        "lateral_not_fallen": float(el[up].max()) if up.any() else None,
    }


def _all_corpus_clips(cfg: Any) -> list:
    """Every clip (MotionClips) of the run's corpus: its folder, or the synthesized corpus of its length and seed
    (synthesized once per process, shared with the reference library)."""
    from training.envs.reference import corpus_clips

    return corpus_clips(cfg.corpus, cfg.corpus_minutes, cfg.corpus_seed)


def _corpus_clips(cfg: Any, heldout: bool) -> list:
    """The run's corpus clips (MotionClips): the training ones or the held-out ones."""
    from training.envs.reference import heldout_pattern

    clips = _all_corpus_clips(cfg)
    held = heldout_pattern(len(clips), cfg.heldout_every)
    return [c for c, h in zip(clips, held, strict=True) if h == heldout]


def motion_matching_straight_walk(cfg: Any, seconds: float) -> Any:
    """Motion-matching clip of paper 7.4: 1 s standing, then `seconds` at 0.8 m/s along +x (30 fps)."""
    from warp_boxloco.motion.matching import MatchingDatabase, match_trajectory

    db = MatchingDatabase.build(_corpus_clips(cfg, heldout=False))
    t = np.arange(int(round((seconds + 1.0) * 30.0)) + 1) / 30.0
    path = np.stack([0.8 * np.clip(t - 1.0, 0.0, None), np.zeros_like(t)], 1)  # (T, 2)
    return match_trajectory(db, path, np.zeros(len(t)))


def _git_commit() -> str | None:
    try:
        return subprocess.run(
            ["git", "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
            cwd=pathlib.Path(__file__).resolve().parents[1],
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None


def evaluate_walk(e: EvalConfig) -> dict[str, Any]:
    """Compute the report of `e.checkpoint` (see the module docstring)."""
    from training.checkpoint import write_json_atomic
    from training.runner import resolve_device

    device = resolve_device(e.device)
    if device == "cpu":
        torch.set_num_threads(1)
    else:
        import warp as wp

        torch.cuda.set_device(torch.device(device))
        # torch ops on the env's tensors must be ordered after the Warp kernels that wrote them (as training.run)
        torch.cuda.set_stream(wp.stream_to_torch(wp.get_stream(device)))
    cfg, policy, norm, state = load_policy(e.checkpoint, device)
    gen = None
    if e.diffusion_checkpoint is not None:  # read first: a bad file stops the run before any trajectory is tracked
        from training.diffusion.longform import MotionGenerator

        try:
            gen = MotionGenerator.load(e.diffusion_checkpoint, device=device)
        except FileNotFoundError as exc:
            raise ValueError(str(exc)) from None
    if e.corpus_minutes is not None:
        if cfg.corpus is not None:
            raise ValueError(f"{e.checkpoint}: trained on the corpus folder {cfg.corpus}; --corpus-minutes only "
                             "changes a synthesized corpus")
        cfg = dataclasses.replace(cfg, corpus_minutes=e.corpus_minutes)
    sets = ReportSets(cfg, device, nworld=e.nworld, seconds=e.seconds, falls_trajectories=e.falls_trajectories,
                      seed=e.seed, gen=gen)
    report = sets(policy, norm)
    report["command"] = "python -m training.eval " + " ".join(sys.argv[1:])
    report["commit"] = _git_commit()
    report["device"] = torch.cuda.get_device_name(torch.device(device)) if device.startswith("cuda") else "cpu"
    report["checkpoint"] = {
        "path": e.checkpoint,
        "iteration": state["iteration"],
        "env_steps": state["env_steps"],
        "training_seconds": state["wall_seconds"],
        "trained_on": state.get("device"),
        # the corpus record's frame means (resume's tolerant corpus check) are no report material
        "corpus": {k: v for k, v in (state.get("corpus") or {}).items() if k != "frame_means"} or None,
    }
    if "held_out_eval" in state:  # policy_best.pt: what training.run measured when it kept it
        report["checkpoint"]["held_out_eval"] = state["held_out_eval"]
    write_json_atomic(report, e.out)
    return report


def main(argv: list[str] | None = None) -> int:
    """Entry point; the last printed line is the report as JSON."""
    from training.run import split_task

    argv = list(sys.argv[1:] if argv is None else argv)
    task, rest = split_task(argv)
    if task == "diffusion":  # before importing the walk config: the diffusion evaluator needs no warp
        from training.diffusion.evaluate import main as diffusion_main

        return int(diffusion_main(rest) or 0)
    from training.config import parse_cli, report_cli

    if task != "walk":
        print(f"error: unknown task {task!r}; choose from walk, diffusion", file=sys.stderr)
        return 2
    e = parse_cli(EvalConfig, rest, "python -m training.eval --task walk", "Evaluate a walk-only tracking policy.")
    return report_cli(lambda: evaluate_walk(e), e.json,
                      default=lambda x: x.tolist() if hasattr(x, "tolist") else str(x))


if __name__ == "__main__":
    sys.exit(main())
