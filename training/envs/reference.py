"""Reference motions for tracking: clips stacked into one frame table, with velocities and a split.

The tracking environments index one (F, nq) table of qpos frames on the device; every frame knows
the last frame of its clip, so a world can play any clip from any start frame without host help.
Velocities are central finite differences in MuJoCo's qvel convention (root linear velocity in
the world frame, angular velocities in the child/body frame).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable, Sequence

import numpy as np


@dataclasses.dataclass(frozen=True)
class Topology:
    """Which qpos/qvel entries are the free root, ball joints and hinges (MuJoCo layout)."""

    nq: int
    nv: int
    ball_qadr: np.ndarray  # (nball,) qpos address of each ball quaternion
    ball_dadr: np.ndarray  # (nball,) qvel address of each ball joint's angular velocity
    hinge_qadr: np.ndarray  # (nhinge,)
    hinge_dadr: np.ndarray  # (nhinge,)

    @classmethod
    def from_joints(
        cls, jnt_type: Sequence[int], jnt_qposadr: Sequence[int], jnt_dofadr: Sequence[int], nq: int, nv: int
    ) -> Topology:
        """Build from MuJoCo-style joint arrays (type codes: 0 free, 1 ball, 2 slide, 3 hinge).

        Raises:
            ValueError: if joint 0 is not a free joint at qpos 0 (a floating-base character is required).
        """
        jt = np.asarray(jnt_type, int)
        qa, da = np.asarray(jnt_qposadr, int), np.asarray(jnt_dofadr, int)
        if len(jt) == 0 or jt[0] != 0 or qa[0] != 0:
            raise ValueError("tracking needs a character whose first joint is a free root at qpos[0:7]")
        if (jt[1:] == 0).any():
            raise ValueError("tracking supports one free joint (the root); found more")
        hinge = (jt == 2) | (jt == 3)
        return cls(nq, nv, qa[jt == 1].copy(), da[jt == 1].copy(), qa[hinge].copy(), da[hinge].copy())

    @classmethod
    def from_spec(cls, spec: object) -> Topology:
        """Build from a `warp_boxloco.spec.ModelSpec`."""
        return cls.from_joints(spec.jnt_type, spec.jnt_qposadr, spec.jnt_dofadr, spec.nq, spec.nv)

    @property
    def quat_qadr(self) -> np.ndarray:
        """qpos addresses of all quaternions (root first)."""
        return np.concatenate([[3], self.ball_qadr]).astype(np.int32)


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of (..., 4) wxyz quaternions."""
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        -1,
    )


def _quat_log(q: np.ndarray) -> np.ndarray:
    """Rotation vectors (..., 3) of unit wxyz quaternions (..., 4), shortest arc."""
    q = np.where(q[..., :1] < 0, -q, q)
    s = np.linalg.norm(q[..., 1:], axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, q[..., :1])
    return q[..., 1:] * np.where(s > 1e-12, angle / np.maximum(s, 1e-12), 2.0)


def _angular_velocity(q: np.ndarray, fps: float) -> np.ndarray:
    """Local-frame angular velocity (T, 3) of a (T, 4) quaternion track by central differences."""
    if len(q) < 2:
        return np.zeros((len(q), 3))
    prev = np.concatenate([q[:1], q[:-2], q[-2:-1]])  # (T, 4)
    nxt = np.concatenate([q[1:2], q[2:], q[-1:]])
    span = np.full((len(q), 1), 2.0)
    span[0] = span[-1] = 1.0
    conj = prev * np.array([1.0, -1.0, -1.0, -1.0])
    return _quat_log(_quat_mul(conj, nxt)) * fps / span


def finite_difference_qvel(qpos: np.ndarray, fps: float, topo: Topology) -> np.ndarray:
    """Velocities (T, nv) of a clip's qpos (T, nq) in MuJoCo's qvel convention."""
    t = len(qpos)
    qvel = np.zeros((t, topo.nv))
    if t < 2:
        return qvel
    span = np.full((t, 1), 2.0)
    span[0] = span[-1] = 1.0
    grad = np.concatenate([qpos[1:2], qpos[2:], qpos[-1:]]) - np.concatenate([qpos[:1], qpos[:-2], qpos[-2:-1]])
    grad = grad * fps / span  # (T, nq)
    qvel[:, 0:3] = grad[:, 0:3]
    qvel[:, 3:6] = _angular_velocity(qpos[:, 3:7], fps)
    for qa, da in zip(topo.ball_qadr, topo.ball_dadr, strict=True):
        qvel[:, da : da + 3] = _angular_velocity(qpos[:, qa : qa + 4], fps)
    for qa, da in zip(topo.hinge_qadr, topo.hinge_dadr, strict=True):
        qvel[:, da] = grad[:, qa]
    return qvel


