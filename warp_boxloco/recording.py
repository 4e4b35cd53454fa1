"""Recordings of the character and objects (numpy only) and the Recorder protocol that fills them.

A `Recording` is what every output writer consumes (USD animation, UsdSkel, BVH, pyvista previews):
per-frame world poses of each character body and each object, the shapes attached to them, static
scene shapes and planned paths. Quaternions are (w, x, y, z); Z up, metres.

Recorders follow the protocol `begin_frame(t)`, `log_state(model, state)`, `end_frame()`, `close()`
(STYLE.md item 24): `RecordingRecorder` keeps frames in memory, `NullRecorder` drops them; the USD and
preview recorders in `usd/` wrap a RecordingRecorder and write on `close()`.
"""

from __future__ import annotations

import dataclasses
import os
from typing import Any, Protocol

import numpy as np

SHAPE_KINDS = ("box", "sphere", "capsule", "cylinder")


@dataclasses.dataclass
class Shape:
    """A primitive shape in its body's frame, with MuJoCo's size convention."""

    kind: str
    """"box", "sphere", "capsule" or "cylinder" (capsule/cylinder axis = local z)."""
    size: np.ndarray
    """(3,) box: half extents; sphere: (r, 0, 0); capsule: (r, half segment, 0); cylinder: (r, half height, 0)."""
    pos: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))
    """(3,) centre in the body frame [m]."""
    quat: np.ndarray = dataclasses.field(default_factory=lambda: np.array([1.0, 0, 0, 0]))
    """(4,) orientation in the body frame (w, x, y, z)."""
    rgba: np.ndarray = dataclasses.field(default_factory=lambda: np.array([0.8, 0.6, 0.4, 1.0]))

    def __post_init__(self) -> None:
        if self.kind not in SHAPE_KINDS:
            raise ValueError(f"unknown shape kind {self.kind!r}; expected one of {SHAPE_KINDS}")
        self.size = np.asarray(self.size, np.float64).reshape(3)
        self.pos = np.asarray(self.pos, np.float64).reshape(3)
        self.quat = np.asarray(self.quat, np.float64).reshape(4)
        self.rgba = np.asarray(self.rgba, np.float64).reshape(4)


