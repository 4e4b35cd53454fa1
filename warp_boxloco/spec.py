"""Host-side description of a compiled MJCF model (numpy only), the input of `builder.finalize`.

`mjcf.load_spec(path)` produces it; `builder` turns it into a batched `types.Model` on a Warp device.
Other layers (motion FK, USD export, previews) read skeleton and shape data from here without Warp.
Arrays follow MuJoCo's compiled-model names and meanings; body 0 is MuJoCo's world body here, so
`nbody` counts it (the public `Model.nbody` excludes it).
"""

from __future__ import annotations

import dataclasses
import enum

import numpy as np


class JointType(enum.IntEnum):
    """MuJoCo joint type codes."""

    FREE = 0
    BALL = 1
    SLIDE = 2
    HINGE = 3


class GeomType(enum.IntEnum):
    """MuJoCo geom type codes (the subset we simulate)."""

    PLANE = 0
    SPHERE = 2
    CAPSULE = 3
    ELLIPSOID = 4  # exact inertia; collides as a sphere of its mean radius (documented approximation)
    CYLINDER = 5
    BOX = 6


JNT_NQ = {JointType.FREE: 7, JointType.BALL: 4, JointType.SLIDE: 1, JointType.HINGE: 1}
JNT_NV = {JointType.FREE: 6, JointType.BALL: 3, JointType.SLIDE: 1, JointType.HINGE: 1}


@dataclasses.dataclass
class ModelSpec:
    """A compiled model on the host. Quaternions are (w, x, y, z); lengths in metres, masses in kg."""

    name: str
    path: str
    timestep: float
    gravity: np.ndarray  # (3,) m/s^2
    # bodies (index 0 = world)
    body_name: list[str]
    body_parentid: np.ndarray  # (nbody,) int
    body_rootid: np.ndarray  # (nbody,) int: top-level ancestor (child of world)
    body_pos: np.ndarray  # (nbody, 3) offset in parent frame
    body_quat: np.ndarray  # (nbody, 4) orientation in parent frame
    body_mass: np.ndarray  # (nbody,)
    body_ipos: np.ndarray  # (nbody, 3) centre of mass in body frame
    body_inertia: np.ndarray  # (nbody, 3, 3) inertia about the COM, in body frame [kg m^2]
    body_jntadr: np.ndarray  # (nbody,) first joint of the body, -1 if none
    body_jntnum: np.ndarray  # (nbody,)
    body_dofadr: np.ndarray  # (nbody,) first dof, -1 if none
    body_dofnum: np.ndarray  # (nbody,)
    # joints
    jnt_name: list[str]
    jnt_type: np.ndarray  # (njnt,) JointType
    jnt_bodyid: np.ndarray  # (njnt,)
    jnt_qposadr: np.ndarray  # (njnt,)
    jnt_dofadr: np.ndarray  # (njnt,)
    jnt_pos: np.ndarray  # (njnt, 3) anchor in body frame
    jnt_axis: np.ndarray  # (njnt, 3) hinge/slide axis in body frame (unit)
    jnt_limited: np.ndarray  # (njnt,) bool
    jnt_range: np.ndarray  # (njnt, 2) rad (ball: [0, max swing]) or m
    jnt_stiffness: np.ndarray  # (njnt,) N m/rad (spring to qpos_spring)
    # dofs
    dof_jntid: np.ndarray  # (nv,)
    dof_bodyid: np.ndarray  # (nv,)
    dof_parentid: np.ndarray  # (nv,) previous dof in the tree (-1 at a tree root), MuJoCo's dof_parentid
    dof_armature: np.ndarray  # (nv,)
    dof_damping: np.ndarray  # (nv,)
    dof_kp: np.ndarray  # (nv,) stable-PD stiffness [N m/rad], 0 = no PD
    dof_kd: np.ndarray  # (nv,) stable-PD damping [N m s/rad]
    dof_taumax: np.ndarray  # (nv,) residual torque limit [N m] (inf = unlimited)
    qpos0: np.ndarray  # (nq,)
    # geoms
    geom_name: list[str]
    geom_type: np.ndarray  # (ngeom,) GeomType
    geom_bodyid: np.ndarray  # (ngeom,)
    geom_size: np.ndarray  # (ngeom, 3) MuJoCo's size (sphere r; capsule r, half-length; box half-extents; ...)
    geom_pos: np.ndarray  # (ngeom, 3) in body frame
    geom_quat: np.ndarray  # (ngeom, 4) in body frame (capsule/cylinder axis = local z)
    geom_friction: np.ndarray  # (ngeom, 3) sliding, torsional, rolling
    geom_contype: np.ndarray  # (ngeom,)
    geom_conaffinity: np.ndarray  # (ngeom,)
    geom_rgba: np.ndarray  # (ngeom, 4)
    # actuators (motor only): ctrl -> qfrc through gear
    actuator_name: list[str] = dataclasses.field(default_factory=list)
    actuator_dofadr: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0, int))
    actuator_gear: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))
    actuator_ctrlrange: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 2)))
    # contact pairs excluded by <contact><exclude> (body ids)
    exclude_pairs: list[tuple[int, int]] = dataclasses.field(default_factory=list)
    # (nq,) where joint springs rest (MuJoCo's qpos_spring: springref for hinges and slides); None: qpos0
    qpos_spring: np.ndarray | None = None
    integrator: str = "Euler"  # <option integrator>: "Euler" or "RK4" ("implicitfast" loads as "Euler")

    @property
    def nbody(self) -> int:
        return len(self.body_name)

    @property
    def njnt(self) -> int:
        return len(self.jnt_name)

    @property
    def nq(self) -> int:
        return int(self.qpos0.shape[0])

    @property
    def nv(self) -> int:
        return int(self.dof_jntid.shape[0])

    @property
    def ngeom(self) -> int:
        return len(self.geom_name)

    def body_id(self, name: str) -> int:
        """Index of the body called `name` (0 is the world)."""
        return self.body_name.index(name)

    def joint_id(self, name: str) -> int:
        """Index of the joint called `name`."""
        return self.jnt_name.index(name)
