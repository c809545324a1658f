/* Small dense linear algebra for the quad-fmu native FMUs; see linalg.h. */
#include "linalg.h"

#include <float.h>
#include <math.h>
#include <string.h>

#define N2MAX (2 * QF_NMAX)
#define SIGN_MAX_ITER 100
#define SCHUR_MAX_ITER 60

int qf_lu(int n, double *a, int *piv)
{
    int info = 0;
    for (int k = 0; k < n; ++k) {
        int p = k;
        double best = fabs(a[k * n + k]);
        for (int i = k + 1; i < n; ++i) {
            double v = fabs(a[i * n + k]);
            if (v > best) { best = v; p = i; }
        }
        piv[k] = p;
        if (p != k) {
            for (int j = 0; j < n; ++j) {
                double t = a[k * n + j]; a[k * n + j] = a[p * n + j]; a[p * n + j] = t;
            }
        }
        double pivot = a[k * n + k];
        if (pivot == 0.0) {
            if (info == 0) info = k + 1;
            continue;
        }
        for (int i = k + 1; i < n; ++i) {
            double l = a[i * n + k] / pivot;
            a[i * n + k] = l;
            if (l != 0.0)
                for (int j = k + 1; j < n; ++j) a[i * n + j] -= l * a[k * n + j];
        }
    }
    return info;
}

void qf_lu_solve(int n, const double *lu, const int *piv, double *b)
{
    for (int k = 0; k < n; ++k) {
        if (piv[k] != k) { double t = b[k]; b[k] = b[piv[k]]; b[piv[k]] = t; }
    }
    for (int i = 1; i < n; ++i) {
        double s = b[i];
        for (int j = 0; j < i; ++j) s -= lu[i * n + j] * b[j];
        b[i] = s;
    }
    for (int i = n - 1; i >= 0; --i) {
        double s = b[i];
        for (int j = i + 1; j < n; ++j) s -= lu[i * n + j] * b[j];
        b[i] = s / lu[i * n + i];
    }
}

double qf_norm1(int n, const double *a)
{
    double best = 0.0;
    for (int j = 0; j < n; ++j) {
        double s = 0.0;
        for (int i = 0; i < n; ++i) s += fabs(a[i * n + j]);
        if (s > best || s != s) best = s;
    }
    return best;
}

/* inv = a^-1 from the LU factors: the solves of qf_lu_solve for all columns of I at
 * once, row by row (the same operations in the same order for every entry, so the
 * same result as n calls of qf_lu_solve; the rows vectorize). */
static void inverse_from_lu(int n, const double *lu, const int *piv, double *inv)
{
    for (int i = 0; i < n * n; ++i) inv[i] = 0.0;
    for (int i = 0; i < n; ++i) inv[i * n + i] = 1.0;
    for (int k = 0; k < n; ++k)
        if (piv[k] != k)
            for (int j = 0; j < n; ++j) {
                double t = inv[k * n + j];
                inv[k * n + j] = inv[piv[k] * n + j];
                inv[piv[k] * n + j] = t;
            }
    for (int i = 1; i < n; ++i)
        for (int l = 0; l < i; ++l) {
            double f = lu[i * n + l];
            for (int j = 0; j < n; ++j) inv[i * n + j] -= f * inv[l * n + j];
        }
    for (int i = n - 1; i >= 0; --i) {
        for (int l = i + 1; l < n; ++l) {
            double f = lu[i * n + l];
            for (int j = 0; j < n; ++j) inv[i * n + j] -= f * inv[l * n + j];
        }
        double d = lu[i * n + i];
        for (int j = 0; j < n; ++j) inv[i * n + j] /= d;
    }
}

/* x <- (L U)^-1 x (trans 0) or (L U)^-T x (trans 1), the row swaps left out: what
 * dgecon applies to the estimator's vectors (the swaps permute the columns of F^-1,
 * which leaves its 1-norm as it is). */
static void lu_apply_inverse(int n, const double *lu, int trans, double *x)
{
    if (!trans) {
        for (int i = 1; i < n; ++i) {                    /* L unit lower */
            double s = x[i];
            for (int j = 0; j < i; ++j) s -= lu[i * n + j] * x[j];
            x[i] = s;
        }
        for (int i = n - 1; i >= 0; --i) {               /* U */
            double s = x[i];
            for (int j = i + 1; j < n; ++j) s -= lu[i * n + j] * x[j];
            x[i] = s / lu[i * n + i];
        }
    } else {
        for (int i = 0; i < n; ++i) {                    /* U' lower */
            double s = x[i];
            for (int j = 0; j < i; ++j) s -= lu[j * n + i] * x[j];
            x[i] = s / lu[i * n + i];
        }
        for (int i = n - 2; i >= 0; --i) {               /* L' unit upper */
            double s = x[i];
            for (int j = i + 1; j < n; ++j) s -= lu[j * n + i] * x[j];
            x[i] = s;
        }
    }
}

static double sum_abs(int n, const double *x)
{
    double s = 0.0;
    for (int i = 0; i < n; ++i) s += fabs(x[i]);
    return s;
}

