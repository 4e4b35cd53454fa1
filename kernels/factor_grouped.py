"""The trunk rows of the branch-parallel LTDL (`kernels.tree.trunk_row`) launched so that a block holds one group
of 32 worlds' threads.

The row kernel runs one thread per (trunk dof, world) with the world fastest, so a warp is 32 worlds of one trunk
row and a block of 64 two such warps; the warps of one world group's trunk rows lie nworld / 64 blocks apart, on
other SMs. But every trunk row of a world reads the same branch rows (D_k, L_k at the trunk dofs above k), each
from L2 again (the trunk rows are ~10.4-10.9 ns a world-step, the step's second largest stage). Here a block is
ROWS warps of one group of 32 worlds (a warp per trunk row, those past ROWS taken by the same warps in turn), on
one SM, so what they share comes from L2 once a block and the other reads hit L1. The same thread code as the row
kernel. Session 26's A/B (an H200, 16384 worlds) timed this stage 2.2 ns faster; the dof rows and the branch
columns launched alike were slower (1.6-1.9 and 0.6-0.7 ns) and went.
"""

import warp as wp

from kernels.layout import ModelArrays, StateArrays
from kernels.tree import trunk_row

ROWS = 16
"""Warps a block: the trunk rows of one world group taken at once (the humanoid has 15)."""

LANES = 32
"""Worlds a block: one warp's lanes."""

wp.set_module_options({"enable_backward": False, "block_dim": ROWS * LANES})


@wp.kernel
def trunk_rows_grouped_kernel(m: ModelArrays, s: StateArrays):
    """Per (world group, row lane, world lane), dim (ceil(nworld / LANES), ROWS, LANES), launched in blocks of
    ROWS * LANES threads (this module's block_dim): trunk rows r, r + ROWS, ... of world g * LANES + lane."""
    g, r, lane = wp.tid()
    w = g * LANES + lane
    if w >= s.qLD.shape[1]:
        return
    t = r
    while t < m.ntrunk:
        trunk_row(m, s, t, w)
        t += ROWS
