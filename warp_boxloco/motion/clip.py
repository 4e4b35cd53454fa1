"""`MotionClip`: a sampled motion of a skeleton, and the operations on it.

Representation (documented contract, other packages rely on it):

* `fps` frames per second; `root_pos` (T, 3) world position of the root body [m], Z up;
  `root_quat` (T, 4) its world orientation, wxyz.
* `joint_quat` (T, J, 4): every joint's local rotation in the skeleton's joint order, wxyz, child frame
  (MuJoCo's ball-joint qpos meaning). **Hinge joints are stored as quaternions too**: a hinge angle a
  about axis n is the quaternion (cos a/2, n sin a/2). Converting to qpos takes the twist of the stored
  quaternion about the hinge axis (`quat.swing_twist`), which is exact for hinge-only rotations and the
  closest hinge angle otherwise (e.g. after retargeting a 3-DoF source wrist).
* `contacts` optional (T, C) bool foot-contact labels, columns named by `contact_names`
  (the synthesizer writes ["lankle", "rankle"]).
* `labels` optional dict of per-frame (T, ...) arrays carried through slicing/resampling (e.g. gait mode).

qpos/qvel use the humanoid's MuJoCo layout: root xyz + quat, then per joint (in order) 4 numbers for a
ball, 1 for a hinge; qvel root linear velocity in the world frame, root angular velocity in the root
body frame, ball angular velocity in the child frame (MuJoCo's `mj_differentiatePos` convention).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from . import quat as Q
from .skeleton import BALL, HINGE, Skeleton, fk, humanoid_skeleton


@dataclasses.dataclass
class MotionClip:
    """A motion of `skeleton` sampled at `fps`; see the module docstring for the conventions."""

    fps: float
    root_pos: np.ndarray  # (T, 3)
    root_quat: np.ndarray  # (T, 4)
    joint_quat: np.ndarray  # (T, J, 4)
    skeleton: Skeleton = dataclasses.field(default_factory=humanoid_skeleton, repr=False)
    contacts: np.ndarray | None = None  # (T, C) bool
    contact_names: list[str] = dataclasses.field(default_factory=list)
    labels: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)  # name -> (T, ...)
    name: str = ""

    def __post_init__(self) -> None:
        self.root_pos = np.asarray(self.root_pos, dtype=np.float64)
        self.root_quat = np.asarray(self.root_quat, dtype=np.float64)
        self.joint_quat = np.asarray(self.joint_quat, dtype=np.float64)
        t = self.root_pos.shape[0]
        j = self.skeleton.njoint
        if self.root_pos.shape != (t, 3) or self.root_quat.shape != (t, 4) or self.joint_quat.shape != (t, j, 4):
            raise ValueError(
                f"MotionClip {self.name!r}: shapes root_pos {self.root_pos.shape}, root_quat {self.root_quat.shape}, "
                f"joint_quat {self.joint_quat.shape} do not match T={t}, J={j}")
        if self.contacts is not None:
            self.contacts = np.asarray(self.contacts, dtype=bool)
            if self.contacts.shape[0] != t:
                raise ValueError(f"MotionClip {self.name!r}: contacts have {self.contacts.shape[0]} frames, not {t}")
        for k, v in self.labels.items():
            if len(v) != t:
                raise ValueError(f"MotionClip {self.name!r}: label {k!r} has {len(v)} frames, not {t}")
        if not self.fps > 0:
            raise ValueError(f"MotionClip {self.name!r}: fps must be positive, got {self.fps}")

    @property
    def num_frames(self) -> int:
        """Number of frames T."""
        return int(self.root_pos.shape[0])

    def first_non_finite_frame(self) -> int | None:
        """Index of the first frame with a NaN or infinity in its root or joint rotations (None: all finite)."""
        ok = (np.isfinite(self.root_pos).all(axis=1) & np.isfinite(self.root_quat).all(axis=1)
              & np.isfinite(self.joint_quat).all(axis=(1, 2)))
        return None if ok.all() else int(np.argmin(ok))

    @property
    def duration(self) -> float:
        """Length in seconds, (T - 1) / fps."""
        return (self.num_frames - 1) / self.fps

    def copy(self) -> MotionClip:
        """A deep copy (the skeleton is shared)."""
        return dataclasses.replace(
            self, root_pos=self.root_pos.copy(), root_quat=self.root_quat.copy(), joint_quat=self.joint_quat.copy(),
            contacts=None if self.contacts is None else self.contacts.copy(),
            contact_names=list(self.contact_names), labels={k: v.copy() for k, v in self.labels.items()})

    def fk(self) -> tuple[np.ndarray, np.ndarray]:
        """World positions (T, J + 1, 3) and orientations (T, J + 1, 4) of all bodies, root first."""
        return fk(self.skeleton, self.root_pos, self.root_quat, self.joint_quat)

    # ------------------------------------------------------------------ qpos / qvel
    def to_qpos(self) -> np.ndarray:
        """MuJoCo qpos (T, nq): root xyz, root quat, then per joint a quat (ball) or an angle (hinge)."""
        cols = [self.root_pos, Q.normalize(self.root_quat)]
        for j, kind in enumerate(self.skeleton.joint_type):
            q = self.joint_quat[:, j]
            if kind == BALL:
                cols.append(Q.normalize(q))
            else:
                cols.append(Q.swing_twist(q, self.skeleton.joint_axis[j])[1][:, None])
        return np.concatenate(cols, axis=1)

    def to_qvel(self, method: str = "central") -> np.ndarray:
        """Finite-difference MuJoCo qvel (T, nv).

        Args:
            method: "forward" gives frame t the velocity that carries qpos[t] to qpos[t + 1]
                (mj_differentiatePos(qpos[t], qpos[t+1]) * fps; the last frame repeats the previous one);
                "central" uses qpos[t - 1] -> qpos[t + 1] over 2 / fps (one-sided at the ends).
        """
        return qvel_from_qpos(self.skeleton, self.to_qpos(), self.fps, method)

    @classmethod
    def from_qpos(cls, qpos: np.ndarray, fps: float, skeleton: Skeleton | None = None, **kw: object) -> MotionClip:
        """Build a clip from MuJoCo qpos (T, nq) of `skeleton` (default: the shipped humanoid)."""
        skel = skeleton or humanoid_skeleton()
        qpos = np.asarray(qpos, dtype=np.float64)
        nq = 7 + sum(4 if k == BALL else 1 for k in skel.joint_type)
        if qpos.ndim != 2 or qpos.shape[1] != nq:
            raise ValueError(f"qpos must have shape (T, {nq}) for this skeleton, got {qpos.shape}")
        jq = np.empty((qpos.shape[0], skel.njoint, 4))
        a = 7
        for j, kind in enumerate(skel.joint_type):
            if kind == BALL:
                jq[:, j] = Q.normalize(qpos[:, a:a + 4])
                a += 4
            else:
                jq[:, j] = Q.from_axis_angle(skel.joint_axis[j], qpos[:, a])
                a += 1
        return cls(fps=fps, root_pos=qpos[:, :3], root_quat=Q.normalize(qpos[:, 3:7]), joint_quat=jq,
                   skeleton=skel, **kw)

    # ------------------------------------------------------------------ editing
    def slice(self, start: int, stop: int | None = None, step: int = 1) -> MotionClip:
        """Frames [start:stop:step] as a new clip (fps divided by step; step >= 1, see `reversed`)."""
        if step < 1:
            raise ValueError(f"slice step must be >= 1, got {step} (use reversed() to play backwards)")
        s = slice(start, stop, step)
        return dataclasses.replace(
            self, fps=self.fps / step, root_pos=self.root_pos[s].copy(), root_quat=self.root_quat[s].copy(),
            joint_quat=self.joint_quat[s].copy(), contacts=None if self.contacts is None else self.contacts[s].copy(),
            contact_names=list(self.contact_names), labels={k: v[s].copy() for k, v in self.labels.items()})

    def reversed(self) -> MotionClip:
        """The clip played backwards (same fps); contacts and labels reversed too."""
        r = slice(None, None, -1)
        return dataclasses.replace(
            self, root_pos=self.root_pos[r].copy(), root_quat=self.root_quat[r].copy(),
            joint_quat=self.joint_quat[r].copy(), contacts=None if self.contacts is None else self.contacts[r].copy(),
            contact_names=list(self.contact_names), labels={k: v[r].copy() for k, v in self.labels.items()})

    def resample(self, fps: float) -> MotionClip:
        """The clip at another frame rate over the same duration: lerp positions, slerp rotations.

        Contacts and labels take the nearest source frame.
        """
        n = int(np.floor(self.duration * fps + 1e-9)) + 1
        t = np.arange(n) / fps * self.fps  # fractional source frame
        i0 = np.clip(np.floor(t).astype(int), 0, self.num_frames - 1)
        i1 = np.minimum(i0 + 1, self.num_frames - 1)
        w = t - i0  # (n,)
        pos = self.root_pos[i0] * (1 - w[:, None]) + self.root_pos[i1] * w[:, None]
        rq = Q.slerp(self.root_quat[i0], self.root_quat[i1], w)
        jq = Q.slerp(self.joint_quat[i0], self.joint_quat[i1], np.broadcast_to(w[:, None], (n, self.skeleton.njoint)))
        near = np.clip(np.rint(t).astype(int), 0, self.num_frames - 1)
        return dataclasses.replace(
            self, fps=float(fps), root_pos=pos, root_quat=rq, joint_quat=jq,
            contacts=None if self.contacts is None else self.contacts[near].copy(),
            contact_names=list(self.contact_names), labels={k: v[near].copy() for k, v in self.labels.items()})

    def mirror(self) -> MotionClip:
        """Left/right mirror image in the sagittal (x-z) plane: y -> -y and left joints swap with right.

        A reflection R -> M R M (M = diag(1, -1, 1)) maps quaternion (w, x, y, z) to (w, -x, y, -z). This is
        an exact involution (sign flips and permutations only); it yields a valid motion of the same
        skeleton when the skeleton is left/right symmetric in its rest pose, as our humanoid is.
        """
        perm = self.skeleton.mirror_map()
        flip = np.array([1.0, -1.0, 1.0, -1.0])
        pos = self.root_pos * np.array([1.0, -1.0, 1.0])
        names = list(self.contact_names)
        contacts = None
        if self.contacts is not None:
            # column i of the mirror is the column of the mirrored name (e.g. lankle <-> rankle)
            def partner(n: str) -> str:
                if n not in self.skeleton.joint_names:
                    return n
                m = self.skeleton.joint_names[perm[self.skeleton.index(n)]]
                return m if m in names else n

            contacts = self.contacts[:, [names.index(partner(n)) for n in names]].copy()
        return dataclasses.replace(
            self, root_pos=pos, root_quat=self.root_quat * flip, joint_quat=self.joint_quat[:, perm] * flip,
            contacts=contacts, contact_names=names, labels={k: v.copy() for k, v in self.labels.items()},
            name=self.name + "_mirror" if not self.name.endswith("_mirror") else self.name[: -len("_mirror")])

    def transformed(self, yaw: float, offset: np.ndarray) -> MotionClip:
        """The clip rotated about world z by `yaw` [rad] (about the origin), then translated by `offset` (3,)."""
        qz = Q.from_axis_angle(np.array([0.0, 0.0, 1.0]), yaw)
        out = self.copy()
        out.root_pos = Q.rotate(qz, self.root_pos) + np.asarray(offset, dtype=np.float64)
        out.root_quat = Q.mul(qz, self.root_quat)
        return out


def snap_fps(fps: float, rel: float = 1e-4) -> float:
    """`fps` rounded to a whole number when within `rel` of it (files store 1/30 s as 0.033332 or 0.0333333)."""
    r = round(fps)
    return float(r) if r > 0 and abs(fps - r) <= rel * fps else float(fps)


def qvel_from_qpos(skel: Skeleton, qpos: np.ndarray, fps: float, method: str = "central") -> np.ndarray:
    """Finite-difference MuJoCo qvel (T, nv) of qpos (T, nq); see `MotionClip.to_qvel`."""
    qpos = np.asarray(qpos, dtype=np.float64)
    t = qpos.shape[0]
    if t < 2:
        raise ValueError("need at least 2 frames for velocities")
    if method == "forward":
        a, b, dt = np.arange(t - 1), np.arange(1, t), 1.0 / fps
        v = _diff_pos(skel, qpos[a], qpos[b], dt)
        return np.concatenate([v, v[-1:]], axis=0)
    if method != "central":
        raise ValueError(f"method must be 'forward' or 'central', got {method!r}")
    a = np.concatenate([[0], np.arange(t - 2), [t - 2]])
    b = np.concatenate([[1], np.arange(2, t), [t - 1]])
    dt = (b - a) / fps
    return _diff_pos(skel, qpos[a], qpos[b], dt[:, None])


def _diff_pos(skel: Skeleton, q1: np.ndarray, q2: np.ndarray, dt: np.ndarray | float) -> np.ndarray:
    """MuJoCo's mj_differentiatePos for this skeleton's layout, (N, nv)."""
    cols = [(q2[:, :3] - q1[:, :3]), Q.to_rotvec(Q.mul(Q.conj(q1[:, 3:7]), q2[:, 3:7]))]
    a = 7
    for kind in skel.joint_type:
        if kind == BALL:
            cols.append(Q.to_rotvec(Q.mul(Q.conj(q1[:, a:a + 4]), q2[:, a:a + 4])))
            a += 4
        elif kind == HINGE:
            cols.append(q2[:, a:a + 1] - q1[:, a:a + 1])
            a += 1
    return np.concatenate(cols, axis=1) / dt


def concatenate(clips: list[MotionClip], blend_frames: int = 0, align: bool = True) -> MotionClip:
    """Join clips end to end, cross-fading `blend_frames` frames at each seam.

    Args:
        clips: clips of one skeleton and fps.
        blend_frames: overlap length k; the last k frames of the running clip and the first k of the next
            are blended with a smoothstep weight (lerp positions, slerp rotations), so the result has
            sum(T) - k * (n - 1) frames. 0 butts them together.
        align: rotate (about z) and translate each next clip so its first frame's root heading and ground
            position match the frame it blends into (the last frame when k = 0); heights are kept.
    """
    if not clips:
        raise ValueError("concatenate needs at least one clip")
    out = clips[0].copy()
    for nxt in clips[1:]:
        if nxt.skeleton.joint_names != out.skeleton.joint_names or abs(nxt.fps - out.fps) > 1e-9:
            raise ValueError(f"cannot concatenate {nxt.name!r}: skeleton or fps differ")
        k = int(blend_frames)
        if k < 0 or k > min(out.num_frames, nxt.num_frames):
            raise ValueError(f"blend_frames {k} must be within [0, min clip length]")
        b = nxt.copy()
        if align:
            anchor = out.num_frames - max(k, 1)
            dyaw = Q.yaw(out.root_quat[anchor]) - Q.yaw(b.root_quat[0])
            b = b.transformed(dyaw, np.zeros(3))
            off = out.root_pos[anchor] - b.root_pos[0]
            off[2] = 0.0
            b.root_pos = b.root_pos + off
        head = out.slice(0, out.num_frames - k)
        if k:
            a_tail = out.slice(out.num_frames - k)
            w = (np.arange(1, k + 1) / (k + 1))
            w = w * w * (3.0 - 2.0 * w)  # smoothstep: zero slope at both ends of the seam
            bl = b.slice(0, k)
            bl.root_pos = a_tail.root_pos * (1 - w[:, None]) + bl.root_pos * w[:, None]
            bl.root_quat = Q.slerp(a_tail.root_quat, bl.root_quat, w)
            wj = np.broadcast_to(w[:, None], bl.joint_quat.shape[:2])  # (k, J)
            bl.joint_quat = Q.slerp(a_tail.joint_quat, bl.joint_quat, wj)
            parts = [head, bl, b.slice(k)]
        else:
            parts = [head, b]
        out = _stack(parts, out.name)
    return out


def _stack(parts: list[MotionClip], name: str) -> MotionClip:
    first = parts[0]
    has_c = all(p.contacts is not None for p in parts)
    keys = set.intersection(*(set(p.labels) for p in parts))
    return MotionClip(
        fps=first.fps, root_pos=np.concatenate([p.root_pos for p in parts]),
        root_quat=np.concatenate([p.root_quat for p in parts]),
        joint_quat=np.concatenate([p.joint_quat for p in parts]), skeleton=first.skeleton,
        contacts=np.concatenate([p.contacts for p in parts]) if has_c else None,
        contact_names=list(first.contact_names) if has_c else [],
        labels={k: np.concatenate([p.labels[k] for p in parts]) for k in keys}, name=name)
