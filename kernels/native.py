"""Native C++ bodies for the innermost loops of the serial stages, written once for any memory order.

Warp's generated code for `a[i, w]` wraps a negative index and multiplies it by the runtime stride on every
access, which is most of the cost of the short contiguous loops of the LTDL factor and the PGS sweep on the
CPU (one thread per world walks its own rows there). These loops compute the two end pointers once and step
by the array's stride; where the stride is one element (the CPU's world-major scratch, `builder.make_state`)
the compiler vectorises them. On a GPU the same code runs with the world-last strides. Each element sees the
same float operations in the same order as the Warp loop it replaces (no fused multiply-adds either: the CPU
build does not contract), so results are bit-identical.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.func_native("""
const size_t st = ld.strides[0];
char* base = reinterpret_cast<char*>(ld.data) + size_t(w) * ld.strides[1];
const bool unit = st == sizeof(float);
const size_t e = st / sizeof(float);
const int* par = parent.data;
const size_t sp = parent.strides[0] / sizeof(int);
const int* adr = madr.data;
const size_t sa = madr.strides[0] / sizeof(int);
const int* dep = depth.data;
const size_t sd = depth.strides[0] / sizeof(int);
float* rk = reinterpret_cast<float*>(base + size_t(adr[size_t(k) * sa]) * st);
const float dk = rk[0];
int i = par[size_t(k) * sp];
size_t pk = 1;
while (i >= 0) {
    const float a = rk[pk * e] / dk;
    if (i >= lo) {
        float* d = reinterpret_cast<float*>(base + size_t(adr[size_t(i) * sa]) * st);
        const float* s = rk + pk * e;
        const int n = dep[size_t(i) * sd] + 1;
        if (unit) {
            for (int q = 0; q < n; ++q)
                d[q] = d[q] - s[q] * a;
        } else {
#if defined(__clang__) && !defined(__CUDA_ARCH__)
            // one simple loop for the strided case: unrolled, its pointers spilled and stepped on every pair even
            // where the contiguous loop ran (the whole factor 1.5x slower)
            #pragma clang loop unroll(disable) vectorize(disable)
#endif
            for (int q = 0; q < n; ++q)
                d[q * e] = d[q * e] - s[q * e] * a;
        }
    }
    rk[pk * e] = a;
    i = par[size_t(i) * sp];
    ++pk;
}
""")
def factor_dof_rows(ld: wp.array2d(dtype=float), parent: wp.array(dtype=int), madr: wp.array(dtype=int),
                    depth: wp.array(dtype=int), w: int, k: int, lo: int):
    """LTDL step of dof k on the tree-sparse ld (row i at madr[i]: i and its depth[i] ancestors): row k's entries
    become L_ki = H_ki / D_k and each ancestor row i >= lo loses L_ki times the tail of row k (i's own ancestors,
    contiguous: no fill-in)."""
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
    for (int q = 0; q < n; ++q) {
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


@wp.func_native("""
const size_t sr = y.strides[0];
const size_t si = y.strides[1];
char* yb = reinterpret_cast<char*>(y.data) + size_t(w) * y.strides[2] + size_t(r) * sr;
const char* lb = reinterpret_cast<const char*>(ld.data) + size_t(w) * ld.strides[1];
const size_t sl = ld.strides[0];
const int* par = parent.data;
const size_t sp = parent.strides[0] / sizeof(int);
const int* adr = madr.data;
const size_t sa = madr.strides[0] / sizeof(int);
while (k >= 0) {
    const size_t ok = size_t(k) * si;
    const float x0 = *reinterpret_cast<const float*>(yb + ok);
    float x1 = 0.0f, x2 = 0.0f;
    if (nb == 3) {
        x1 = *reinterpret_cast<const float*>(yb + sr + ok);
        x2 = *reinterpret_cast<const float*>(yb + 2 * sr + ok);
    }
    const char* lk = lb + size_t(adr[size_t(k) * sa]) * sl;
    int i = par[size_t(k) * sp];
    size_t p = 1;
    while (i >= 0) {
        const float lki = *reinterpret_cast<const float*>(lk + p * sl);
        const size_t oi = size_t(i) * si;
        float* y0 = reinterpret_cast<float*>(yb + oi);
        *y0 = *y0 - lki * x0;
        if (nb == 3) {
            float* y1 = reinterpret_cast<float*>(yb + sr + oi);
            float* y2 = reinterpret_cast<float*>(yb + 2 * sr + oi);
            *y1 = *y1 - lki * x1;
            *y2 = *y2 - lki * x2;
        }
        i = par[size_t(i) * sp];
        ++p;
    }
    k = par[size_t(k) * sp];
}
""")
def chain_eliminate(y: wp.array3d(dtype=float), ld: wp.array2d(dtype=float), parent: wp.array(dtype=int),
                    madr: wp.array(dtype=int), w: int, r: int, nb: int, k: int):
    """L^T x = j on rows r .. r + nb - 1 (nb: 1 or 3) of y, in place, for dof k and each of its ancestors in turn
    (leaves up): y[r + q, i] -= L_ki y[r + q, k] for every ancestor i of k, L_ki = ld[madr[k] + p] for the p-th."""
    ...


@wp.func_native("""
const char* lb = reinterpret_cast<const char*>(ld.data) + size_t(w) * ld.strides[1];
const size_t sl = ld.strides[0];
char* xb = reinterpret_cast<char*>(x.data) + size_t(col) * x.strides[1];
const size_t sx = x.strides[0];
const int* par = parent.data;
const size_t sp = parent.strides[0] / sizeof(int);
const float xk = *reinterpret_cast<const float*>(xb + size_t(k) * sx);
const char* lk = lb + size_t(adr) * sl;
int i = par[size_t(k) * sp];
size_t p = 1;
while (i >= lo) {
    float* xi = reinterpret_cast<float*>(xb + size_t(i) * sx);
    *xi = *xi - *reinterpret_cast<const float*>(lk + p * sl) * xk;
    i = par[size_t(i) * sp];
    ++p;
}
""")
def ancestors_sub(ld: wp.array2d(dtype=float), parent: wp.array(dtype=int), w: int, x: wp.array2d(dtype=float),
                  col: int, k: int, adr: int, lo: int):
    """x[i, col] -= L_ki x[k, col] for dof k's ancestors i >= lo (L_ki = ld[adr + p, w] for the p-th ancestor)."""
    ...


