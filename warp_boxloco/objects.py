"""Scenes of the humanoid with boxes, cylinders, platforms and projectiles, written as MJCF.

Dynamic objects are free bodies in the same batched model as the character, so one contact solve
handles character-object, object-object and object-platform contact. Per-world variation (sizes,
masses, frictions, which objects are present) goes through `Model.set_per_world` and
`Model.set_objects_active`; projectiles are spheres parked out of the scene until `spawn` throws one.
"""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np

import warp_boxloco as wb
from warp_boxloco.mjcf import HUMANOID_PATH

PARK_Z = -50.0  # [m] where inactive objects wait (frozen, excluded from contact)


@dataclasses.dataclass
class Box:
    """A dynamic box (or cylinder) resting or placed in the scene."""

    name: str
    size: tuple[float, float, float]  # full extents [m] (cylinder: diameter, diameter, height)
    pos: tuple[float, float, float]
    mass: float = 1.0
    friction: float = 1.0
    yaw_deg: float = 0.0
    shape: str = "box"


@dataclasses.dataclass
class Platform:
    """A static box: platform, table or obstacle."""

    name: str
    size: tuple[float, float, float]  # full extents [m]
    pos: tuple[float, float, float]  # centre
    friction: float = 1.0


def scene_xml(boxes: list[Box], platforms: list[Platform] = (), humanoid: bool = True, projectiles: int = 0,
              projectile_radius: float = 0.05, projectile_mass: float = 0.5, floor_friction: float = 1.0,
              timestep: float = 1.0 / 120.0, gravity: str = "0 0 -9.81") -> str:
    """MJCF text of a scene (loads in MuJoCo too)."""
    parts = []
    for p in platforms:
        half = " ".join(f"{0.5 * s:g}" for s in p.size)
        parts.append(f'<geom name="{p.name}" type="box" size="{half}" pos="{" ".join(map(str, p.pos))}" '
                     f'friction="{p.friction:g}" contype="1" conaffinity="1"/>')
    for b in boxes:
        yaw = math.radians(b.yaw_deg)
        quat = f"{math.cos(yaw / 2):g} 0 0 {math.sin(yaw / 2):g}"
        if b.shape == "cylinder":
            geom = f'type="cylinder" size="{0.5 * b.size[0]:g} {0.5 * b.size[2]:g}"'
        else:
            geom = f'type="box" size="{" ".join(f"{0.5 * s:g}" for s in b.size)}"'
        parts.append(f'<body name="{b.name}" pos="{" ".join(map(str, b.pos))}" quat="{quat}"><freejoint/>'
                     f'<geom name="{b.name}" {geom} mass="{b.mass:g}" friction="{b.friction:g}" contype="1" '
                     f'conaffinity="1"/></body>')
    for k in range(projectiles):
        parts.append(f'<body name="projectile{k}" pos="{k} 0 {PARK_Z}"><freejoint/><geom name="projectile{k}" '
                     f'type="sphere" size="{projectile_radius:g}" mass="{projectile_mass:g}" contype="1" '
                     f'conaffinity="1"/></body>')
    body = "\n    ".join(parts)
    if humanoid:
        xml = open(HUMANOID_PATH).read()
        xml = re.sub(r'<option [^>]*/>', f'<option timestep="{timestep!r}" gravity="{gravity}"/>', xml)
        xml = xml.replace('friction="1.0 0.005 0.0001"/>\n    </default>\n  </default>',
                          f'friction="{floor_friction:g} 0.005 0.0001"/>\n    </default>\n  </default>', 1)
        return xml.replace("  </worldbody>", f"    {body}\n  </worldbody>", 1)
    return (f'<mujoco model="boxloco_scene"><option timestep="{timestep!r}" gravity="{gravity}"/>\n'
            f'  <worldbody>\n    <geom name="floor" type="plane" size="50 50 0.1" friction="{floor_friction:g}"/>\n'
            f'    {body}\n  </worldbody>\n</mujoco>')


def free_joint_adr(model: wb.Model, body: str) -> tuple[int, int]:
    """(qpos address, dof address) of the free joint of `body`."""
    spec = model.spec
    b = spec.body_id(body)
    j = spec.body_jntadr[b]
    if j < 0 or spec.jnt_type[j] != wb.spec.JointType.FREE:
        raise ValueError(f"body '{body}' has no free joint")
    return int(spec.jnt_qposadr[j]), int(spec.jnt_dofadr[j])


def spawn(model: wb.Model, state: wb.State, body: str, worlds: np.ndarray, pos: np.ndarray, vel: np.ndarray) -> None:
    """Throw the (parked) object `body` into `worlds` at `pos` [m] with linear velocity `vel` [m/s].

    As in the paper's Table 2 test: a sphere of given mass at 3 m/s horizontal every 0.5 s.
    """
    worlds = np.atleast_1d(np.asarray(worlds, dtype=int))
    qa, da = free_joint_adr(model, body)
    q = state.qpos.numpy()
    v = state.qvel.numpy()
    q[worlds, qa : qa + 3] = pos
    q[worlds, qa + 3 : qa + 7] = [1.0, 0.0, 0.0, 0.0]
    v[worlds, da : da + 3] = vel
    v[worlds, da + 3 : da + 6] = 0.0
    state.qpos.assign(q)
    state.qvel.assign(v)
    active = _active_mask(model, body)
    active[worlds] = True
    model.set_objects_active([body], active[:, None])


def _active_mask(model: wb.Model, body: str) -> np.ndarray:
    b = model.spec.body_id(body)
    frozen = np.broadcast_to(model.arrays.body_frozen.numpy(), (model.nworld, model.spec.nbody))
    return ~frozen[:, b].astype(bool)


def park(model: wb.Model, state: wb.State, bodies: list[str], worlds: np.ndarray | None = None) -> None:
    """Take objects out of the scene in `worlds` (default: all): frozen below the floor, no contact."""
    worlds = np.arange(model.nworld) if worlds is None else np.atleast_1d(worlds)
    q = state.qpos.numpy()
    v = state.qvel.numpy()
    active = np.ones((model.nworld, len(bodies)), dtype=bool)
    for k, body in enumerate(bodies):
        qa, da = free_joint_adr(model, body)
        q[worlds, qa : qa + 3] = [3.0 * k, 0.0, PARK_Z]
        v[worlds, da : da + 6] = 0.0
        active[:, k] = _active_mask(model, body)
        active[worlds, k] = False
    state.qpos.assign(q)
    state.qvel.assign(v)
    model.set_objects_active(bodies, active)