static int index_abs_max(int n, const double *x)        /* the first, as idamax */
{
    int best = 0;
    for (int i = 1; i < n; ++i)
        if (fabs(x[i]) > fabs(x[best])) best = i;
    return best;
}

/* LAPACK dlacn2's estimate of ||(L U)^-1||_1 (Higham's algorithm: at most five
 * gradient steps over the vertices of the unit ball, then the alternating-sign test
 * vector), with the same steps and tests. */
static double inverse_norm1_estimate(int n, const double *lu)
{
    enum { ITMAX = 5 };
    double x[N2MAX];
    int sgn[N2MAX];
    for (int i = 0; i < n; ++i) x[i] = 1.0 / n;
    lu_apply_inverse(n, lu, 0, x);
    if (n == 1) return fabs(x[0]);
    double est = sum_abs(n, x);
    for (int i = 0; i < n; ++i) {
        x[i] = x[i] >= 0.0 ? 1.0 : -1.0;
        sgn[i] = (int)x[i];
    }
    lu_apply_inverse(n, lu, 1, x);
    int j = index_abs_max(n, x), iter = 2;
    for (;;) {
        for (int i = 0; i < n; ++i) x[i] = 0.0;
        x[j] = 1.0;
        lu_apply_inverse(n, lu, 0, x);
        double old = est;
        est = sum_abs(n, x);
        int repeated = 1;
        for (int i = 0; i < n && repeated; ++i)
            repeated = (x[i] >= 0.0 ? 1 : -1) == sgn[i];
        if (repeated || est <= old) break;     /* converged, or cycling */
        for (int i = 0; i < n; ++i) {
            x[i] = x[i] >= 0.0 ? 1.0 : -1.0;
            sgn[i] = (int)x[i];
        }
        lu_apply_inverse(n, lu, 1, x);
        int last = j;
        j = index_abs_max(n, x);
        if (!(x[last] != fabs(x[j]) && iter < ITMAX)) break;
        ++iter;
    }
    double alt = 1.0;
    for (int i = 0; i < n; ++i) {
        x[i] = alt * (1.0 + (double)i / (double)(n - 1));
        alt = -alt;
    }
    lu_apply_inverse(n, lu, 0, x);
    double tail = 2.0 * (sum_abs(n, x) / (double)(3 * n));
    return tail > est ? tail : est;
}

double qf_cond1(int n, const double *a, const double *lu, const int *piv)
{
    (void)piv;
    for (int k = 0; k < n; ++k)
        if (lu[k * n + k] == 0.0) return INFINITY;
    double anorm = qf_norm1(n, a);
    double ainvnm = inverse_norm1_estimate(n, lu);
    /* dgecon: rcond = (1 / ainvnm) / anorm, 0 if either norm is 0; the caller's cond
     * is 1 / rcond */
    double rcond = anorm != 0.0 && ainvnm != 0.0 ? (1.0 / ainvnm) / anorm : 0.0;
    return rcond > 0.0 ? 1.0 / rcond : INFINITY;
}

int qf_inverse(int n, const double *a, double *inv)
{
    double lu[N2MAX * N2MAX];
    int piv[N2MAX];
    memcpy(lu, a, sizeof(double) * (size_t)(n * n));
    int info = qf_lu(n, lu, piv);
    if (info == 0) inverse_from_lu(n, lu, piv, inv);
    return info;
}

int qf_cholesky_ok(int n, const double *a)
{
    double c[QF_NMAX * QF_NMAX];
    for (int j = 0; j < n; ++j) {
        double s = a[j * n + j];
        for (int k = 0; k < j; ++k) s -= c[j * n + k] * c[j * n + k];
        if (!(s > 0.0)) return -1;          /* also nan */
        double d = sqrt(s);
        c[j * n + j] = d;
        for (int i = j + 1; i < n; ++i) {
            double t = a[i * n + j];
            for (int k = 0; k < j; ++k) t -= c[i * n + k] * c[j * n + k];
            c[i * n + j] = t / d;
        }
    }
    return 0;
}

/* The products below accumulate each entry over l in ascending order from +0.0, a row
 * of c at a time in a local accumulator (acc[:] += op(a)[i][l] b[l][:]), so that the
 * inner loops run over contiguous rows. Rows of QF_NX_ROW entries (the quadrotor's 12
 * states, the length of nearly every row here) get the loop at that constant length,
 * which the compiler unrolls into registers; the sums are the same at any length.
 * The _sparse variants skip the terms whose a[i][l] is exactly zero: for a model
 * matrix (A, B, R: mostly structural zeros) times a finite b, a skipped term would
 * add +-0.0 to a sum that starts at +0.0, so every entry is the same bit for bit. */
#define QF_NX_ROW 12

/* acc (s) = sum_l a_l b[l][:], a_l = a[l * stride], l = 0 .. k-1 */
static inline void row_product(int s, int k, const double *a, int stride, const double *b,
                               double *acc, int skip_zeros)
{
    for (int j = 0; j < s; ++j) acc[j] = 0.0;
    for (int l = 0; l < k; ++l) {
        double f = a[l * stride];
        if (skip_zeros && f == 0.0) continue;
        const double *bl = b + l * s;
        for (int j = 0; j < s; ++j) acc[j] += f * bl[j];
    }
}

