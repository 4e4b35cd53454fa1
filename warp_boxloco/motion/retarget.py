"""Retargeting a clip of any skeleton onto the humanoid: rest-pose alignment plus a name map.

Method (per frame, all joints at once):

1. **Map**: a user-editable table of `target <- source` lines (see `RetargetMap.parse`). A line
   `lowerback upperback chest <- chest` *spreads* one source joint over a chain of target joints: the
   chain's total rotation is split into equal powers R^(1/n), so the chain's end orientation is exact.
   Target joints without a line keep their rest rotation (identity).
2. **Rest alignment**: for each mapped joint, a constant offset M_j = W_s,rest^-1 A_j^-1 W_j,rest where
   A_j is the shortest-arc rotation taking the source bone direction (joint -> next mapped descendant)
   onto the target's, both in their rest poses. Then W_j(t) = W_s(t) M_j: the target bone points where the
   source bone points, whatever the two rest poses are (T-pose humanoid vs the DeepMimic arms-down rest).
3. **Root**: the hip centre follows the source hip centre scaled by the leg-length ratio, with the
   rest-pose hip height above the sole matched, so standing feet stay on the ground.
4. **Limits**: rotations beyond the target's joint ranges are scaled back into range
   (`synth.clamp_to_limits`), hinge joints keep their twist about the hinge axis.

Errors (`RetargetError`) name the unknown joint and the map line.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from . import quat as Q
from .clip import MotionClip
from .skeleton import Skeleton, fk, humanoid_skeleton


class RetargetError(ValueError):
    """A retarget map names a joint that does not exist, or is malformed (message names line and joint)."""


@dataclasses.dataclass
class RetargetMap:
    """Target joint chains, each driven by one source joint (or the source root)."""

    entries: list[tuple[list[str], str]]  # ([target joints...], source joint)
    source_hips: tuple[str, str] = ("", "")  # (left, right) source hip joints for the root placement
    name: str = ""

    @classmethod
    def parse(cls, text: str, name: str = "<map>") -> RetargetMap:
        """Parse the table format.

        One mapping per line: `target [target ...] <- source`; `#` starts a comment; a line
        `hips <- left_source_hip right_source_hip` names the source hips used to place the root.
        The root is mapped with the target root's name (e.g. `pelvis <- Hips`).
        """
        entries: list[tuple[list[str], str]] = []
        hips = ("", "")
        for ln, raw in enumerate(text.splitlines(), start=1):
            line = raw.split("#", 1)[0].strip()
            if not line:
                continue
            if "<-" not in line:
                raise RetargetError(f"{name}: line {ln}: expected 'target ... <- source', got {raw.strip()!r}")
            lhs, rhs = (s.split() for s in line.split("<-", 1))
            if not lhs or not rhs:
                raise RetargetError(f"{name}: line {ln}: empty side in {raw.strip()!r}")
            if lhs == ["hips"]:
                if len(rhs) != 2:
                    raise RetargetError(f"{name}: line {ln}: 'hips <-' needs a left and a right source joint")
                hips = (rhs[0], rhs[1])
                continue
            if len(rhs) != 1:
                raise RetargetError(f"{name}: line {ln}: one source joint per line, got {rhs}")
            entries.append((lhs, rhs[0]))
        return cls(entries=entries, source_hips=hips, name=name)

    def to_text(self) -> str:
        """The map in its editable table format."""
        lines = [f"hips <- {self.source_hips[0]} {self.source_hips[1]}"] if self.source_hips[0] else []
        lines += [" ".join(t) + " <- " + s for t, s in self.entries]
        return "\n".join(lines) + "\n"

    def validate(self, source: Skeleton, target: Skeleton) -> None:
        """Raise RetargetError naming the first joint that neither skeleton has."""
        src = set(source.body_names)
        tgt = set(target.body_names)
        for targets, s in self.entries:
            if s not in src:
                raise RetargetError(f"{self.name}: unknown source joint {s!r} (source joints: {source.body_names})")
            for t in targets:
                if t not in tgt:
                    raise RetargetError(f"{self.name}: unknown target joint {t!r} (target joints: {target.body_names})")
        for h in self.source_hips:
            if h and h not in src:
                raise RetargetError(f"{self.name}: unknown source hip joint {h!r}")


DEEPMIMIC_MAP = RetargetMap.parse("""
# humanoid <- DeepMimic humanoid (pybullet_data/humanoid/humanoid.urdf)
hips <- left_hip right_hip
pelvis <- root
lowerback upperback chest <- chest
lowerneck upperneck <- neck
lhip <- left_hip
lknee <- left_knee
lankle <- left_ankle
rhip <- right_hip
rknee <- right_knee
rankle <- right_ankle
lshoulder <- left_shoulder
lelbow <- left_elbow
rshoulder <- right_shoulder
relbow <- right_elbow
""", name="DEEPMIMIC_MAP")

# a Mixamo/CMU-like BVH naming (Hips, Spine, LeftUpLeg...), as many exporters write it
BVH_MAP = RetargetMap.parse("""
hips <- LeftUpLeg RightUpLeg
pelvis <- Hips
lowerback <- Spine
upperback <- Spine1
chest <- Spine2
lowerneck <- Neck
upperneck <- Head
lhip <- LeftUpLeg
lknee <- LeftLeg
lankle <- LeftFoot
rhip <- RightUpLeg
rknee <- RightLeg
rankle <- RightFoot
lclavicle <- LeftShoulder
lshoulder <- LeftArm
lelbow <- LeftForeArm
lwrist <- LeftHand
rclavicle <- RightShoulder
rshoulder <- RightArm
relbow <- RightForeArm
rwrist <- RightHand
""", name="BVH_MAP")


def _rest_world(skel: Skeleton) -> tuple[np.ndarray, np.ndarray]:
    return fk(skel, np.zeros(3), Q.identity(), Q.identity((skel.njoint,)))


def _lowest_rest_point(skel: Skeleton, xpos: np.ndarray, body: int, frame: np.ndarray) -> float:
    """Height of a foot's lowest rest point (sole box, else end site, else the joint); `frame` rotates local offsets."""
    if body in skel.boxes:
        pos, half = skel.boxes[body]
        corners = pos + half * np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        return float(xpos[body, 2] + np.min(Q.rotate(frame, corners)[:, 2]))
    if body in skel.end_sites:
        return float(min(xpos[body, 2], xpos[body, 2] + Q.rotate(frame, skel.end_sites[body])[2]))
    return float(xpos[body, 2])


