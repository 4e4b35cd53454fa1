"""Native C++ bodies for the innermost loops of the serial stages, written once for any memory order.

Warp's generated code for `a[i, w]` wraps a negative index and multiplies it by the runtime stride on every
access, which is most of the cost of the short loops of the LTDL factor and solves, the Y rows, the Delassus
blocks and the PGS sweep on the CPU (one thread per world walks its own rows there). These loops compute
their base pointers once and step by the arrays' strides; where a stride is one element (the CPU's
world-major scratch, `builder.make_state`) the compiler can vectorise. On a GPU the same code runs with the
world-last strides. Each element sees the same float operations in the same order as the Warp loops they
replaced (no fused multiply-adds either: the CPU build does not contract), so results are bit-identical.

Dof chains (a dof, then its ancestors to the root) are walked through `dof_ancestor` (entry madr[k] + p: the
p-th ancestor of k, the column of that entry of the tree-sparse matrix), not by chasing dof_parentid: the
next dof is then an independent load, not one that waits for the previous one. The model's int arrays are
contiguous (built from numpy), so they are indexed directly.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})

# the strided (GPU-layout) copy of a loop whose contiguous copy the CPU runs: kept simple, since unrolled its
# pointers are spilled and stepped on every call even where the contiguous loop ran (the factor 1.5x slower)
# The opening of the chain functions over rows r .. r + nb - 1 of y (world w) that also read world w's LDL
# factor ld: the row block's and the factor column's addresses, and dof k's ancestor list (ak0, n0 + 1 entries).
_Y_LD_CHAIN = """
if (k < 0) return;
const size_t sr = y.strides[0], si = y.strides[1];
char* yb = reinterpret_cast<char*>(y.data) + size_t(w) * y.strides[2] + size_t(r) * sr;
const char* lb = reinterpret_cast<const char*>(ld.data) + size_t(w) * ld.strides[1];
const size_t sl = ld.strides[0];
const int* ak0 = anc.data + madr.data[k];
const int n0 = depth.data[k];
"""

_SIMPLE_LOOP = """
#if defined(__clang__) && !defined(__CUDA_ARCH__)
#pragma clang loop unroll(disable) vectorize(disable)
#endif
"""


@wp.func_native("""
const size_t st = ld.strides[0];
char* base = reinterpret_cast<char*>(ld.data) + size_t(w) * ld.strides[1];
const bool unit = st == sizeof(float);
const size_t e = st / sizeof(float);
const int adrk = madr.data[k];
const int nk = depth.data[k];
float* rk = reinterpret_cast<float*>(base + size_t(adrk) * st);
const float dk = rk[0];
for (int pk = 1; pk <= nk - tail; ++pk) {
    const int i = anc.data[adrk + pk];
    const float a = rk[pk * e] / dk;
    if (i >= lo) {
        // row i (i and its ancestors) against the tail of row k from entry pk on: the same dofs
        float* d = reinterpret_cast<float*>(base + size_t(madr.data[i]) * st);
        const float* s = rk + pk * e;
        const int n = nk - pk + 1 - tail;
        if (unit) {
            for (int q = 0; q < n; ++q)
                d[q] = d[q] - s[q] * a;
        } else {
#if defined(__CUDA_ARCH__)
            // a GPU: chunks of 4 whose loads precede their stores (rows i and k are disjoint, but the compiler
            // cannot know it, so one at a time each load would wait behind the store before it); the same
            // operations per element. CUDA only: in the CPU build it slowed the contiguous loop above ~5 %
            // (see _SIMPLE_LOOP), so the CPU's world-last test state runs the plain loop; the CUDA tests
            // (test_dynamics_oracle, test_tree_parallel --device cuda) cover this one.
            int q = 0;
            for (; q + 4 <= n; q += 4) {
                float dq[4], sq[4];
#pragma unroll
                for (int j = 0; j < 4; ++j) {
                    dq[j] = d[(q + j) * e];
                    sq[j] = s[(q + j) * e];
                }
#pragma unroll
                for (int j = 0; j < 4; ++j)
                    d[(q + j) * e] = dq[j] - sq[j] * a;
            }
#else
            int q = 0;
#endif
""" + _SIMPLE_LOOP + """
            for (; q < n; ++q)
                d[q * e] = d[q * e] - s[q * e] * a;
        }
    }
    rk[pk * e] = a;
}
""")
def factor_dof_rows(ld: wp.array2d(dtype=float), anc: wp.array(dtype=int), madr: wp.array(dtype=int),
                    depth: wp.array(dtype=int), w: int, k: int, lo: int, tail: int):
    """LTDL step of dof k on the tree-sparse ld (row i at madr[i]: i and its depth[i] ancestors): row k's entries
    become L_ki = H_ki / D_k and each ancestor row i >= lo loses L_ki times the tail of row k (i's own ancestors,
    contiguous: no fill-in). The last `tail` columns of every row (a branch's trunk ancestors) are left alone,
    entries and normalisation both (`kernels.tree.branch_columns_kernel` does them; 0: none left)."""
    ...


@wp.func_native("""
const char* lk = reinterpret_cast<const char*>(ld.data) + size_t(w) * ld.strides[1] + size_t(madr.data[k]) * ld.strides[0];
const size_t sl = ld.strides[0];
char* xb = reinterpret_cast<char*>(x.data) + size_t(col) * x.strides[1];
const size_t sx = x.strides[0];
const int* ak = anc.data + madr.data[k];
const int nk = depth.data[k];
const float xk = *reinterpret_cast<const float*>(xb + size_t(k) * sx);
if (sx == sizeof(float)) {  // the CPU's world-major scratch: the plain loop (the chunked one was ~5 % slower there)
""" + _SIMPLE_LOOP + """
    for (int p = 1; p <= nk && ak[p] >= lo; ++p) {
        float* xi = reinterpret_cast<float*>(xb + size_t(ak[p]) * sx);
        *xi = *xi - *reinterpret_cast<const float*>(lk + p * sl) * xk;
    }
    return;
}
// world-last strides (a GPU's): ancestors descend in index, so those >= lo come first; counted before any store,
// then updated in chunks of 4 whose loads precede their stores (one at a time, each load would wait behind the
// previous store)
int np = 0;
while (np < nk && ak[np + 1] >= lo)
    ++np;
int p = 1;
for (; p + 4 <= np + 1; p += 4) {
    float xv[4], lv[4];
#pragma unroll
    for (int j = 0; j < 4; ++j) {
        xv[j] = *reinterpret_cast<const float*>(xb + size_t(ak[p + j]) * sx);
        lv[j] = *reinterpret_cast<const float*>(lk + (p + j) * sl);
    }
#pragma unroll
    for (int j = 0; j < 4; ++j)
        *reinterpret_cast<float*>(xb + size_t(ak[p + j]) * sx) = xv[j] - lv[j] * xk;
}
for (; p <= np; ++p) {
    float* xi = reinterpret_cast<float*>(xb + size_t(ak[p]) * sx);
    *xi = *xi - *reinterpret_cast<const float*>(lk + p * sl) * xk;
}
""")
def ancestors_sub(ld: wp.array2d(dtype=float), anc: wp.array(dtype=int), madr: wp.array(dtype=int),
                  depth: wp.array(dtype=int), w: int, x: wp.array2d(dtype=float), col: int, k: int, lo: int):
    """x[i, col] -= L_ki x[k, col] for dof k's ancestors i >= lo (a step of L^T z = b from the leaves up)."""
    ...


@wp.func_native("""
const char* lk = reinterpret_cast<const char*>(ld.data) + size_t(w) * ld.strides[1] + size_t(madr.data[k]) * ld.strides[0];
const size_t sl = ld.strides[0];
const char* xb = reinterpret_cast<const char*>(x.data) + size_t(col) * x.strides[1];
const size_t sx = x.strides[0];
const int* ak = anc.data + madr.data[k];
const int nk = depth.data[k];
float acc = *reinterpret_cast<const float*>(xb + size_t(k) * sx);
int p = 1;
#if defined(__CUDA_ARCH__)
// a GPU: four ancestors' loads issued before their terms (in a loop the compiler does not unroll, each term
// waited for its own two loads, a memory latency per ancestor); the terms in the same order, so the same bits.
// CUDA only, as in factor_dof_rows; the CUDA tests cover it.
for (; p + 4 <= nk + 1; p += 4) {
    float lv[4], xv[4];
#pragma unroll
    for (int j = 0; j < 4; ++j) {
        lv[j] = *reinterpret_cast<const float*>(lk + (p + j) * sl);
        xv[j] = *reinterpret_cast<const float*>(xb + size_t(ak[p + j]) * sx);
    }
#pragma unroll
    for (int j = 0; j < 4; ++j)
        acc = acc - lv[j] * xv[j];
}
#endif
for (; p <= nk; ++p)
    acc = acc - *reinterpret_cast<const float*>(lk + p * sl) * *reinterpret_cast<const float*>(xb + size_t(ak[p]) * sx);
return acc;
""")
def ancestors_dot(ld: wp.array2d(dtype=float), anc: wp.array(dtype=int), madr: wp.array(dtype=int),
                  depth: wp.array(dtype=int), w: int, x: wp.array2d(dtype=float), col: int, k: int) -> float:
    """x[k, col] - sum over dof k's ancestors i of L_ki x[i, col] (a step of L x = y from the root down)."""
    ...


@wp.func_native("""
const int adr = madr.data[i];
const int* ai = anc.data + adr;
const int ni = depth.data[i];
const char* cb = reinterpret_cast<const char*>(cdof.data) + size_t(w) * cdof.strides[1];
const size_t sc = cdof.strides[0];
char* mb = reinterpret_cast<char*>(qm.data) + size_t(w) * qm.strides[1] + size_t(adr) * qm.strides[0];
char* lb = reinterpret_cast<char*>(ld.data) + size_t(w) * ld.strides[1] + size_t(adr) * ld.strides[0];
int k = 0;
#if defined(__CUDA_ARCH__)
// a GPU: four ancestors at a time, their motion subspaces loaded before the four entries are stored (the
// compiler cannot know qM, qLD and cdof apart, so one at a time each load would wait behind the stores before
// it); the same operations per entry. CUDA only, as in factor_dof_rows; the CUDA tests cover it.
for (; k + 4 <= ni + 1; k += 4) {
    wp::spatial_vector a[4];
#pragma unroll
    for (int j = 0; j < 4; ++j)
        a[j] = *reinterpret_cast<const wp::spatial_vector*>(cb + size_t(ai[k + j]) * sc);
#pragma unroll
    for (int j = 0; j < 4; ++j) {
        float v = wp::add(wp::dot(wp::spatial_top(a[j]), wp::spatial_top(f)), wp::dot(wp::spatial_bottom(a[j]), wp::spatial_bottom(f)));
        if (k + j == 0)
            v = wp::add(v, armature);
        *reinterpret_cast<float*>(mb + (k + j) * qm.strides[0]) = v;
        *reinterpret_cast<float*>(lb + (k + j) * ld.strides[0]) = v;
    }
}
#endif
for (; k <= ni; ++k) {
    const wp::spatial_vector& a = *reinterpret_cast<const wp::spatial_vector*>(cb + size_t(ai[k]) * sc);
    float v = wp::add(wp::dot(wp::spatial_top(a), wp::spatial_top(f)), wp::dot(wp::spatial_bottom(a), wp::spatial_bottom(f)));
    if (k == 0)
        v = wp::add(v, armature);
    *reinterpret_cast<float*>(mb + k * qm.strides[0]) = v;
    *reinterpret_cast<float*>(lb + k * ld.strides[0]) = v;
}
""")
def mass_row_entries(qm: wp.array2d(dtype=float), ld: wp.array2d(dtype=float), cdof: wp.array2d(dtype=wp.spatial_vector),
                     anc: wp.array(dtype=int), madr: wp.array(dtype=int), depth: wp.array(dtype=int), w: int, i: int,
                     f: wp.spatial_vector, armature: float):
    """Row i of the tree-sparse M into qm and ld: entry p is cdof[j] . f for i's p-th ancestor j (`spatial_dot`'s
    sums; f: the composite inertia of i's body times cdof[i]), armature added on the diagonal."""
    ...


# ---- walks along the dof chain of dof k (k, then its ancestors; none for k < 0) over rows of a row-block array
# (efc_j, efc_y: [row, dof, world]) ----


@wp.func_native("""
if (k < 0) return;
const size_t sr = dst.strides[0], si = dst.strides[1];
const size_t tr = src.strides[0], ti = src.strides[1];
char* db = reinterpret_cast<char*>(dst.data) + size_t(w) * dst.strides[2] + size_t(r) * sr;
const char* sb = reinterpret_cast<const char*>(src.data) + size_t(w) * src.strides[2] + size_t(r) * tr;
const int* ak = anc.data + madr.data[k];
const int nk = depth.data[k];
for (int p = 0; p <= nk; ++p) {
    const size_t i = size_t(ak[p]);
    for (int q = 0; q < nb; ++q)
        *reinterpret_cast<float*>(db + q * sr + i * si) = *reinterpret_cast<const float*>(sb + q * tr + i * ti);
}
""")
def chain_copy(dst: wp.array3d(dtype=float), src: wp.array3d(dtype=float), anc: wp.array(dtype=int),
               madr: wp.array(dtype=int), depth: wp.array(dtype=int), w: int, r: int, nb: int, k: int):
    """dst[r + q, i, w] = src[r + q, i, w] for q < nb along the chain of dof k."""
    ...


@wp.func_native(_Y_LD_CHAIN + """
for (int p = 0; p <= n0; ++p) {
    const int i = ak0[p];
    const float sc = 1.0f / wp::sqrt(*reinterpret_cast<const float*>(lb + size_t(madr.data[i]) * sl));
    for (int q = 0; q < nb; ++q) {
        float* e = reinterpret_cast<float*>(yb + q * sr + size_t(i) * si);
        *e = *e * sc;
    }
}
""")
def chain_scale(y: wp.array3d(dtype=float), ld: wp.array2d(dtype=float), anc: wp.array(dtype=int),
                madr: wp.array(dtype=int), depth: wp.array(dtype=int), w: int, r: int, nb: int, k: int):
    """y[r + q, i, w] *= D_i^-1/2 (D_i = ld[madr[i], w]) for q < nb along the chain of dof k."""
    ...


@wp.func_native(_Y_LD_CHAIN + """
for (int t = 0; t <= n0; ++t) {
    const int kk = ak0[t];
    const size_t ok = size_t(kk) * si;
    const float x0 = *reinterpret_cast<const float*>(yb + ok);
    float x1 = 0.0f, x2 = 0.0f;
    if (nb == 3) {
        x1 = *reinterpret_cast<const float*>(yb + sr + ok);
        x2 = *reinterpret_cast<const float*>(yb + 2 * sr + ok);
    }
    const int adr = madr.data[kk];
    const char* lk = lb + size_t(adr) * sl;
    const int* ak = anc.data + adr;
    const int nk = n0 - t;  // kk's depth: kk is k's t-th ancestor
    for (int p = 1; p <= nk; ++p) {
        const float lki = *reinterpret_cast<const float*>(lk + p * sl);
        const size_t oi = size_t(ak[p]) * si;
        float* y0 = reinterpret_cast<float*>(yb + oi);
        *y0 = *y0 - lki * x0;
        if (nb == 3) {
            float* y1 = reinterpret_cast<float*>(yb + sr + oi);
            float* y2 = reinterpret_cast<float*>(yb + 2 * sr + oi);
            *y1 = *y1 - lki * x1;
            *y2 = *y2 - lki * x2;
        }
    }
}
""")
def chain_eliminate(y: wp.array3d(dtype=float), ld: wp.array2d(dtype=float), anc: wp.array(dtype=int),
                    madr: wp.array(dtype=int), depth: wp.array(dtype=int), w: int, r: int, nb: int, k: int):
    """L^T x = j on rows r .. r + nb - 1 (nb: 1 or 3) of y, in place, for dof k and each of its ancestors in turn
    (leaves up): y[r + q, i] -= L_ki y[r + q, k] for every ancestor i of k."""
    ...


@wp.func_native("""
if (i < 0) return acc;
const size_t sr = x.strides[0], si = x.strides[1];
const char* rb = reinterpret_cast<const char*>(x.data) + size_t(w) * x.strides[2] + size_t(r) * sr;
const char* cb = reinterpret_cast<const char*>(x.data) + size_t(w) * x.strides[2] + size_t(c) * sr;
const int* ai = anc.data + madr.data[i];
const int ni = depth.data[i];
int p0 = 0;
if (d >= 0) {  // from the first dof whose body is an ancestor of body d (the other block's, on this tree)
    while (p0 <= ni) {
        const int ab = bodyid.data[ai[p0]];
        if (ab <= d && d < treeend.data[ab])
            break;
        ++p0;
    }
}
float a00 = acc.data[0][0], a01 = acc.data[0][1], a02 = acc.data[0][2];
float a10 = acc.data[1][0], a11 = acc.data[1][1], a12 = acc.data[1][2];
float a20 = acc.data[2][0], a21 = acc.data[2][1], a22 = acc.data[2][2];
for (int p = p0; p <= ni; ++p) {
    const size_t o = size_t(ai[p]) * si;
    const float r0 = *reinterpret_cast<const float*>(rb + o);
    const float r1 = *reinterpret_cast<const float*>(rb + sr + o);
    const float r2 = *reinterpret_cast<const float*>(rb + 2 * sr + o);
    const float c0 = *reinterpret_cast<const float*>(cb + o);
    const float c1 = *reinterpret_cast<const float*>(cb + sr + o);
    const float c2 = *reinterpret_cast<const float*>(cb + 2 * sr + o);
    a00 = a00 + r0 * c0; a01 = a01 + r0 * c1; a02 = a02 + r0 * c2;
    a10 = a10 + r1 * c0; a11 = a11 + r1 * c1; a12 = a12 + r1 * c2;
    a20 = a20 + r2 * c0; a21 = a21 + r2 * c1; a22 = a22 + r2 * c2;
}
return wp::mat33(a00, a01, a02, a10, a11, a12, a20, a21, a22);
""")
def chain_dots3(x: wp.array3d(dtype=float), anc: wp.array(dtype=int), madr: wp.array(dtype=int),
                depth: wp.array(dtype=int), bodyid: wp.array(dtype=int), treeend: wp.array(dtype=int), w: int, r: int,
                c: int, i: int, d: int, acc: wp.mat33) -> wp.mat33:
    """acc + sum over the chain of dof i of x[r + q, k, w] x[c + p, k, w] at (q, p), q, p < 3: a 3 x 3 Delassus
    block of two contacts along one dof chain, one walk for its nine sums; with d >= 0 the chain starts at its
    first dof whose body (`bodyid`) is an ancestor of body d (`treeend`: one past the last body of a subtree)."""
    ...


@wp.func_native("""
if (k < 0) return;
const size_t si = y.strides[1];
const char* yb = reinterpret_cast<const char*>(y.data) + size_t(w) * y.strides[2] + size_t(r) * y.strides[0];
char* tb = reinterpret_cast<char*>(t.data) + size_t(w) * t.strides[1];
const size_t st = t.strides[0];
const int* ak = anc.data + madr.data[k];
const int nk = depth.data[k];
for (int p = 0; p <= nk; ++p) {
    const size_t i = size_t(ak[p]);
    float* e = reinterpret_cast<float*>(tb + i * st);
    *e = *e + lam * *reinterpret_cast<const float*>(yb + i * si);
}
""")
def chain_add_row(t: wp.array2d(dtype=float), y: wp.array3d(dtype=float), anc: wp.array(dtype=int),
                  madr: wp.array(dtype=int), depth: wp.array(dtype=int), w: int, r: int, k: int, lam: float):
    """t[i, w] += lam y[r, i, w] along the chain of dof k (Y^T lambda, row by row)."""
    ...


@wp.func_native("""
if (k < 0) return acc;
const size_t si = y.strides[1];
const char* yb = reinterpret_cast<const char*>(y.data) + size_t(w) * y.strides[2] + size_t(r) * y.strides[0];
const char* tb = reinterpret_cast<const char*>(t.data) + size_t(w) * t.strides[1];
const size_t st = t.strides[0];
const int* ak = anc.data + madr.data[k];
const int nk = depth.data[k];
float a = acc;
for (int p = 0; p <= nk; ++p) {
    const size_t i = size_t(ak[p]);
    a = a + *reinterpret_cast<const float*>(yb + i * si) * *reinterpret_cast<const float*>(tb + i * st);
}
return a;
""")
def chain_dot_row(y: wp.array3d(dtype=float), t: wp.array2d(dtype=float), anc: wp.array(dtype=int),
                  madr: wp.array(dtype=int), depth: wp.array(dtype=int), w: int, r: int, k: int, acc: float) -> float:
    """acc + sum of y[r, i, w] t[i, w] along the chain of dof k."""
    ...


@wp.func_native("""
if (k < 0) return;
const size_t sr = x.strides[0], si = x.strides[1];
char* xb = reinterpret_cast<char*>(x.data) + size_t(w) * x.strides[2] + size_t(r) * sr;
const int* ak = anc.data + madr.data[k];
const int nk = depth.data[k];
for (int p = 0; p <= nk; ++p)
    for (int q = 0; q < nb; ++q)
        *reinterpret_cast<float*>(xb + q * sr + size_t(ak[p]) * si) = 0.0f;
""")
def chain_zero(x: wp.array3d(dtype=float), anc: wp.array(dtype=int), madr: wp.array(dtype=int),
               depth: wp.array(dtype=int), w: int, r: int, nb: int, k: int):
    """x[r + q, i, w] = 0 for q < nb along the chain of dof k."""
    ...


@wp.func_native("""
if (k < 0) return;
const size_t sr = j.strides[0], si = j.strides[1];
char* jb = reinterpret_cast<char*>(j.data) + size_t(w) * j.strides[2] + size_t(r) * sr;
const char* cb = reinterpret_cast<const char*>(cdof.data) + size_t(w) * cdof.strides[1];
const int* ak = anc.data + madr.data[k];
const int nk = depth.data[k];
int p = 0;
#if defined(__CUDA_ARCH__)
// a GPU: four chain dofs at a time, their motion subspaces and Jacobian entries loaded before the twelve
// stores (one at a time, each load waited behind the stores before it: the compiler cannot know cdof and
// efc_j apart); the same operations per entry. CUDA only, as in mass_row_entries; the CUDA tests cover it.
for (; p + 4 <= nk + 1; p += 4) {
    wp::spatial_vector c[4];
    float old[4][3];
#pragma unroll
    for (int u = 0; u < 4; ++u) {
        const int i = ak[p + u];
        c[u] = *reinterpret_cast<const wp::spatial_vector*>(cb + size_t(i) * cdof.strides[0]);
        for (int q = 0; q < 3; ++q)
            old[u][q] = *reinterpret_cast<const float*>(jb + q * sr + size_t(i) * si);
    }
#pragma unroll
    for (int u = 0; u < 4; ++u) {
        const wp::vec3 col = wp::mul(sign, wp::mul(frame, wp::add(wp::spatial_bottom(c[u]),
                                                                  wp::cross(wp::spatial_top(c[u]), wp::sub(pos, ref)))));
        for (int q = 0; q < 3; ++q)
            *reinterpret_cast<float*>(jb + q * sr + size_t(ak[p + u]) * si) = wp::add(old[u][q], col[q]);
    }
}
#endif
for (; p <= nk; ++p) {
    const int i = ak[p];
    const wp::spatial_vector& c = *reinterpret_cast<const wp::spatial_vector*>(cb + size_t(i) * cdof.strides[0]);
    // sign * (frame * point_velocity_column(c, pos, ref)), as kernels.math computes it
    const wp::vec3 col = wp::mul(sign, wp::mul(frame, wp::add(wp::spatial_bottom(c), wp::cross(wp::spatial_top(c),
                                                                                               wp::sub(pos, ref)))));
    for (int q = 0; q < 3; ++q) {
        float* e = reinterpret_cast<float*>(jb + q * sr + size_t(i) * si);
        *e = wp::add(*e, col[q]);
    }
}
""")
def chain_point_jacobian(j: wp.array3d(dtype=float), cdof: wp.array2d(dtype=wp.spatial_vector),
                         anc: wp.array(dtype=int), madr: wp.array(dtype=int), depth: wp.array(dtype=int), w: int,
                         r: int, k: int, pos: wp.vec3, ref: wp.vec3, frame: wp.mat33, sign: float):
    """j[r + q, i, w] += sign frame[q] . (velocity of the point pos per unit velocity of dof i) along the chain of
    dof k: a contact's normal and tangent Jacobian rows (cdof given at the tree's reference point ref)."""
    ...


@wp.func_native("""
const size_t s0 = a.strides[0], s1 = a.strides[1];
char* base = reinterpret_cast<char*>(a.data) + size_t(w) * a.strides[2];
for (int q = 0; q < 3; ++q)
    for (int p = 0; p < 3; ++p)
        *reinterpret_cast<float*>(base + size_t(r + q) * s0 + size_t(c + p) * s1) = blk.data[q][p];
for (int q = 0; q < 3; ++q)  // the mirror last, as before (on the diagonal block it overwrites the block)
    for (int p = 0; p < 3; ++p)
        *reinterpret_cast<float*>(base + size_t(c + p) * s0 + size_t(r + q) * s1) = blk.data[q][p];
""")
def store_block3(a: wp.array3d(dtype=float), w: int, r: int, c: int, blk: wp.mat33):
    """a[r + q, c + p, w] = a[c + p, r + q, w] = blk[q, p]: a 3 x 3 Delassus block and its mirror."""
    ...


@wp.func_native("""
if (k < 0) return acc;
const size_t sr = j.strides[0], si = j.strides[1];
const char* jb = reinterpret_cast<const char*>(j.data) + size_t(w) * j.strides[2] + size_t(r) * sr;
const char* qb = reinterpret_cast<const char*>(qvel.data) + size_t(w) * qvel.strides[0];
const int* ak = anc.data + madr.data[k];
const int nk = depth.data[k];
float v[3] = {acc[0], acc[1], acc[2]};
for (int p = 0; p <= nk; ++p) {
    const size_t i = size_t(ak[p]);
    const float q = *reinterpret_cast<const float*>(qb + i * qvel.strides[1]);
    for (int c = 0; c < nb; ++c)
        v[c] = wp::add(v[c], wp::mul(*reinterpret_cast<const float*>(jb + c * sr + i * si), q));
}
return wp::vec3(v[0], v[1], v[2]);
""")
def chain_jv(j: wp.array3d(dtype=float), qvel: wp.array2d(dtype=float), anc: wp.array(dtype=int),
             madr: wp.array(dtype=int), depth: wp.array(dtype=int), w: int, r: int, nb: int, k: int,
             acc: wp.vec3) -> wp.vec3:
    """acc + (j[r + q] . qvel[w]) for q < nb (components beyond nb: acc's) along the chain of dof k: the rows' free
    velocities J qdot."""
    ...


@wp.func_native("""
const char* cp = reinterpret_cast<const char*>(con_pair.data) + size_t(w) * con_pair.strides[0];
const char* pp = reinterpret_cast<const char*>(prev_pair.data) + size_t(w) * prev_pair.strides[0];
const char* px = reinterpret_cast<const char*>(prev_pos.data) + size_t(w) * prev_pos.strides[0];
const char* pl = reinterpret_cast<const char*>(prev_lambda.data) + size_t(w) * prev_lambda.strides[0];
int k = 0;  // contact c is the k-th of its pair
for (int i = 0; i < c; ++i)
    k += *reinterpret_cast<const int*>(cp + size_t(i) * con_pair.strides[1]) == pair;
const int nprev = *reinterpret_cast<const int*>(reinterpret_cast<const char*>(prev_n.data) + size_t(w) * prev_n.strides[0]);
const float dmax = 0.02;  // as Warp writes the constant
int seen = 0;
for (int j = 0; j < nprev; ++j) {
    if (*reinterpret_cast<const int*>(pp + size_t(j) * prev_pair.strides[1]) == pair) {
        if (seen == k) {
            const wp::vec3& x = *reinterpret_cast<const wp::vec3*>(px + size_t(j) * prev_pos.strides[1]);
            if (wp::length(wp::sub(x, pos)) < dmax)
                return *reinterpret_cast<const wp::vec3*>(pl + size_t(j) * prev_lambda.strides[1]);
            return wp::vec3(0.0f);
        }
        ++seen;
    }
}
return wp::vec3(0.0f);
""")
def previous_impulse(con_pair: wp.array2d(dtype=int), prev_n: wp.array(dtype=int), prev_pair: wp.array2d(dtype=int),
                     prev_pos: wp.array2d(dtype=wp.vec3), prev_lambda: wp.array2d(dtype=wp.vec3), w: int, c: int,
                     pair: int, pos: wp.vec3) -> wp.vec3:
    """`kernels.constraint.warm_start_impulse`'s search: the impulse of the previous step's contact that matches
    contact c (the k-th of its pair against the previous k-th, if it moved less than 2 cm), else zero."""
    ...


def _span3_chunks(size: int) -> str:
    """`add_rows3_span`'s strided loop over chunks of `size` rows (q, n, a0..a2, vb, sk, sv, d0..d2 in scope): the
    chunk's 4 * size loads, then its stores."""
    return f"""    for (; q + {size} <= n; q += {size}) {{
        float x0[{size}], x1[{size}], x2[{size}], vq[{size}];
#pragma unroll
        for (int j = 0; j < {size}; ++j) {{
            x0[j] = *reinterpret_cast<const float*>(a0 + (q + j) * sk);
            x1[j] = *reinterpret_cast<const float*>(a1 + (q + j) * sk);
            x2[j] = *reinterpret_cast<const float*>(a2 + (q + j) * sk);
            vq[j] = *reinterpret_cast<const float*>(vb + (q + j) * sv);
        }}
#pragma unroll
        for (int j = 0; j < {size}; ++j)
            if (x0[j] != 0.0f || x1[j] != 0.0f || x2[j] != 0.0f)
                *reinterpret_cast<float*>(vb + (q + j) * sv) = vq[j] + (x0[j] * d0 + x1[j] * d1 + x2[j] * d2);
    }}
"""


# ---- PGS: a row's impulse change applied to the velocities of the rows it couples to (efc_a: [row, row, world],
# efc_v: [row, world]) ----


# The projected step of a contact's three rows (normal, then the two friction rows), from its Delassus entries
# a00 a11 a22 a01 a02, row velocities v0 vr1 vr2, impulses l0 l1 l2, bias b0, friction mu1 and the sweep's change
# so far: new impulses n0 n1 n2, their changes d0 d1 d2 and the change ch (`pgs_contact_step`, and the sweeps of
# `kernels.pgs_shared`).
CONTACT_STEP = """// the normal row: a unilateral projection
const float eps = 1e-09;  // as Warp writes the constant
const float arr = wp::add(a00, eps);
const float n0 = wp::max(0.0f, wp::sub(l0, wp::div(wp::sub(v0, b0), arr)));
const float d0 = wp::sub(n0, l0);
// convergence is judged by the row velocity the change makes (A_rr |d|), so light and heavy bodies settle alike
float ch = wp::max(change, wp::mul(arr, wp::abs(d0)));
// the two friction rows, seeing the normal's change: an isotropic step, then projection onto the disk
const float aiso = wp::add(wp::max(a11, a22), eps);
const float v1 = wp::add(vr1, wp::mul(a01, d0));
const float v2 = wp::add(vr2, wp::mul(a02, d0));
float n1 = wp::sub(l1, wp::div(v1, aiso));
float n2 = wp::sub(l2, wp::div(v2, aiso));
const float lim = wp::mul(mu1, n0);
const float norm = wp::sqrt(wp::add(wp::mul(n1, n1), wp::mul(n2, n2)));
if (norm > lim) {
    const float tiny = 1e-12;
    const float sc = wp::div(lim, wp::max(norm, tiny));
    n1 = wp::mul(n1, sc);
    n2 = wp::mul(n2, sc);
}
const float d1 = wp::sub(n1, l1), d2 = wp::sub(n2, l2);
ch = wp::max(ch, wp::mul(aiso, wp::max(wp::abs(d1), wp::abs(d2))));
"""


@wp.func_native("""
const size_t s0 = a.strides[0], s1 = a.strides[1];
const char* ab = reinterpret_cast<const char*>(a.data) + size_t(w) * a.strides[2];
#define A_(i, k) (*reinterpret_cast<const float*>(ab + size_t(i) * s0 + size_t(k) * s1))
#define ROW_(x, i) (*reinterpret_cast<float*>(reinterpret_cast<char*>(x.data) + size_t(i) * x.strides[0] + size_t(w) * x.strides[1]))
const int r1 = r + 1, r2 = r + 2;
// every input first: a load after the store to lam could alias it for the compiler, so it would wait for the
// previous one (on a GPU with a few warps per scheduler, one memory latency per load instead of one in all)
const float a00 = A_(r, r), a11 = A_(r1, r1), a22 = A_(r2, r2), a01 = A_(r, r1), a02 = A_(r, r2);
const float v0 = ROW_(v, r), vr1 = ROW_(v, r1), vr2 = ROW_(v, r2), b0 = ROW_(bias, r), mu1 = ROW_(mu, r1);
const float l0 = ROW_(lam, r), l1 = ROW_(lam, r1), l2 = ROW_(lam, r2);
""" + CONTACT_STEP + """ROW_(lam, r) = n0;
ROW_(lam, r1) = n1;
ROW_(lam, r2) = n2;
#undef A_
#undef ROW_
return wp::vec4(ch, d0, d1, d2);
""")
def pgs_contact_step(a: wp.array3d(dtype=float), v: wp.array2d(dtype=float), lam: wp.array2d(dtype=float),
                     bias: wp.array2d(dtype=float), mu: wp.array2d(dtype=float), w: int, r: int,
                     change: float) -> wp.vec4:
    """One PGS step of the contact at rows r (normal), r + 1, r + 2 (friction): new impulses into lam; returns
    (the largest row-velocity change so far, A_rr |d| over the rows, including `change`; the three impulse
    changes). The row velocities are left to `add_rows3_span`."""
    ...


@wp.func_native("""
const size_t sk = a.strides[1];
const char* base = reinterpret_cast<const char*>(a.data) + size_t(w) * a.strides[2] + size_t(lo) * sk;
const char* a0 = base + size_t(r) * a.strides[0];
const char* a1 = a0 + a.strides[0];
const char* a2 = a1 + a.strides[0];
char* vb = reinterpret_cast<char*>(v.data) + size_t(w) * v.strides[1] + size_t(lo) * v.strides[0];
const int n = hi - lo + 1;
if (sk == sizeof(float) && v.strides[0] == sizeof(float)) {
    const float* f0 = reinterpret_cast<const float*>(a0);
    const float* f1 = reinterpret_cast<const float*>(a1);
    const float* f2 = reinterpret_cast<const float*>(a2);
    float* vf = reinterpret_cast<float*>(vb);
    for (int q = 0; q < n; ++q) {
        const float x0 = f0[q], x1 = f1[q], x2 = f2[q];
        if (x0 != 0.0f || x1 != 0.0f || x2 != 0.0f)
            vf[q] = vf[q] + (x0 * d0 + x1 * d1 + x2 * d2);
    }
} else {
    // world-last strides (a GPU's): chunks whose loads all come before their stores, so that they are in flight
    // together; one at a time, each load waits behind the previous store to v (possibly the same memory to the
    // compiler). Chunks of 8 first (32 loads in flight: a humanoid contact's 24-row span in three round trips
    // instead of six), then of 4. The same operations per element as the loop below.
    const size_t sv = v.strides[0];
    int q = 0;
""" + _span3_chunks(8) + _span3_chunks(4) + _SIMPLE_LOOP + """
    for (; q < n; ++q) {
        const float x0 = *reinterpret_cast<const float*>(a0 + q * sk);
        const float x1 = *reinterpret_cast<const float*>(a1 + q * sk);
        const float x2 = *reinterpret_cast<const float*>(a2 + q * sk);
        float* vq = reinterpret_cast<float*>(vb + q * v.strides[0]);
        if (x0 != 0.0f || x1 != 0.0f || x2 != 0.0f)
            *vq = *vq + (x0 * d0 + x1 * d1 + x2 * d2);
    }
}
""")
def add_rows3_span(a: wp.array3d(dtype=float), v: wp.array2d(dtype=float), w: int, r: int, lo: int, hi: int, d0: float,
                   d1: float, d2: float):
    """v[k, w] += a[r, k, w] d0 + a[r + 1, k, w] d1 + a[r + 2, k, w] d2 for lo <= k <= hi, skipping the k where all
    three entries are zero (PGS: a contact's three impulse changes applied to the row velocities of its span)."""
    ...


@wp.func_native("""
const size_t sk = a.strides[1];
const char* ar = reinterpret_cast<const char*>(a.data) + size_t(w) * a.strides[2] + size_t(r) * a.strides[0]
                 + size_t(lo) * sk;
char* vb = reinterpret_cast<char*>(v.data) + size_t(w) * v.strides[1] + size_t(lo) * v.strides[0];
const int n = hi - lo + 1;
for (int q = 0; q < n; ++q) {
    const float x = *reinterpret_cast<const float*>(ar + q * sk);
    float* vq = reinterpret_cast<float*>(vb + q * v.strides[0]);
    if (x != 0.0f)
        *vq = *vq + x * d;
}
""")
def add_row_span(a: wp.array3d(dtype=float), v: wp.array2d(dtype=float), w: int, r: int, lo: int, hi: int, d: float):
    """v[k, w] += a[r, k, w] d for lo <= k <= hi where the entry is non-zero (PGS: a limit row's change)."""
    ...