/* c = op(a) b, op(a)[i][l] = a[i * k + l] (trans 0) or a[l * r + i] (trans 1) */
static void product(int r, int k, int s, const double *a, const double *b, double *c,
                    int trans, int skip_zeros)
{
    int stride_i = trans ? 1 : k, stride_l = trans ? r : 1;
    for (int i = 0; i < r; ++i) {
        double acc[N2MAX];
        if (s == QF_NX_ROW)
            row_product(QF_NX_ROW, k, a + i * stride_i, stride_l, b, acc, skip_zeros);
        else
            row_product(s, k, a + i * stride_i, stride_l, b, acc, skip_zeros);
        memcpy(c + i * s, acc, sizeof(double) * (size_t)s);
    }
}

/* c = a b with a (r x k), b (k x s) */
static void matmul(int r, int k, int s, const double *a, const double *b, double *c)
{
    product(r, k, s, a, b, c, 0, 0);
}

static void matmul_sparse(int r, int k, int s, const double *a, const double *b, double *c)
{
    product(r, k, s, a, b, c, 0, 1);
}

/* c = a' b with a (k x r), b (k x s) */
static void matmul_tn(int r, int k, int s, const double *a, const double *b, double *c)
{
    product(r, k, s, a, b, c, 1, 0);
}

static void matmul_tn_sparse(int r, int k, int s, const double *a, const double *b, double *c)
{
    product(r, k, s, a, b, c, 1, 1);
}

/* c = a b' with a (r x k), b (s x k) */
static void matmul_nt(int r, int k, int s, const double *a, const double *b, double *c)
{
    double bt[N2MAX * N2MAX];
    for (int j = 0; j < s; ++j)
        for (int l = 0; l < k; ++l) bt[l * s + j] = b[j * k + l];
    matmul(r, k, s, a, bt, c);
}

static void symmetrize(int n, double *x)
{
    for (int i = 0; i < n; ++i)
        for (int j = i + 1; j < n; ++j) {
            double v = 0.5 * (x[i * n + j] + x[j * n + i]);
            x[i * n + j] = v; x[j * n + i] = v;
        }
}

static int all_finite(int count, const double *x)
{
    for (int i = 0; i < count; ++i)
        if (!isfinite(x[i])) return 0;
    return 1;
}

static double fro(int count, const double *x)
{
    double s = 0.0;
    for (int i = 0; i < count; ++i) s += x[i] * x[i];
    return sqrt(s);
}

/* One scaled Newton step of the sign iteration on Z (order n) in place; inv, lu
 * scratch. Returns the 1-norm of the change of Z, or -1 if Z is singular. */
static double sign_step(int n, double *z, int scale, double *inv, double *lu)
{
    int piv[N2MAX];
    memcpy(lu, z, sizeof(double) * (size_t)(n * n));
    if (qf_lu(n, lu, piv) != 0) return -1.0;
    inverse_from_lu(n, lu, piv, inv);
    double c = 1.0;
    if (scale) {
        double logdet = 0.0;
        for (int k = 0; k < n; ++k) logdet += log(fabs(lu[k * n + k]));
        c = exp(-logdet / n);
        if (!isfinite(c) || c <= 0.0) c = 1.0;
    }
    double delta = 0.0;
    for (int j = 0; j < n; ++j) {
        double s = 0.0;
        for (int i = 0; i < n; ++i) {
            double nz = 0.5 * (c * z[i * n + j] + inv[i * n + j] / c);
            s += fabs(nz - z[i * n + j]);
            z[i * n + j] = nz;
        }
        if (s > delta || s != s) delta = s;
    }
    return delta;
}

/* Iterate Z to sign(Z). Returns 0 once converged, -1 otherwise. */
static int sign_iterate(int n, double *z)
{
    double inv[N2MAX * N2MAX], lu[N2MAX * N2MAX];
    int scale = 1, extra = -1;
    for (int it = 0; it < SIGN_MAX_ITER; ++it) {
        double delta = sign_step(n, z, scale, inv, lu);
        if (!(delta >= 0.0) || !all_finite(n * n, z)) return -1;
        if (extra >= 0) {
            if (--extra < 0) return 0;
            continue;
        }
        double nrm = qf_norm1(n, z);
        if (delta <= 1e-2 * nrm) scale = 0;  /* near convergence scaling only hurts */
        if (delta <= 1e-10 * nrm) extra = 1; /* quadratic: two more steps reach rounding */
    }
    return -1;
}

