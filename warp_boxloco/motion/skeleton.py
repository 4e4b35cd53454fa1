"""Skeletons (a root body plus a tree of rotational joints) and forward kinematics in numpy and torch.

A `Skeleton` is what FK, BVH I/O, mirroring and retargeting need: names, parents, fixed offsets and rest
rotations of each joint's body in its parent frame, and per joint its kind (ball or one-axis hinge), axis
and range. Index conventions: body 0 is the root (the free-floating body, the pelvis of our humanoid);
body j + 1 belongs to joint j. `joint_parent[j]` is a *body* index (0 = root).

`humanoid_skeleton()` builds the skeleton of the shipped humanoid MJCF (or any MJCF with one free root and
ball/hinge joints at body origins) from `warp_boxloco.mjcf.load_spec`, including body masses (for the
centre of mass) and box geoms (the feet, for contact metrics).
"""

from __future__ import annotations

import dataclasses
import functools
import pathlib
import re

import numpy as np

from . import quat as Q

BALL = "ball"
HINGE = "hinge"

HUMANOID_XML = pathlib.Path(__file__).resolve().parents[1] / "assets" / "humanoid.xml"


class SkeletonError(ValueError):
    """A skeleton file or definition is malformed; the message names the file and element."""


@dataclasses.dataclass
class Skeleton:
    """A kinematic tree: root body + joints, each joint rotating the body it is named after."""

    root_name: str
    joint_names: list[str]
    joint_parent: np.ndarray  # (J,) int, body index of the parent (0 = root, j + 1 = joint j)
    offsets: np.ndarray  # (J, 3) body origin in the parent body frame [m]
    rest_quat: np.ndarray  # (J, 4) body rest orientation in the parent frame (MJCF body quat)
    joint_type: list[str]  # (J,) "ball" or "hinge"
    joint_axis: np.ndarray  # (J, 3) hinge axis in the body frame (unit; unused for ball)
    joint_range: np.ndarray  # (J, 2) rad: ball [0, max rotation angle]; hinge [lo, hi]; inf = unlimited
    end_sites: dict[int, np.ndarray] = dataclasses.field(default_factory=dict)  # body index -> leaf tip offset
    root_rest_height: float = 0.0  # root height in the rest pose (qpos0) [m]
    # body index -> (centre, half size) of its box geom (the feet: contact and skate metrics)
    boxes: dict[int, tuple[np.ndarray, np.ndarray]] = dataclasses.field(default_factory=dict)
    masses: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))  # (J + 1,) body masses [kg] if known
    coms: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 3)))  # (J + 1, 3) body-frame COMs

    @property
    def njoint(self) -> int:
        """Number of joints J (bodies are J + 1 with the root)."""
        return len(self.joint_names)

    @property
    def body_names(self) -> list[str]:
        """Root name then joint names, the FK output order."""
        return [self.root_name, *self.joint_names]

    def index(self, name: str) -> int:
        """Joint index of `name`; raises KeyError naming the joint if absent."""
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise KeyError(f"unknown joint {name!r}; joints are {self.joint_names}") from None

    def mirror_map(self) -> np.ndarray:
        """(J,) joint index of each joint's left/right counterpart (itself on the midline), from the names.

        Recognised patterns: a leading 'l'/'r' (our humanoid: lhip/rhip), 'Left'/'Right' anywhere, and
        'L_'/'R_' or '_l'/'_r' affixes.
        """
        pairs = [(r"^l(?=[a-z])", "r"), (r"^r(?=[a-z])", "l"), ("Left", "Right"), ("Right", "Left"),
                 ("left", "right"), ("right", "left"), (r"^L_", "R_"), (r"^R_", "L_"), (r"_l$", "_r"), (r"_r$", "_l")]
        out = np.arange(self.njoint)
        for j, name in enumerate(self.joint_names):
            for pat, rep in pairs:
                other = re.sub(pat, rep, name, count=1)
                if other != name and other in self.joint_names:
                    out[j] = self.joint_names.index(other)
                    break
        return out

    def children(self, body: int) -> list[int]:
        """Joint indices whose parent is `body`."""
        return [j for j in range(self.njoint) if int(self.joint_parent[j]) == body]


