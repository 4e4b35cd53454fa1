"""MJCF loader for the subset of MuJoCo's format that warp_boxloco simulates.

`load_spec(path)` parses an MJCF file (with `<include>`s and nested default classes) into a host
`ModelSpec` with MuJoCo's compiled-model meaning: the same bodies, joints, dofs, qpos layout and
inertias that `mujoco.MjModel.from_xml_path` produces for the same file, so MuJoCo C is an exact
oracle for everything contact-free.

Supported (dynamics): compiler (angle, eulerseq, inertiafromgeom, autolimits, boundmass, boundinertia,
balanceinertia, settotalmass), option (timestep, gravity, the flags gravity, contact, constraint, limit,
spring, damper and passive; integrator: Euler, RK4, and implicitfast, which loads as Euler because for the elements read
here MuJoCo's implicitfast makes implicit exactly the joint damping that our Euler step treats
implicitly; implicit, which also linearises the Coriolis forces, raises MJCFError), default classes,
worldbody/body (pos, quat, euler, axisangle, xyaxes, zaxis, childclass), frame (pos, orientation, childclass:
moves the bodies, joints, geoms and inertials inside it, nested frames composed), joint/freejoint (free, ball,
hinge, slide; pos, axis, range, limited, armature, damping, stiffness, ref), geom (plane, sphere,
capsule, ellipsoid, cylinder, box; size, fromto, pos, orientation, mass, density, friction, contype,
conaffinity), inertial (pos, orientation, mass, diaginertia, fullinertia), motor actuators,
contact/exclude, custom numerics `pd_<joint>` = (kp, kd, torque limit).
Accepted without effect, because they only style rendering or tune MuJoCo's own solver: visual,
asset, statistic, size, light, camera, site, sensor, keyframe, tendon/fixed without limits or
springs, the other option flags, and the attributes listed in `_INERT_ATTRS`. Settings that would
change the dynamics and are not simulated raise `MJCFError` when they take effect (fluid density,
viscosity or wind, gravcomp, springdamper); joint
frictionloss (dry friction) is not simulated and warns. Anything else raises `MJCFError` naming the
file, line, element and attribute.
"""

from __future__ import annotations

import dataclasses
import math
import os
import warnings
import xml.parsers.expat

import numpy as np

from warp_boxloco.spec import JNT_NV, GeomType, JointType, ModelSpec

HUMANOID_PATH = os.path.join(os.path.dirname(__file__), "assets", "humanoid.xml")


class MJCFError(ValueError):
    """A malformed or unsupported MJCF input; the message names file, line, element and attribute."""


@dataclasses.dataclass
class _Node:
    tag: str
    attrib: dict[str, str]
    line: int
    file: str
    children: list[_Node] = dataclasses.field(default_factory=list)

    def where(self) -> str:
        return f"{self.file}:{self.line}: <{self.tag}>"


# Attributes that only matter to MuJoCo's renderer or its own solver settings.
_INERT_ATTRS = {
    "name", "class", "rgba", "material", "group", "user", "margin", "gap", "solref", "solimp", "solmix",
    "priority", "condim", "solreflimit", "solimplimit", "solreffriction", "solimpfriction", "frictionloss",
    "ctrllimited", "forcelimited", "forcerange", "actuatorfrclimited", "actuatorfrcrange", "hfield", "mesh",
    "fitscale", "texture", "springdamper", "limited", "mocap", "gravcomp", "dclass", "align", "actuatorgravcomp",
}
_IGNORED_ELEMENTS = {"visual", "asset", "statistic", "size", "light", "camera", "site", "sensor", "keyframe",
                     "extension"}
_ORIENT = ("quat", "euler", "axisangle", "xyaxes", "zaxis")
_ALLOWED = {
    "compiler": {"angle", "eulerseq", "inertiafromgeom", "autolimits", "coordinate", "meshdir", "texturedir",
                 "assetdir", "discardvisual", "boundmass", "boundinertia", "balanceinertia", "settotalmass",
                 "inertiagrouprange", "strippath", "fusestatic", "alignfree", "usethread", "exactmeshinertia"},
    "option": {"timestep", "gravity", "integrator", "solver", "iterations", "tolerance", "ls_iterations",
               "ls_tolerance", "noslip_iterations", "cone", "jacobian", "impratio", "wind", "magnetic", "density",
               "viscosity", "o_margin", "o_solref", "o_solimp", "o_friction", "ccd_iterations", "sdf_iterations",
               "apirate", "noslip_tolerance", "ccd_tolerance", "sdf_initpoints", "actuatorgroupdisable"},
    "flag": None,  # option/flag: every flag is accepted
    "body": {"pos", "childclass", *_ORIENT},
    "joint": {"type", "pos", "axis", "range", "armature", "damping", "stiffness", "ref", "springref"},
    "freejoint": set(),
    "geom": {"type", "size", "fromto", "pos", "mass", "density", "friction", "contype", "conaffinity", "shellinertia",
             *_ORIENT},
    "inertial": {"pos", "mass", "diaginertia", "fullinertia", *_ORIENT},
    "frame": {"pos", "childclass", *_ORIENT},
    "motor": {"joint", "gear", "ctrlrange"},
    "exclude": {"body1", "body2"},
    "fixed": {"range"},
    "numeric": {"data", "size"},
    "tendon_joint": {"joint", "coef"},
}


def _parse_xml(path: str) -> _Node:
    """Parse an XML file into `_Node`s that remember their source line."""
    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError as e:
        raise MJCFError(f"{path}: cannot read MJCF file ({e.strerror})") from None
    parser = xml.parsers.expat.ParserCreate()
    stack: list[_Node] = []
    root: list[_Node] = []

    def start(tag, attrs):
        node = _Node(tag, dict(attrs), parser.CurrentLineNumber, path)
        (stack[-1].children if stack else root).append(node)
        stack.append(node)

    def end(tag):
        stack.pop()

    parser.StartElementHandler = start
    parser.EndElementHandler = end
    try:
        parser.Parse(data, True)
    except xml.parsers.expat.ExpatError as e:
        raise MJCFError(f"{path}:{e.lineno}: malformed XML ({xml.parsers.expat.ErrorString(e.code)})") from None
    if not root or root[0].tag != "mujoco":
        raise MJCFError(f"{path}:1: the root element must be <mujoco>")
    return root[0]