@dataclasses.dataclass
class Recording:
    """Per-frame world poses of character bodies and objects, sampled uniformly at `fps`."""

    fps: float
    body_names: list[str]
    body_parent: np.ndarray
    """(B,) index of each body's parent in `body_names`, -1 for the root."""
    body_pos: np.ndarray
    """(T, B, 3) world positions of the body frames [m]."""
    body_quat: np.ndarray
    """(T, B, 4) world orientations (w, x, y, z)."""
    body_shapes: list[list[Shape]]
    """Shapes of each body, in the body frame."""
    object_names: list[str] = dataclasses.field(default_factory=list)
    object_pos: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 0, 3)))
    """(T, O, 3) [m]"""
    object_quat: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 0, 4)))
    """(T, O, 4)"""
    object_shapes: list[Shape] = dataclasses.field(default_factory=list)
    static_shapes: list[tuple[str, Shape]] = dataclasses.field(default_factory=list)
    """(name, shape) of static colliders, the shape's pos/quat in the world frame."""
    paths: list[np.ndarray] = dataclasses.field(default_factory=list)
    """Planned root paths, each (N, 3) world points [m] (drawn by previews)."""
    name: str = "recording"

    def __post_init__(self) -> None:
        self.body_parent = np.asarray(self.body_parent, int).reshape(-1)
        self.body_pos = np.asarray(self.body_pos, np.float64)
        self.body_quat = np.asarray(self.body_quat, np.float64)
        t, b = self.body_pos.shape[:2]
        if self.object_pos.size == 0:
            self.object_pos = np.zeros((t, len(self.object_names), 3))
            self.object_quat = np.tile(np.array([1.0, 0, 0, 0]), (t, len(self.object_names), 1))
        self.object_pos = np.asarray(self.object_pos, np.float64)
        self.object_quat = np.asarray(self.object_quat, np.float64)
        o = len(self.object_names)
        checks = {
            "body_pos": (self.body_pos.shape, (t, b, 3)),
            "body_quat": (self.body_quat.shape, (t, b, 4)),
            "object_pos": (self.object_pos.shape, (t, o, 3)),
            "object_quat": (self.object_quat.shape, (t, o, 4)),
        }
        for key, (got, want) in checks.items():
            if tuple(got) != want:
                raise ValueError(f"Recording {self.name!r}: {key} has shape {tuple(got)}, expected {want}")
        if len(self.body_names) != b or len(self.body_parent) != b or len(self.body_shapes) != b:
            raise ValueError(
                f"Recording {self.name!r}: {b} bodies but {len(self.body_names)} names, "
                f"{len(self.body_parent)} parents, {len(self.body_shapes)} shape lists"
            )
        if len(self.object_shapes) != o:
            raise ValueError(f"Recording {self.name!r}: {o} objects but {len(self.object_shapes)} shapes")
        if any(p >= i for i, p in enumerate(self.body_parent)) or (b and self.body_parent[0] != -1):
            raise ValueError(f"Recording {self.name!r}: parents must precede children and body 0 must be the root")
        if not self.fps > 0:
            raise ValueError(f"Recording {self.name!r}: fps must be positive, got {self.fps}")

    @property
    def num_frames(self) -> int:
        """Number of frames T."""
        return int(self.body_pos.shape[0])

    def save(self, path: str) -> None:
        """Write to an .npz file (atomically: a temporary file is moved into place)."""
        shapes = [(i, s) for i, ss in enumerate(self.body_shapes) for s in ss]
        arrays = {
            "fps": np.array(self.fps),
            "name": np.array(self.name),
            "body_names": np.array(self.body_names),
            "body_parent": self.body_parent,
            "body_pos": self.body_pos,
            "body_quat": self.body_quat,
            "object_names": np.array(self.object_names, dtype=str),
            "object_pos": self.object_pos,
            "object_quat": self.object_quat,
        }
        for key, items in (
            ("body", shapes),
            ("object", list(enumerate(self.object_shapes))),
            ("static", [(n, s) for n, s in self.static_shapes]),
        ):
            arrays[f"{key}_shape_owner"] = np.array([str(i) for i, _ in items], dtype=str)
            arrays[f"{key}_shape_kind"] = np.array([s.kind for _, s in items], dtype=str)
            arrays[f"{key}_shape_data"] = np.array(
                [np.concatenate([s.size, s.pos, s.quat, s.rgba]) for _, s in items]
            ).reshape(-1, 14)
        for k, p in enumerate(self.paths):
            arrays[f"path_{k}"] = np.asarray(p, np.float64)
        tmp = f"{path}.tmp.npz"
        np.savez_compressed(tmp, **arrays)
        os.replace(tmp, path)

    @staticmethod
    def load(path: str) -> Recording:
        """Read a recording written by `save`."""
        try:
            z = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as e:
            raise ValueError(f"{path}: not a recording .npz ({e})") from None

        def shapes(key: str) -> list[tuple[str, Shape]]:
            d = z[f"{key}_shape_data"]
            return [
                (o, Shape(k, r[:3], r[3:6], r[6:10], r[10:14]))
                for o, k, r in zip(z[f"{key}_shape_owner"], z[f"{key}_shape_kind"], d, strict=False)
            ]

        names = [str(n) for n in z["body_names"]]
        body_shapes: list[list[Shape]] = [[] for _ in names]
        for owner, s in shapes("body"):
            body_shapes[int(owner)].append(s)
        paths = [z[f"path_{k}"] for k in range(len(z.files)) if f"path_{k}" in z.files]
        return Recording(
            float(z["fps"]),
            names,
            z["body_parent"],
            z["body_pos"],
            z["body_quat"],
            body_shapes,
            [str(n) for n in z["object_names"]],
            z["object_pos"],
            z["object_quat"],
            [s for _, s in shapes("object")],
            [(str(o), s) for o, s in shapes("static")],
            paths,
            str(z["name"]),
        )