@wp.func_native("""
const char* lb = reinterpret_cast<const char*>(ld.data) + size_t(w) * ld.strides[1];
const size_t sl = ld.strides[0];
const char* xb = reinterpret_cast<const char*>(x.data) + size_t(col) * x.strides[1];
const size_t sx = x.strides[0];
const int* par = parent.data;
const size_t sp = parent.strides[0] / sizeof(int);
const char* lk = lb + size_t(adr) * sl;
float acc = *reinterpret_cast<const float*>(xb + size_t(k) * sx);
int i = par[size_t(k) * sp];
size_t p = 1;
while (i >= 0) {
    acc = acc - *reinterpret_cast<const float*>(lk + p * sl) * *reinterpret_cast<const float*>(xb + size_t(i) * sx);
    i = par[size_t(i) * sp];
    ++p;
}
return acc;
""")
def ancestors_dot(ld: wp.array2d(dtype=float), parent: wp.array(dtype=int), w: int, x: wp.array2d(dtype=float),
                  col: int, k: int, adr: int) -> float:
    """x[k, col] - sum over dof k's ancestors i of L_ki x[i, col] (L_ki = ld[adr + p, w] for the p-th ancestor)."""
    ...


# ---- walks along one dof chain (dof k, then its ancestors to the root) over rows of a row-block array
# (efc_j, efc_y: [row, dof, world]); `parent` is dof_parentid ----