def _expand_includes(node: _Node, chain: tuple[str, ...]) -> None:
    """Replace `<include file=...>` by the children of the included file's <mujoco> element.

    `chain` holds the real paths of the files being expanded around this node, outermost first: a file
    met again on it is an include cycle. Element nesting does not count (a 30-link tail is fine).
    """
    out = []
    for child in node.children:
        if child.tag == "include":
            fname = child.attrib.get("file")
            if not fname:
                raise MJCFError(f"{child.where()}: attribute 'file' is required")
            sub_path = os.path.join(os.path.dirname(child.file), fname)
            real = os.path.realpath(sub_path)
            if real in chain:
                raise MJCFError(f"{child.where()}: include cycle: {' -> '.join([*chain, real])}")
            sub = _parse_xml(sub_path)
            _expand_includes(sub, (*chain, real))
            out.extend(sub.children)
        else:
            _expand_includes(child, chain)
            out.append(child)
    node.children = out


def _floats(node: _Node, key: str, value: str, n: int | tuple[int, ...] | None = None) -> np.ndarray:
    try:
        arr = np.array([float(x) for x in value.split()], dtype=np.float64)
    except ValueError:
        raise MJCFError(f"{node.where()}: attribute '{key}' must be numbers, got '{value}'") from None
    if n is not None:
        allowed = (n,) if isinstance(n, int) else n
        if arr.size not in allowed:
            raise MJCFError(f"{node.where()}: attribute '{key}' needs {' or '.join(map(str, allowed))} numbers, "
                            f"got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise MJCFError(f"{node.where()}: attribute '{key}' has a non-finite value '{value}'")
    return arr


def _scalar(node: _Node, a: dict[str, str], key: str, default: float) -> float:
    """One finite number attribute of `a` (an element's attributes with its class defaults), or `default`."""
    return float(_floats(node, key, a[key], 1)[0]) if key in a else default


def _integer(node: _Node, a: dict[str, str], key: str, default: int) -> int:
    if key not in a:
        return default
    try:
        return int(a[key])
    except ValueError:
        raise MJCFError(f"{node.where()}: attribute '{key}' must be an integer, got '{a[key]}'") from None


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw])


def quat_to_mat(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a unit quaternion (w, x, y, z)."""
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def mat_to_quat(r: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z, w >= 0) of a rotation matrix."""
    t = np.trace(r)
    if t > 0:
        s = math.sqrt(t + 1.0) * 2
        q = np.array([0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s])
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2]) * 2
        q = np.array([(r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s])
    elif r[1, 1] > r[2, 2]:
        s = math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2]) * 2
        q = np.array([(r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s])
    else:
        s = math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1]) * 2
        q = np.array([(r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s])
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


_Frame = tuple[np.ndarray, np.ndarray]  # a <frame>'s pose in its body: pos (3,), quat (4,) w x y z


def _in_frame(frame: _Frame | None, pos: np.ndarray, quat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A pose given inside `frame`, expressed in the frame's parent (the pose itself outside any frame)."""
    if frame is None:
        return pos, quat
    q = _quat_mul(frame[1], quat)
    return frame[0] + quat_to_mat(frame[1]) @ pos, q / np.linalg.norm(q)


def _axis_angle_quat(axis: np.ndarray, angle: float) -> np.ndarray:
    axis = axis / np.linalg.norm(axis)
    return np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * axis])


def _zaxis_quat(z: np.ndarray) -> np.ndarray:
    """Minimal rotation taking (0, 0, 1) to z (MuJoCo's zaxis and fromto convention)."""
    z = z / np.linalg.norm(z)
    a = np.cross([0.0, 0.0, 1.0], z)
    s = np.linalg.norm(a)
    if s < 1e-10:
        return np.array([1.0, 0, 0, 0]) if z[2] > 0 else np.array([0.0, 1.0, 0, 0])
    return _axis_angle_quat(a / s, math.atan2(s, z[2]))


def _integrator(node: _Node, value: str) -> str:
    """`<option integrator>` as the integrator we run (see the module docstring for implicitfast / implicit)."""
    if value in ("Euler", "RK4"):
        return value
    if value == "implicitfast":
        # MuJoCo's implicitfast makes the velocity derivative of the passive and actuator forces implicit,
        # without the Coriolis terms; for what this loader accepts (joint damping, motors without velocity
        # dependence) that is exactly the joint damping our Euler step already treats implicitly
        return "Euler"
    if value == "implicit":
        raise MJCFError(f"{node.where()}: attribute 'integrator': 'implicit' is not supported (MuJoCo's implicit "
                        "integrator also linearises the Coriolis and centrifugal forces in qvel, which we do not); "
                        "use 'implicitfast' or 'Euler' (the same step for the joints, dampers and motors we load) "
                        "or 'RK4'")
    raise MJCFError(f"{node.where()}: attribute 'integrator' must be Euler, RK4, implicit or implicitfast, "
                    f"got '{value}'")