def retarget(clip: MotionClip, rmap: RetargetMap, target: Skeleton | None = None,
             target_feet: tuple[str, str] = ("lankle", "rankle"), clamp: bool = True) -> MotionClip:
    """Retarget `clip` (any skeleton) onto `target` (default: the humanoid) with `rmap`; see the module doc."""
    from .synth import clamp_to_limits

    tgt = target or humanoid_skeleton()
    src = clip.skeleton
    rmap.validate(src, tgt)
    t = clip.num_frames
    s_xpos, s_xquat = clip.fk()  # (T, Bs, 3/4)
    s_rest_p, s_rest_q = _rest_world(src)
    t_rest_p, t_rest_q = _rest_world(tgt)
    sb = {n: i for i, n in enumerate(src.body_names)}
    tb = {n: i for i, n in enumerate(tgt.body_names)}
    driver: dict[int, int] = {}  # target body -> source body
    spread: list[list[int]] = []
    for targets, s in rmap.entries:
        ids = [tb[x] for x in targets]
        # the chain's last joint carries the source rotation; the spread step shares it out
        driver[ids[-1]] = sb[s]
        if len(ids) > 1:
            spread.append(ids)
    parent = np.concatenate([[-1], tgt.joint_parent])

    def next_driven(body: int) -> int | None:
        stack = [j + 1 for j in tgt.children(body)]
        while stack:
            b = stack.pop(0)
            if b in driver:
                return b
            stack += [j + 1 for j in tgt.children(b)]
        return None

    # constant offsets M_j: first turn the source's rest frame onto the target's (root alignment A_root),
    # then per bone the shortest arc from the aligned source bone onto the target bone
    a_root = _root_alignment(rmap, src, driver, t_rest_p, s_rest_p, sb) if 0 in driver else Q.identity()
    s_al = Q.rotate(a_root, s_rest_p)  # (Bs, 3) source rest positions in the target's rest frame
    offs: dict[int, np.ndarray] = {}
    for b, s in driver.items():
        a = a_root
        d = next_driven(b)
        if b != 0 and d is not None:
            vt = t_rest_p[d] - t_rest_p[b]
            vs = s_al[driver[d]] - s_al[s]
            if np.linalg.norm(vt) > 1e-6 and np.linalg.norm(vs) > 1e-6:
                a = Q.mul(_shortest_arc(Q.normalize(vs), Q.normalize(vt)), a_root)
        offs[b] = Q.mul(Q.mul(Q.conj(s_rest_q[s]), Q.conj(a)), t_rest_q[b])
    # world orientations of driven bodies, then locals down the tree
    world = np.empty((t, tgt.njoint + 1, 4))
    root_src = driver.get(0)
    world[:, 0] = Q.mul(s_xquat[:, root_src], offs[0]) if root_src is not None else clip.root_quat
    jq = Q.identity((t, tgt.njoint))
    for j in range(tgt.njoint):
        b = j + 1
        p = int(parent[b])
        base = Q.mul(world[:, p], tgt.rest_quat[j])
        if b in driver:
            w = Q.mul(s_xquat[:, driver[b]], offs[b])
            jq[:, j] = Q.mul(Q.conj(base), w)
        world[:, b] = Q.mul(base, jq[:, j])
    for chain in spread:  # equal shares R^(1/n) of the chain's product of locals (rest quats identity)
        total = Q.identity((t,))
        for b in chain:
            total = Q.mul(total, jq[:, b - 1])
        share = Q.from_rotvec(Q.to_rotvec(total) / len(chain))
        for b in chain:
            jq[:, b - 1] = share
    for j, kind in enumerate(tgt.joint_type):  # hinges keep their twist about the axis
        if kind == "hinge":
            jq[:, j] = Q.from_axis_angle(tgt.joint_axis[j], Q.swing_twist(jq[:, j], tgt.joint_axis[j])[1])
    if clamp:
        jq = clamp_to_limits(tgt, jq)
    # root placement from the hip centres
    lh, rh = rmap.source_hips
    if not lh:
        raise RetargetError(f"{rmap.name}: the map needs a 'hips <- left right' line to place the root")
    s_hip = 0.5 * (s_xpos[:, sb[lh]] + s_xpos[:, sb[rh]])  # (T, 3)
    t_feet = [tb[n] for n in target_feet]
    t_hips = [int(parent[int(parent[f])]) for f in t_feet]  # foot <- knee <- hip
    ratio = _leg_length(tgt, t_rest_p, t_hips[0]) / _leg_length(src, s_rest_p, sb[lh])
    s_sole = _lowest_rest_point(src, s_al, _foot_of(src, sb[lh]), a_root)
    t_sole = _lowest_rest_point(tgt, t_rest_p, t_feet[0], Q.identity())
    s_hip_rest = 0.5 * (s_al[sb[lh]] + s_al[sb[rh]])
    t_hip_rest = 0.5 * (t_rest_p[t_hips[0]] + t_rest_p[t_hips[1]])
    hip = s_hip * ratio
    # standing height: the rest hip height above the sole maps onto the target's
    hip[:, 2] = (s_hip[:, 2] - (s_hip_rest[2] - s_sole)) * ratio + (t_hip_rest[2] - t_sole)
    root_pos = hip - Q.rotate(world[:, 0], t_hip_rest)  # t_hip_rest is relative to the root at the origin
    return MotionClip(fps=clip.fps, root_pos=root_pos, root_quat=world[:, 0], joint_quat=jq, skeleton=tgt,
                      contacts=None, name=clip.name + "_retarget", labels={k: v.copy() for k, v in clip.labels.items()})


