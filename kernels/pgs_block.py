"""PGS with one block of lanes per (row group, world): `SimOptions.pgs_tiled` (`kernels.constraint.pgs_rows_tiled`).

A module of its own: Warp compiles a module once per block size it is launched with, and this kernel runs in
blocks of 32 lanes where every other kernel of the step uses the default block size. The module's block size is
set to 32, so that `tools/gpu_aot.sh` (which compiles for a module's own block size) builds what `physics.step`
launches (`physics.PGS_LANES`).
"""

import warp as wp

from kernels.constraint import pgs_rows_tiled
from kernels.layout import ModelArrays, StateArrays

LANES = 32

wp.set_module_options({"enable_backward": False, "block_dim": LANES})


@wp.kernel
def pgs_tiled_kernel(m: ModelArrays, s: StateArrays):
    """Projected Gauss-Seidel, one block of lanes per (row group, world) (dim (ntree, nworld, lanes))."""
    g, w, lane = wp.tid()
    if g < s.ngroup[w]:  # the same for the whole block
        span = s.group_span[g, w]
        pgs_rows_tiled(m, s, w, g, span[0], span[1], lane, wp.block_dim())