class _Compiler:
    def __init__(self, root: _Node, path: str):
        self.root = root
        self.path = path
        self.angle_scale = math.pi / 180.0  # MJCF default: degrees
        self.eulerseq = "xyz"
        self.inertiafromgeom = "auto"
        self.autolimits = True
        self.timestep = 0.002
        self.gravity = np.array([0.0, 0.0, -9.81])
        self.integrator = "Euler"
        self.mass_rules: dict[str, float | bool] = {}  # compiler boundmass / boundinertia / ... (applied last)
        self.flags: dict[str, bool] = {}  # option/flag name -> enabled
        self.defaults: dict[str, dict[str, dict[str, str]]] = {}
        self.default_parent: dict[str, str | None] = {}

    def _apply_mass_rules(self, spec: ModelSpec) -> None:
        """MuJoCo's compiler mass rules, in its order: per body (world excluded) the mass and principal
        inertia lower bounds, then balanceinertia, then one scale of all masses and inertias to settotalmass."""
        r = self.mass_rules
        for b in range(1, len(spec.body_mass)):
            if "boundmass" in r:
                spec.body_mass[b] = max(spec.body_mass[b], r["boundmass"])
            if "boundinertia" in r or r.get("balanceinertia"):
                vals, vecs = np.linalg.eigh(spec.body_inertia[b])
                if "boundinertia" in r:
                    vals = np.maximum(vals, r["boundinertia"])
                if r.get("balanceinertia") and vals[0] + vals[1] < vals[2] * (1 - 1e-12):
                    vals = np.full(3, vals.mean())
                spec.body_inertia[b] = (vecs * vals) @ vecs.T
        total = float(r.get("settotalmass", 0.0))
        if total > 0:
            scale = total / spec.body_mass[1:].sum()
            spec.body_mass[1:] *= scale
            spec.body_inertia[1:] *= scale

    def _apply_flags(self, spec: ModelSpec) -> None:
        """Option flags that switch parts of the dynamics off (MuJoCo's names; both spellings of passive)."""
        off = {k for k, on in self.flags.items() if not on}
        if "gravity" in off:
            spec.gravity[:] = 0.0
        if off & {"contact", "constraint"}:
            spec.geom_contype[:] = 0
            spec.geom_conaffinity[:] = 0
        if off & {"limit", "constraint"}:
            spec.jnt_limited[:] = False
        if off & {"spring", "passive"}:
            spec.jnt_stiffness[:] = 0.0
        if off & {"damper", "passive"}:
            spec.dof_damping[:] = 0.0

    # ---- attribute access with default classes ----
    def _check_attrs(self, node: _Node, kind: str) -> None:
        allowed = _ALLOWED.get(kind)
        if allowed is None:
            return
        for key in node.attrib:
            if key not in allowed and key not in _INERT_ATTRS:
                raise MJCFError(f"{node.where()}: unsupported attribute '{key}'")

    def _attrs(self, node: _Node, kind: str, cls: str) -> dict[str, str]:
        merged: dict[str, str] = {}
        chain = []
        c: str | None = cls
        while c is not None:
            chain.append(c)
            c = self.default_parent.get(c)
        for c in reversed(chain):
            merged.update(self.defaults.get(c, {}).get(kind, {}))
        merged.update(node.attrib)
        return merged

    def _read_defaults(self, node: _Node, parent: str | None) -> None:
        name = node.attrib.get("class", "main")
        if parent is None and name != "main":
            name = name  # a top-level named default is a child of main in MuJoCo; keep main as its parent
            self.default_parent.setdefault("main", None)
            parent = "main"
        if name in self.defaults and name != "main":
            raise MJCFError(f"{node.where()}: default class '{name}' defined twice")
        self.defaults.setdefault(name, {})
        self.default_parent[name] = parent
        for child in node.children:
            if child.tag == "default":
                self._read_defaults(child, name)
            elif child.tag in ("joint", "geom", "motor", "inertial"):
                self._check_attrs(child, child.tag)
                self.defaults[name].setdefault(child.tag, {}).update(child.attrib)
            elif child.tag in ("site", "camera", "light", "material", "mesh", "tendon", "general", "position",
                               "velocity", "pair", "equality", "texture"):
                continue  # defaults of elements we ignore or reject where they are used
            else:
                raise MJCFError(f"{child.where()}: unsupported element in <default>")

    def _orientation(self, node: _Node, a: dict[str, str]) -> np.ndarray:
        given = [k for k in _ORIENT if k in node.attrib]
        if len(given) > 1:
            raise MJCFError(f"{node.where()}: more than one orientation given ({', '.join(given)})")
        if "quat" in node.attrib:
            q = _floats(node, "quat", a["quat"], 4)
            n = np.linalg.norm(q)
            if n < 1e-10:
                raise MJCFError(f"{node.where()}: attribute 'quat' has zero norm")
            return q / n
        if "axisangle" in node.attrib:
            v = _floats(node, "axisangle", a["axisangle"], 4)
            if np.linalg.norm(v[:3]) < 1e-10:
                raise MJCFError(f"{node.where()}: attribute 'axisangle' has a zero axis")
            return _axis_angle_quat(v[:3], v[3] * self.angle_scale)
        if "euler" in node.attrib:
            e = _floats(node, "euler", a["euler"], 3) * self.angle_scale
            q = np.array([1.0, 0, 0, 0])
            for ax, ang in zip(self.eulerseq, e, strict=True):
                unit = {"x": [1.0, 0, 0], "y": [0, 1.0, 0], "z": [0, 0, 1.0]}[ax.lower()]
                r = _axis_angle_quat(np.array(unit), ang)
                q = _quat_mul(q, r) if ax.islower() else _quat_mul(r, q)
            return q / np.linalg.norm(q)
        if "xyaxes" in node.attrib:
            v = _floats(node, "xyaxes", a["xyaxes"], 6)
            x = v[:3] / np.linalg.norm(v[:3])
            y = v[3:] - x * np.dot(x, v[3:])
            y /= np.linalg.norm(y)
            return mat_to_quat(np.stack([x, y, np.cross(x, y)], axis=1))
        if "zaxis" in node.attrib:
            return _zaxis_quat(_floats(node, "zaxis", a["zaxis"], 3))
        return np.array([1.0, 0, 0, 0])

    # ---- compile ----
    def compile(self) -> ModelSpec:
        root = self.root
        worldbody = None
        numerics: dict[str, np.ndarray] = {}
        motors: list[tuple[_Node, dict[str, str]]] = []
        excludes: list[_Node] = []
        # compiler and option first: they change how everything else is read
        for child in root.children:
            if child.tag == "compiler":
                self._check_attrs(child, "compiler")
                a = child.attrib
                if a.get("coordinate", "local") != "local":
                    raise MJCFError(f"{child.where()}: only coordinate='local' is supported")
                if "angle" in a:
                    if a["angle"] not in ("degree", "radian"):
                        raise MJCFError(f"{child.where()}: attribute 'angle' must be degree or radian")
                    self.angle_scale = math.pi / 180.0 if a["angle"] == "degree" else 1.0
                if "eulerseq" in a:
                    seq = a["eulerseq"]
                    if len(seq) != 3 or any(c not in "xyzXYZ" for c in seq):
                        raise MJCFError(f"{child.where()}: attribute 'eulerseq' must be 3 of xyzXYZ")
                    self.eulerseq = seq
                self.inertiafromgeom = a.get("inertiafromgeom", self.inertiafromgeom)
                if self.inertiafromgeom not in ("true", "false", "auto"):
                    raise MJCFError(f"{child.where()}: attribute 'inertiafromgeom' must be true, false or auto")
                self.autolimits = a.get("autolimits", "true") == "true"
                for key in ("boundmass", "boundinertia", "settotalmass"):
                    if key in a:
                        self.mass_rules[key] = float(_floats(child, key, a[key], 1)[0])
                if a.get("balanceinertia", "false") not in ("true", "false"):
                    raise MJCFError(f"{child.where()}: attribute 'balanceinertia' must be true or false")
                self.mass_rules["balanceinertia"] = a.get("balanceinertia", "false") == "true"
            elif child.tag == "option":
                self._check_attrs(child, "option")
                for key in ("density", "viscosity", "wind"):
                    if key in child.attrib and np.any(_floats(child, key, child.attrib[key]) != 0):
                        raise MJCFError(f"{child.where()}: attribute '{key}' turns on MuJoCo's fluid forces, which "
                                        "this simulator does not model")
                for f in child.children:
                    if f.tag != "flag":
                        raise MJCFError(f"{f.where()}: unsupported element in <option>")
                    for key, val in f.attrib.items():
                        if key not in _FLAGS:
                            raise MJCFError(f"{f.where()}: unknown flag '{key}'")
                        if val not in ("enable", "disable"):
                            raise MJCFError(f"{f.where()}: flag '{key}' must be enable or disable, got '{val}'")
                        self.flags[key] = val == "enable"
                if "timestep" in child.attrib:
                    self.timestep = float(_floats(child, "timestep", child.attrib["timestep"], 1)[0])
                    if self.timestep <= 0:
                        raise MJCFError(f"{child.where()}: attribute 'timestep' must be positive")
                if "gravity" in child.attrib:
                    self.gravity = _floats(child, "gravity", child.attrib["gravity"], 3)
                if "integrator" in child.attrib:
                    self.integrator = _integrator(child, child.attrib["integrator"])
        self.defaults["main"] = {}
        self.default_parent["main"] = None
        for child in root.children:
            if child.tag == "default":
                self._read_defaults(child, None)
        for child in root.children:
            tag = child.tag
            if tag in ("compiler", "option", "default") or tag in _IGNORED_ELEMENTS:
                continue
            if tag == "worldbody":
                if worldbody is not None:
                    raise MJCFError(f"{child.where()}: more than one <worldbody> is not supported")
                worldbody = child
            elif tag == "custom":
                for c in child.children:
                    if c.tag == "numeric":
                        self._check_attrs(c, "numeric")
                        numerics[c.attrib.get("name", "")] = _floats(c, "data", c.attrib.get("data", ""))
                    elif c.tag not in ("text", "tuple"):
                        raise MJCFError(f"{c.where()}: unsupported element in <custom>")
            elif tag == "actuator":
                for c in child.children:
                    if c.tag != "motor":
                        raise MJCFError(f"{c.where()}: unsupported actuator type (only <motor> is supported)")
                    motors.append((c, self._attrs(c, "motor", c.attrib.get("class", "main"))))
                    self._check_attrs(c, "motor")
            elif tag == "contact":
                for c in child.children:
                    if c.tag != "exclude":
                        raise MJCFError(f"{c.where()}: unsupported element in <contact> (only <exclude>)")
                    self._check_attrs(c, "exclude")
                    excludes.append(c)
            elif tag == "tendon":
                for c in child.children:
                    if c.tag != "fixed":
                        raise MJCFError(f"{c.where()}: unsupported tendon type (only inert <fixed> tendons)")
                    for key in ("range", "stiffness", "damping"):
                        if key in c.attrib and np.any(_floats(c, key, c.attrib[key]) != 0):
                            raise MJCFError(f"{c.where()}: tendon attribute '{key}' changes the dynamics and is "
                                            "not supported")
            else:
                raise MJCFError(f"{child.where()}: unsupported element")
        if worldbody is None:
            raise MJCFError(f"{self.path}: no <worldbody>")

        b = _Builder(self)
        b.add_world(worldbody)
        spec = b.finish(numerics)
        self._apply_mass_rules(spec)
        self._apply_flags(spec)
        name_to_body = {n: i for i, n in enumerate(spec.body_name)}
        for node in excludes:
            ids = []
            for key in ("body1", "body2"):
                nm = node.attrib.get(key)
                if nm not in name_to_body:
                    raise MJCFError(f"{node.where()}: attribute '{key}' names unknown body '{nm}'")
                ids.append(name_to_body[nm])
            spec.exclude_pairs.append((ids[0], ids[1]))
        for node, a in motors:
            jn = a.get("joint")
            if jn not in spec.jnt_name:
                raise MJCFError(f"{node.where()}: attribute 'joint' names unknown joint '{jn}'")
            j = spec.jnt_name.index(jn)
            if spec.jnt_type[j] not in (JointType.HINGE, JointType.SLIDE):
                raise MJCFError(f"{node.where()}: motors are supported on hinge and slide joints only")
            spec.actuator_name.append(a.get("name", f"motor{len(spec.actuator_name)}"))
            gear = _floats(node, "gear", a.get("gear", "1"))[0]
            cr = _floats(node, "ctrlrange", a.get("ctrlrange", "0 0"), 2)
            if a.get("ctrllimited", "auto") == "false" or (cr[0] == 0 and cr[1] == 0):
                cr = np.array([-np.inf, np.inf])
            spec.actuator_dofadr = np.append(spec.actuator_dofadr, spec.jnt_dofadr[j]).astype(int)
            spec.actuator_gear = np.append(spec.actuator_gear, gear)
            spec.actuator_ctrlrange = np.vstack([spec.actuator_ctrlrange, cr[None]])
        return spec


