"""Motion-matching baseline (the paper's comparison in Table 3): follow a root trajectory by stitching corpus frames.

Features of database frame i (all in the frame's own heading frame, so they are invariant to where and
which way the clip walks):

* future root positions at +10/+20/+30 frames (2 each) and future heading directions (cos, sin) there,
* current root velocity (2) and yaw rate (1),
* both feet's positions (3 each) and velocities (3 each), so a jump keeps the gait phase.

Each group is divided by its standard deviation over the database and weighted. At run time the query
takes the trajectory part from the *desired* path (relative to where the character is now, so drift is
pulled back) and the pose part from the frame being played. Every `search_every` frames (or at a clip
end) the nearest database frame is looked up by brute force; if it is not the frame that would play
next anyway, playback jumps there with a `blend` -frame cross-fade (slerp of joints, lerp of root
height and velocity). The root is integrated from the played frames' local root displacements.
Finally `lock_feet` pins feet labelled in contact (the database frames' labels) to where they touched
down and re-solves the legs by IK, which removes most of the sliding the cross-fades cause.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from . import quat as Q
from .clip import MotionClip

_HORIZON = (10, 20, 30)


@dataclasses.dataclass
class MatchConfig:
    """Weights and timing of the matcher."""

    search_every: int = 10
    """Frames between nearest-neighbour searches."""
    blend: int = 6
    """Cross-fade length of a jump [frames]."""
    w_traj: float = 1.0
    """Weight of future positions and directions."""
    w_vel: float = 1.0
    """Weight of current root velocity and yaw rate."""
    w_feet: float = 0.75
    """Weight of foot positions and velocities."""
    min_gain: float = 0.02
    """A jump must lower the feature distance by this fraction over continuing."""
    foot_lock: bool = True
    """Post-process with foot-locking leg IK (feet labelled in contact keep their ground position)."""
    lock_fade: int = 4
    """Frames over which a released foot returns to the played pose."""


def _heading_frame(q: np.ndarray) -> np.ndarray:
    return Q.from_axis_angle(np.array([0.0, 0.0, 1.0]), Q.yaw(q))


@dataclasses.dataclass
class MatchingDatabase:
    """Per-frame features and playback data of a set of humanoid clips (one fps)."""

    fps: float
    features: np.ndarray  # (N, F) normalised, weighted
    scale: np.ndarray  # (F,) divisor applied to raw features
    clip_id: np.ndarray  # (N,)
    frame_id: np.ndarray  # (N,)
    joint_quat: np.ndarray  # (N, J, 4)
    root_height: np.ndarray  # (N,)
    root_tilt: np.ndarray  # (N, 4) root orientation relative to its heading frame
    delta: np.ndarray  # (N, 3) local root displacement (dx, dy) and yaw change to the next frame
    last_ok: np.ndarray  # (N,) bool: frame i + max horizon exists in the same clip
    skeleton: object = None
    contacts: np.ndarray | None = None  # (N, 2) bool foot contacts [lankle, rankle] of each frame

    @classmethod
    def build(cls, clips: list[MotionClip], cfg: MatchConfig | None = None) -> MatchingDatabase:
        """Index clips (all at the same fps, humanoid skeleton)."""
        cfg = cfg or MatchConfig()
        if not clips:
            raise ValueError("matching database needs at least one clip")
        fps = clips[0].fps
        raw, cid, fid, jq, rh, tilt, delta, ok, con = [], [], [], [], [], [], [], [], []
        for c, clip in enumerate(clips):
            if abs(clip.fps - fps) > 1e-9:
                raise ValueError(f"clip {clip.name!r} has fps {clip.fps}, database uses {fps}")
            f, d, okc, tl = _clip_features(clip)
            raw.append(f)
            delta.append(d)
            ok.append(okc)
            tilt.append(tl)
            cid.append(np.full(clip.num_frames, c))
            fid.append(np.arange(clip.num_frames))
            jq.append(clip.joint_quat)
            rh.append(clip.root_pos[:, 2])
            if clip.contacts is not None and clip.contact_names == ["lankle", "rankle"]:
                con.append(clip.contacts)
            else:
                from .metrics import height_contacts

                con.append(height_contacts(clip))
        raw = np.concatenate(raw)
        okm = np.concatenate(ok)
        groups = _groups()
        w = {"traj": cfg.w_traj, "vel": cfg.w_vel, "feet": cfg.w_feet}
        scale = np.ones(raw.shape[1])
        for name, sl in groups.items():
            sd = float(np.std(raw[okm, sl])) or 1.0
            scale[sl] = sd / w[name.split("_")[0]]
        return cls(fps=fps, features=raw / scale, scale=scale, clip_id=np.concatenate(cid),
                   frame_id=np.concatenate(fid),
                   joint_quat=np.concatenate(jq), root_height=np.concatenate(rh), root_tilt=np.concatenate(tilt),
                   delta=np.concatenate(delta), last_ok=okm, skeleton=clips[0].skeleton,
                   contacts=np.concatenate(con))

    def query(self, q: np.ndarray) -> tuple[int, float]:
        """Nearest valid database frame to raw feature vector q (F,): (index, squared distance)."""
        d = np.sum((self.features - q / self.scale) ** 2, axis=1)
        d[~self.last_ok] = np.inf
        i = int(np.argmin(d))
        return i, float(d[i])


def _groups() -> dict[str, slice]:
    h = len(_HORIZON)
    return {"traj_pos": slice(0, 2 * h), "traj_dir": slice(2 * h, 4 * h), "vel": slice(4 * h, 4 * h + 3),
            "feet_pos": slice(4 * h + 3, 4 * h + 9), "feet_vel": slice(4 * h + 9, 4 * h + 15)}


def _clip_features(clip: MotionClip) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    t = clip.num_frames
    hq = _heading_frame(clip.root_quat)  # (T, 4)
    inv = Q.conj(hq)
    yaw = np.unwrap(Q.yaw(clip.root_quat))
    xy = np.concatenate([clip.root_pos[:, :2], np.zeros((t, 1))], axis=1)
    feats = []
    hmax = max(_HORIZON)
    idx = np.arange(t)
    for h in _HORIZON:
        j = np.minimum(idx + h, t - 1)
        feats.append(Q.rotate(inv, xy[j] - xy)[:, :2])
    for h in _HORIZON:
        j = np.minimum(idx + h, t - 1)
        feats.append(np.stack([np.cos(yaw[j] - yaw), np.sin(yaw[j] - yaw)], axis=1))
    nxt = np.minimum(idx + 1, t - 1)
    vel = Q.rotate(inv, xy[nxt] - xy)[:, :2] * clip.fps
    dyaw = (yaw[nxt] - yaw) * clip.fps
    feats.append(np.concatenate([vel, dyaw[:, None]], axis=1))
    xpos, _ = clip.fk()
    feet = [clip.skeleton.index(n) + 1 for n in ("lankle", "rankle")]
    fp = np.concatenate([Q.rotate(inv, xpos[:, b] - clip.root_pos) for b in feet], axis=1)
    fv = np.concatenate([Q.rotate(inv, xpos[nxt, b] - xpos[:, b]) * clip.fps for b in feet], axis=1)
    feats += [fp, fv]
    delta = np.concatenate([vel / clip.fps, (yaw[nxt] - yaw)[:, None]], axis=1)
    ok = idx + hmax < t - 1
    tilt = Q.mul(inv, clip.root_quat)
    return np.concatenate(feats, axis=1), delta, ok, tilt


def match_trajectory(db: MatchingDatabase, path_xy: np.ndarray, heading: np.ndarray, cfg: MatchConfig | None = None,
                     name: str = "motion_matching", start_index: int | None = None) -> MotionClip:
    """Follow a desired root path by motion matching.

    Args:
        db: the database (its fps is the trajectory's fps).
        path_xy: (T, 2) desired root ground positions [m].
        heading: (T,) desired facing yaw [rad].
        cfg: matcher settings.
        name: clip name.
        start_index: database frame of the character's current pose (None: chosen by the first search
            with the database's mean foot features).

    Returns:
        A humanoid clip of T frames; labels "db_index" (T,) and "jump" (T,) bool.
    """
    cfg = cfg or MatchConfig()
    t_total = len(path_xy)
    heading = np.unwrap(np.asarray(heading, dtype=np.float64))
    pos = np.array(path_xy[0], dtype=np.float64)
    yaw = float(heading[0])
    nj = db.joint_quat.shape[1]
    out_pos = np.zeros((t_total, 3))
    out_q = np.zeros((t_total, 4))
    out_j = np.zeros((t_total, nj, 4))
    index = np.zeros(t_total, dtype=np.int64)
    jump = np.zeros(t_total, dtype=bool)
    cur: int | None = start_index
    prev: int | None = None  # index of the stream being faded out
    fade = 0
    for t in range(t_total):
        at_end = cur is not None and not db.last_ok[cur]
        if cur is None or t % cfg.search_every == 0 or at_end:
            q = _query(db, cur, pos, yaw, path_xy, heading, t)
            best, dist = db.query(q)
            keep = cur is not None and db.last_ok[cur]
            if keep:
                d_cur = float(np.sum((db.features[cur] - q / db.scale) ** 2))
                keep = dist > d_cur * (1 - cfg.min_gain)
            if cur is None:
                cur = best
            elif not keep and abs(best - cur) > 3:
                prev, cur, fade = cur, best, cfg.blend
                jump[t] = True
        # pose of the frame (cross-faded during a jump)
        jq, h, tilt, d = db.joint_quat[cur], db.root_height[cur], db.root_tilt[cur], db.delta[cur]
        if fade > 0 and prev is not None:
            w = 1.0 - fade / (cfg.blend + 1)
            jq = Q.slerp(db.joint_quat[prev], jq, np.full(nj, w))
            h = (1 - w) * db.root_height[prev] + w * h
            tilt = Q.slerp(db.root_tilt[prev], tilt, w)
            d = (1 - w) * db.delta[prev] + w * d
            prev = min(prev + 1, len(db.delta) - 1)
            fade -= 1
        yq = Q.from_axis_angle(np.array([0.0, 0.0, 1.0]), yaw)
        out_pos[t] = [pos[0], pos[1], h]
        out_q[t] = Q.mul(yq, tilt)
        out_j[t] = jq
        index[t] = cur
        # advance the root by the played frame's local displacement
        step = Q.rotate(yq, np.array([d[0], d[1], 0.0]))[:2]
        pos = pos + step
        yaw = yaw + float(d[2])
        cur = min(cur + 1, len(db.delta) - 1)
    clip = MotionClip(fps=db.fps, root_pos=out_pos, root_quat=out_q, joint_quat=out_j, skeleton=db.skeleton,
                      contacts=db.contacts[index] if db.contacts is not None else None,
                      contact_names=["lankle", "rankle"] if db.contacts is not None else [],
                      labels={"db_index": index, "jump": jump}, name=name)
    if cfg.foot_lock and clip.contacts is not None:
        clip = lock_feet(clip, cfg.lock_fade)
    return clip


def lock_feet(clip: MotionClip, fade: int = 4, near: float = 0.01) -> MotionClip:
    """Foot-locking IK: the parts of a contact foot that touch the ground stop sliding.

    For a foot labelled in contact, its sole corners within `near` of the ground are followed frame to
    frame; their mean horizontal slide is subtracted, accumulated over the contact, from the foot's
    position (heel/toe roll, which keeps the touching edge still, passes through unchanged), and any foot
    dipping into the ground is lifted onto it. The legs are
    re-solved with the synthesizer's two-link IK with the played foot orientation (then clamped to the
    joint ranges); after lift-off the accumulated offset fades out over `fade` frames.
    """
    from .metrics import _corners
    from .synth import _leg_ik, clamp_to_limits

    skel = clip.skeleton
    xpos, xquat = clip.fk()
    out = clip.copy()
    t_all = clip.num_frames
    for hip, foot in (("lhip", "lankle"), ("rhip", "rankle")):
        b = skel.index(foot) + 1
        c = clip.contacts[:, clip.contact_names.index(foot)]
        pos, half = skel.boxes[b]
        pts = xpos[:, b, None, :] + Q.rotate(xquat[:, b, None, :], _corners(half, pos)[None])  # (T, 4, 3)
        low = pts[..., 2] < near
        offset = np.zeros((t_all, 3))
        release, faded = None, 0
        for t in range(1, t_all):
            if c[t] and c[t - 1]:
                both = low[t] & low[t - 1]
                slide = (pts[t, both, :2] - pts[t - 1, both, :2]).mean(axis=0) if np.any(both) else np.zeros(2)
                offset[t, :2] = offset[t - 1, :2] - slide
                release, faded = offset[t].copy(), 0
            elif c[t]:  # touch-down: start from the faded remainder
                offset[t] = offset[t - 1]
            elif release is not None and faded < fade:
                faded += 1
                offset[t] = release * (1.0 - faded / (fade + 1))
            else:
                release = None
        target = xpos[:, b] + offset
        # and no sole corner below the ground (blended poses can dip a foot into it)
        target[:, 2] += np.maximum(0.0, -pts[..., 2].min(axis=1))
        fwd = Q.rotate(xquat[:, b], np.array([1.0, 0.0, 0.0]))
        fwd[:, 2] = 0.0
        hq, kq, aq, _ = _leg_ik(skel, hip, xquat[:, 0], xpos[:, skel.index(hip) + 1], target, xquat[:, b],
                                Q.normalize(fwd))
        h = skel.index(hip)
        out.joint_quat[:, h], out.joint_quat[:, h + 1], out.joint_quat[:, h + 2] = hq, kq, aq
    out.joint_quat = clamp_to_limits(skel, out.joint_quat)
    return out


def _query(db: MatchingDatabase, cur: int | None, pos: np.ndarray, yaw: float, path: np.ndarray, heading: np.ndarray,
           t: int) -> np.ndarray:
    """Raw feature vector: desired future trajectory relative to the character, pose part from frame `cur`."""
    n = len(path)
    c, s = np.cos(yaw), np.sin(yaw)
    parts = []
    for h in _HORIZON:
        d = path[min(t + h, n - 1)] - pos
        parts.append([c * d[0] + s * d[1], -s * d[0] + c * d[1]])
    for h in _HORIZON:
        a = heading[min(t + h, n - 1)] - yaw
        parts.append([np.cos(a), np.sin(a)])
    traj = np.concatenate(parts)
    if cur is None:
        # no pose yet: desired velocity from the path, feet from the database mean
        v = (path[min(t + 1, n - 1)] - path[t]) * db.fps
        vl = [c * v[0] + s * v[1], -s * v[0] + c * v[1], (heading[min(t + 1, n - 1)] - heading[t]) * db.fps]
        feet = np.mean(db.features[:, 4 * len(_HORIZON) + 3:] * db.scale[4 * len(_HORIZON) + 3:], axis=0)
        return np.concatenate([traj, vl, feet])
    raw = db.features[cur] * db.scale
    return np.concatenate([traj, raw[4 * len(_HORIZON):]])
