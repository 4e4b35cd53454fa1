"""The two stages of the branch-parallel LTDL whose threads reread each other's inputs, launched so that a block
holds one group of 32 worlds' threads: the trunk rows (`kernels.tree.trunk_row`) and the branch columns
(`kernels.tree.branch_column`).

`kernels.tree.trunk_rows_kernel` runs one thread per (trunk dof, world) with the world fastest, so a warp is 32
worlds of one trunk row, and a block of 64 two such warps. Every trunk row of a world reads the same branch rows
(D_k, L_k at the trunk dofs above k), but the warps of one world group's ~15 rows lie 256 blocks apart at 16384
worlds, on different SMs: each reads them from L2 again, the stage's traffic (10.9 ns a world-step on an H100,
the step's second largest). The branch columns (7.8 ns) are alike: the 6 to 15 trunk columns of a branch each
read the branch's own L entries. Here a block is ROWS warps of one group of 32 worlds (a warp per trunk row or
branch column, those past ROWS taken by the same warps in turn), on one SM, so a branch row comes from L2 once a
block and its other reads hit L1. The same thread code as the row-parallel kernels, so the same bits.
"""

import warp as wp

from kernels.layout import ModelArrays, StateArrays
from kernels.tree import branch_column, trunk_row

ROWS = 16
"""Warps a block: the trunk rows (the humanoid has 15) or branch columns of one world group taken at once."""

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


@wp.kernel
def branch_columns_grouped_kernel(m: ModelArrays, s: StateArrays):
    """As `trunk_rows_grouped_kernel`, for the branch columns: columns r, r + ROWS, ... of world g * LANES + lane
    (the humanoid's 57: a leg's 6, an arm's or the head's 15, numbered branch by branch)."""
    g, r, lane = wp.tid()
    w = g * LANES + lane
    if w >= s.qLD.shape[1]:
        return
    e = r
    while e < m.nbranch_column:
        branch_column(m, s, e, w)
        e += ROWS