def heldout_pattern(nclip: int, every: int) -> np.ndarray:
    """(nclip,) bool: every k-th clip (index % k == k - 1) held out; none for k <= 1 or fewer than k clips."""
    heldout = np.zeros(nclip, bool)
    if every > 1 and nclip >= every:
        heldout[every - 1 :: every] = True
    return heldout


@dataclasses.dataclass
class ReferenceLibrary:
    """All reference frames of a set of clips at one frame rate."""

    fps: float
    qpos: np.ndarray  # (F, nq) float32
    qvel: np.ndarray  # (F, nv) float32
    clip_start: np.ndarray  # (C,) first frame of each clip
    clip_end: np.ndarray  # (C,) last frame of each clip (inclusive)
    frame_clip: np.ndarray  # (F,) clip of each frame
    names: list[str]
    heldout: np.ndarray  # (C,) bool, clips kept out of training

    @classmethod
    def from_clips(
        cls,
        clips: Sequence[np.ndarray],
        fps: float,
        topo: Topology,
        names: Sequence[str] | None = None,
        heldout_every: int = 0,
    ) -> ReferenceLibrary:
        """Stack clips of qpos frames (T_i, nq).

        Args:
            clips: qpos tracks, each (T_i, nq) with T_i >= 2, quaternions (w, x, y, z).
            fps: frame rate of every clip.
            topo: joint layout of the character.
            names: clip names (default clip0, clip1, ...).
            heldout_every: hold out every k-th clip (index % k == k - 1) for evaluation; 0 keeps all.

        Raises:
            ValueError: on wrong widths, too-short clips, non-finite frames or an empty training set.
        """
        names = list(names) if names is not None else [f"clip{i}" for i in range(len(clips))]
        if not clips:
            raise ValueError("no reference clips given")
        if len(names) != len(clips):
            raise ValueError(f"{len(names)} clip names for {len(clips)} reference clips")
        for name, c in zip(names, clips, strict=True):
            c = np.asarray(c)
            if c.ndim != 2 or c.shape[1] != topo.nq:
                raise ValueError(f"reference clip {name!r}: shape {c.shape}, expected (T, {topo.nq})")
            if len(c) < 2:
                raise ValueError(f"reference clip {name!r}: needs at least 2 frames, has {len(c)}")
            if not np.isfinite(c).all():
                raise ValueError(
                    f"reference clip {name!r}: non-finite values in frame {int(np.where(~np.isfinite(c))[0][0])}"
                )
        lengths = np.array([len(c) for c in clips])
        start = np.concatenate([[0], np.cumsum(lengths)[:-1]])
        heldout = heldout_pattern(len(clips), heldout_every)
        qpos = np.concatenate([np.asarray(c, np.float64) for c in clips])
        qvel = np.concatenate([finite_difference_qvel(np.asarray(c, np.float64), fps, topo) for c in clips])
        return cls(
            fps=float(fps),
            qpos=qpos.astype(np.float32),
            qvel=qvel.astype(np.float32),
            clip_start=start.astype(np.int32),
            clip_end=(start + lengths - 1).astype(np.int32),
            frame_clip=np.repeat(np.arange(len(clips)), lengths).astype(np.int32),
            names=names,
            heldout=heldout,
        )

    @property
    def nframe(self) -> int:
        """Number of frames of all clips together."""
        return int(self.qpos.shape[0])

    @property
    def frame_clip_end(self) -> np.ndarray:
        """(F,) last frame of each frame's clip."""
        return self.clip_end[self.frame_clip]

    def start_mask(self, min_frames: float = 1.0, heldout: bool = False) -> np.ndarray:
        """(F,) bool: frames an episode may start at (at least `min_frames` of reference left).

        Args:
            min_frames: frames of reference that must follow the start frame.
            heldout: select starts in the held-out clips instead of the training clips.
        """
        left = self.frame_clip_end - np.arange(self.nframe)
        return (left >= min_frames) & (self.heldout[self.frame_clip] == heldout)

    def seconds(self, heldout: bool = False) -> float:
        """Duration [s] of the training (or held-out) clips."""
        sel = self.heldout == heldout
        return float((self.clip_end[sel] - self.clip_start[sel] + 1).sum() / self.fps)