@functools.lru_cache(maxsize=8)
def _from_spec(path: str | None) -> Skeleton:
    """Build the skeleton from `warp_boxloco.mjcf.load_spec` (one free root, then ball/hinge joints)."""
    from ..mjcf import load_spec
    from ..spec import GeomType, JointType

    spec = load_spec(path)
    where = spec.path or "humanoid.xml"
    if spec.nbody < 2 or spec.body_jntnum[1] != 1 or spec.jnt_type[spec.body_jntadr[1]] != JointType.FREE:
        raise SkeletonError(f"{where}: the first body must carry one free joint (the root)")
    root = 1
    names, parents, offsets, rests, types, axes, ranges = [], [], [], [], [], [], []
    body_of: dict[int, int] = {root: 0}  # spec body id -> our body index
    boxes: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    for b in range(2, spec.nbody):
        if spec.body_rootid[b] != root:
            continue  # other free bodies (boxes of a scene) are not part of the character
        if spec.body_jntnum[b] != 1:
            raise SkeletonError(f"{where}: body {spec.body_name[b]}: expected one joint, found {spec.body_jntnum[b]}")
        j = spec.body_jntadr[b]
        kind = JointType(int(spec.jnt_type[j]))
        if kind not in (JointType.BALL, JointType.HINGE):
            raise SkeletonError(f"{where}: joint {spec.jnt_name[j]}: type {kind.name} not supported (ball, hinge)")
        if np.any(np.abs(spec.jnt_pos[j]) > 1e-12):
            raise SkeletonError(f"{where}: joint {spec.jnt_name[j]}: anchors off the body origin are not supported")
        names.append(spec.body_name[b])
        parents.append(body_of[int(spec.body_parentid[b])])
        offsets.append(np.array(spec.body_pos[b], dtype=np.float64))
        rests.append(Q.normalize(spec.body_quat[b]))
        types.append(BALL if kind == JointType.BALL else HINGE)
        axes.append(np.array(spec.jnt_axis[j], dtype=np.float64))
        if spec.jnt_limited[j]:
            ranges.append(np.array(spec.jnt_range[j], dtype=np.float64))
        else:
            ranges.append(np.array([0.0, np.inf]) if kind == JointType.BALL else np.array([-np.inf, np.inf]))
        body_of[b] = len(names)
    masses = np.zeros(len(names) + 1)
    coms = np.zeros((len(names) + 1, 3))
    for b, ours in body_of.items():
        masses[ours] = spec.body_mass[b]
        coms[ours] = spec.body_ipos[b]
    for g in range(spec.ngeom):
        b = int(spec.geom_bodyid[g])
        if b in body_of and spec.geom_type[g] == GeomType.BOX and np.allclose(np.abs(spec.geom_quat[g]), [1, 0, 0, 0]):
            boxes[body_of[b]] = (np.array(spec.geom_pos[g], dtype=np.float64),
                                 np.array(spec.geom_size[g], dtype=np.float64))
    skel = Skeleton(
        root_name=spec.body_name[root], joint_names=names, joint_parent=np.array(parents, dtype=int),
        offsets=np.array(offsets), rest_quat=np.array(rests), joint_type=types, joint_axis=np.array(axes),
        joint_range=np.array(ranges), root_rest_height=float(spec.body_pos[root][2]), boxes=boxes,
        masses=masses, coms=coms)
    for body in range(1, skel.njoint + 1):
        if not skel.children(body):
            # a leaf's tip for BVH "End Site": 10 cm along the direction from its parent, or down
            off = skel.offsets[body - 1]
            n = np.linalg.norm(off)
            skel.end_sites[body] = 0.1 * off / n if n > 1e-9 else np.array([0.0, 0.0, -0.1])
    return skel


