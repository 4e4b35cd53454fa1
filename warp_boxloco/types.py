"""Model / State / Control of the batched simulator: dataclasses of `wp.array`s, world axis first.

A `Model` is static per batch (topology, inertias, gains, geoms); fields marked "per world" have a
leading axis of 1 (shared) or `nworld` (randomised) and are changed with `Model.set_per_world`.
A `State` holds what one step changes; a `Control` what the user sets before a step. The kernels see
the same arrays through the Warp structs in `kernels/layout.py`.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import warp as wp

from kernels.layout import ControlArrays, ModelArrays, StateArrays
from warp_boxloco.spec import ModelSpec

# State.flags bits
FLAG_NAN = 1  # the world went non-finite during a step and was parked at qpos0
FLAG_CONTACT_OVERFLOW = 2  # more contacts than ncon_max: the extra ones were counted, not used
FLAG_CONSTRAINT_OVERFLOW = 4  # more constraint rows than nefc_max
FLAG_FELL_THROUGH = 8  # a body fell below Model.fall_height

PER_WORLD_FIELDS = ("body_mass", "body_ipos", "body_inertia", "body_frozen", "dof_kp", "dof_kd", "dof_taumax",
                    "geom_size", "geom_pos", "geom_friction", "geom_active", "geom_rbound")


@dataclasses.dataclass
class Model:
    """A batch of `nworld` copies of one MJCF model on a Warp device."""

    spec: ModelSpec
    """The compiled host model (numpy), MuJoCo's layout."""
    nworld: int
    """Number of parallel worlds."""
    device: str
    nq: int
    """Generalised coordinates per world (MuJoCo's qpos layout)."""
    nv: int
    """Degrees of freedom per world."""
    nbody: int
    """Bodies per world, MuJoCo's world body excluded."""
    njnt: int
    ngeom: int
    nu: int
    """Motor actuators."""
    npair: int
    """Geom pairs tested for contact (explicit list, no all-pairs scan)."""
    ncon_max: int
    """Contact capacity per world; overflow is counted in State.con_overflow and flagged."""
    nefc_max: int
    """Constraint-row capacity per world (3 per contact, 1 per active joint limit)."""
    nM: int
    """Entries of the tree-sparse mass matrix."""
    dt: float
    """Time step [s] (MJCF <option timestep>)."""
    arrays: ModelArrays
    """The device struct the kernels read (shares every array below)."""
    pair_geom: np.ndarray
    """(npair, 2) geom ids of the contact pairs."""
    tree_parallel: bool = False
    """Smooth dynamics with one thread per (body | dof, world) instead of one per world (SimOptions)."""
    integrator: str = "Euler"
    """Time integrator, "Euler" (semi-implicit) or "RK4": SimOptions.integrator, else MJCF's <option integrator>."""
    ntree: int = 1
    """Kinematic trees that can carry constraint rows (the most PGS row groups of a world)."""
    pgs_groups: bool = True
    """PGS per independent row group (SimOptions.pgs_groups)."""
    pgs_shared: bool = False
    """Row groups' PGS sweeps in GPU shared memory (SimOptions.pgs_shared)."""
    register_cap: bool = False
    """efc_a and the narrow phase from their register-capped kernels (SimOptions.register_cap)."""
    nbranch: int = 0
    """Dof chains below the last fork of their tree (SimOptions.branch_factor; builder.dof_branches)."""
    ntrunk: int = 0
    """Dofs outside the branches."""
    nbranch_column: int = 0
    """Trunk columns of the branch rows, all branches (the threads of kernels.tree.branch_columns_kernel)."""
    nblock_max: int = 0
    """Most row blocks a world can have (a contact's three rows, or one joint-limit row): the threads per world
    of the block-parallel stages (kernels.constraint.block_row)."""
    branch_factor: bool = True
    """Branch-parallel LTDL on the tree-parallel Euler path (SimOptions.branch_factor)."""
    concurrent_contacts: bool = True
    """Contact stages on a second stream beside the smooth stages, on a GPU (SimOptions.concurrent_contacts)."""
    block_dim: int = 0
    """CUDA threads per block of the step's launches, 0: each kernel module's own (SimOptions.block_dim)."""
    grouped_stages: tuple[str, ...] = ()
    """Stages launched in blocks of one group of 32 worlds (SimOptions.grouped_stages)."""
    cpu_threads: int = 1
    """CPU threads the per-world step splits the worlds over (SimOptions.cpu_threads, resolved)."""

    @property
    def body_names(self) -> list[str]:
        """Names of the bodies in xpos order (world body excluded)."""
        return self.spec.body_name[1:]

    def per_world(self, name: str) -> wp.array:
        """The array of a per-world field, shape (1 | nworld, n)."""
        if name not in PER_WORLD_FIELDS:
            raise KeyError(f"{name} is not a per-world model field ({', '.join(PER_WORLD_FIELDS)})")
        return getattr(self.arrays, name)

    def set_per_world(self, name: str, values: np.ndarray) -> None:
        """Replace a per-world field by `values` of shape (nworld, n, ...) or (n, ...) shared by all worlds.

        Changing geom sizes also updates their bounding spheres; changing masses or inertias takes
        effect at the next step (inertia is read every step).
        """
        old = self.per_world(name)
        values = np.asarray(values)
        if values.shape == old.shape[1:] + tuple(old.dtype._shape_ if hasattr(old.dtype, "_shape_") else ()):
            values = values[None]
        if values.shape[0] not in (1, self.nworld) or values.shape[1] != old.shape[1]:
            raise ValueError(f"{name}: expected shape (1 or {self.nworld}, {old.shape[1]}, ...), got {values.shape}")
        host_dtype = np.int32 if name in ("geom_active", "body_frozen") else np.float32
        arr = wp.array(values.astype(host_dtype), dtype=old.dtype, device=self.device)
        setattr(self.arrays, name, arr)
        if name == "geom_size":
            from warp_boxloco.builder import geom_rbound

            rb = np.stack([geom_rbound(self.spec.geom_type, s) for s in values.reshape(values.shape[0], -1, 3)])
            self.arrays.geom_rbound = wp.array(rb.astype(np.float32), dtype=float, device=self.device)

    def set_objects_active(self, bodies: list[str], active: np.ndarray) -> None:
        """Per-world object mask: `active` (nworld, len(bodies)) of bool. Inactive objects are excluded
        from contact and parked where they are (park them away from the scene by setting their qpos)."""
        active = np.asarray(active, dtype=bool).reshape(self.nworld, len(bodies))
        ids = [self.spec.body_id(b) for b in bodies]
        gact = np.broadcast_to(self.arrays.geom_active.numpy(), (self.nworld, self.ngeom)).copy()
        frozen = np.broadcast_to(self.arrays.body_frozen.numpy(), (self.nworld, self.spec.nbody)).copy()
        for k, b in enumerate(ids):
            geoms = np.where(self.spec.geom_bodyid == b)[0]
            gact[:, geoms] = active[:, k : k + 1]
            frozen[:, b] = ~active[:, k]
        self.set_per_world("geom_active", gact)
        self.set_per_world("body_frozen", frozen)

    def state(self) -> State:
        """A fresh state: every world at qpos0, at rest."""
        from warp_boxloco.builder import make_state

        return make_state(self)

    def control(self) -> Control:
        """A fresh control: no applied force, no residual torque, PD targets at qpos0."""
        from warp_boxloco.builder import make_control

        return make_control(self)


