"""PGS of a row group with its Delassus block in the GPU's shared memory: one thread per (group, world), as
`kernels.pipeline.pgs_group_kernel`, launched in blocks of 32 threads (this module's `block_dim`).

One thread per (group, world) gives a standing humanoid's 16384 worlds 512 warps, and every contact step of its
sweeps waits on memory for the row types, Delassus entries and row velocities it reads: a chain of dependent
round trips, 40 contact steps long, that is most of the stage's ~18 ns a world-step. Here each thread first
copies its group's block of A (the upper triangle: 300 floats for 24 rows), the row types, velocities, impulses,
biases and friction coefficients into its own column of shared memory, and sweeps there with no load from
memory at all. The copy issues its loads in chunks before their stores (twelve entries of a row of A, four
rows of the rest): stored one by one, each store waits for its load, and a 24-row block costs 300 round trips,
of the same order as the sweeps it saves (session 23's timing of the one-by-one copy: 0.98x standing, 0.94x
with boxes). Its own column only: no thread reads another's, so no barrier. 48.5 KB of static shared memory a
block of 32 (with Warp's own 128 B; 48 KiB is what a block may declare) caps the staged groups at 24 rows (a
humanoid's eight foot contacts, a box's four corners); larger ones, and the CPU, run
`kernels.constraint.pgs_rows` from memory. Same sweeps, rows and per-element float operations as that
one-thread sweep: the same results up to the compiler's contraction.
"""

import warp as wp

from kernels.constraint import pgs_rows
from kernels.layout import ModelArrays, StateArrays
from kernels.native import CONTACT_STEP

wp.set_module_options({"enable_backward": False, "block_dim": 32})

ROWS = 24
"""The most rows of a group staged in shared memory."""

_STAGED = """
#if defined(__CUDA_ARCH__)
#define CAP_ """ + str(ROWS) + """
const int n = hi - lo + 1;
if (n <= 0 || n > CAP_ || blockDim.x > 32) return -1;
// [entry][thread]: the block's 32 threads in consecutive banks, each in its own column
__shared__ float sh_a[CAP_ * (CAP_ + 1) / 2][32];
__shared__ float sh_v[CAP_][32];
__shared__ float sh_l[CAP_][32];
__shared__ float sh_p[CAP_][32];  // a normal or limit row's bias, a friction row's coefficient
__shared__ signed char sh_t[CAP_][32];  // the row's type where it is this group's, else -1
const int ln = threadIdx.x;
#define ROWP_(x, i) (reinterpret_cast<char*>(x.data) + size_t(i) * x.strides[0] + size_t(w) * x.strides[1])
#define AG_(i, k) (*reinterpret_cast<const float*>(reinterpret_cast<const char*>(a.data) + size_t(i) * a.strides[0] + size_t(k) * a.strides[1] + size_t(w) * a.strides[2]))
#define SI_(i, k) ((i) * n - ((i) * ((i) - 1)) / 2 + ((k) - (i)))
#define SA_(i, k) sh_a[(i) <= (k) ? SI_(i, k) : SI_(k, i)][ln]
#define F_(x, i) (*reinterpret_cast<const float*>(ROWP_(x, i)))
#define I_(x, i) (*reinterpret_cast<const int*>(ROWP_(x, i)))
// the rows, four at a time: every load of the four before any store
for (int i0 = 0; i0 < n; i0 += 4) {
    int gq[4], tq[4];
    float vq[4], lq[4], bq[4], mq[4];
#pragma unroll
    for (int q = 0; q < 4; ++q) {
        const int ri = lo + (i0 + q < n ? i0 + q : i0);
        gq[q] = I_(grp, ri);
        tq[q] = I_(typ, ri);
        vq[q] = F_(v, ri);
        lq[q] = F_(lam, ri);
        bq[q] = F_(bias, ri);
        mq[q] = F_(mu, ri);
    }
#pragma unroll
    for (int q = 0; q < 4; ++q) {
        const int i = i0 + q;
        if (i < n) {
            const int t = gq[q] == g ? tq[q] : -1;
            sh_t[i][ln] = static_cast<signed char>(t);
            sh_v[i][ln] = vq[q];
            sh_l[i][ln] = lq[q];
            sh_p[i][ln] = t == 1 ? mq[q] : bq[q];
        }
    }
}
// A's upper triangle as the one-thread sweep reads it: row i's entries within its span (written there, coupled
// or exact zeros; a row outside it shares no tree with i, so its entry is zero, as the mirror written by the
// other row's span would be), twelve loads of a row in flight before their stores
for (int i = 0; i < n; ++i) {
    const int ri = lo + i;
    const int* spi = reinterpret_cast<const int*>(ROWP_(span, ri));
    const int s0 = spi[0], s1 = spi[1];
    for (int k0 = i; k0 < n; k0 += 12) {
        float x[12];
#pragma unroll
        for (int q = 0; q < 12; ++q)
            x[q] = AG_(ri, lo + (k0 + q < n ? k0 + q : k0));
#pragma unroll
        for (int q = 0; q < 12; ++q) {
            const int k = k0 + q, rk = lo + k;
            if (k < n)
                sh_a[SI_(i, k)][ln] = (rk >= s0 && rk <= s1) ? x[q] : 0.0f;
        }
    }
}
int it = 0;
float change = 1.0e30f;
while (it < iterations && change > tolerance) {
    it += 1;
    change = 0.0f;
    int j = 0;
    while (j < n) {
        const int t = sh_t[j][ln];
        if (t < 0 || t == 1) {  // another group's row, or a friction row (its normal's step takes it)
            j += 1;
            continue;
        }
        if (t == 0) {
            const float b0 = sh_p[j][ln], mu1 = sh_p[j + 1][ln];
            const float a00 = SA_(j, j), a11 = SA_(j + 1, j + 1), a22 = SA_(j + 2, j + 2);
            const float a01 = SA_(j, j + 1), a02 = SA_(j, j + 2);
            const float v0 = sh_v[j][ln], vr1 = sh_v[j + 1][ln], vr2 = sh_v[j + 2][ln];
            const float l0 = sh_l[j][ln], l1 = sh_l[j + 1][ln], l2 = sh_l[j + 2][ln];
""" + CONTACT_STEP + """
            change = ch;
            sh_l[j][ln] = n0;
            sh_l[j + 1][ln] = n1;
            sh_l[j + 2][ln] = n2;
            if (d0 != 0.0f || d1 != 0.0f || d2 != 0.0f) {
                for (int k = 0; k < n; ++k) {
                    const float x0 = SA_(j, k), x1 = SA_(j + 1, k), x2 = SA_(j + 2, k);
                    if (x0 != 0.0f || x1 != 0.0f || x2 != 0.0f)
                        sh_v[k][ln] = sh_v[k][ln] + (x0 * d0 + x1 * d1 + x2 * d2);
                }
            }
            j += 3;
            continue;
        }
        // a joint-limit row: unilateral (`kernels.constraint.limit_row_step`)
        const float bl = sh_p[j][ln];
        const float arr = wp::add(SA_(j, j), 1e-09f);
        const float vl = sh_v[j][ln], ll = sh_l[j][ln];
        const float nl = wp::max(0.0f, wp::sub(ll, wp::div(wp::sub(vl, bl), arr)));
        const float dl = wp::sub(nl, ll);
        change = wp::max(change, wp::mul(arr, wp::abs(dl)));
        sh_l[j][ln] = nl;
        if (dl != 0.0f) {
            for (int k = 0; k < n; ++k) {
                const float x = SA_(j, k);
                if (x != 0.0f)
                    sh_v[k][ln] = sh_v[k][ln] + x * dl;
            }
        }
        j += 1;
    }
}
// back to memory: this group's rows only (rows of another group in lo..hi are another thread's)
for (int i = 0; i < n; ++i) {
    if (sh_t[i][ln] >= 0) {
        *reinterpret_cast<float*>(ROWP_(lam, lo + i)) = sh_l[i][ln];
        *reinterpret_cast<float*>(ROWP_(v, lo + i)) = sh_v[i][ln];
    }
}
#undef CAP_
#undef ROWP_
#undef AG_
#undef SI_
#undef SA_
#undef F_
#undef I_
return it;
#else
return -1;
#endif
"""