def humanoid_skeleton(path: str | pathlib.Path | None = None) -> Skeleton:
    """The skeleton of an MJCF humanoid (None = the shipped `assets/humanoid.xml`), cached per path.

    Returns a fresh copy each call, so callers may edit it.
    """
    skel = _from_spec(None if path is None else str(path))
    return dataclasses.replace(
        skel,
        joint_names=list(skel.joint_names),
        joint_type=list(skel.joint_type),
        end_sites={k: v.copy() for k, v in skel.end_sites.items()},
        boxes=dict(skel.boxes),
        masses=skel.masses.copy(),
        coms=skel.coms.copy(),
    )


def fk(skel: Skeleton, root_pos: np.ndarray, root_quat: np.ndarray, joint_quat: np.ndarray
       ) -> tuple[np.ndarray, np.ndarray]:
    """Forward kinematics in numpy.

    Args:
        skel: the skeleton.
        root_pos: (..., 3) root body position in the world.
        root_quat: (..., 4) root body orientation (wxyz).
        joint_quat: (..., J, 4) local joint rotations (child frame, applied after the rest rotation).

    Returns:
        (xpos (..., J + 1, 3), xquat (..., J + 1, 4)): world position and orientation of every body,
        root first, MuJoCo's xpos/xquat order for the humanoid.
    """
    root_pos = np.asarray(root_pos, dtype=np.float64)
    xpos = [root_pos]
    xquat = [Q.normalize(root_quat)]
    for j in range(skel.njoint):
        p = int(skel.joint_parent[j])
        xpos.append(xpos[p] + Q.rotate(xquat[p], skel.offsets[j]))
        xquat.append(Q.mul(Q.mul(xquat[p], skel.rest_quat[j]), joint_quat[..., j, :]))
    return np.stack(xpos, axis=-2), np.stack(xquat, axis=-2)


def fk_torch(skel: Skeleton, root_pos, root_quat, joint_quat):  # noqa: ANN001, ANN201 (torch is imported lazily)
    """Forward kinematics in torch: batched, differentiable, on the inputs' device and dtype.

    Args:
        skel: the skeleton.
        root_pos: tensor (..., 3).
        root_quat: tensor (..., 4) wxyz (need not be unit; it is normalized).
        joint_quat: tensor (..., J, 4) (normalized per joint).

    Returns:
        (xpos (..., J + 1, 3), xquat (..., J + 1, 4)) tensors.
    """
    import torch

    dt, dev = root_pos.dtype, root_pos.device
    offsets = torch.as_tensor(skel.offsets, dtype=dt, device=dev)
    rest = torch.as_tensor(skel.rest_quat, dtype=dt, device=dev)
    jq = joint_quat / joint_quat.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    xpos = [root_pos]
    xquat = [root_quat / root_quat.norm(dim=-1, keepdim=True).clamp_min(1e-12)]
    for j in range(skel.njoint):
        p = int(skel.joint_parent[j])
        xpos.append(xpos[p] + quat_rotate_torch(xquat[p], offsets[j].expand_as(root_pos)))
        xquat.append(quat_mul_torch(quat_mul_torch(xquat[p], rest[j].expand_as(xquat[p])), jq[..., j, :]))
    return torch.stack(xpos, dim=-2), torch.stack(xquat, dim=-2)


def quat_mul_torch(a, b):  # noqa: ANN001, ANN201
    """Hamilton product of torch quaternions (..., 4), wxyz."""
    import torch

    aw, ax, ay, az = a.unbind(-1)
    bw, bx, by, bz = b.unbind(-1)
    return torch.stack(
        [aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
         aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw], dim=-1)


def quat_rotate_torch(q, v):  # noqa: ANN001, ANN201
    """Rotate torch vectors v (..., 3) by unit quaternions q (..., 4)."""
    import torch

    u = q[..., 1:]
    t = 2.0 * torch.cross(u, v, dim=-1)
    return v + q[..., :1] * t + torch.cross(u, t, dim=-1)