_GEOM_KIND = {2: "sphere", 3: "capsule", 5: "cylinder", 6: "box"}


def shapes_from_spec(spec: Any) -> tuple[list[str], np.ndarray, list[list[Shape]]]:
    """Body names, parents and shapes of a `ModelSpec` (MuJoCo's world body and planes left out).

    Args:
        spec: a `warp_boxloco.spec.ModelSpec` (from `warp_boxloco.mjcf.load_spec`).

    Returns:
        names (B,), parents (B,) with -1 for bodies attached to the world, and per-body shapes.
    """
    names = list(spec.body_name[1:])
    parents = np.asarray(spec.body_parentid[1:], int) - 1  # world (0) -> -1
    shapes: list[list[Shape]] = [[] for _ in names]
    for g in range(len(spec.geom_type)):
        b = int(spec.geom_bodyid[g])
        kind = _GEOM_KIND.get(int(spec.geom_type[g]))
        if b == 0 or kind is None:
            continue
        shapes[b - 1].append(Shape(kind, spec.geom_size[g], spec.geom_pos[g], spec.geom_quat[g], spec.geom_rgba[g]))
    return names, parents, shapes


def scene_shapes(scene: Any) -> tuple[list[str], list[Shape], list[tuple[str, Shape]]]:
    """Object names and shapes (body frame) and static shapes (world frame) of a `warp_boxloco.scene.Scene`."""
    names, shapes = [], []
    for o in scene.objects:
        names.append(o.name)
        if o.shape == "cylinder":
            shapes.append(Shape("cylinder", [0.5 * o.size[0], 0.5 * o.size[2], 0], rgba=[0.3, 0.5, 0.9, 1]))
        else:
            shapes.append(Shape("box", 0.5 * o.size, rgba=[0.85, 0.65, 0.35, 1]))
    statics = []
    for group, rgba in ((scene.platforms, [0.55, 0.55, 0.6, 1]), (scene.obstacles, [0.35, 0.35, 0.4, 1])):
        for b in group:
            q = np.array([np.cos(b.yaw / 2), 0, 0, np.sin(b.yaw / 2)])
            statics.append((b.name, Shape("box", 0.5 * b.size, b.center, q, rgba)))
    return names, shapes, statics


class Recorder(Protocol):
    """Output sink stepped by a simulation loop."""

    def begin_frame(self, t: float) -> None:
        """Start a frame at simulation time t [s]."""

    def log_state(self, model: Any, state: Any) -> None:
        """Record the state (body poses of world 0) into the current frame."""

    def end_frame(self) -> None:
        """Finish the current frame."""

    def close(self) -> None:
        """Flush and write outputs."""


class NullRecorder:
    """A Recorder that records nothing (for tests and headless runs)."""

    def begin_frame(self, t: float) -> None:  # noqa: D102
        pass

    def log_state(self, model: Any, state: Any) -> None:  # noqa: D102
        pass

    def end_frame(self) -> None:  # noqa: D102
        pass

    def close(self) -> None:  # noqa: D102
        pass