def _foot_of(skel: Skeleton, hip_body: int) -> int:
    """The last body of the chain below a hip (its foot)."""
    b = hip_body
    while True:
        kids = skel.children(b)
        if not kids:
            return b
        b = kids[0] + 1


def _leg_length(skel: Skeleton, rest_p: np.ndarray, hip_body: int) -> float:
    """Hip-to-ankle distance in the rest pose (the ankle is the second body below the hip)."""
    b = hip_body
    for _ in range(2):
        kids = skel.children(b)
        if not kids:
            break
        b = kids[0] + 1
    return float(np.linalg.norm(rest_p[b] - rest_p[hip_body]))


def _root_alignment(rmap: RetargetMap, src: Skeleton, driver: dict[int, int], t_rest_p: np.ndarray,
                    s_rest_p: np.ndarray, sb: dict[str, int]) -> np.ndarray:
    """Rotation taking the source's rest body frame onto the target's, snapped to a multiple of 90 degrees.

    Frames: x = left (left hip - right hip), z = up (hip centre -> highest driven target body's source),
    y = z cross x. Snapping keeps the exact alignment of skeletons that share a convention (no tilt from
    slightly different spine offsets) while fixing a different up/forward convention (SMPL's Y up).
    """
    lh, rh = rmap.source_hips
    tl = next((b for b, s_ in driver.items() if s_ == sb.get(lh)), None)
    tr = next((b for b, s_ in driver.items() if s_ == sb.get(rh)), None)
    if not lh or tl is None or tr is None:
        return Q.identity()
    top = max(driver, key=lambda b: t_rest_p[b, 2])

    def frame(p: np.ndarray, left: int, right: int, up_body: int) -> np.ndarray:
        x = Q.normalize(p[left] - p[right])
        u = p[up_body] - 0.5 * (p[left] + p[right])
        z = Q.normalize(u - np.dot(u, x) * x)
        return np.stack([x, np.cross(z, x), z], axis=1)

    rt = frame(t_rest_p, tl, tr, top)
    rs = frame(s_rest_p, sb[lh], sb[rh], driver[top])
    a = rt @ rs.T
    snapped = np.zeros((3, 3))
    for i in range(3):  # nearest signed permutation, row by row
        k = int(np.argmax(np.abs(a[i])))
        snapped[i, k] = np.sign(a[i, k])
    if abs(np.linalg.det(snapped) - 1.0) > 1e-9:
        return Q.from_matrix(a)
    return Q.from_matrix(snapped)