/* Real Schur form by Householder reduction to Hessenberg form and the Francis
 * double-shift QR iteration (Golub and Van Loan, algorithms 7.4.2 and 7.5.2):
 * a (n x n) is overwritten by T = U' a U, upper quasi-triangular (1 x 1 blocks and
 * 2 x 2 blocks, the latter not standardized), and u receives U. Returns 0, or -1
 * if a block needs more than SCHUR_MAX_ITER sweeps. One function on purpose: the
 * reduction, the deflation tests and the double-shift sweep share the working arrays
 * and indices of the textbook algorithms, and written as they are there it can be
 * read against them line by line; split, every part would take most of them as
 * arguments. */
#define A_(i, j) a[(i) * n + (j)]
/* U is accumulated transposed (ut = U'), so that applying a reflector to its columns
 * is a row update, which vectorizes; every entry gets the same operations, in the
 * same order, as in the column form. */
int qf_real_schur(int n, double *a, double *u)
{
    double ut[QF_NMAX * QF_NMAX];
    for (int i = 0; i < n * n; ++i) ut[i] = 0.0;
    for (int i = 0; i < n; ++i) ut[i * n + i] = 1.0;
    for (int k = 0; k + 2 < n; ++k) {
        int len = n - k - 1;
        double v[QF_NMAX], norm = 0.0;
        for (int i = 0; i < len; ++i) { v[i] = A_(k + 1 + i, k); norm += v[i] * v[i]; }
        norm = sqrt(norm);
        if (norm == 0.0) continue;
        double alpha = v[0] > 0.0 ? -norm : norm;
        v[0] -= alpha;
        double vv = 0.0;
        for (int i = 0; i < len; ++i) vv += v[i] * v[i];
        double beta = 2.0 / vv;
        double sj[QF_NMAX];                        /* P a, rows k+1 .. n-1: */
        for (int j = k; j < n; ++j) sj[j] = 0.0;   /* s_j = beta sum_i v_i a_(k+1+i, j) */
        for (int i = 0; i < len; ++i) {
            const double *ai = a + (k + 1 + i) * n;
            for (int j = k; j < n; ++j) sj[j] += v[i] * ai[j];
        }
        for (int j = k; j < n; ++j) sj[j] *= beta;
        for (int i = 0; i < len; ++i) {
            double *ai = a + (k + 1 + i) * n;
            for (int j = k; j < n; ++j) ai[j] -= sj[j] * v[i];
        }
        for (int r = 0; r < n; ++r) {              /* a P, columns k+1 .. n-1 */
            double s = 0.0;
            for (int i = 0; i < len; ++i) s += A_(r, k + 1 + i) * v[i];
            s *= beta;
            for (int i = 0; i < len; ++i) A_(r, k + 1 + i) -= s * v[i];
        }
        double tr[QF_NMAX];                        /* u P: rows k+1 .. n-1 of ut */
        for (int r = 0; r < n; ++r) tr[r] = 0.0;
        for (int i = 0; i < len; ++i) {
            const double *ui = ut + (k + 1 + i) * n;
            for (int r = 0; r < n; ++r) tr[r] += ui[r] * v[i];
        }
        for (int r = 0; r < n; ++r) tr[r] *= beta;
        for (int i = 0; i < len; ++i) {
            double *ui = ut + (k + 1 + i) * n;
            for (int r = 0; r < n; ++r) ui[r] -= tr[r] * v[i];
        }
        A_(k + 1, k) = alpha;
        for (int i = 1; i < len; ++i) A_(k + 1 + i, k) = 0.0;
    }

    double scale = qf_norm1(n, a);
    int hi = n - 1, iter = 0;
    while (hi >= 1) {
        int l = hi;                                /* the active block is l .. hi */
        while (l > 0) {
            double s = fabs(A_(l - 1, l - 1)) + fabs(A_(l, l));
            if (s == 0.0) s = scale;
            if (fabs(A_(l, l - 1)) <= DBL_EPSILON * s) { A_(l, l - 1) = 0.0; break; }
            --l;
        }
        if (l >= hi - 1) { hi = l - 1; iter = 0; continue; }   /* a 1 x 1 or 2 x 2 block */
        if (++iter > SCHUR_MAX_ITER) return -1;
        double sum, prod;                          /* of the two shifts */
        if (iter % 10 == 0) {
            /* Exceptional shifts: a complex pair at distance about e from A(hi, hi),
             * where the eigenvalues of the unconverged block are. (A pair around 0
             * instead would not move a cluster of eigenvalues away from 0, such as a
             * near-defective pair at -1, which the standard shifts converge to only
             * linearly.) */
            double e = fabs(A_(hi, hi - 1)) + fabs(A_(hi - 1, hi - 2));
            double h = A_(hi, hi) + 0.75 * e;
            sum = 2.0 * h;
            prod = h * h + 0.4375 * e * e;
        } else {
            sum = A_(hi - 1, hi - 1) + A_(hi, hi);
            prod = A_(hi - 1, hi - 1) * A_(hi, hi) - A_(hi - 1, hi) * A_(hi, hi - 1);
        }
        /* first column of (H - s1 I)(H - s2 I) */
        double x = A_(l, l) * A_(l, l) + A_(l, l + 1) * A_(l + 1, l) - sum * A_(l, l) + prod;
        double y = A_(l + 1, l) * (A_(l, l) + A_(l + 1, l + 1) - sum);
        double z = A_(l + 1, l) * A_(l + 2, l + 1);
        for (int k = l; k < hi; ++k) {
            int len = (k + 2 <= hi) ? 3 : 2;       /* the last reflector is 2 x 2 */
            double v[3] = {x, y, len == 3 ? z : 0.0};
            double norm = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
            if (norm != 0.0) {
                double alpha = v[0] > 0.0 ? -norm : norm;
                v[0] -= alpha;
                double beta = 2.0 / (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
                int first = k > l ? k - 1 : l, last = k + 3 < hi ? k + 3 : hi;
                double v0 = v[0], v1 = v[1], v2 = v[2];
                if (len == 3) {
                    double *restrict a0 = a + k * n, *restrict a1 = a0 + n,
                           *restrict a2 = a1 + n;
                    for (int j = first; j < n; ++j) {  /* from the left, rows k .. k+2 */
                        double s = beta * (v0 * a0[j] + v1 * a1[j] + v2 * a2[j]);
                        a0[j] -= s * v0; a1[j] -= s * v1; a2[j] -= s * v2;
                    }
                    for (int r = 0; r <= last; ++r) {  /* from the right, columns k .. k+2 */
                        double *c0 = a + r * n + k;
                        double s = beta * (c0[0] * v0 + c0[1] * v1 + c0[2] * v2);
                        c0[0] -= s * v0; c0[1] -= s * v1; c0[2] -= s * v2;
                    }
                    double *restrict u0 = ut + k * n, *restrict u1 = u0 + n,
                           *restrict u2 = u1 + n;
                    for (int r = 0; r < n; ++r) {
                        double s = beta * (u0[r] * v0 + u1[r] * v1 + u2[r] * v2);
                        u0[r] -= s * v0; u1[r] -= s * v1; u2[r] -= s * v2;
                    }
                } else {
                    double *restrict a0 = a + k * n, *restrict a1 = a0 + n;
                    for (int j = first; j < n; ++j) {
                        double s = beta * (v0 * a0[j] + v1 * a1[j]);
                        a0[j] -= s * v0; a1[j] -= s * v1;
                    }
                    for (int r = 0; r <= last; ++r) {
                        double *c0 = a + r * n + k;
                        double s = beta * (c0[0] * v0 + c0[1] * v1);
                        c0[0] -= s * v0; c0[1] -= s * v1;
                    }
                    double *restrict u0 = ut + k * n, *restrict u1 = u0 + n;
                    for (int r = 0; r < n; ++r) {
                        double s = beta * (u0[r] * v0 + u1[r] * v1);
                        u0[r] -= s * v0; u1[r] -= s * v1;
                    }
                }
                if (k > l) {                       /* the bulge's column is now (alpha, 0, 0) */
                    A_(k, k - 1) = alpha;
                    for (int i = 1; i < len; ++i) A_(k + i, k - 1) = 0.0;
                }
            }
            if (k + 1 < hi) {
                x = A_(k + 1, k);
                y = A_(k + 2, k);
                z = (k + 3 <= hi) ? A_(k + 3, k) : 0.0;
            }
        }
    }
    for (int i = 0; i < n; ++i)
        for (int j = 0; j < n; ++j) u[i * n + j] = ut[j * n + i];
    return 0;
}

/* Solve the (p q) x (p q) system T11' Y + Y T22 = C for Y (p x q, p, q in {1, 2};
 * t11, t22 the diagonal blocks read from t with stride n). y holds C on entry. */
static int small_sylvester(int n, const double *t, int i0, int p, int j0, int q, double *y)
{
    double M[16], b[4];
    int pq = p * q;
    for (int i = 0; i < 16; ++i) M[i] = 0.0;
    for (int a = 0; a < p; ++a)
        for (int c = 0; c < q; ++c) {
            int row = a * q + c;
            b[row] = y[row];
            for (int e = 0; e < p; ++e) M[row * pq + e * q + c] += t[(i0 + e) * n + i0 + a];
            for (int d = 0; d < q; ++d) M[row * pq + a * q + d] += t[(j0 + d) * n + j0 + c];
        }
    for (int k = 0; k < pq; ++k) {                 /* Gaussian elimination, partial pivoting */
        int piv = k;
        for (int i = k + 1; i < pq; ++i)
            if (fabs(M[i * pq + k]) > fabs(M[piv * pq + k])) piv = i;
        if (M[piv * pq + k] == 0.0) return -1;
        if (piv != k) {
            for (int j = 0; j < pq; ++j) {
                double s = M[k * pq + j]; M[k * pq + j] = M[piv * pq + j]; M[piv * pq + j] = s;
            }
            double s = b[k]; b[k] = b[piv]; b[piv] = s;
        }
        for (int i = k + 1; i < pq; ++i) {
            double f = M[i * pq + k] / M[k * pq + k];
            for (int j = k; j < pq; ++j) M[i * pq + j] -= f * M[k * pq + j];
            b[i] -= f * b[k];
        }
    }
    for (int k = pq - 1; k >= 0; --k) {
        double s = b[k];
        for (int j = k + 1; j < pq; ++j) s -= M[k * pq + j] * y[j];
        y[k] = s / M[k * pq + k];
    }
    return 0;
}

/* The largest real part of the eigenvalues of the diagonal block of t at i0 (size p). */
static double block_abscissa(int n, const double *t, int i0, int p)
{
    if (p == 1) return t[i0 * n + i0];
    double a = t[i0 * n + i0], b = t[i0 * n + i0 + 1];
    double c = t[(i0 + 1) * n + i0], d = t[(i0 + 1) * n + i0 + 1];
    double half = 0.5 * (a + d), disc = 0.25 * (a - d) * (a - d) + b * c;
    return disc > 0.0 ? half + sqrt(disc) : half;
}

/* A' X + X A + W = 0 from the sign function of M = [[A', W], [0, -A]] (order 2 n):
 * for a Hurwitz A, sign(M) = [[-I, 2 X], [0, I]]. qf_lyapunov's fallback where the QR
 * iteration does not converge (a tight cluster of eigenvalues, such as a perturbed
 * Jordan block, can keep its subdiagonal entries near sqrt(eps) for hundreds of
 * sweeps). 0, or -1 if the iteration fails or A is not Hurwitz (the first block of
 * sign(M), sign(A'), is not -I). */
static int lyapunov_sign(int n, const double *A, const double *W, double *X)
{
    int N = 2 * n;
    double z[N2MAX * N2MAX];
    for (int i = 0; i < n; ++i)
        for (int j = 0; j < n; ++j) {
            z[i * N + j] = A[j * n + i];
            z[i * N + n + j] = W[i * n + j];
            z[(n + i) * N + j] = 0.0;
            z[(n + i) * N + n + j] = -A[i * n + j];
        }
    if (sign_iterate(N, z) != 0) return -1;
    for (int i = 0; i < n; ++i)
        for (int j = 0; j < n; ++j)
            if (!(fabs(z[i * N + j] + (i == j ? 1.0 : 0.0)) <= 1e-6)) return -1;
    for (int i = 0; i < n; ++i)
        for (int j = 0; j < n; ++j) X[i * n + j] = 0.5 * z[i * N + n + j];
    symmetrize(n, X);
    return all_finite(n * n, X) ? 0 : -1;
}

int qf_lyapunov(int n, const double *A, const double *W, double *X)
{
    double t[QF_NMAX * QF_NMAX], u[QF_NMAX * QF_NMAX];
    double c[QF_NMAX * QF_NMAX], tmp[QF_NMAX * QF_NMAX];
    int start[QF_NMAX + 1], size[QF_NMAX], blocks = 0;
    if (n < 1 || n > QF_NMAX) return -1;
    memcpy(t, A, sizeof(double) * (size_t)(n * n));
    if (qf_real_schur(n, t, u) != 0) return lyapunov_sign(n, A, W, X);
    for (int i = 0; i < n; i += size[blocks++]) {
        start[blocks] = i;
        size[blocks] = (i + 1 < n && t[(i + 1) * n + i] != 0.0) ? 2 : 1;
        if (!(block_abscissa(n, t, i, size[blocks]) < 0.0)) return -1;   /* not Hurwitz */
    }
    /* T' Y + Y T = C with C = -U' W U, block by block (Bartels-Stewart), Y symmetric */
    matmul(n, n, n, W, u, tmp);
    matmul_tn(n, n, n, u, tmp, c);
    for (int i = 0; i < n * n; ++i) c[i] = -c[i];
    for (int bi = 0; bi < blocks; ++bi)
        for (int bj = bi; bj < blocks; ++bj) {
            int i0 = start[bi], p = size[bi], j0 = start[bj], q = size[bj];
            double y[4];
            for (int a = 0; a < p; ++a)
                for (int e = 0; e < q; ++e) {
                    int i = i0 + a, j = j0 + e;
                    double s = c[i * n + j];
                    for (int k = 0; k < i0; ++k) s -= t[k * n + i] * c[k * n + j];
                    for (int k = 0; k < j0; ++k) s -= c[i * n + k] * t[k * n + j];
                    y[a * q + e] = s;
                }
            if (small_sylvester(n, t, i0, p, j0, q, y) != 0) return -1;
            for (int a = 0; a < p; ++a)            /* c holds Y where it is solved */
                for (int e = 0; e < q; ++e) {
                    c[(i0 + a) * n + j0 + e] = y[a * q + e];
                    c[(j0 + e) * n + i0 + a] = y[a * q + e];
                }
        }
    matmul_nt(n, n, n, c, u, tmp);                 /* X = U Y U' */
    matmul(n, n, n, u, tmp, X);
    symmetrize(n, X);
    return all_finite(n * n, X) ? 0 : -1;
}

double qf_care_residual(int n, int m, const double *A, const double *B, const double *Q,
                        const double *Rinv, const double *L)
{
    double AL[QF_NMAX * QF_NMAX], LB[QF_NMAX * QF_MMAX], LBR[QF_NMAX * QF_MMAX];
    double quad[QF_NMAX * QF_NMAX], res[QF_NMAX * QF_NMAX];
    matmul_tn_sparse(n, n, n, A, L, AL);
    matmul(n, n, m, L, B, LB);
    matmul(n, m, m, LB, Rinv, LBR);
    matmul_nt(n, m, n, LBR, LB, quad);
    for (int i = 0; i < n; ++i)
        for (int j = 0; j < n; ++j)
            res[i * n + j] = AL[i * n + j] + AL[j * n + i] - quad[i * n + j] + Q[i * n + j];
    int nn = n * n;
    return fro(nn, res) / (2.0 * fro(nn, AL) + fro(nn, quad) + fro(nn, Q));
}

/* K = (B Rinv)' L; the next Newton-Kleinman iterate X from L. 0 or -1. */
static int newton_step(int n, int m, const double *A, const double *B, const double *Q,
                       const double *R, const double *Rinv, const double *L, double *X)
{
    double BR[QF_NMAX * QF_MMAX], K[QF_MMAX * QF_NMAX], RK[QF_MMAX * QF_NMAX];
    double Acl[QF_NMAX * QF_NMAX], W[QF_NMAX * QF_NMAX];
    matmul_sparse(n, m, m, B, Rinv, BR);
    matmul_tn_sparse(m, n, n, BR, L, K);
    matmul_sparse(n, m, n, B, K, Acl);
    for (int i = 0; i < n * n; ++i) Acl[i] = A[i] - Acl[i];
    matmul_sparse(m, m, n, R, K, RK);
    matmul_tn(n, m, n, K, RK, W);
    for (int i = 0; i < n * n; ++i) W[i] += Q[i];
    if (qf_lyapunov(n, Acl, W, X) != 0) return -1;
    return all_finite(n * n, X) ? 0 : -1;
}

/* Householder least squares: x (n x s) minimizing ||M x - rhs||, M (p x n), p >= n.
 * M and rhs are overwritten. 0, or -1 if M is rank deficient. */
static int least_squares(int p, int n, int s, double *M, double *rhs, double *x)
{
    for (int k = 0; k < n; ++k) {
        double norm = 0.0;
        for (int i = k; i < p; ++i) norm += M[i * n + k] * M[i * n + k];
        norm = sqrt(norm);
        if (!(norm > 0.0)) return -1;
        double alpha = M[k * n + k] > 0.0 ? -norm : norm;
        double v[2 * N2MAX];
        for (int i = k; i < p; ++i) v[i] = M[i * n + k];
        v[k] -= alpha;
        double vv = 0.0;
        for (int i = k; i < p; ++i) vv += v[i] * v[i];
        if (vv > 0.0) {
            for (int j = k; j < n; ++j) {
                double t = 0.0;
                for (int i = k; i < p; ++i) t += v[i] * M[i * n + j];
                t = 2.0 * t / vv;
                for (int i = k; i < p; ++i) M[i * n + j] -= t * v[i];
            }
            for (int j = 0; j < s; ++j) {
                double t = 0.0;
                for (int i = k; i < p; ++i) t += v[i] * rhs[i * s + j];
                t = 2.0 * t / vv;
                for (int i = k; i < p; ++i) rhs[i * s + j] -= t * v[i];
            }
        }
    }
    for (int j = 0; j < s; ++j)
        for (int i = n - 1; i >= 0; --i) {
            double t = rhs[i * s + j];
            for (int l = i + 1; l < n; ++l) t -= M[i * n + l] * x[l * s + j];
            if (M[i * n + i] == 0.0) return -1;
            x[i * s + j] = t / M[i * n + i];
        }
    return 0;
}

int qf_care_scratch(int n, int m, const double *A, const double *B, const double *Q,
                    const double *R, const double *Rinv, int max_iter, double tol,
                    double *L, double *residual)
{
    int N = 2 * n;
    double Z[N2MAX * N2MAX], G[QF_NMAX * QF_NMAX], BR[QF_NMAX * QF_MMAX];
    double M[N2MAX * QF_NMAX], rhs[N2MAX * QF_NMAX], X[QF_NMAX * QF_NMAX];
    if (n < 1 || n > QF_NMAX || m < 1 || m > QF_MMAX) return -1;
    matmul(n, m, m, B, Rinv, BR);
    matmul_nt(n, m, n, BR, B, G);
    /* H = [[A, -G], [-Q, -A']] */
    for (int i = 0; i < n; ++i)
        for (int j = 0; j < n; ++j) {
            Z[i * N + j] = A[i * n + j];
            Z[i * N + n + j] = -G[i * n + j];
            Z[(n + i) * N + j] = -Q[i * n + j];
            Z[(n + i) * N + n + j] = -A[j * n + i];
        }
    if (sign_iterate(N, Z) != 0) return -1;
    /* [Z12; Z22 + I] X = -[Z11 + I; Z21] */
    for (int i = 0; i < n; ++i)
        for (int j = 0; j < n; ++j) {
            double d = (i == j) ? 1.0 : 0.0;
            M[i * n + j] = Z[i * N + n + j];
            M[(n + i) * n + j] = Z[(n + i) * N + n + j] + d;
            rhs[i * n + j] = -(Z[i * N + j] + d);
            rhs[(n + i) * n + j] = -Z[(n + i) * N + j];
        }
    if (least_squares(N, n, n, M, rhs, X) != 0) return -1;
    symmetrize(n, X);
    if (!all_finite(n * n, X)) return -1;
    /* Newton-Kleinman polishing: iterate to the tolerance, then one step more. */
    /* Like the Schur method it replaces, the result need not meet tol (an
     * ill-conditioned equation may not allow it; the next warm Newton solve
     * polishes it): the best stabilizing iterate is kept if its residual is at
     * most sqrt(tol). */
    double r = INFINITY;
    int polished = 0, ok = 0;
    for (int it = 0; it < max_iter && polished < 2; ++it) {
        if (newton_step(n, m, A, B, Q, R, Rinv, X, L) != 0) break;
        double rn = qf_care_residual(n, m, A, B, Q, Rinv, L);
        if (ok && !(rn <= r)) break;        /* keep the best converged X */
        memcpy(X, L, sizeof(double) * (size_t)(n * n));
        r = rn;
        ok = 1;
        if (r <= tol) ++polished;
    }
    if (!ok || !(r <= sqrt(tol)) || qf_cholesky_ok(n, X) != 0) return -1;
    memcpy(L, X, sizeof(double) * (size_t)(n * n));
    *residual = r;
    return 0;
}

int qf_riccati_init(qf_riccati *s, int n, int m, const double *Q, const double *R)
{
    if (n < 1 || n > QF_NMAX || m < 1 || m > QF_MMAX) return -1;
    memset(s, 0, sizeof *s);
    s->n = n; s->m = m;
    memcpy(s->Q, Q, sizeof(double) * (size_t)(n * n));
    memcpy(s->R, R, sizeof(double) * (size_t)(m * m));
    if (qf_inverse(m, R, s->Rinv) != 0) return -1;
    s->tol = 1e-10;
    s->max_iter = 10;
    s->warm_start = 1;
    return 0;
}

void qf_riccati_reset(qf_riccati *s)
{
    s->have = 0;
    s->newton_steps = 0;
    s->schur_fallbacks = 0;
}

/* Newton-Kleinman from L0 as quad_fmu.riccati.RiccatiSolver._newton: 0 or -1. */
static int newton(qf_riccati *s, const double *A, const double *B, const double *L0,
                  double *L, double *residual)
{
    int n = s->n;
    double X[QF_NMAX * QF_NMAX];
    memcpy(X, L0, sizeof(double) * (size_t)(n * n));
    for (int it = 0; it < s->max_iter; ++it) {
        int rc = newton_step(n, s->m, A, B, s->Q, s->R, s->Rinv, X, L);
        ++s->newton_steps;
        if (rc != 0) return -1;
        double r = qf_care_residual(n, s->m, A, B, s->Q, s->Rinv, L);
        if (r <= s->tol) {
            if (qf_cholesky_ok(n, L) != 0) return -1;
            *residual = r;
            return 0;
        }
        memcpy(X, L, sizeof(double) * (size_t)(n * n));
    }
    return -1;
}

int qf_riccati_solve(qf_riccati *s, const double *A, const double *B, double *L, double *K,
                     double *residual, int *method)
{
    int n = s->n, m = s->m, rc = -1;
    if (s->warm_start && s->have >= 1) {
        if (s->have >= 2) {            /* the extrapolation of the last three, or two */
            double E[QF_NMAX * QF_NMAX];
            if (s->have >= 3)
                for (int i = 0; i < n * n; ++i)
                    E[i] = 3.0 * (s->L[i] - s->L_prev[i]) + s->L_prev2[i];
            else
                for (int i = 0; i < n * n; ++i) E[i] = 2.0 * s->L[i] - s->L_prev[i];
            rc = newton(s, A, B, E, L, residual);
        }
        if (rc != 0) rc = newton(s, A, B, s->L, L, residual);
        if (rc != 0) ++s->schur_fallbacks;
        if (rc == 0 && method) *method = QF_METHOD_NEWTON;
    }
    if (rc != 0) {
        rc = qf_care_scratch(n, m, A, B, s->Q, s->R, s->Rinv, s->max_iter, s->tol, L,
                             residual);
        if (rc != 0) return -1;
        if (method) *method = QF_METHOD_SCRATCH;
    }
    double BR[QF_NMAX * QF_MMAX];
    matmul_sparse(n, m, m, B, s->Rinv, BR);
    matmul_tn_sparse(m, n, n, BR, L, K);
    memcpy(s->L_prev2, s->L_prev, sizeof(double) * (size_t)(n * n));
    memcpy(s->L_prev, s->L, sizeof(double) * (size_t)(n * n));
    memcpy(s->L, L, sizeof(double) * (size_t)(n * n));
    if (s->have < QF_RICCATI_KEPT) ++s->have;
    return 0;
}
