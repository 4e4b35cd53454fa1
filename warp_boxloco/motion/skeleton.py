"""Skeletons (a root body plus a tree of rotational joints) and forward kinematics in numpy and torch.

A `Skeleton` is what FK, BVH I/O, mirroring and retargeting need: names, parents, fixed offsets and rest
rotations of each joint's body in its parent frame, and per joint its kind (ball or one-axis hinge), axis
and range. Index conventions: body 0 is the root (the free-floating body, the pelvis of our humanoid);
body j + 1 belongs to joint j. `joint_parent[j]` is a *body* index (0 = root).

`humanoid_skeleton()` reads the shipped humanoid MJCF (or any MJCF with one free root and ball/hinge
joints at body origins) with a small XML reader, so this module needs neither MuJoCo nor the lead's
`mjcf.load_spec`.
"""

from __future__ import annotations

import dataclasses
import functools
import pathlib
import re
import xml.etree.ElementTree as ET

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
    boxes: dict[int, tuple[np.ndarray, np.ndarray]] = dataclasses.field(default_factory=dict)  # body -> (pos, half size)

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


def _floats(text: str, n: int, where: str) -> np.ndarray:
    vals = np.array([float(x) for x in text.split()])
    if vals.shape != (n,):
        raise SkeletonError(f"{where}: expected {n} numbers, got {text!r}")
    return vals


@functools.lru_cache(maxsize=8)
def _read_mjcf(path: str) -> Skeleton:
    try:
        tree = ET.parse(path)
    except (ET.ParseError, OSError) as exc:
        raise SkeletonError(f"{path}: cannot parse MJCF: {exc}") from exc
    root = tree.getroot()
    compiler = root.find("compiler")
    degree = compiler is None or compiler.get("angle", "degree") == "degree"
    # joint defaults: class name -> dict of attributes, resolved through nesting
    classes: dict[str, dict[str, str]] = {}

    def walk_defaults(node: ET.Element, inherited: dict[str, str], name: str) -> None:
        attrs = dict(inherited)
        j = node.find("joint")
        if j is not None:
            attrs.update(j.attrib)
        classes[name] = attrs
        for child in node.findall("default"):
            walk_defaults(child, attrs, child.get("class", name))

    top = root.find("default")
    if top is not None:
        walk_defaults(top, {}, "main")
    else:
        classes["main"] = {}
    world = root.find("worldbody")
    if world is None:
        raise SkeletonError(f"{path}: no <worldbody>")
    bodies = world.findall("body")
    if len(bodies) != 1:
        raise SkeletonError(f"{path}: expected one top-level body, found {len(bodies)}")
    names, parents, offsets, rests, types, axes, ranges = [], [], [], [], [], [], []
    end_sites: dict[int, np.ndarray] = {}
    boxes: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    root_body = bodies[0]
    root_pos = _floats(root_body.get("pos", "0 0 0"), 3, f"{path}: body {root_body.get('name')}")

    def body_quat(b: ET.Element) -> np.ndarray:
        for bad in ("euler", "axisangle", "xyaxes", "zaxis"):
            if bad in b.attrib:
                raise SkeletonError(f"{path}: body {b.get('name')}: attribute {bad!r} not supported by the motion reader")
        return Q.normalize(_floats(b.get("quat", "1 0 0 0"), 4, f"{path}: body {b.get('name')}"))

    def visit(b: ET.Element, parent_body: int, cls: str) -> None:
        for child in b.findall("body"):
            ccls = child.get("childclass", cls)
            joints = child.findall("joint")
            name = child.get("name")
            if len(joints) != 1:
                raise SkeletonError(f"{path}: body {name}: expected exactly one joint, found {len(joints)}")
            j = joints[0]
            attrs = dict(classes.get(j.get("class", ccls), classes["main"]))
            attrs.update(j.attrib)
            jtype = attrs.get("type", "hinge")
            if jtype not in (BALL, HINGE):
                raise SkeletonError(f"{path}: joint {j.get('name')}: type {jtype!r} not supported (ball, hinge)")
            if np.any(_floats(attrs.get("pos", "0 0 0"), 3, f"{path}: joint {j.get('name')}") != 0):
                raise SkeletonError(f"{path}: joint {j.get('name')}: joint anchors off the body origin are not supported")
            rng = attrs.get("range")
            scale = np.pi / 180.0 if degree else 1.0
            r = _floats(rng, 2, f"{path}: joint {j.get('name')}") * scale if rng else np.array([-np.inf, np.inf])
            if jtype == BALL and rng is None:
                r = np.array([0.0, np.inf])
            names.append(name)
            parents.append(parent_body)
            offsets.append(_floats(child.get("pos", "0 0 0"), 3, f"{path}: body {name}"))
            rests.append(body_quat(child))
            types.append(jtype)
            axes.append(Q.normalize(_floats(attrs.get("axis", "0 0 1"), 3, f"{path}: joint {j.get('name')}")))
            ranges.append(r)
            me = len(names)
            for g in child.findall("geom"):
                if g.get("type") == "box" and "quat" not in g.attrib:  # the feet: contact and skate metrics
                    boxes[me] = (_floats(g.get("pos", "0 0 0"), 3, f"{path}: geom {g.get('name')}"),
                                 _floats(g.get("size", "0 0 0"), 3, f"{path}: geom {g.get('name')}"))
            visit(child, me, ccls)

    visit(root_body, 0, root_body.get("childclass", "main"))
    skel = Skeleton(
        root_name=root_body.get("name", "root"),
        joint_names=names,
        joint_parent=np.array(parents, dtype=int),
        offsets=np.array(offsets),
        rest_quat=np.array(rests),
        joint_type=types,
        joint_axis=np.array(axes),
        joint_range=np.array(ranges),
        end_sites=end_sites,
        root_rest_height=float(root_pos[2]),
        boxes=boxes,
    )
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
    skel = _read_mjcf(str(path or HUMANOID_XML))
    return dataclasses.replace(
        skel,
        joint_names=list(skel.joint_names),
        joint_type=list(skel.joint_type),
        end_sites={k: v.copy() for k, v in skel.end_sites.items()},
        boxes=dict(skel.boxes),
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
