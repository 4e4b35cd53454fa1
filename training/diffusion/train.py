"""Train the waypoint motion diffusion model: `python -m training.run --task diffusion [options]`.

Also runnable as `python -m training.diffusion.train` (same options). A run trains for `--minutes` of
wall-clock time (or `--max-steps`), shows a tqdm bar, appends to `OUT/train_log.csv` (a run without
`--resume` first moves a folder holding an earlier run to `OUT.1`, `.2`, ...), and writes two files
atomically (temporary file, then `os.replace`) every `--checkpoint-every-s` seconds and at the end:

- `OUT/diffusion.pt`: the shippable checkpoint (EMA weights, config, normaliser, waypoint limits and
  metadata: exact command, corpus seed, commit), well under 16 MiB for the default size;
- `STATE_DIR/train_state.pt` (default OUT): raw weights + optimiser for `--resume` (about 3x larger, not shipped).

`--nproc N` trains data-parallel on N processes (torch.distributed, see `distributed.py`): the same
files, written by rank 0, resumable with any N. `--init PATH` starts from a checkpoint's weights with a
fresh optimiser (fine-tuning with other loss weights).

The corpus comes from `warp_boxloco.motion.corpus`: `load_corpus(--corpus-dir)` when given, else
`synthesize_corpus(--corpus-minutes, --corpus-seed)` (numpy, seconds), so a fresh machine needs nothing
but this repository. The last line printed is a JSON summary.
"""

from __future__ import annotations

import argparse
import ast
import copy
import csv
import dataclasses
import inspect
import json
import math
import os
import subprocess
import sys
import textwrap
import time
import typing

import torch

from training.distributed import Dist, RankError, maybe_die

from .data import WindowSampler
from .distributed import launch
from .longform import Normalizer
from .losses import FootContactLoss
from .model import DiffusionConfig, MotionDenoiser, count_parameters
from .motion_data import motion
from .schedule import CosineSchedule, x0_loss


@dataclasses.dataclass
class TrainConfig:
    """Options of a diffusion training run (flags are the kebab-case field names)."""

    device: str = "cpu"
    """Torch device: cpu or cuda."""
    minutes: float = 5.0
    """Wall-clock budget of this invocation [min]."""
    max_steps: int = 0
    """Stop after this many optimiser steps in total (0 = no limit); when set, the learning rate decays over the
    steps rather than the time budget, so a run's result does not depend on how fast the machine is."""
    batch_size: int = 256
    """Windows per step."""
    lr: float = 4e-4
    """Peak AdamW learning rate (linear warm-up, then cosine decay to 10 % over --max-steps, or the time budget)."""
    warmup_steps: int = 300
    """Learning-rate warm-up steps."""
    weight_decay: float = 0.01
    """AdamW weight decay."""
    ema: float = 0.999
    """Decay of the exponential moving average whose weights are shipped."""
    vel_weight: float = 0.0
    """Weight of the frame-velocity loss term (0 = the plain x0 objective)."""
    root_weight: float = 1.0
    """Loss weight of the root features (egocentric and goal-centric) relative to the joint rotations."""
    contact_weight: float = 0.0
    """Weight of the foot-contact loss (sole velocity error^2 [m^2/s^2] on labelled stance frames; 0 = off)."""
    out: str = "runs/diffusion"
    """Output folder for checkpoints and the CSV log."""
    state_dir: str = ""
    """Folder of train_state.pt (the resume state, ~3x the checkpoint); empty: OUT."""
    resume: bool = False
    """Continue from OUT/train_state.pt."""
    init: str = ""
    """Start from the (EMA) weights, normaliser and limits of this diffusion.pt (fresh optimiser); empty: random."""
    corpus_dir: str = ""
    """Load the corpus from this folder (warp_boxloco.motion.corpus.load_corpus: a built corpus or a folder of
    your own BVH / AMASS / DeepMimic / qpos files); empty: synthesize one."""
    corpus_minutes: float = 20.0
    """Minutes of synthesized motion."""
    corpus_seed: int = 0
    """Seed of the synthesized corpus (recorded in the checkpoint)."""
    mirror: bool = True
    """Add left/right mirrored clips."""
    seed: int = 0
    """Torch seed of initialisation and batches."""
    checkpoint_every_s: float = 120.0
    """Seconds between checkpoints."""
    log_every: int = 50
    """Steps between CSV log rows."""
    # model (see DiffusionConfig)
    d_model: int = DiffusionConfig.d_model
    """Transformer width."""
    n_layer: int = DiffusionConfig.n_layer
    """Transformer blocks."""
    n_head: int = DiffusionConfig.n_head
    """Attention heads."""
    cond_drop: float = DiffusionConfig.cond_drop
    """Waypoint drop probability for classifier-free guidance."""
    bidirectional: bool = True
    """Train the goal-centric root too (--no-bidirectional: egocentric-only model)."""
    nproc: int = 1
    """Data-parallel processes (torch.distributed: gloo on CPU, NCCL with one GPU per rank); batch-size is global."""