def corpus_clips(corpus: str | None, minutes: float, seed: int) -> list:
    """The corpus's MotionClips: read from the folder `corpus`, or synthesized (`minutes`, `seed`) — once per
    process: an evaluation needs them for the library, the falls' waypoints and motion matching (~5 s each for
    30 minutes). The clips are shared, so callers only read them."""
    if corpus is not None:
        from warp_boxloco.motion.corpus import load_corpus

        return load_corpus(corpus)
    return list(_synthesized(float(minutes), int(seed)))


@functools.lru_cache(maxsize=2)
def _synthesized(minutes: float, seed: int) -> tuple:
    from warp_boxloco.motion.corpus import synthesize_corpus

    return tuple(synthesize_corpus(minutes, seed=seed))


def load_library(
    topo: Topology,
    corpus: str | None = None,
    minutes: float = 6.0,
    seed: int = 0,
    heldout_every: int = 10,
    fps: float = 30.0,
    extra: Callable[[list], tuple[list[str], list[np.ndarray]]] | None = None,
) -> ReferenceLibrary:
    """Reference library of the motion corpus (warp_boxloco.motion): a corpus folder or a synthesized one.

    Args:
        topo: joint layout of the character.
        corpus: folder written by ``python -m warp_boxloco.motion corpus``; None synthesizes in memory.
        minutes: length of the synthesized corpus.
        seed: seed of the synthesized corpus.
        heldout_every: hold out every k-th clip of the corpus for evaluation.
        fps: frame rate the clips are resampled to.
        extra: more training clips made from the corpus's training clips (MotionClips at `fps`), as names and
            qpos tracks at `fps` (`training.envs.generated.generated_clips`); appended after the corpus, never
            held out.
    """
    clips = corpus_clips(corpus, minutes, seed)
    clips = [c if abs(c.fps - fps) <= 1e-9 else c.resample(fps) for c in clips]
    qpos = [c.to_qpos() for c in clips]
    names = [c.name for c in clips]
    heldout = heldout_pattern(len(clips), heldout_every)
    if extra is not None:
        more_names, more_qpos = extra([c for c, h in zip(clips, heldout, strict=True) if not h])
        names, qpos = names + list(more_names), qpos + list(more_qpos)
    lib = ReferenceLibrary.from_clips(qpos, fps, topo, names=names)
    lib.heldout[: len(clips)] = heldout
    return lib


def fingerprint(lib: ReferenceLibrary) -> str:
    """Short hash of a library's frames and split, bit-exact (shown in checkpoints and reports)."""
    import hashlib

    h = hashlib.sha1(lib.qpos.tobytes())
    h.update(lib.clip_end.tobytes())
    h.update(lib.heldout.tobytes())
    return h.hexdigest()[:16]


# A synthesized corpus is not bit-identical across machines: numpy's SIMD sin/cos/exp differ in their last
# bits between CPUs (an H100 host and the 2-core dev box hashed the same seed differently), so a resume
# compares the layout exactly and the frames to a tolerance instead of trusting the exact hash.
_BLOCK = 90  # frames per mean in `corpus_signature`
_SIGNATURE_ATOL = 1e-4  # m / rad / quaternion component, on block means


def corpus_signature(lib: ReferenceLibrary) -> dict:
    """What a checkpoint records to recognise its corpus on another machine: `fingerprint`, a hash of the
    layout (frames, clip ends, held-out split) and the mean qpos of every `_BLOCK` frames (float32, ~0.4 MB
    per hour of motion)."""
    import hashlib

    h = hashlib.sha1(np.asarray(lib.qpos.shape, np.int64).tobytes())
    h.update(lib.clip_end.tobytes())
    h.update(lib.heldout.tobytes())
    q = lib.qpos.astype(np.float64)
    starts = np.arange(0, len(q), _BLOCK)
    counts = np.diff(np.append(starts, len(q)))[:, None]
    means = (np.add.reduceat(q, starts, axis=0) / counts).astype(np.float32)
    return {"fingerprint": fingerprint(lib), "layout": h.hexdigest()[:16], "frame_means": means}


def same_corpus(recorded: dict, lib: ReferenceLibrary) -> bool:
    """Whether a checkpoint's `corpus` record (`corpus_signature` or, from older checkpoints, the exact
    `fingerprint` alone) describes this library."""
    if recorded.get("fingerprint") == fingerprint(lib):
        return True
    if "frame_means" not in recorded:
        return False
    mine = corpus_signature(lib)
    theirs = np.asarray(recorded["frame_means"], np.float64)
    return (recorded.get("layout") == mine["layout"] and theirs.shape == mine["frame_means"].shape
            and bool(np.all(np.abs(theirs - mine["frame_means"]) <= _SIGNATURE_ATOL)))