# MuJoCo's option flags (and the pre-3.0 "passive"); the ones that change what is simulated here are applied
_FLAGS = {
    "constraint", "equality", "frictionloss", "limit", "contact", "spring", "damper", "gravity", "clampctrl",
    "warmstart", "filterparent", "actuation", "refsafe", "sensor", "midphase", "eulerdamp", "autoreset",
    "nativeccd", "island", "override", "energy", "fwdinv", "invdiscrete", "multiccd", "passive", "sleep",
}

_GEOM_TYPES = {"plane": GeomType.PLANE, "sphere": GeomType.SPHERE, "capsule": GeomType.CAPSULE,
               "cylinder": GeomType.CYLINDER, "box": GeomType.BOX, "ellipsoid": GeomType.ELLIPSOID}
_JOINT_TYPES = {"free": JointType.FREE, "ball": JointType.BALL, "hinge": JointType.HINGE, "slide": JointType.SLIDE}


def _geom_mass_inertia(gtype: GeomType, size: np.ndarray, density: float) -> tuple[float, np.ndarray]:
    """Mass and principal inertia (in the geom frame) of a solid primitive, as MuJoCo computes them."""
    if gtype == GeomType.SPHERE:
        r = size[0]
        m = density * 4.0 / 3.0 * math.pi * r**3
        return m, np.full(3, 0.4 * m * r * r)
    if gtype == GeomType.CAPSULE:
        r, h = size[0], 2.0 * size[1]
        ms = density * 4.0 / 3.0 * math.pi * r**3  # two hemispheres
        mc = density * math.pi * r * r * h
        ixx = mc * (3 * r * r + h * h) / 12.0 + ms * (0.4 * r * r + h * h / 4.0 + 3.0 * h * r / 8.0)
        izz = mc * r * r / 2.0 + ms * 0.4 * r * r
        return ms + mc, np.array([ixx, ixx, izz])
    if gtype == GeomType.CYLINDER:
        r, h = size[0], 2.0 * size[1]
        m = density * math.pi * r * r * h
        return m, np.array([m * (3 * r * r + h * h) / 12.0] * 2 + [m * r * r / 2.0])
    if gtype == GeomType.ELLIPSOID:
        a, bb, c = size
        m = density * 4.0 / 3.0 * math.pi * a * bb * c
        return m, m / 5.0 * np.array([bb * bb + c * c, a * a + c * c, a * a + bb * bb])
    if gtype == GeomType.BOX:
        a, bb, c = 2.0 * size
        m = density * a * bb * c
        return m, m / 12.0 * np.array([bb * bb + c * c, a * a + c * c, a * a + bb * bb])
    return 0.0, np.zeros(3)


