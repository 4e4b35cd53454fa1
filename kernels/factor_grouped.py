"""Stages of the smooth dynamics whose threads reread each other's inputs, launched so that a block holds one
group of 32 worlds' threads: the dof rows (`kernels.tree.dof_row`), the branch columns
(`kernels.tree.branch_column`) and the trunk rows (`kernels.tree.trunk_row`) of the branch-parallel LTDL.

Their row kernels run one thread per (element, world) with the world fastest, so a warp is 32 worlds of one
element and a block of 64 two such warps; the warps of one world group's elements lie nworld / 64 blocks apart, on
other SMs. But the elements of a world read much the same data: every trunk row the same branch rows (D_k, L_k
at the trunk dofs above k; the trunk rows are 10.9 ns a world-step on an H100, the step's second largest stage),
every trunk column of a branch the branch's own L entries (7.8 ns), every dof its ancestors' motion axes and
composite inertias (6.9 ns) — each from L2 again. Here a block is ROWS warps of one group of 32 worlds (a warp per
element, those past ROWS taken by the same warps in turn), on one SM, so what they share comes from L2 once a block
and the other reads hit L1. The same thread code as the row kernels, so the same bits.
"""

import warp as wp

from kernels.layout import ControlArrays, ModelArrays, StateArrays
from kernels.tree import branch_column, dof_row, trunk_row

ROWS = 16
"""Warps a block: the elements of one world group taken at once (the humanoid has 15 trunk rows, 57 branch columns
and 59 dofs: one, four and four rounds)."""

LANES = 32
"""Worlds a block: one warp's lanes."""

wp.set_module_options({"enable_backward": False, "block_dim": ROWS * LANES})


@wp.kernel
def dof_grouped_kernel(m: ModelArrays, s: StateArrays, c: ControlArrays, mode: int):
    """Per (world group, element lane, world lane), dim (ceil(nworld / LANES), ROWS, LANES), launched in blocks of
    ROWS * LANES threads (this module's block_dim): dofs r, r + ROWS, ... of world g * LANES + lane."""
    g, r, lane = wp.tid()
    w = g * LANES + lane
    if w >= s.qLD.shape[1]:
        return
    i = r
    while i < m.nv:
        dof_row(m, s, c, mode, i, w)
        i += ROWS


@wp.kernel
def branch_columns_grouped_kernel(m: ModelArrays, s: StateArrays):
    """As `dof_grouped_kernel`, for the branch columns (a leg's 6, an arm's or the head's 15, numbered branch by
    branch)."""
    g, r, lane = wp.tid()
    w = g * LANES + lane
    if w >= s.qLD.shape[1]:
        return
    e = r
    while e < m.nbranch_column:
        branch_column(m, s, e, w)
        e += ROWS


@wp.kernel
def trunk_rows_grouped_kernel(m: ModelArrays, s: StateArrays):
    """As `dof_grouped_kernel`, for the trunk rows."""
    g, r, lane = wp.tid()
    w = g * LANES + lane
    if w >= s.qLD.shape[1]:
        return
    t = r
    while t < m.ntrunk:
        trunk_row(m, s, t, w)
        t += ROWS