@wp.func_native(_STAGED)
def pgs_rows_shared(a: wp.array3d(dtype=float), v: wp.array2d(dtype=float), lam: wp.array2d(dtype=float),
                    bias: wp.array2d(dtype=float), mu: wp.array2d(dtype=float), typ: wp.array2d(dtype=int),
                    grp: wp.array2d(dtype=int), span: wp.array2d(dtype=wp.vec2i), w: int, g: int, lo: int, hi: int,
                    iterations: int, tolerance: float) -> int:
    """PGS sweeps of rows lo..hi of group g of world w from shared memory (the sweeps taken), or -1 where it
    cannot run: on the CPU, a group of more than `ROWS` rows, a block of more than 32 threads."""
    ...


@wp.func
def pgs_group_shared_world(m: ModelArrays, s: StateArrays, w: int, g: int):
    """`kernels.constraint.pgs_group_world` with the group's rows in shared memory where they fit."""
    if g < s.ngroup[w]:
        span = s.group_span[g, w]
        it = pgs_rows_shared(s.efc_a, s.efc_v, s.efc_lambda, s.efc_bias, s.efc_mu, s.efc_type, s.efc_group,
                             s.efc_span, w, g, span[0], span[1], m.solver_iterations, m.solver_tolerance)
        if it >= 0:
            s.group_sweeps[g, w] = it
        else:
            pgs_rows(m, s, w, g, span[0], span[1])


@wp.kernel
def pgs_group_shared_kernel(m: ModelArrays, s: StateArrays):
    """Projected Gauss-Seidel, one thread per (row group, world), sweeping in shared memory (launched with this
    module's block_dim of 32: `warp_boxloco.physics.launch_stage`)."""
    g, w = wp.tid()
    pgs_group_shared_world(m, s, w, g)
