"""warp_boxloco: box loco-manipulation on a batched articulated-body simulator written in NVIDIA Warp.

The simulator API (see DESIGN.md):

    import warp_boxloco as wb
    model = wb.load_model(path=None, nworld=1, device="cpu")
    state, control = model.state(), model.control()
    wb.kinematics(model, state); wb.mass_matrix(model, state); wb.bias_forces(model, state)
    wb.step(model, state, control)
"""

from __future__ import annotations

from warp_boxloco.builder import SimOptions
from warp_boxloco.mjcf import HUMANOID_PATH, MJCFError, load_spec
from warp_boxloco.physics import (
    StateError,
    bias_forces,
    check_overlaps,
    find_overlaps,
    forward,
    kinematics,
    load_model,
    mass_matrix,
    step,
    validate_state,
)
from warp_boxloco.types import (
    FLAG_CONSTRAINT_OVERFLOW,
    FLAG_CONTACT_OVERFLOW,
    FLAG_FELL_THROUGH,
    FLAG_NAN,
    Control,
    Model,
    State,
)

__all__ = [
    "FLAG_CONSTRAINT_OVERFLOW",
    "FLAG_CONTACT_OVERFLOW",
    "FLAG_FELL_THROUGH",
    "FLAG_NAN",
    "HUMANOID_PATH",
    "MJCFError",
    "Control",
    "Model",
    "SimOptions",
    "State",
    "StateError",
    "bias_forces",
    "check_overlaps",
    "find_overlaps",
    "forward",
    "kinematics",
    "load_model",
    "load_spec",
    "mass_matrix",
    "step",
    "validate_state",
]