@wp.func_native("""
const size_t sr = dst.strides[0], si = dst.strides[1];
const size_t tr = src.strides[0], ti = src.strides[1];
char* db = reinterpret_cast<char*>(dst.data) + size_t(w) * dst.strides[2] + size_t(r) * sr;
const char* sb = reinterpret_cast<const char*>(src.data) + size_t(w) * src.strides[2] + size_t(r) * tr;
const int* par = parent.data;
const size_t sp = parent.strides[0] / sizeof(int);
while (k >= 0) {
    for (int q = 0; q < nb; ++q)
        *reinterpret_cast<float*>(db + q * sr + size_t(k) * si) = *reinterpret_cast<const float*>(sb + q * tr + size_t(k) * ti);
    k = par[size_t(k) * sp];
}
""")
def chain_copy(dst: wp.array3d(dtype=float), src: wp.array3d(dtype=float), parent: wp.array(dtype=int), w: int,
               r: int, nb: int, k: int):
    """dst[r + q, i, w] = src[r + q, i, w] for q < nb along the chain of dof k."""
    ...


@wp.func_native("""
const size_t sr = y.strides[0], si = y.strides[1];
char* yb = reinterpret_cast<char*>(y.data) + size_t(w) * y.strides[2] + size_t(r) * sr;
const char* lb = reinterpret_cast<const char*>(ld.data) + size_t(w) * ld.strides[1];
const int* par = parent.data;
const size_t sp = parent.strides[0] / sizeof(int);
const int* adr = madr.data;
const size_t sa = madr.strides[0] / sizeof(int);
while (k >= 0) {
    const float sc = 1.0f / wp::sqrt(*reinterpret_cast<const float*>(lb + size_t(adr[size_t(k) * sa]) * ld.strides[0]));
    for (int q = 0; q < nb; ++q) {
        float* e = reinterpret_cast<float*>(yb + q * sr + size_t(k) * si);
        *e = *e * sc;
    }
    k = par[size_t(k) * sp];
}
""")
def chain_scale(y: wp.array3d(dtype=float), ld: wp.array2d(dtype=float), parent: wp.array(dtype=int),
                madr: wp.array(dtype=int), w: int, r: int, nb: int, k: int):
    """y[r + q, i, w] *= D_i^-1/2 (D_i = ld[madr[i], w]) for q < nb along the chain of dof k."""
    ...


@wp.func_native("""
const size_t si = y.strides[1];
const char* yb = reinterpret_cast<const char*>(y.data) + size_t(w) * y.strides[2] + size_t(r) * y.strides[0];
char* tb = reinterpret_cast<char*>(t.data) + size_t(w) * t.strides[1];
const size_t st = t.strides[0];
const int* par = parent.data;
const size_t sp = parent.strides[0] / sizeof(int);
while (k >= 0) {
    float* e = reinterpret_cast<float*>(tb + size_t(k) * st);
    *e = *e + lam * *reinterpret_cast<const float*>(yb + size_t(k) * si);
    k = par[size_t(k) * sp];
}
""")
def chain_add_row(t: wp.array2d(dtype=float), y: wp.array3d(dtype=float), parent: wp.array(dtype=int), w: int,
                  r: int, k: int, lam: float):
    """t[i, w] += lam y[r, i, w] along the chain of dof k (Y^T lambda, row by row)."""
    ...


@wp.func_native("""
const size_t si = y.strides[1];
const char* yb = reinterpret_cast<const char*>(y.data) + size_t(w) * y.strides[2] + size_t(r) * y.strides[0];
const char* tb = reinterpret_cast<const char*>(t.data) + size_t(w) * t.strides[1];
const size_t st = t.strides[0];
const int* par = parent.data;
const size_t sp = parent.strides[0] / sizeof(int);
float a = acc;
while (k >= 0) {
    a = a + *reinterpret_cast<const float*>(yb + size_t(k) * si) * *reinterpret_cast<const float*>(tb + size_t(k) * st);
    k = par[size_t(k) * sp];
}
return a;
""")
def chain_dot_row(y: wp.array3d(dtype=float), t: wp.array2d(dtype=float), parent: wp.array(dtype=int), w: int,
                  r: int, k: int, acc: float) -> float:
    """acc + sum of y[r, i, w] t[i, w] along the chain of dof k."""
    ...