class _Builder:
    """Walks the body tree depth-first, in MuJoCo's order, filling the spec's lists."""

    def __init__(self, comp: _Compiler):
        self.c = comp
        self.body: dict[str, list] = {k: [] for k in ("name", "parent", "root", "pos", "quat", "mass", "ipos",
                                                      "inertia", "jntadr", "jntnum", "dofadr", "dofnum")}
        self.jnt: dict[str, list] = {k: [] for k in ("name", "type", "body", "qposadr", "dofadr", "pos", "axis",
                                                     "limited", "range", "stiffness", "armature", "damping", "ref")}
        self.geom: dict[str, list] = {k: [] for k in ("name", "type", "body", "size", "pos", "quat", "friction",
                                                      "contype", "conaffinity", "rgba")}
        self.qpos0: list[float] = []
        self.qpos_spring: list[float] = []
        self.nv = 0
        self.jnt_nodes: list[_Node] = []

    def add_world(self, node: _Node) -> None:
        self._new_body("world", -1, np.zeros(3), np.array([1.0, 0, 0, 0]))
        self.body["root"][0] = 0
        self._body_contents(node, 0, "main", is_world=True)

    def _new_body(self, name, parent, pos, quat) -> int:
        bid = len(self.body["name"])
        for k, v in (("name", name), ("parent", parent), ("root", 0), ("pos", pos), ("quat", quat), ("mass", 0.0),
                     ("ipos", np.zeros(3)), ("inertia", np.zeros((3, 3))), ("jntadr", -1), ("jntnum", 0),
                     ("dofadr", -1), ("dofnum", 0)):
            self.body[k].append(v)
        return bid

    def _body_contents(self, node: _Node, bid: int, childclass: str, is_world: bool = False) -> None:
        geoms_for_inertia: list[tuple[float, np.ndarray, np.ndarray, np.ndarray]] = []
        inertial = self._children(node, bid, childclass, is_world, None, geoms_for_inertia)
        if is_world:
            return
        use_geoms = self.c.inertiafromgeom == "true" or (self.c.inertiafromgeom == "auto" and inertial is None)
        if use_geoms:
            self._inertia_from_geoms(bid, geoms_for_inertia)
        elif inertial is not None:
            self._read_inertial(*inertial, bid)

    def _children(self, node: _Node, bid: int, childclass: str, is_world: bool, frame: _Frame | None,
                  geoms: list) -> tuple[_Node, _Frame | None] | None:
        """Add the bodies, joints and geoms under `node` (a body or a <frame> in it) to body `bid`; returns its
        <inertial> and the frame it sits in. `frame`: pose (pos, quat) of the enclosing <frame>s in the body."""
        inertial = None
        for child in node.children:
            tag = child.tag
            if tag == "body":
                self._add_body(child, bid, childclass, frame)
            elif tag in ("joint", "freejoint"):
                if is_world:
                    raise MJCFError(f"{child.where()}: joints are not allowed in <worldbody>")
                self._add_joint(child, bid, childclass, frame)
            elif tag == "geom":
                g = self._add_geom(child, bid, childclass, frame)
                if g is not None:
                    geoms.append(g)
            elif tag == "inertial":
                if is_world:
                    raise MJCFError(f"{child.where()}: <inertial> is not allowed in <worldbody>")
                inertial = (child, frame)
            elif tag == "frame":
                self.c._check_attrs(child, "frame")
                sub = self._children(child, bid, self._childclass(child, childclass), is_world,
                                     self._frame_pose(child, frame), geoms)
                inertial = sub if sub is not None else inertial
            elif tag in ("site", "camera", "light"):
                continue
            else:
                raise MJCFError(f"{child.where()}: unsupported element in <{node.tag}>")
        return inertial

    def _childclass(self, node: _Node, childclass: str) -> str:
        """The default class a body's or frame's children take: its own childclass, else the one around it."""
        cc = node.attrib.get("childclass", childclass)
        if cc not in self.c.defaults:
            raise MJCFError(f"{node.where()}: attribute 'childclass' names unknown default class '{cc}'")
        return cc

    def _frame_pose(self, node: _Node, outer: _Frame | None) -> _Frame:
        """A <frame>'s pose in its body: its own pos/orientation after those of the frames around it."""
        a = node.attrib
        pos = _floats(node, "pos", a["pos"], 3) if "pos" in a else np.zeros(3)
        return _in_frame(outer, pos, self.c._orientation(node, a))

    def _add_body(self, node: _Node, parent: int, childclass: str, frame: _Frame | None = None) -> None:
        a = node.attrib
        for key in a:
            if key not in _ALLOWED["body"] and key not in _INERT_ATTRS:
                raise MJCFError(f"{node.where()}: unsupported attribute '{key}'")
        if a.get("mocap", "false") == "true":
            raise MJCFError(f"{node.where()}: mocap bodies are not supported")
        if float(_floats(node, "gravcomp", a.get("gravcomp", "0"), 1)[0]) != 0:
            raise MJCFError(f"{node.where()}: attribute 'gravcomp' (gravity compensation) is not simulated")
        cc = self._childclass(node, childclass)
        pos = _floats(node, "pos", a["pos"], 3) if "pos" in a else np.zeros(3)
        pos, quat = _in_frame(frame, pos, self.c._orientation(node, a))
        name = a.get("name", f"body{len(self.body['name'])}")
        bid = self._new_body(name, parent, pos, quat)
        self.body["root"][bid] = bid if parent == 0 else self.body["root"][parent]
        self._body_contents(node, bid, cc)

    def _cls(self, node: _Node, childclass: str) -> str:
        cls = node.attrib.get("class", childclass)
        if cls not in self.c.defaults:
            raise MJCFError(f"{node.where()}: attribute 'class' names unknown default class '{cls}'")
        return cls

    def _add_joint(self, node: _Node, bid: int, childclass: str, frame: _Frame | None = None) -> None:
        if node.tag == "freejoint":
            for key in node.attrib:
                if key not in _INERT_ATTRS:
                    raise MJCFError(f"{node.where()}: unsupported attribute '{key}'")
            a = {"type": "free", "name": node.attrib.get("name", "")}
        else:
            self.c._check_attrs(node, "joint")
            a = self.c._attrs(node, "joint", self._cls(node, childclass))
        tname = a.get("type", "hinge")
        if tname not in _JOINT_TYPES:
            raise MJCFError(f"{node.where()}: unknown joint type '{tname}' (free, ball, hinge or slide)")
        jtype = _JOINT_TYPES[tname]
        if jtype == JointType.FREE and self.body["parent"][bid] != 0:
            raise MJCFError(f"{node.where()}: a free joint is allowed only in a top-level body")
        jid = len(self.jnt["name"])
        if self.body["jntadr"][bid] < 0:
            self.body["jntadr"][bid] = jid
            self.body["dofadr"][bid] = self.nv
        self.body["jntnum"][bid] += 1
        self.body["dofnum"][bid] += JNT_NV[jtype]
        axis = _floats(node, "axis", a["axis"], 3) if "axis" in a else np.array([0.0, 0, 1])
        if np.linalg.norm(axis) < 1e-10:
            raise MJCFError(f"{node.where()}: attribute 'axis' has zero length")
        axis = axis / np.linalg.norm(axis)
        jpos = _floats(node, "pos", a["pos"], 3) if "pos" in a else np.zeros(3)
        if frame is not None:
            jpos, axis = frame[0] + quat_to_mat(frame[1]) @ jpos, quat_to_mat(frame[1]) @ axis
        rng = _floats(node, "range", a["range"], 2) if "range" in a else np.zeros(2)
        limited_attr = a.get("limited", "auto")
        if limited_attr == "auto":
            limited = bool("range" in a) if self.c.autolimits else False
        else:
            limited = limited_attr == "true"
        if jtype in (JointType.HINGE, JointType.BALL):
            rng = rng * self.c.angle_scale
        if limited and jtype == JointType.FREE:
            raise MJCFError(f"{node.where()}: a free joint cannot be limited")
        if limited and rng[0] > rng[1]:
            raise MJCFError(f"{node.where()}: attribute 'range' has min > max")
        ref = float(_floats(node, "ref", a["ref"], 1)[0]) if "ref" in a else 0.0
        springref = float(_floats(node, "springref", a["springref"], 1)[0]) if "springref" in a else 0.0
        if jtype == JointType.HINGE:
            ref *= self.c.angle_scale
            springref *= self.c.angle_scale
        if "springdamper" in a and np.any(_floats(node, "springdamper", a["springdamper"], 2) != 0):
            raise MJCFError(f"{node.where()}: attribute 'springdamper' is not supported (give stiffness and damping)")
        if float(_floats(node, "frictionloss", a.get("frictionloss", "0"), 1)[0]) > 0 and self.c.flags.get(
            "frictionloss", True
        ):
            warnings.warn(f"{node.where()}: joint frictionloss (dry friction) is not simulated; the joint moves "
                          "without it", stacklevel=2)
        for k, v in (("name", a.get("name", f"joint{jid}")), ("type", jtype), ("body", bid),
                     ("qposadr", len(self.qpos0)), ("dofadr", self.nv),
                     ("pos", jpos), ("axis", axis),
                     ("limited", limited), ("range", rng),
                     ("stiffness", _scalar(node, a, "stiffness", 0.0)),
                     ("armature", _scalar(node, a, "armature", 0.0)),
                     ("damping", _scalar(node, a, "damping", 0.0)), ("ref", ref)):
            self.jnt[k].append(v)
        if jtype == JointType.FREE:
            self.qpos0 += list(self.body["pos"][bid]) + list(self.body["quat"][bid])
            self.qpos_spring += list(self.body["pos"][bid]) + list(self.body["quat"][bid])
        elif jtype == JointType.BALL:
            self.qpos0 += [1.0, 0.0, 0.0, 0.0]
            self.qpos_spring += [1.0, 0.0, 0.0, 0.0]
        else:
            self.qpos0.append(ref)
            self.qpos_spring.append(springref)
        self.nv += JNT_NV[jtype]
        self.jnt_nodes.append(node)

    def _add_geom(self, node: _Node, bid: int, childclass: str, frame: _Frame | None = None):
        self.c._check_attrs(node, "geom")
        a = self.c._attrs(node, "geom", self._cls(node, childclass))
        tname = a.get("type", "sphere")
        if tname not in _GEOM_TYPES:
            raise MJCFError(f"{node.where()}: unsupported geom type '{tname}' "
                            "(plane, sphere, capsule, ellipsoid, cylinder, box)")
        gtype = _GEOM_TYPES[tname]
        size = np.zeros(3)
        if "size" in a:
            s = _floats(node, "size", a["size"], (1, 2, 3))
            size[: s.size] = s
        pos = _floats(node, "pos", a["pos"], 3) if "pos" in a else np.zeros(3)
        quat = self.c._orientation(node, node.attrib if any(k in node.attrib for k in _ORIENT) else a)
        if "fromto" in a:
            if gtype not in (GeomType.CAPSULE, GeomType.CYLINDER, GeomType.BOX):
                raise MJCFError(f"{node.where()}: attribute 'fromto' applies to capsule, cylinder and box only")
            ft = _floats(node, "fromto", a["fromto"], 6)
            vec = ft[3:] - ft[:3]
            if np.linalg.norm(vec) < 1e-10:
                raise MJCFError(f"{node.where()}: attribute 'fromto' has coincident end points")
            pos = 0.5 * (ft[:3] + ft[3:])
            quat = _zaxis_quat(vec)
            if gtype == GeomType.BOX:
                size[2] = 0.5 * np.linalg.norm(vec)
            else:
                size[1] = 0.5 * np.linalg.norm(vec)
        pos, quat = _in_frame(frame, pos, quat)
        need = {GeomType.SPHERE: 1, GeomType.CAPSULE: 2, GeomType.CYLINDER: 2, GeomType.BOX: 3,
                GeomType.ELLIPSOID: 3}.get(gtype, 0)
        if gtype != GeomType.PLANE and np.any(size[:need] <= 0):
            raise MJCFError(f"{node.where()}: geom size must be positive, got {size[:need].tolist()}")
        if gtype == GeomType.PLANE and bid != 0:
            raise MJCFError(f"{node.where()}: planes are supported only as static geoms in <worldbody>")
        fr = np.array([1.0, 0.005, 0.0001])
        if "friction" in a:
            f = _floats(node, "friction", a["friction"], (1, 2, 3))
            fr[: f.size] = f
        if fr[0] < 0:
            raise MJCFError(f"{node.where()}: friction must be non-negative")
        rgba = _floats(node, "rgba", a["rgba"], 4) if "rgba" in a else np.array([0.5, 0.5, 0.5, 1.0])
        gid = len(self.geom["name"])
        for k, v in (("name", a.get("name", f"geom{gid}")), ("type", gtype), ("body", bid), ("size", size),
                     ("pos", pos), ("quat", quat), ("friction", fr), ("contype", _integer(node, a, "contype", 1)),
                     ("conaffinity", _integer(node, a, "conaffinity", 1)), ("rgba", rgba)):
            self.geom[k].append(v)
        if bid == 0 or gtype == GeomType.PLANE:
            return None
        density = _scalar(node, a, "density", 1000.0)
        m_unit, inertia = _geom_mass_inertia(gtype, size, density)
        if "mass" in a:
            mass = _scalar(node, a, "mass", 0.0)
            if mass < 0:
                raise MJCFError(f"{node.where()}: attribute 'mass' must be non-negative")
            inertia = inertia * (mass / m_unit) if m_unit > 0 else inertia * 0
        else:
            mass = m_unit
        return mass, pos, quat, inertia

    def _inertia_from_geoms(self, bid: int, geoms) -> None:
        mass = sum(g[0] for g in geoms)
        if mass <= 0:
            return
        com = sum(g[0] * g[1] for g in geoms) / mass
        inertia = np.zeros((3, 3))
        for m, p, q, diag in geoms:
            r = quat_to_mat(q)
            d = p - com
            inertia += r @ np.diag(diag) @ r.T + m * (np.dot(d, d) * np.eye(3) - np.outer(d, d))
        self.body["mass"][bid] = mass
        self.body["ipos"][bid] = com
        self.body["inertia"][bid] = inertia

    def _read_inertial(self, node: _Node, frame: _Frame | None, bid: int) -> None:
        self.c._check_attrs(node, "inertial")
        a = node.attrib
        if "mass" not in a or "pos" not in a:
            raise MJCFError(f"{node.where()}: <inertial> needs 'mass' and 'pos'")
        mass = float(_floats(node, "mass", a["mass"], 1)[0])
        if mass < 0:
            raise MJCFError(f"{node.where()}: attribute 'mass' must be non-negative")
        if "fullinertia" in a:
            f = _floats(node, "fullinertia", a["fullinertia"], 6)
            inertia = np.array([[f[0], f[3], f[4]], [f[3], f[1], f[5]], [f[4], f[5], f[2]]])
        elif "diaginertia" in a:
            r = quat_to_mat(self.c._orientation(node, a))
            inertia = r @ np.diag(_floats(node, "diaginertia", a["diaginertia"], 3)) @ r.T
        else:
            raise MJCFError(f"{node.where()}: <inertial> needs 'diaginertia' or 'fullinertia'")
        ev = np.linalg.eigvalsh(inertia)
        if np.any(ev < -1e-12):
            raise MJCFError(f"{node.where()}: inertia is not positive semi-definite")
        if ev[0] + ev[1] < ev[2] * (1 - 1e-9) and not self.c.mass_rules.get("balanceinertia"):
            raise MJCFError(f"{node.where()}: principal inertia {ev.tolist()} violates A + B >= C (as MuJoCo, "
                            "set <compiler balanceinertia=\"true\"/> to replace it by the mean)")
        ipos = _floats(node, "pos", a["pos"], 3)
        if frame is not None:
            r = quat_to_mat(frame[1])
            ipos, inertia = frame[0] + r @ ipos, r @ inertia @ r.T
        self.body["mass"][bid] = mass
        self.body["ipos"][bid] = ipos
        self.body["inertia"][bid] = inertia

    def finish(self, numerics: dict[str, np.ndarray]) -> ModelSpec:
        B, J, G = self.body, self.jnt, self.geom
        nv = self.nv
        jtypes = np.array(J["type"], dtype=int)
        dof_jntid = np.zeros(nv, dtype=int)
        dof_bodyid = np.zeros(nv, dtype=int)
        dof_armature = np.zeros(nv)
        dof_damping = np.zeros(nv)
        for j in range(len(J["name"])):
            n = JNT_NV[JointType(jtypes[j])]
            sl = slice(J["dofadr"][j], J["dofadr"][j] + n)
            dof_jntid[sl] = j
            dof_bodyid[sl] = J["body"][j]
            dof_armature[sl] = J["armature"][j]
            dof_damping[sl] = J["damping"][j]
        # previous dof in the tree: within a body the previous dof, else the last dof of the nearest ancestor
        dof_parentid = np.full(nv, -1, dtype=int)
        last_dof = [-1] * len(B["name"])
        for b in range(1, len(B["name"])):
            prev = last_dof[B["parent"][b]]
            for k in range(B["dofnum"][b]):
                d = B["dofadr"][b] + k
                dof_parentid[d] = prev
                prev = d
            last_dof[b] = prev
        kp = np.zeros(nv)
        kd = np.zeros(nv)
        taumax = np.full(nv, np.inf)
        names = J["name"]
        for key, val in numerics.items():
            if not key.startswith("pd_"):
                continue
            jn = key[3:]
            if jn not in names:
                raise MJCFError(f"{self.c.path}: custom numeric '{key}' names unknown joint '{jn}'")
            if val.size != 3 or val[0] < 0 or val[1] < 0 or val[2] <= 0:
                raise MJCFError(f"{self.c.path}: custom numeric '{key}' must be 'kp kd torque_limit' (kp, kd >= 0)")
            j = names.index(jn)
            if jtypes[j] == JointType.FREE:
                raise MJCFError(f"{self.c.path}: custom numeric '{key}': the free root joint has no PD gains")
            sl = slice(J["dofadr"][j], J["dofadr"][j] + JNT_NV[JointType(jtypes[j])])
            kp[sl], kd[sl], taumax[sl] = val
        return ModelSpec(
            name=self.c.root.attrib.get("model", os.path.basename(self.c.path)),
            path=self.c.path,
            timestep=self.c.timestep,
            gravity=self.c.gravity.copy(),
            integrator=self.c.integrator,
            body_name=list(B["name"]),
            body_parentid=np.array(B["parent"], dtype=int),
            body_rootid=np.array(B["root"], dtype=int),
            body_pos=np.array(B["pos"], dtype=float).reshape(-1, 3),
            body_quat=np.array(B["quat"], dtype=float).reshape(-1, 4),
            body_mass=np.array(B["mass"], dtype=float),
            body_ipos=np.array(B["ipos"], dtype=float).reshape(-1, 3),
            body_inertia=np.array(B["inertia"], dtype=float).reshape(-1, 3, 3),
            body_jntadr=np.array(B["jntadr"], dtype=int),
            body_jntnum=np.array(B["jntnum"], dtype=int),
            body_dofadr=np.array(B["dofadr"], dtype=int),
            body_dofnum=np.array(B["dofnum"], dtype=int),
            jnt_name=list(J["name"]),
            jnt_type=jtypes,
            jnt_bodyid=np.array(J["body"], dtype=int),
            jnt_qposadr=np.array(J["qposadr"], dtype=int),
            jnt_dofadr=np.array(J["dofadr"], dtype=int),
            jnt_pos=np.array(J["pos"], dtype=float).reshape(-1, 3),
            jnt_axis=np.array(J["axis"], dtype=float).reshape(-1, 3),
            jnt_limited=np.array(J["limited"], dtype=bool),
            jnt_range=np.array(J["range"], dtype=float).reshape(-1, 2),
            jnt_stiffness=np.array(J["stiffness"], dtype=float),
            dof_jntid=dof_jntid,
            dof_bodyid=dof_bodyid,
            dof_parentid=dof_parentid,
            dof_armature=dof_armature,
            dof_damping=dof_damping,
            dof_kp=kp,
            dof_kd=kd,
            dof_taumax=taumax,
            qpos0=np.array(self.qpos0, dtype=float),
            qpos_spring=np.array(self.qpos_spring, dtype=float),
            geom_name=list(G["name"]),
            geom_type=np.array(G["type"], dtype=int),
            geom_bodyid=np.array(G["body"], dtype=int),
            geom_size=np.array(G["size"], dtype=float).reshape(-1, 3),
            geom_pos=np.array(G["pos"], dtype=float).reshape(-1, 3),
            geom_quat=np.array(G["quat"], dtype=float).reshape(-1, 4),
            geom_friction=np.array(G["friction"], dtype=float).reshape(-1, 3),
            geom_contype=np.array(G["contype"], dtype=int),
            geom_conaffinity=np.array(G["conaffinity"], dtype=int),
            geom_rgba=np.array(G["rgba"], dtype=float).reshape(-1, 4),
        )


def load_spec(path: str | os.PathLike | None = None) -> ModelSpec:
    """Parse and compile an MJCF file into a host `ModelSpec`.

    Args:
        path: MJCF file; None loads the shipped humanoid (`assets/humanoid.xml`).

    Returns:
        The compiled model, MuJoCo's layout and meaning.

    Raises:
        MJCFError: malformed XML, unsupported elements or attributes, bad values (file and line named).
    """
    path = os.fspath(path) if path is not None else HUMANOID_PATH
    root = _parse_xml(path)
    _expand_includes(root, (os.path.realpath(path),))
    return _Compiler(root, path).compile()


def spec_from_string(xml_text: str, name: str = "<string>") -> ModelSpec:
    """Compile MJCF given as a string (relative includes resolve against the temporary folder: load files
    with includes by path)."""
    import tempfile

    with tempfile.NamedTemporaryFile("w", suffix=".xml", delete=False) as f:
        f.write(xml_text)
        tmp = f.name
    try:
        spec = load_spec(tmp)
    except MJCFError as e:
        raise MJCFError(str(e).replace(tmp, name)) from None
    finally:
        os.unlink(tmp)
    spec.path = name
    return spec