@dataclasses.dataclass
class State:
    """Per-step state of every world. Public arrays are float32, indexed with the world axis first.

    On a GPU they are stored world-fastest (neighbouring worlds in neighbouring words, what the kernels' one
    thread per (entry, world) reads best): `wp.to_torch` gives a strided tensor of the same shape, `.numpy()`
    and `.assign` the usual (nworld, n) arrays. Control arrays likewise."""

    qpos: wp.array
    """Generalised positions, shape (nworld, nq); MuJoCo layout, quaternions (w, x, y, z)."""
    qvel: wp.array
    """Generalised velocities, shape (nworld, nv); free joint: world linear, body angular."""
    qacc: wp.array
    """Generalised accelerations of the last step (constraints included), shape (nworld, nv)."""
    xpos: wp.array
    """Body origins in the world frame [m], shape (nworld, nbody) of vec3 (MuJoCo's body i+1)."""
    xquat: wp.array
    """Body orientations (w, x, y, z), shape (nworld, nbody) of vec4."""
    qfrc_bias: wp.array
    """Bias forces C(q, qdot) + g(q), shape (nworld, nv) — filled by `bias_forces` and `step`."""
    flags: wp.array
    """Per-world status bits (FLAG_*), shape (nworld,); sticky until `reset_flags`."""
    ncon: wp.array
    """Contacts used in the last step, shape (nworld,)."""
    con_overflow: wp.array
    """Contacts found beyond ncon_max in the last step, shape (nworld,)."""
    con_pos: wp.array
    """Contact points [m], shape (nworld, ncon_max) of vec3."""
    con_normal: wp.array
    """Contact normals from geom 1 to geom 2, shape (nworld, ncon_max) of vec3."""
    con_depth: wp.array
    """Penetration depths [m] (> 0: overlap), shape (nworld, ncon_max)."""
    con_pair: wp.array
    """Index into Model.pair_geom of each contact, shape (nworld, ncon_max)."""
    con_force: wp.array
    """Contact force (normal, tangent 1, tangent 2) [N] in the contact frame, shape (nworld, ncon_max) of vec3."""
    arrays: StateArrays
    """The device struct the kernels read and write (shares the arrays above plus scratch)."""

    def reset_flags(self) -> None:
        """Clear every world's status bits."""
        self.flags.zero_()


@dataclasses.dataclass
class Control:
    """Inputs applied during the next steps."""

    qfrc_applied: wp.array
    """Generalised forces [N | N m], shape (nworld, nv)."""
    pd_target: wp.array
    """Stable-PD target pose, MuJoCo qpos layout, shape (nworld, nq); only dofs with gains use it."""
    tau_residual: wp.array
    """Residual torques on top of PD [N m], shape (nworld, nv), clamped to the per-dof limit."""
    ctrl: wp.array
    """Motor controls, shape (nworld, nu) (MJCF <motor>, force = gear * ctrl)."""
    arrays: ControlArrays