def _shortest_arc(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Unit quaternion of the smallest rotation taking unit vector a onto unit vector b."""
    c = np.cross(a, b)
    d = float(np.dot(a, b))
    if d < -1 + 1e-9:  # opposite: any perpendicular axis
        axis = np.cross(a, [1.0, 0, 0])
        if np.linalg.norm(axis) < 1e-6:
            axis = np.cross(a, [0, 1.0, 0])
        return Q.from_axis_angle(Q.normalize(axis), np.pi)
    return Q.normalize(np.array([1.0 + d, *c]))


def to_humanoid(clip: MotionClip) -> MotionClip:
    """A clip whose joints carry the humanoid's names (e.g. read back from our own BVH) on the MJCF skeleton.

    Raises RetargetError naming the first joint the humanoid lacks; use `retarget` for other skeletons.
    """
    h = humanoid_skeleton()
    names = clip.skeleton.joint_names
    for n in names:
        if n not in h.joint_names:
            raise RetargetError(f"{clip.name}: joint {n!r} is not a humanoid joint; retarget it with a map instead")
    missing = [n for n in h.joint_names if n not in names]
    if missing:
        raise RetargetError(f"{clip.name}: humanoid joints missing from the clip: {missing}")
    perm = [names.index(n) for n in h.joint_names]
    jq = clip.joint_quat[:, perm]
    for j, kind in enumerate(h.joint_type):
        if kind == "hinge":
            jq[:, j] = Q.from_axis_angle(h.joint_axis[j], Q.swing_twist(jq[:, j], h.joint_axis[j])[1])
    return dataclasses.replace(clip, joint_quat=jq, skeleton=h, labels=dict(clip.labels))