class RecordingRecorder:
    """Collects frames into a `Recording` (world `world` of a batched state).

    Args:
        fps: frame rate of the recording; frames are expected every 1 / fps s of simulation time.
        body_names, body_parent, body_shapes: from `shapes_from_spec`.
        object_names, object_shapes, static_shapes: from `scene_shapes` (optional).
        world: which world of a batched state to record.
    """

    def __init__(
        self,
        fps: float,
        body_names: list[str],
        body_parent: np.ndarray,
        body_shapes: list[list[Shape]],
        object_names: list[str] | None = None,
        object_shapes: list[Shape] | None = None,
        static_shapes: list[tuple[str, Shape]] | None = None,
        world: int = 0,
    ) -> None:
        self.fps, self.world = fps, world
        self.meta = (
            list(body_names),
            np.asarray(body_parent),
            body_shapes,
            list(object_names or []),
            list(object_shapes or []),
            list(static_shapes or []),
        )
        self.frames: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
        self._cur: dict[str, np.ndarray] | None = None
        self.paths: list[np.ndarray] = []
        # Which rows of state.xpos are character bodies and which are objects (None: all character).
        self.character_rows: np.ndarray | None = None
        self.object_rows: np.ndarray | None = None

    @classmethod
    def from_spec(cls, spec: Any, fps: float, world: int = 0, **kwargs: Any) -> RecordingRecorder:
        """A recorder for a compiled model: the tree of its first body is the character, every other
        top-level body (a free box or cylinder) an object, with the geoms of each as shapes.

        Args:
            spec: `ModelSpec` of the simulated model (humanoid plus scene objects).
            fps: frame rate of the recording.
            world: which world of a batched state to record.
            **kwargs: passed on (e.g. static_shapes).
        """
        names, parents, shapes = shapes_from_spec(spec)
        root = np.asarray(spec.body_rootid[1:], int)  # top-level ancestor of each body (MuJoCo ids)
        char = np.flatnonzero(root == root[0])
        objs = np.flatnonzero(root != root[0])
        objs = objs[parents[objs] < 0]  # one object per top-level body
        remap = {int(b): i for i, b in enumerate(char)}
        rec = cls(
            fps, [names[b] for b in char], np.array([remap.get(int(parents[b]), -1) for b in char]),
            [shapes[b] for b in char], [names[b] for b in objs],
            [shapes[b][0] if shapes[b] else Shape("box", [0.05, 0.05, 0.05]) for b in objs], world=world, **kwargs,
        )  # fmt: skip
        rec.character_rows, rec.object_rows = char, objs
        return rec

    def begin_frame(self, t: float) -> None:
        """Start a frame (t is informational: frames are uniform at fps)."""
        self._cur = {}

    def log_state(self, model: Any, state: Any) -> None:
        """Take `state.xpos`/`state.xquat` (nworld, nbody, 3/4) of world `world`, as wp.arrays or numpy."""
        xpos = (state.xpos.numpy() if hasattr(state.xpos, "numpy") else np.asarray(state.xpos))[self.world]
        xquat = (state.xquat.numpy() if hasattr(state.xquat, "numpy") else np.asarray(state.xquat))[self.world]
        if self.character_rows is None:
            self.log_poses(xpos, xquat)
        else:
            c, o = self.character_rows, self.object_rows
            self.log_poses(xpos[c], xquat[c], xpos[o], xquat[o])

    def log_poses(
        self,
        body_pos: np.ndarray,
        body_quat: np.ndarray,
        object_pos: np.ndarray | None = None,
        object_quat: np.ndarray | None = None,
    ) -> None:
        """Record plain arrays: bodies (B, 3)/(B, 4) and objects (O, 3)/(O, 4) in world coordinates."""
        if self._cur is None:
            raise RuntimeError("log_poses outside begin_frame/end_frame")
        self._cur["bp"], self._cur["bq"] = np.array(body_pos, np.float64), np.array(body_quat, np.float64)
        if object_pos is not None:
            self._cur["op"], self._cur["oq"] = np.array(object_pos, np.float64), np.array(object_quat, np.float64)

    def end_frame(self) -> None:
        """Store the frame."""
        if self._cur is None or "bp" not in self._cur:
            raise RuntimeError("end_frame without a logged state")
        n_obj = len(self.meta[3])
        op = self._cur.get("op", np.zeros((n_obj, 3)))
        oq = self._cur.get("oq", np.tile(np.array([1.0, 0, 0, 0]), (n_obj, 1)))
        self.frames.append((self._cur["bp"], self._cur["bq"], op, oq))
        self._cur = None

    @property
    def recording(self) -> Recording:
        """The frames so far as a Recording."""
        names, parent, shapes, onames, oshapes, statics = self.meta
        if not self.frames:
            raise ValueError("no frames recorded")
        bp, bq, op, oq = (np.stack(x) for x in zip(*self.frames, strict=False))
        return Recording(self.fps, names, parent, bp, bq, shapes, onames, op, oq, oshapes, statics, list(self.paths))

    def close(self) -> None:
        """Nothing to flush: the recording stays in memory."""
