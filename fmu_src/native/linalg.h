/* Small dense linear algebra for the quad-fmu native FMUs (C99, libm only).
 *
 * Matrices are row-major, tightly packed (a[i * n + j]), of order n <= QF_NMAX
 * (the Hamiltonian of the Riccati solver has order 2 n <= 2 QF_NMAX). No
 * function allocates memory or keeps state between calls: work arrays live on
 * the stack (at most a few 2 QF_NMAX x 2 QF_NMAX blocks, about 40 kB) and all
 * state of the Riccati solver is in the qf_riccati struct the caller owns.
 *
 * What the Python reference (quad_fmu/riccati.py, quad_fmu/controller.py) uses
 * and what this file uses instead:
 *
 * - LU with partial pivoting (LAPACK dgetrf): the same algorithm, unblocked.
 * - 1-norm condition number (LAPACK dgecon): the same estimator, Higham's
 *   algorithm as LAPACK's dlacn2 runs it (the same start, sign and cycling tests,
 *   at most five iterations, the alternating-sign vector last), applied through
 *   the LU factors; the triangular solves are plain loops (dgecon's scaled
 *   dlatrs solves only differ from them near overflow). The estimate is a lower
 *   bound of the exact condition number, and the gate cond_1(F) <= 1e12 decides
 *   on the number the Python controller computes, to rounding.
 * - Lyapunov solver (dgees + dtrsyl, Bartels-Stewart): the same method. The real
 *   Schur form comes from a Householder Hessenberg reduction and the Francis
 *   double-shift QR iteration, unblocked, with exceptional shifts near the bottom
 *   of the block every tenth sweep; the quasi-triangular equation is solved
 *   block by block (1 x 1 and 2 x 2 blocks, systems of order at most 4). The Schur
 *   diagonal blocks give the Hurwitz test. Where the QR iteration does not split a
 *   block (a tight cluster of eigenvalues), the sign function of
 *   [[A', W], [0, -A]] solves the equation instead.
 * - Riccati from scratch (scipy solve_continuous_are, Schur method): the sign
 *   function of the Hamiltonian, the stable subspace from a Householder least
 *   squares solve, then Newton-Kleinman polishing to full accuracy.
 */
#ifndef QF_LINALG_H
#define QF_LINALG_H

#include <stdint.h>

#include "prefix.h"

#define QF_NMAX 16
#define QF_MMAX 8

/* LU of a (n x n) in place with partial pivoting; piv[k] the row swapped with k.
 * Returns 0, or k + 1 if U[k][k] is exactly zero (then F is singular), like dgetrf. */
int qf_lu(int n, double *a, int *piv);
/* Solve (LU) x = b in place (b holds x on return). */
void qf_lu_solve(int n, const double *lu, const int *piv, double *b);
/* max_j sum_i |a_ij| */
double qf_norm1(int n, const double *a);
/* The 1-norm condition number of a from a and its LU as dgecon estimates it:
 * ||a||_1 times dlacn2's estimate of ||a^-1||_1 (inf if a pivot is zero). */
double qf_cond1(int n, const double *a, const double *lu, const int *piv);
/* inv = a^-1; returns qf_lu's info (inv undefined if non-zero). */
int qf_inverse(int n, const double *a, double *inv);
/* 0 if the symmetric a is positive definite (a Cholesky factorization succeeds). */
int qf_cholesky_ok(int n, const double *a);

/* The real Schur form: a (n x n) is overwritten by T = U' a U, upper quasi-triangular
 * (1 x 1 and 2 x 2 diagonal blocks, the latter not standardized), and u receives U.
 * Returns 0, or -1 if a block is not split after 60 QR sweeps. */
int qf_real_schur(int n, double *a, double *u);
/* X with A' X + X A + W = 0 (W symmetric), X symmetrized: Bartels-Stewart on the real
 * Schur form, or the sign function where the QR iteration does not split a block.
 * Returns 0, or -1 if A is not Hurwitz (or neither method converges, or a value is
 * not finite). */
int qf_lyapunov(int n, const double *A, const double *W, double *X);

/* ||A'L + LA - L B Rinv B' L + Q||_F / (2||A'L||_F + ||L B Rinv B' L||_F + ||Q||_F),
 * quad_fmu.riccati.relative_residual. */
double qf_care_residual(int n, int m, const double *A, const double *B, const double *Q,
                        const double *Rinv, const double *L);

/* The stabilizing L of A'L + LA - L B R^-1 B'L + Q = 0 from scratch: Hamiltonian
 * sign function, then Newton-Kleinman polishing. Returns 0 (L, residual set) or -1. */
int qf_care_scratch(int n, int m, const double *A, const double *B, const double *Q,
                    const double *R, const double *Rinv, int max_iter, double tol,
                    double *L, double *residual);

/* Earlier solutions the warm start keeps: L, L_prev, L_prev2. */
#define QF_RICCATI_KEPT 3

/* The warm-started solver of quad_fmu.riccati.RiccatiSolver. */
typedef struct {
    int n, m;
    double Q[QF_NMAX * QF_NMAX], R[QF_MMAX * QF_MMAX], Rinv[QF_MMAX * QF_MMAX];
    double tol;
    int max_iter;
    int warm_start;
    /* warm start: have = number of earlier solutions kept (0 .. QF_RICCATI_KEPT) */
    int have;
    double L[QF_NMAX * QF_NMAX], L_prev[QF_NMAX * QF_NMAX], L_prev2[QF_NMAX * QF_NMAX];
    /* counters, as the Python solver's */
    int64_t newton_steps, schur_fallbacks;  /* fixed width: one state layout everywhere */
} qf_riccati;

/* Returns 0, or -1 if the sizes are out of range or R is singular. */
int qf_riccati_init(qf_riccati *s, int n, int m, const double *Q, const double *R);
void qf_riccati_reset(qf_riccati *s);
/* Solve for (A, B): L (n x n), K = R^-1 B' L (m x n), residual. Returns 0, or -1
 * if no stabilizing solution was found (the warm start is then left unchanged). */
int qf_riccati_solve(qf_riccati *s, const double *A, const double *B, double *L, double *K,
                     double *residual, int *method);
#define QF_METHOD_NEWTON 1
#define QF_METHOD_SCRATCH 2

#endif