def field_docs(cls: type) -> dict[str, str]:
    """The attribute docstrings (string right after a field) of a dataclass, read from its source."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body, docs = tree.body[0].body, {}
    for a, b in zip(body, body[1:], strict=False):
        if isinstance(a, ast.AnnAssign) and isinstance(b, ast.Expr) and isinstance(b.value, ast.Constant):
            docs[a.target.id] = str(b.value.value).replace("%", "%%")  # argparse formats help with %
    return docs


def parse_args(argv: list[str]) -> TrainConfig:
    """Flags from the dataclass fields (typed, documented), e.g. `--batch-size 512 --no-mirror`."""
    p = argparse.ArgumentParser(prog="python -m training.run --task diffusion", description=__doc__.split("\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    hints, docs = typing.get_type_hints(TrainConfig), field_docs(TrainConfig)
    for f in dataclasses.fields(TrainConfig):
        flag = "--" + f.name.replace("_", "-")
        kind = hints[f.name]
        if kind is bool:
            p.add_argument(flag, action=argparse.BooleanOptionalAction, default=f.default, help=docs.get(f.name))
        else:
            p.add_argument(flag, type=kind, default=f.default, help=docs.get(f.name))
    return TrainConfig(**vars(p.parse_args(argv)))


def atomic_save(obj: object, path: str) -> None:
    """torch.save to a temporary file in the same folder, then rename over `path`."""
    tmp = f"{path}.tmp{os.getpid()}"
    torch.save(obj, tmp)
    os.replace(tmp, path)


def git_commit() -> str:
    """HEAD of the repository this file is in, or "unknown"."""
    try:
        here = os.path.dirname(os.path.abspath(__file__))
        return subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True,
                              timeout=5).stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def load_clips(cfg: TrainConfig) -> list:
    """The training corpus as MotionClips (mirrored copies added when cfg.mirror)."""
    corpus = motion("corpus")

    clips = corpus.load_corpus(cfg.corpus_dir) if cfg.corpus_dir else corpus.synthesize_corpus(
        cfg.corpus_minutes, seed=cfg.corpus_seed)
    clips = [c if abs(c.fps - 30.0) < 1e-6 else c.resample(30.0) for c in clips]
    return clips + [c.mirror() for c in clips] if cfg.mirror else clips


def model_config(cfg: TrainConfig, n_joints: int) -> DiffusionConfig:
    """The DiffusionConfig implied by the training options."""
    return DiffusionConfig(n_joints=n_joints, bidirectional=cfg.bidirectional, d_model=cfg.d_model,
                           n_layer=cfg.n_layer, n_head=cfg.n_head, cond_drop=cfg.cond_drop)


def train_step(
    model: MotionDenoiser,
    opt: torch.optim.Optimizer,
    sched: CosineSchedule,
    x: torch.Tensor,
    c: torch.Tensor,
    cfg: TrainConfig,
    feat_w: torch.Tensor,
    contact_loss: FootContactLoss | None = None,
    contacts: torch.Tensor | None = None,
    draws: tuple[torch.Tensor, torch.Tensor, torch.Tensor | None] | None = None,
    reducer: Dist | None = None,
    extra: torch.Tensor | None = None,
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """One optimiser step on normalised windows: loss, backward, gradients averaged over ranks, clip, step.

    A rank's loss is normalised as its share of the global batch (equal shares, and the contact term
    divided by the mean stance count over ranks), so averaging the gradients over ranks gives the
    gradient of the concatenated batch: the update equals the single-process one.

    Args:
        model, opt, sched: the network, its optimiser and the noise schedule.
        x: (B, 2N, D) normalised windows of this rank; c: (B, 18) normalised conditions.
        cfg: training options (weights of the loss terms).
        feat_w: (D,) per-feature loss weights.
        contact_loss: the foot-contact term (None: off), with `contacts` (B, 2N, 2) its stance labels.
        draws: fixed (t, noise, drop mask) instead of random ones (tests).
        reducer: collectives (None: one process).
        extra: (K,) numbers summed over ranks in the same all-reduce (loss log, stop flag).

    Returns:
        extra summed over ranks with the mean loss over ranks prepended, and the loss parts of this rank
        (both on the device: reading them waits for the GPU, so the loop does that only when it logs).
    """
    red = reducer or Dist()
    mcfg, lay = model.cfg, model.cfg.layout
    autocast = (torch.autocast("cuda", dtype=torch.bfloat16) if x.device.type == "cuda"
                else torch.autocast("cpu", enabled=False))
    with autocast:
        loss, parts, pred = x0_loss(model, sched, x, c, mcfg.cond_drop, cfg.vel_weight, mcfg.n_seg, feat_w,
                                    lay.joints.start, draws=draws)
    if contact_loss is not None:
        count = FootContactLoss.stance_count(contacts)
        denom = red.all_sum(count) / red.world_size if red.world_size > 1 else None
        foot = contact_loss(pred, x, c, contacts, denom)
        loss = loss + cfg.contact_weight * foot
        parts["contact"] = foot.detach()
    opt.zero_grad(set_to_none=True)
    loss.backward()
    params = list(model.parameters())
    extra = torch.zeros(0, device=x.device) if extra is None else extra.to(x.device)
    summed = red.average_grads(params, torch.cat([loss.detach().float().reshape(1), extra.float()]))
    summed[0] /= red.world_size
    torch.nn.utils.clip_grad_norm_(params, 1.0)
    opt.step()
    return summed, parts


class _NoBar:
    """Stand-in for tqdm where it is not installed."""

    def __init__(self, *_: object, **__: object) -> None:
        self.n = 0

    def set_postfix(self, **_: object) -> None:  # noqa: D102
        pass

    def refresh(self) -> None:  # noqa: D102
        pass

    def close(self) -> None:  # noqa: D102
        pass


def train(cfg: TrainConfig, clips: list, command: str, reducer: Dist | None = None) -> dict:
    """Run one training invocation (one rank of it when data-parallel); returns the summary that `main` prints.

    Args:
        cfg: options.
        clips: MotionClips at 30 fps.
        command: the exact command line, stored in the checkpoint.
        reducer: this rank's collectives (None: a single process).
    """
    try:
        from tqdm import tqdm
    except ImportError:  # progress bars are optional (the GPU box may lack tqdm)
        tqdm = _NoBar

    red = reducer or Dist()
    lead = red.rank == 0
    dev = torch.device(cfg.device)
    torch.manual_seed(cfg.seed)  # the same initial weights on every rank (broadcast below to be sure)
    if lead and not cfg.resume:
        from training.checkpoint import set_aside_earlier_run

        earlier = set_aside_earlier_run(cfg.out, ("diffusion.pt", "train_state.pt", "train_log.csv"))
        if earlier is not None:
            print(f"diffusion: {cfg.out} held an earlier run and this one does not --resume it: moved that to "
                  f"{earlier}", file=sys.stderr)
    os.makedirs(cfg.out, exist_ok=True)
    os.makedirs(cfg.state_dir or cfg.out, exist_ok=True)
    state_path = os.path.join(cfg.state_dir or cfg.out, "train_state.pt")
    ckpt_path = os.path.join(cfg.out, "diffusion.pt")
    mcfg = model_config(cfg, clips[0].joint_quat.shape[1])
    data = WindowSampler(clips, mcfg.layout, dev)
    model = MotionDenoiser(mcfg).to(dev)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay, betas=(0.9, 0.99))
    step, elapsed_before, history = 0, 0.0, []
    if cfg.resume and os.path.exists(state_path):
        st = torch.load(state_path, map_location=dev, weights_only=False)
        if st["config"] != dataclasses.asdict(mcfg):
            raise ValueError(f"{state_path}: model config {st['config']} differs from the requested {mcfg}")
        model.load_state_dict(st["model"])
        opt.load_state_dict(st["opt"])
        ema = copy.deepcopy(model)
        ema.load_state_dict(st["ema"])
        norm, limits = Normalizer(**st["norm"]).to(dev), st["limits"]
        step, elapsed_before = st["step"], st["elapsed_s"]
        history = list(st["meta"].get("history", [st["meta"].get("command", "?")]))
    elif cfg.init:
        st = torch.load(cfg.init, map_location=dev, weights_only=False)
        if st["config"] != dataclasses.asdict(mcfg):
            raise ValueError(f"{cfg.init}: model config {st['config']} differs from the requested {mcfg}")
        model.load_state_dict(st["model"])
        ema = copy.deepcopy(model)
        norm, limits = Normalizer(**st["norm"]).to(dev), st["limits"]
        step, elapsed_before = int(st["meta"].get("step", 0)), float(st["meta"].get("elapsed_s", 0.0))
        history = list(st["meta"].get("history", [st["meta"].get("command", "?")]))
    else:
        red.broadcast_params(model)
        ema = copy.deepcopy(model)
        norm, limits = data.normalizer(), dataclasses.asdict(data.limits())
    ema.eval().requires_grad_(False)
    ema_params, model_params = list(ema.parameters()), list(model.parameters())
    contact_loss = None
    if cfg.contact_weight > 0:
        if data.contacts is None:
            raise ValueError("--contact-weight needs clips with lankle/rankle contact labels")
        contact_loss = FootContactLoss(mcfg.layout, norm, clips[0].skeleton, dev)
    sched = CosineSchedule(mcfg.timesteps).to(dev)
    lay = mcfg.layout
    feat_w = torch.ones(lay.dim, device=dev)
    feat_w[: lay.joints.start] = cfg.root_weight  # root parts come first in the layout
    # per-rank batches from per-rank streams; the schedule draws (t, noise) from the global generator
    gen = torch.Generator().manual_seed(cfg.seed + step + 1_000_003 * red.rank)
    torch.manual_seed(cfg.seed + step + 7919 * red.rank)
    local_batch = cfg.batch_size // red.world_size
    meta = {"command": command, "corpus_seed": cfg.corpus_seed, "corpus_minutes": cfg.corpus_minutes,
            "corpus_dir": cfg.corpus_dir, "mirror": cfg.mirror, "corpus_frames": data.n_frames,
            "commit": git_commit(), "train_config": dataclasses.asdict(cfg), "history": [*history, command],
            "nproc": red.world_size}

    def save() -> None:
        meta.update(step=step, elapsed_s=round(elapsed_before + time.time() - t0, 1))
        if not lead:
            return
        common = {"config": dataclasses.asdict(mcfg), "norm": norm.state_dict(), "limits": limits, "meta": meta}
        atomic_save({**common, "model": {k: v.cpu() for k, v in ema.state_dict().items()}}, ckpt_path)
        atomic_save({**common, "model": model.state_dict(), "ema": ema.state_dict(), "opt": opt.state_dict(),
                     "step": step, "elapsed_s": meta["elapsed_s"]}, state_path)

    log_file = log = None
    if lead:
        log_new = not os.path.exists(os.path.join(cfg.out, "train_log.csv"))
        log_file = open(os.path.join(cfg.out, "train_log.csv"), "a", newline="")  # noqa: SIM115 (closed below)
        log = csv.writer(log_file)
        if log_new:
            log.writerow(["step", "elapsed_s", "loss", "simple", "vel", "contact", "lr", "steps_per_s"])
    budget = cfg.minutes * 60.0
    t0 = last_ckpt = time.time()
    bar = tqdm(total=int(budget), unit="s", desc="diffusion", disable=None if lead else True)
    run_loss, seen, first_step = 0.0, 0, step
    stop = cfg.max_steps > 0 and step >= cfg.max_steps
    try:
        while not stop:
            # warm-up, then cosine from 1 to 0.1 over the step limit or else the time budget (a clock-driven
            # schedule made the same seeded run give another model on a busier machine)
            if cfg.max_steps > 0:
                frac = min(step / cfg.max_steps, 1.0)
            else:
                frac = min((time.time() - t0) / budget, 1.0)
            lr = cfg.lr * min(1.0, (step + 1) / cfg.warmup_steps) * (0.55 + 0.45 * math.cos(math.pi * frac))
            for g in opt.param_groups:
                g["lr"] = lr
            starts = data.sample_starts(local_batch, gen, shard=(red.rank, red.world_size))
            x, c = data.windows(starts)
            x, c = norm.normalize(x), (c - norm.c_mean) / norm.c_std
            # rank 0's clock decides when every rank stops (carried by the gradient all-reduce)
            out_of_time = lead and time.time() - t0 >= budget
            summed, parts = train_step(model, opt, sched, x, c, cfg, feat_w, contact_loss,
                                       data.window_contacts(starts) if contact_loss is not None else None,
                                       reducer=red, extra=torch.tensor([float(out_of_time)]))
            with torch.no_grad():
                torch._foreach_lerp_(ema_params, model_params, 1.0 - cfg.ema)  # ema += (1 - decay) (model - ema)
            step += 1
            if red.world_size > 1:
                maybe_die(red.rank, step)
            # reading device values waits for the GPU: the stop flag every 10 steps, the loss when logging
            stop = (step % 10 == 0 and bool(summed[1] > 0)) or (cfg.max_steps > 0 and step >= cfg.max_steps)
            run_loss, seen = run_loss + summed[0], seen + 1
            if lead and step % cfg.log_every == 0:
                el = time.time() - t0
                log.writerow([step, round(elapsed_before + el, 1), float(run_loss) / seen, float(parts["simple"]),
                              float(parts["vel"]) if "vel" in parts else "",
                              float(parts["contact"]) if "contact" in parts else "", lr,
                              round((step - first_step) / max(el, 1e-9), 2)])
                log_file.flush()
                bar.set_postfix(loss=f"{float(run_loss) / seen:.4f}", step=step)
                run_loss, seen = 0.0, 0
            if step % 20 == 0:
                bar.n = min(int(time.time() - t0), int(budget))
                bar.refresh()
            if lead and time.time() - last_ckpt > cfg.checkpoint_every_s:
                save()
                last_ckpt = time.time()
    finally:
        save()
        bar.close()
        if log_file is not None:
            log_file.close()
    return {"checkpoint": ckpt_path, "step": step, "elapsed_s": meta["elapsed_s"],
            "steps_this_run": step - first_step, "params": count_parameters(model),
            "checkpoint_mib": round(os.path.getsize(ckpt_path) / 2**20, 2) if lead else None, "device": str(dev),
            "nproc": red.world_size}


def main(argv: list[str] | None = None) -> int:
    """Entry point: parse flags, build the corpus, train, print a JSON summary line."""
    argv = list(sys.argv[1:] if argv is None else argv)
    cfg = parse_args(argv)
    if cfg.nproc < 1:
        print(f"error: --nproc must be >= 1, got {cfg.nproc}", file=sys.stderr)
        return 2
    if cfg.device.startswith("cuda") and not torch.cuda.is_available():
        print("error: --device cuda but torch sees no CUDA device", file=sys.stderr)
        return 2
    if cfg.device.startswith("cuda"):
        torch.backends.cuda.matmul.allow_tf32 = True
    direct = sys.argv[0].endswith(os.path.join("diffusion", "train.py"))  # run as python -m training.diffusion.train
    prefix = "python -m training.diffusion.train " if direct else "python -m training.run --task diffusion "
    command = prefix + " ".join(argv)
    t = time.time()
    try:
        clips = load_clips(cfg)
        print(f"corpus: {len(clips)} clips, {sum(c.num_frames for c in clips)} frames in {time.time() - t:.1f} s",
              file=sys.stderr)
        summary = launch(cfg, clips, command) if cfg.nproc > 1 else train(cfg, clips, command)
    except RankError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 3
    except ValueError as exc:  # corpus, checkpoint and config errors name the file and the problem
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
