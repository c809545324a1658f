"""The C sources of the native FMUs (fmu_src/native) against the Python library.

A shared library of linalg.c and model.c (and a small shim giving ctypes the struct
sizes and fields) is compiled with zig cc into a temporary folder and called with
ctypes: the Riccati solver against scipy, eq. 4/5 and the linear models, the plant
trajectory and the controller step along the paper's Fig. 3 run and along runs of
the controller variants with the additions beyond the paper (quad_fmu.scenarios.VARIANTS:
feedforward, observer, integral action, thrust floor, limiter, governor).
"""
import ctypes
import json
import math
import time
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

from quad_fmu.controller import RecedingHorizonController, Status
from quad_fmu.dynamics import f, hover_input
from quad_fmu.linear_models import bl1, bl2, sdc
from quad_fmu.params import LUUKKONEN2011, VCCA2015
from quad_fmu.plant import Actuator, Plant
from quad_fmu.rotor_map import mixer, rotor_speeds_from_u
from quad_fmu.scenarios import VARIANTS, scenario, with_fault, with_variant

pytest.importorskip("ziglang")

from quad_fmu.fmi.native import NATIVE_SOURCES, compile_shared  # noqa: E402

SHIM = r"""
#include "model.h"
#define EXPORT __attribute__((visibility("default")))
EXPORT size_t shim_sizeof_plant(void) { return sizeof(qf_plant); }
EXPORT size_t shim_sizeof_controller(void) { return sizeof(qf_controller); }
EXPORT size_t shim_sizeof_additions(void) { return sizeof(qf_additions); }
EXPORT double shim_controller_kappa(const qf_controller *c) { return c->kappa; }
/* Set the state a step starts from (the Python controller's, before its step). */
EXPORT void shim_controller_sync(qf_controller *c, const double *u, const double *w,
                                 int have_prev, const double *ref3, const int *valid,
                                 const double *d_hat, int have_pred, const double *pred,
                                 const double *xi, int have_r_c, const double *r_c,
                                 double kappa, int have_meas, const double *meas,
                                 int have_shaper_prev, const double *shaper)
{
    for (int i = 0; i < 4; ++i) {
        c->shaper_prev[i] = shaper[i];
        for (int k = 0; k < 4; ++k) c->shaper_z[i][k] = shaper[4 + 4 * i + k];
    }
    c->have_shaper_prev = have_shaper_prev;
    for (int i = 0; i < 4; ++i) {
        c->u[i] = u[i]; c->w[i] = w[i];
        c->ref_prev[i] = ref3[i]; c->ref_rate[i] = ref3[4 + i];
        c->ref_rate_valid[i] = valid[i];
        c->xi[i] = xi[i]; c->r_c[i] = r_c[i];
    }
    for (int i = 0; i < 12; ++i) {
        c->d_hat[i] = d_hat[i]; c->prediction[i] = pred[i]; c->measured[i] = meas[i];
    }
    c->have_prev = have_prev; c->have_prediction = have_pred; c->have_r_c = have_r_c;
    c->have_measured = have_meas;
    c->kappa = kappa;
}
EXPORT int shim_additions_check(const qf_additions *a, char *msg, size_t size)
    { return qf_additions_check(a, msg, size); }
EXPORT void shim_desaturate(const qf_vehicle *p, const double *w_max, const double *u,
                            double *out)
{
    double M[16], Minv[16], Minv_num[16];
    qf_rotor_maps(p, M, Minv);
    qf_inverse(4, M, Minv_num);
    qf_desaturate(M, Minv_num, w_max, p->b, u, out);
}
EXPORT void shim_transition(const double *A, const double *B, const double *K, double h,
                            double *Phi) { qf_closed_loop_transition(12, 4, A, B, K, h, Phi); }
EXPORT const double *shim_plant_x(const qf_plant *s) { return s->x; }
EXPORT const double *shim_plant_w(const qf_plant *s) { return s->w; }
EXPORT const double *shim_controller_u(const qf_controller *c) { return c->u; }
EXPORT const double *shim_controller_w(const qf_controller *c) { return c->w; }
EXPORT int shim_controller_status(const qf_controller *c) { return c->status; }
EXPORT const qf_diagnostics *shim_controller_diag(const qf_controller *c) { return &c->diag; }
EXPORT int64_t shim_controller_newton(const qf_controller *c) { return c->riccati.newton_steps; }
EXPORT int64_t shim_controller_fallbacks(const qf_controller *c)
    { return c->riccati.schur_fallbacks; }
EXPORT int shim_lyapunov(int n, const double *A, const double *W, double *X)
    { return qf_lyapunov(n, A, W, X); }
EXPORT int shim_care(int n, int m, const double *A, const double *B, const double *Q,
                     const double *R, double *L, double *res)
{
    double Rinv[QF_MMAX * QF_MMAX];
    if (qf_inverse(m, R, Rinv) != 0) return -1;
    return qf_care_scratch(n, m, A, B, Q, R, Rinv, 10, 1e-10, L, res);
}
EXPORT double shim_cond1(int n, const double *a)
{
    double lu[QF_NMAX * QF_NMAX]; int piv[QF_NMAX];
    for (int i = 0; i < n * n; ++i) lu[i] = a[i];
    qf_lu(n, lu, piv);
    return qf_cond1(n, a, lu, piv);
}
EXPORT void shim_f(const double *x, const double *u, const qf_vehicle *p, const double *force,
                   double *xdot) { qf_f(x, u, p, force, xdot); }
EXPORT void shim_linear(int model, int literal, const double *x, const double *u,
                        const qf_vehicle *p, double *A, double *B, double *e)
{
    if (model == QF_BL1) qf_bl1(x, u, p, literal, A, B, e);
    else if (model == QF_BL2) qf_bl2(x, u, p, A, B, e);
    else qf_sdc(x, u, p, A, B, e);
}
EXPORT int shim_rotor_speeds(const qf_vehicle *p, const double *w_max, const double *u,
                             double *w, double *M)
{
    double Minv[16];
    qf_rotor_maps(p, M, Minv);
    return qf_rotor_speeds(Minv, w_max, u, w);
}
"""

D = ctypes.POINTER(ctypes.c_double)


class Vehicle(ctypes.Structure):
    _fields_ = [(n, ctypes.c_double) for n in ("b", "l", "d", "m", "g", "Ix", "Iy", "Iz",
                                               "w_max")]


class Diag(ctypes.Structure):
    _fields_ = [("cond_F", ctypes.c_double), ("riccati_residual", ctypes.c_double),
                ("worst_riccati_residual", ctypes.c_double), ("steps", ctypes.c_int64),
                ("saturated", ctypes.c_int64), ("singular_F", ctypes.c_int64),
                ("riccati_failed", ctypes.c_int64)]


class Additions(ctypes.Structure):
    """qf_additions: RecedingHorizonController's fields delta .. step_rate_psi."""
    _fields_ = [("delta", ctypes.c_double), ("feedforward", ctypes.c_int),
                ("step_threshold", ctypes.c_double), ("observer_gain", ctypes.c_double),
                ("integral_gain", ctypes.c_double), ("computation_delay", ctypes.c_int),
                ("thrust_floor", ctypes.c_double), ("limiter", ctypes.c_int),
                ("governor", ctypes.c_int), ("governor_horizon", ctypes.c_double),
                ("governor_points", ctypes.c_int), ("step_rate_x", ctypes.c_double),
                ("step_rate_y", ctypes.c_double), ("step_rate_z", ctypes.c_double),
                ("step_rate_psi", ctypes.c_double)]


def additions(ctrl: RecedingHorizonController) -> Additions:
    return Additions(**{name: (int(getattr(ctrl, name)) if t is ctypes.c_int
                               else float(getattr(ctrl, name)))
                        for name, t in Additions._fields_})


def vehicle(p):
    return Vehicle(**{k: float(v) for k, v in p.as_dict().items()})


def ptr(a):
    return a.ctypes.data_as(D)


def arr(values):
    return np.ascontiguousarray(values, dtype=float)


@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("native")
    shim = tmp / "shim.c"
    shim.write_text(SHIM)
    path = compile_shared(tmp / "libqf.so", [NATIVE_SOURCES / "linalg.c",
                                             NATIVE_SOURCES / "model.c", shim],
                          hidden=False)
    lib = ctypes.CDLL(str(path))
    lib.shim_sizeof_plant.restype = ctypes.c_size_t
    lib.shim_sizeof_controller.restype = ctypes.c_size_t
    lib.shim_sizeof_additions.restype = ctypes.c_size_t
    assert lib.shim_sizeof_additions() == ctypes.sizeof(Additions)
    lib.shim_controller_kappa.restype = ctypes.c_double
    lib.shim_transition.argtypes = [D, D, D, ctypes.c_double, D]
    for name in ("shim_plant_x", "shim_plant_w", "shim_controller_u", "shim_controller_w"):
        getattr(lib, name).restype = D
    lib.shim_controller_diag.restype = ctypes.POINTER(Diag)
    lib.shim_controller_newton.restype = ctypes.c_int64
    lib.shim_controller_fallbacks.restype = ctypes.c_int64
    lib.shim_cond1.restype = ctypes.c_double
    lib.qf_plant_advance.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_char_p,
                                     ctypes.c_size_t]
    lib.qf_plant_init.argtypes = [ctypes.c_void_p, ctypes.POINTER(Vehicle), ctypes.c_int,
                                  ctypes.c_double, D, D, ctypes.c_double]
    lib.qf_controller_init_full.argtypes = [ctypes.c_void_p, ctypes.POINTER(Vehicle),
                                            ctypes.c_int, D, D, ctypes.c_int, D, ctypes.c_int,
                                            ctypes.c_double, ctypes.c_int,
                                            ctypes.POINTER(Additions)]
    return lib


# --- Riccati ------------------------------------------------------------------------------

def c_care(lib, A, B, Q, R):
    n, m = B.shape
    L = np.zeros((n, n))
    res = ctypes.c_double()
    rc = lib.shim_care(n, m, ptr(arr(A)), ptr(arr(B)), ptr(arr(Q)), ptr(arr(R)), ptr(L),
                       ctypes.byref(res))
    return rc, L, res.value


def _random_system(rng, n, m):
    A = rng.standard_normal((n, n))
    B = rng.standard_normal((n, m))
    X = rng.standard_normal((n, n))
    Q = X @ X.T + 0.1 * np.eye(n)
    Y = rng.standard_normal((m, m))
    return A, B, Q, Y @ Y.T + 0.5 * np.eye(m)


def test_care_matches_scipy_on_random_systems(lib):
    """Random (almost surely stabilizable) systems of order 2-16 whose CARE is
    reasonably conditioned (scipy's own residual <= 1e-12): within 1e-9."""
    from quad_fmu.riccati import relative_residual
    rng = np.random.default_rng(2015)
    worst, tried = 0.0, 0
    while tried < 150:
        n = int(rng.integers(2, 17))
        m = int(rng.integers(1, min(n, 8) + 1))
        A, B, Q, R = _random_system(rng, n, m)
        L_ref = scipy.linalg.solve_continuous_are(A, B, Q, R)
        if relative_residual(A, B, Q, np.linalg.inv(R), L_ref) > 1e-12:
            continue
        tried += 1
        rc, L, res = c_care(lib, A, B, Q, R)
        assert rc == 0, (n, m)
        err = np.abs(L - L_ref).max() / np.abs(L_ref).max()
        worst = max(worst, err)
        assert err <= 1e-9, (n, m, err)
        assert res <= 1e-10
    print(f"worst relative difference from scipy over {tried} systems: {worst:.2e}")


def test_care_matches_scipy_on_bl1_along_a_flight(lib):
    """The BL1 models the controller meets along the Fig. 3 run."""
    sc = scenario("vcca2015-fig3")
    models = []
    ctrl = sc.make_controller()
    orig = ctrl._linearize

    def spy(x, u, p):
        lm = orig(x, u, p)
        models.append((lm.A.copy(), lm.B.copy()))
        return lm
    ctrl._linearize = spy
    sc.with_overrides(stop=6.0).simulate(ctrl)
    worst = 0.0
    for A, B in models[::10]:
        L_ref = scipy.linalg.solve_continuous_are(A, B, np.eye(12), np.eye(4))
        rc, L, _ = c_care(lib, A, B, np.eye(12), np.eye(4))
        assert rc == 0
        err = np.abs(L - L_ref).max() / np.abs(L_ref).max()
        worst = max(worst, err)
    assert worst <= 1e-9, worst
    print(f"BL1 along the flight: {len(models[::10])} models, worst {worst:.2e}")


def test_care_refuses_an_unstabilizable_system(lib):
    A = np.diag([1.0, -1.0])
    B = np.array([[0.0], [1.0]])           # the unstable mode is not reachable
    rc, _, _ = c_care(lib, A, B, np.eye(2), np.eye(1))
    assert rc != 0


def test_lyapunov_matches_scipy_and_detects_instability(lib):
    rng = np.random.default_rng(5)
    for n in (1, 3, 8, 12, 16):
        A = rng.standard_normal((n, n))
        A -= (np.abs(np.linalg.eigvals(A).real).max() + 0.5) * np.eye(n)
        W = np.eye(n)
        X = np.zeros((n, n))
        assert lib.shim_lyapunov(n, ptr(arr(A)), ptr(W), ptr(X)) == 0
        X_ref = scipy.linalg.solve_continuous_lyapunov(A.T, -W)
        assert np.abs(X - X_ref).max() <= 1e-10 * np.abs(X_ref).max()
        unstable = arr(A + (np.abs(np.linalg.eigvals(A).real).max() + 0.1) * np.eye(n))
        assert lib.shim_lyapunov(n, ptr(unstable), ptr(W), ptr(X)) != 0


def _gust_closed_loop() -> tuple[np.ndarray, np.ndarray]:
    """A - B K and Q + K' R K of a Newton iterate of the gust scenario (t = 1.03 s), on
    which exceptional shifts about 0 leave the QR iteration unsplit."""
    data = json.loads((Path(__file__).resolve().parents[1] / "helpers" / "data"
                       / "clustered_closed_loop.json").read_text())
    return arr(data["A"]), arr(data["W"])


def test_schur_form_is_orthogonal_quasi_triangular_and_splits_near_defective_pairs(lib):
    """qf_real_schur gives T = U' A U, U orthogonal and T quasi-triangular to rounding,
    within its 60 sweeps a block, on the closed loop of the gust scenario (a
    near-defective pair at -1.0000076 beside -1.0002 and -1.0013, on which exceptional
    shifts about 0 left a block unsplit) and on random matrices with a near-defective
    pair (the exceptional shifts are a pair about the bottom diagonal entry)."""
    cases = [_gust_closed_loop()[0]]
    rng = np.random.default_rng(21)
    for _ in range(100):
        n = int(rng.integers(4, 17))
        lam = -rng.uniform(0.3, 3.0)
        J = np.diag(np.concatenate([lam + rng.normal(0.0, 1e-6, 2),
                                    -rng.uniform(0.1, 60.0, n - 2)]))
        J[0, 1] = rng.uniform(0.5, 2.0)
        S = rng.standard_normal((n, n)) + 3.0 * np.eye(n)
        cases.append(arr(S @ J @ np.linalg.inv(S)))
    for A in cases:
        n = len(A)
        T, U = A.copy(), np.zeros((n, n))
        assert lib.qf_real_schur(n, ptr(T), ptr(U)) == 0
        assert np.abs(U.T @ U - np.eye(n)).max() <= 1e-13 * n
        assert np.abs(U @ T @ U.T - A).max() <= 1e-13 * n * np.abs(A).max()
        assert not np.tril(T, -2).any()
        sub = np.diag(T, -1) != 0.0
        assert not (sub[1:] & sub[:-1]).any(), "two adjacent 2 x 2 blocks overlap"


def _clustered(rng, n: int, lam: float) -> np.ndarray:
    """A random (n, n) matrix with a cluster of 3 to 6 eigenvalues at lam (spread
    1e-9 to 1e-5, with Jordan couplings: a perturbed defective block) and the others
    in [-60, -0.1]."""
    k = int(rng.integers(3, 7))
    ev = np.concatenate([lam + rng.normal(0.0, 10.0 ** rng.uniform(-9, -5), k),
                         -rng.uniform(0.1, 60.0, n - k)])
    J = np.diag(ev)
    for i in range(k - 1):
        J[i, i + 1] = rng.uniform(0.0, 2.0) * (rng.random() < 0.7)
    S = rng.standard_normal((n, n)) + 3.0 * np.eye(n)
    return S @ J @ np.linalg.inv(S)


def test_lyapunov_converges_on_clustered_and_defective_eigenvalues(lib):
    """Closed loops of a flight can have a cluster of eigenvalues with a near-defective
    pair (the gust scenario: -1.0000076 twice, -1.0002 and -1.0013 in one matrix). On
    such clusters the QR iteration's shifts converge only linearly, and on a tight
    cluster of three or more (a perturbed Jordan block) the subdiagonal can stay near
    sqrt(eps) for hundreds of sweeps; the solve then goes on by the sign function. It
    succeeds on every matrix, with a backward error at rounding and scipy's solution to
    the conditioning of the equation, and still refuses a cluster in the right half
    plane."""
    rng = np.random.default_rng(11)
    n = 12
    W = np.eye(n)
    for trial in range(300):
        A = _clustered(rng, n, -rng.uniform(0.3, 3.0))
        X = np.zeros((n, n))
        assert lib.shim_lyapunov(n, ptr(arr(A)), ptr(W), ptr(X)) == 0, trial
        residual = A.T @ X + X @ A + W
        assert np.abs(residual).max() <= 1e-12 * (2 * np.abs(A).max() * np.abs(X).max()
                                                  * n + 1.0), trial
        X_ref = scipy.linalg.solve_continuous_lyapunov(A.T, -W)
        assert np.abs(X - X_ref).max() <= 1e-7 * np.abs(X_ref).max(), trial
        unstable = arr(_clustered(rng, n, rng.uniform(0.3, 3.0)))
        assert lib.shim_lyapunov(n, ptr(unstable), ptr(W), ptr(X)) != 0, trial
    A, W = _gust_closed_loop()
    X = np.zeros((12, 12))
    assert lib.shim_lyapunov(12, ptr(A), ptr(W), ptr(X)) == 0
    X_ref = scipy.linalg.solve_continuous_lyapunov(A.T, -W)
    assert np.abs(X - X_ref).max() <= 1e-9 * np.abs(X_ref).max()


def _badly_scaled(rng, n: int, decades: float) -> np.ndarray:
    """A random matrix with singular values spread over ``decades`` decades."""
    U, _ = np.linalg.qr(rng.standard_normal((n, n)))
    V, _ = np.linalg.qr(rng.standard_normal((n, n)))
    return U @ np.diag(np.logspace(0.0, -decades, n)) @ V.T


def test_condition_estimate_is_lapacks(lib):
    """qf_cond1 is dgecon's estimate (LAPACK, through scipy) on random matrices of
    orders 1 to 16, well and badly conditioned, and F of the quadrotor, and never
    above the exact condition number (to rounding)."""
    from scipy.linalg.lapack import dgecon, dgetrf
    rng = np.random.default_rng(3)
    cases = [rng.standard_normal((n, n)) for n in (1, 2, 3, 5, 8, 16) for _ in range(10)]
    cases += [_badly_scaled(rng, 16, d) for d in (2.0, 6.0, 10.0, 13.0) for _ in range(5)]
    cases += [rng.standard_normal((16, 16)) * np.logspace(-6, 6, 16) for _ in range(10)]
    for x in _states(rng, 10):
        A, B, _ = bl1(x, hover_input(VCCA2015), VCCA2015)
        F = np.zeros((16, 16))
        F[:12, :12], F[:12, 12:] = A, B
        F[12:, [0, 2, 4, 10]] = np.eye(4)
        cases.append(F)
    for F in cases:
        n = len(F)
        lu, piv, _ = dgetrf(F)
        rcond = dgecon(lu, np.abs(F).sum(axis=0).max(), norm="1")[0]
        estimate = 1.0 / rcond
        exact = np.linalg.norm(F, 1) * np.linalg.norm(np.linalg.inv(F), 1)
        c = lib.shim_cond1(n, ptr(arr(F)))
        # The two LU factorizations differ by rounding, which the solves amplify by
        # up to the condition number.
        rel = 1e-9 + 1e-14 * estimate
        assert c == pytest.approx(estimate, rel=rel), (n, c, estimate, exact)
        assert c <= exact * (1 + rel)
    singular = np.ones((4, 4))
    assert lib.shim_cond1(4, ptr(arr(singular))) == math.inf


# --- eq. 4, eq. 5, linear models ------------------------------------------------------------

def _states(rng, k):
    return [rng.uniform(-1.0, 1.0, 12) * np.array([3, 2, 3, 2, 3, 2, 1, 3, 1, 3, 3, 3])
            for _ in range(k)]


@pytest.mark.parametrize("p", [VCCA2015, LUUKKONEN2011])
def test_dynamics_rotor_map_and_linear_models_match(lib, p):
    rng = np.random.default_rng(1)
    v = vehicle(p)
    M_ref = mixer(p)
    worst = 0.0
    for x in _states(rng, 50):
        u = np.array([p.hover_thrust * rng.uniform(0.2, 3.0), *rng.uniform(-0.2, 0.2, 3)])
        force = rng.uniform(-0.1, 0.1, 3)
        for fc in (None, force):
            out = np.zeros(12)
            lib.shim_f(ptr(arr(x)), ptr(u), ctypes.byref(v),
                       None if fc is None else ptr(arr(fc)), ptr(out))
            ref = f(x, u, p, fc)
            worst = max(worst, np.abs(out - ref).max() / max(1.0, np.abs(ref).max()))
        w_max = np.full(4, p.max_rotor_speed)
        w = np.zeros(4)
        M = np.zeros(16)
        sat = lib.shim_rotor_speeds(ctypes.byref(v), ptr(w_max), ptr(u), ptr(w), ptr(M))
        w_ref, sat_ref = rotor_speeds_from_u(u, p)
        assert bool(sat) == sat_ref
        assert np.array_equal(M.reshape(4, 4), M_ref)
        assert np.abs(w - w_ref).max() <= 1e-15 * np.abs(w_ref).max()
        for code, fn in ((1, bl1), (2, bl2), (3, sdc)):
            for literal in ((0, 1) if code == 1 else (0,)):
                A, B, e = np.zeros((12, 12)), np.zeros((12, 4)), np.zeros(12)
                lib.shim_linear(code, literal, ptr(arr(x)), ptr(u), ctypes.byref(v), ptr(A),
                                ptr(B), ptr(e))
                lm = fn(x, u, p, literal=True) if literal else fn(x, u, p)
                assert np.array_equal(A, lm.A)
                assert np.array_equal(B, lm.B)
                scale = max(1.0, np.abs(lm.e).max())
                worst = max(worst, np.abs(e - lm.e).max() / scale)
    assert worst <= 1e-14, worst


def test_rotor_speeds_saturate_beyond_the_same_tolerance(lib):
    """Commands on the envelope, a rounding error or 1e-7 w_max^2 off it: the C status
    is the library's (rotor_map.ENVELOPE_TOLERANCE), inside within rounding, saturated
    beyond, saturated for a NaN."""
    p = VCCA2015
    v, M_ref = vehicle(p), mixer(p)
    top = p.max_rotor_speed ** 2
    w_max = np.full(4, p.max_rotor_speed)
    cases = [(np.full(4, top * (1.0 + eps)), eps > 1e-9) for eps in (0.0, 1e-12, -1e-12, 1e-7)]
    cases += [(np.array([-eps * top, top, top, top]), eps > 1e-9) for eps in (1e-12, 1e-7)]
    for w2, expected in cases:
        u = M_ref @ w2
        w, M = np.zeros(4), np.zeros(16)
        sat = lib.shim_rotor_speeds(ctypes.byref(v), ptr(w_max), ptr(u), ptr(w), ptr(M))
        assert bool(sat) is expected is rotor_speeds_from_u(u, p)[1], w2 / top
    w, M = np.zeros(4), np.zeros(16)
    u = np.array([np.nan, 0.0, 0.0, 0.0])
    assert lib.shim_rotor_speeds(ctypes.byref(v), ptr(w_max), ptr(u), ptr(w), ptr(M))


# --- plant --------------------------------------------------------------------------------

class CPlant:
    def __init__(self, lib, p, rotor_limits=False, tau_motor=0.0, w_max=None, x0=None,
                 max_step=0.005):
        self.lib = lib
        self.buf = ctypes.create_string_buffer(lib.shim_sizeof_plant())
        w_max = arr(np.full(4, p.max_rotor_speed) if w_max is None else w_max)
        x0 = arr(np.zeros(12) if x0 is None else x0)
        lib.qf_plant_init(self.buf, ctypes.byref(vehicle(p)), int(rotor_limits), tau_motor,
                          ptr(w_max), ptr(x0), max_step)

    def set_input(self, u, force):
        self.lib.qf_plant_set_input(self.buf, ptr(arr(u)), ptr(arr(force)))

    def advance(self, h):
        msg = ctypes.create_string_buffer(512)
        rc = self.lib.qf_plant_advance(self.buf, h, msg, 512)
        if rc != 0:
            raise ValueError(msg.value.decode())

    @property
    def x(self):
        return np.ctypeslib.as_array(self.lib.shim_plant_x(self.buf), (12,)).copy()

    @property
    def w(self):
        return np.ctypeslib.as_array(self.lib.shim_plant_w(self.buf), (4,)).copy()


@pytest.mark.parametrize("actuator", [dict(), dict(rotor_limits=True),
                                      dict(rotor_limits=True, tau_motor=0.03),
                                      dict(rotor_limits=True, tau_motor=0.02,
                                           fractions=(1.0, 0.6, 1.0, 1.0))])
def test_plant_trajectory_matches(lib, actuator):
    p = VCCA2015
    fractions = np.asarray(actuator.pop("fractions", (1.0,) * 4))
    w_max = p.max_rotor_speed * fractions
    x0 = np.array([0.1, 0, -0.2, 0, 0.3, 0, 0.05, 0, -0.04, 0, 0.2, 0.1])
    py = Plant(p, Actuator(p, w_max=w_max, **actuator), x0)
    c = CPlant(lib, p, w_max=w_max, x0=x0, **actuator)
    rng = np.random.default_rng(7)
    worst = 0.0
    for k in range(400):
        u = np.array([p.hover_thrust * rng.uniform(0.6, 1.4), *rng.uniform(-2e-3, 2e-3, 3)])
        force = rng.uniform(-0.02, 0.02, 3) if k % 3 else np.zeros(3)
        h = 0.01 if k % 5 else 0.013
        py.set_input(u, force)
        c.set_input(u, force)
        py.advance(h)
        c.advance(h)
        worst = max(worst, np.abs(c.x - py.x).max() / max(1.0, np.abs(py.x).max()))
        assert np.abs(c.w - py.rotor_speeds).max() <= 1e-12 * p.max_rotor_speed
    assert worst <= 1e-12, worst


def test_plant_refusals(lib):
    c = CPlant(lib, VCCA2015)
    with pytest.raises(ValueError, match="inner steps"):
        c.advance(600.0)
    with pytest.raises(ValueError, match="finite"):
        c.advance(float("nan"))
    c.set_input([1e308, 0, 0, 0], [0, 0, 0])
    before = c.x
    with pytest.raises(ValueError, match="overflowed"):
        c.advance(1.0)
    assert np.array_equal(c.x, before)


def test_overflow_message_names_the_largest_entries_as_python_sorts_them(lib):
    """qf_largest_entries: the three entries of largest magnitude, largest first and of
    equal magnitudes the earlier one (Python's stable sorted, which the library's
    overflow message uses), zeros left out where asked."""
    fn = lib.qf_largest_entries
    fn.restype = None
    names = [f"s{i}".encode() for i in range(12)]
    c_names = (ctypes.c_char_p * 12)(*names)
    out = ctypes.create_string_buffer(256)
    rng = np.random.default_rng(5)
    cases = [np.zeros(12), np.eye(12)[3] * -2.0, np.full(12, 7.0),
             np.array([0, -1, 1, 0, 2, -2, 0, 0, 0, 0, 1e308, -0.5])]
    cases += [rng.choice([0.0, 1.0, -1.0, 2.5, -1e300], 12) for _ in range(200)]
    for x in cases:
        for skip_zeros in (0, 1):
            fn(np.ascontiguousarray(x, dtype=float).ctypes.data_as(ctypes.POINTER(ctypes.c_double)),
               c_names, skip_zeros, out, 256)
            top = sorted(zip(range(12), x.tolist()), key=lambda iv: -abs(iv[1]))[:3]
            expected = [(i, v) for i, v in top if v or not skip_zeros]
            got = [item.split("=") for item in out.value.decode().split(", ")] \
                if out.value else []
            assert [(int(n[1:]), float(v)) for n, v in got] == expected, (x, skip_zeros)


# --- controller ---------------------------------------------------------------------------

class CController:
    def __init__(self, lib, ctrl: RecedingHorizonController, cond_max=1e12):
        self.lib = lib
        self.buf = ctypes.create_string_buffer(lib.shim_sizeof_controller())
        w_max = arr(np.asarray(ctrl._w_max) * np.ones(4))
        model = {"BL1": 1, "BL2": 2, "SDC": 3}[ctrl.model]
        rc = lib.qf_controller_init_full(self.buf, ctypes.byref(vehicle(ctrl.params)), model,
                                         ptr(arr(ctrl.Q)), ptr(arr(ctrl.R)),
                                         int(ctrl.rotor_limits), ptr(w_max), int(ctrl.literal),
                                         cond_max, int(ctrl.warm_start),
                                         ctypes.byref(additions(ctrl)))
        assert rc == 0

    def step(self, x, y_ref):
        return self.lib.qf_controller_step(self.buf, ptr(arr(x)), ptr(arr(y_ref)))

    @property
    def u(self):
        return np.ctypeslib.as_array(self.lib.shim_controller_u(self.buf), (4,)).copy()

    @property
    def w(self):
        return np.ctypeslib.as_array(self.lib.shim_controller_w(self.buf), (4,)).copy()

    @property
    def diag(self):
        return self.lib.shim_controller_diag(self.buf).contents

    @property
    def kappa(self):
        return self.lib.shim_controller_kappa(self.buf)

    def sync(self, state):
        (u, w, have_prev, ref3, valid, d_hat, have_pred, pred, xi, have_r_c, r_c, kappa,
         have_meas, meas, have_shaper_prev, shaper) = state
        self.lib.shim_controller_sync(
            self.buf, ptr(arr(u)), ptr(arr(w)), int(have_prev), ptr(ref3),
            valid.ctypes.data_as(ctypes.POINTER(ctypes.c_int)), ptr(arr(d_hat)),
            int(have_pred), ptr(pred), ptr(arr(xi)), int(have_r_c), ptr(r_c),
            ctypes.c_double(kappa), int(have_meas), ptr(meas), int(have_shaper_prev),
            ptr(shaper))


class Recording:
    """A Python controller that records what it is given."""

    def __init__(self, ctrl):
        self.ctrl = ctrl
        self.calls = []
        self.states = []

    @property
    def last(self):
        return self.ctrl.last

    @property
    def diagnostics(self):
        return self.ctrl.diagnostics

    def step(self, x, y_ref):
        before = self.state()
        step = self.ctrl.step(x, y_ref)
        self.calls.append((np.array(x, float), np.array(y_ref, float), step.u.copy(),
                           step.w.copy(), step.status, self.ctrl.kappa))
        self.states.append(before)
        return step

    def state(self):
        """What the C controller's step starts from: last control and the additions'
        state (the Riccati warm start is left to the C solver: it converges to the
        same L from either start)."""
        c = self.ctrl
        diff = c._differentiator
        return (c.last.u.copy(), c.last.w.copy(), diff._prev is not None,
                arr(np.concatenate([np.zeros(4) if diff._prev is None else diff._prev,
                                    diff._rate])),
                np.ascontiguousarray(diff._rate_valid, dtype=np.intc), c.d_hat.copy(),
                c._prediction is not None,
                arr(np.zeros(12) if c._prediction is None else c._prediction), c.xi.copy(),
                c.r_c is not None, arr(np.zeros(4) if c.r_c is None else c.r_c), c.kappa,
                c._measured is not None,
                arr(np.zeros(12) if c._measured is None else c._measured),
                c._shaper._prev is not None,
                arr(np.concatenate([np.zeros(4) if c._shaper._prev is None
                                    else c._shaper._prev, np.ravel(c._shaper._z)])))


SCENARIOS = [("vcca2015-fig3", {}), ("vcca2015-fig3", {"model": "SDC"}),
             ("vcca2015-fig3", {"model": "BL2"}), ("vcca2015-fig3", {"literal": True}),
             ("rotor-limits", {}), ("rotor-limits-tuned", {}), ("mass-mismatch", {}),
             ("yaw180", {}), ("gust", {})]


@pytest.mark.parametrize("name,changes", SCENARIOS)
def test_controller_step_matches_along_the_run(lib, name, changes):
    sc = scenario(name).with_overrides(**changes)
    rec = Recording(sc.make_controller())
    sc.simulate(rec)
    c = CController(lib, sc.make_controller())
    worst = 0.0
    statuses = {}
    for x, y_ref, u_ref, w_ref, status_ref, _ in rec.calls:
        status = c.step(x, y_ref)
        assert status == int(status_ref)
        statuses[Status(status).name] = statuses.get(Status(status).name, 0) + 1
        scale = max(1.0, np.abs(u_ref).max())
        worst = max(worst, np.abs(c.u - u_ref).max() / scale)
        assert np.abs(c.w - w_ref).max() <= 1e-9 * max(1.0, np.abs(w_ref).max())
    assert worst <= 1e-9, worst
    d, py = c.diag, rec.ctrl.diagnostics
    assert (d.steps, d.saturated, d.singular_F, d.riccati_failed) == \
        (py.steps, py.saturated, py.singular_F, py.riccati_failed)
    # The same iteration from the same warm starts: the Newton step counts agree but
    # where an iterate's residual lands within rounding of the tolerance.
    c_newton = lib.shim_controller_newton(c.buf)
    assert abs(c_newton - rec.ctrl.newton_steps) <= max(3, 0.002 * rec.ctrl.newton_steps)
    print(f"{name} {changes}: {len(rec.calls)} steps {statuses}, worst u difference "
          f"{worst:.2e}, Newton steps C {lib.shim_controller_newton(c.buf)} "
          f"Python {rec.ctrl.newton_steps}")


def boundary_tie(w, w_max, status_a, status_b, rel=1e-9) -> bool:
    """True if two statuses may differ by rounding alone: one OK, the other SATURATED,
    and a rotor square w_i^2 of the command within rel w_max^2 of 0 or w_max^2. The
    reference governor puts the command exactly on the rotor envelope (that is its
    ratio test), where clipped != w^2 is decided by the last bit."""
    if {int(status_a), int(status_b)} != {int(Status.OK), int(Status.SATURATED)}:
        return False
    top = np.square(w_max) * np.ones(4)
    w2 = np.square(np.asarray(w, dtype=float))
    return bool(np.any(np.minimum(w2, np.abs(top - w2)) <= rel * top))


#: "name+fault": the scenario with that fault (the measurement held for 0.5 s: the
#: observer's prediction stands in for it).
VARIANT_SCENARIOS = ["vcca2015-fig3", "circle", "yaw180", "gust", "rotor-limits",
                     "mass-mismatch", "vcca2015-fig3+sensor-dropout",
                     "rotor-limits+sensor-dropout"]


@pytest.mark.parametrize("name,variant", [
    (name, variant) for name in VARIANT_SCENARIOS for variant in VARIANTS
    # integral action has no prediction to fly on through a held measurement: the
    # vehicle is thrown over and the plant refuses its step (docs section 12)
    if not ("+sensor-dropout" in name and VARIANTS[variant]["observer_gain"] == 0)])
def test_controller_variant_step_matches_along_the_run(lib, name, variant):
    """The additions (feedforward, observer or integral action, thrust floor, limiter,
    governor; scenarios.VARIANTS) along a closed-loop run of the Python controller:
    the C step from the same x, y_ref and controller state gives the same status, u
    and w^2 within 1e-9, the governor's kappa within 1e-9, and the same counts. The
    one exception: OK against SATURATED where the command sits on the rotor envelope
    to rounding (:func:`boundary_tie`, counted and printed; the saturated counts may
    differ by as many).

    Each C step starts from the Python controller's state before that step (last
    control, differentiator history, observer estimate and prediction, integrator,
    governor reference, step shaper): replayed open loop (x recorded, not responding
    to u), the governor's and the observer's recursions amplify a difference of 1e-14
    to 0.1 in about 100 steps in the Python controller itself, so a free-running
    replay tests that sensitivity, not the port. The closed loop through the FMUs
    (test_native_fmus.py) runs free."""
    base, _, fault = name.partition("+")
    sc = with_variant(scenario(base), variant)
    sc = with_fault(sc, fault) if fault else sc
    rec = Recording(sc.make_controller())
    sc.simulate(rec)
    c = CController(lib, sc.make_controller())
    worst_u = worst_kappa = worst_w2 = worst_tie = 0.0
    statuses = {}
    ties = 0
    w_max = np.asarray(sc.make_controller()._w_max)
    M = mixer(sc.controller_params)
    for k, (x, y_ref, u_ref, w_ref, status_ref, kappa_ref) in enumerate(rec.calls):
        c.sync(rec.states[k])
        status = c.step(x, y_ref)
        if status != int(status_ref):
            assert boundary_tie(w_ref, w_max, status, status_ref), (k, status, status_ref)
            ties += 1
        statuses[Status(status).name] = statuses.get(Status(status).name, 0) + 1
        du = np.abs(c.u - u_ref).max() / max(1.0, np.abs(u_ref).max())
        # w^2, not w: the limiter puts rotors at w = 0, where sqrt turns a rounding
        # difference of w^2 (1e-11 of 1e5) into one of w (1e-6). Measured as thrust
        # and torques (the mixer M w^2), the space of u and of the Riccati tolerance:
        # w^2 = M^-1 u divides the yaw torque by d, 40 times smaller than b, so a
        # 1e-10 difference of u is one of 2e-9 in w^2 relative to its largest entry.
        w2, w2_ref = np.square(c.w), np.square(w_ref)
        dw2 = np.abs(M @ (w2 - w2_ref)).max() / max(1.0, np.abs(M @ w2_ref).max())
        if status != int(status_ref):
            worst_tie = max(worst_tie, du)
        else:
            worst_u = max(worst_u, du)
            worst_w2 = max(worst_w2, dw2)
        worst_kappa = max(worst_kappa, abs(c.kappa - kappa_ref))
    assert worst_u <= 1e-9, worst_u
    if not sc.rotor_limits:       # with them, a tie decides whether u is limited at all
        assert worst_tie <= 1e-9, worst_tie
    assert worst_w2 <= 1e-9, worst_w2
    assert worst_kappa <= 1e-9, worst_kappa
    d, py = c.diag, rec.ctrl.diagnostics
    assert (d.steps, d.singular_F, d.riccati_failed) == \
        (py.steps, py.singular_F, py.riccati_failed)
    assert abs(d.saturated - py.saturated) <= ties
    kappas = [k for *_, k in rec.calls]
    print(f"{name} {variant}: {len(rec.calls)} steps {statuses}, worst u difference "
          f"{worst_u:.2e}, worst kappa difference {worst_kappa:.2e} (kappa < 1 at "
          f"{sum(k < 1.0 for k in kappas)} steps), boundary ties {ties} (worst u "
          f"difference there {worst_tie:.1e}), worst w^2 difference {worst_w2:.1e}")


def test_desaturate_matches(lib):
    from quad_fmu.rotor_map import desaturate
    rng = np.random.default_rng(11)
    for p in (VCCA2015, LUUKKONEN2011):
        v = vehicle(p)
        for fractions in ((1.0,) * 4, (0.5, 1.0, 1.0, 0.8)):
            w_max = arr(p.max_rotor_speed * np.asarray(fractions))
            for _ in range(300):
                u = np.array([p.hover_thrust * rng.uniform(-0.5, 6.0),
                              *(rng.uniform(-1, 1, 3) * p.hover_thrust * p.l
                                * rng.choice([1e-3, 0.1, 1.0, 3.0]))])
                u[3] *= p.d / p.b / p.l
                out = np.zeros(4)
                lib.shim_desaturate(ctypes.byref(v), ptr(w_max), ptr(u), ptr(out))
                ref = desaturate(u, p, w_max)
                assert np.abs(out - ref).max() <= 1e-12 * max(1.0, np.abs(ref).max()), u


def test_closed_loop_transition_matches(lib):
    from quad_fmu.governor import closed_loop_transition
    rng = np.random.default_rng(12)
    for h in (1e-3, 0.05, 0.3, 2.0, 1e308):
        A, B, K = rng.standard_normal((12, 12)), rng.standard_normal((12, 4)), \
            rng.standard_normal((4, 12))
        Phi = np.zeros((12, 12))
        lib.shim_transition(ptr(arr(A)), ptr(arr(B)), ptr(arr(K)), h, ptr(Phi))
        with np.errstate(over="ignore"):
            ref = closed_loop_transition(A, B, K, h)
        if h == 1e308:                       # (A - B K) h overflows: no transition
            assert np.isnan(ref).all() and np.isnan(Phi).all()
            continue
        assert np.abs(Phi - ref).max() <= 1e-12 * max(1.0, np.abs(ref).max()), h


@pytest.mark.parametrize("a, b", [
    ([1.0, 2.0, 3.0], [1.0, 4.0, -2.0]),           # 0.5
    ([1.0, 2.0], [0.1, 0.1]),                      # fits: 1
    ([5.0, 1.0], [1.0, 1.0]),                      # outside, further out: 0
    ([5.0, 1.0], [-10.0, 2.0]),                    # outside, moving back: 0.5
    ([-0.0, 1.0], [-1.0, 0.0]),                    # -0.0 kept as numpy keeps it
    ([2.0, np.nan], [0.0, 0.0]),                   # nothing moves: 1
    ([2.0, 1.0], [np.nan, 1.0]),                   # an unknown move: 0
    ([np.nan, 1.0], [1.0, 1.0]),                   # an unknown start: 0
])
def test_largest_fraction_matches(lib, a, b):
    from quad_fmu.governor import largest_fraction
    lib.qf_largest_fraction.restype = ctypes.c_double
    a, b = np.array(a), np.array(b)
    top = np.full(4, 4.0)
    k = lib.qf_largest_fraction(len(a), ptr(a), ptr(b), ptr(top))
    ref = largest_fraction(a, b, 4.0)
    assert np.array([k]).tobytes() == np.array([ref]).tobytes(), (k, ref)


@pytest.mark.parametrize("field,value", [
    ("delta", 0.0), ("delta", float("inf")), ("governor_horizon", -1.0),
    ("observer_gain", 1.5), ("observer_gain", -0.1), ("integral_gain", -1.0),
    ("thrust_floor", 2.0), ("governor_points", 0), ("governor_points", 10001),
    ("step_threshold", 0.0), ("step_rate_x", -1.0), ("step_rate_z", float("nan")),
    ("step_rate_psi", float("inf")), ("step_rate_y", 1.0001e4)])
def test_additions_refused_with_the_library_message(lib, field, value):
    from quad_fmu.errors import ParameterError
    with pytest.raises(ParameterError) as info:
        RecedingHorizonController(**{field: value})
    good = additions(RecedingHorizonController())
    setattr(good, field, value)
    msg = ctypes.create_string_buffer(256)
    assert lib.shim_additions_check(ctypes.byref(good), msg, 256) == -1
    text = msg.value.decode()
    assert text.split(", got")[0] == str(info.value).split(", got")[0], (text, info.value)
    assert lib.shim_additions_check(ctypes.byref(additions(RecedingHorizonController())),
                                    msg, 256) == 0


def test_controller_start_is_hover(lib):
    c = CController(lib, RecedingHorizonController())
    py = RecedingHorizonController()
    assert np.array_equal(c.u, py.last.u)
    assert np.abs(c.w - py.last.w).max() <= 1e-12


def test_controller_holds_on_an_ill_conditioned_F(lib):
    """cond_max gates: with cond_max = 2 nothing passes (status SINGULAR_F_HELD)."""
    c = CController(lib, RecedingHorizonController(), cond_max=2.0)
    u0 = c.u
    assert c.step(np.zeros(12), np.zeros(4)) == Status.SINGULAR_F_HELD
    assert np.array_equal(c.u, u0)


@pytest.mark.parametrize("variant", [None, "tuned"])
def test_controller_step_timing(lib, variant):
    """The C control step through ctypes along the Fig. 3 run (20 s, 2000 steps), with
    every addition off and with the "tuned" variant: median, 10-90 % range and max
    (printed; a loose bound). The call overhead of ctypes (about 1 us) is included."""
    sc = scenario("vcca2015-fig3")
    if variant is not None:
        sc = with_variant(sc, variant)
    rec = Recording(sc.make_controller())
    sc.simulate(rec)
    c = CController(lib, sc.make_controller())
    times = []
    for x, y_ref, *_ in rec.calls:
        xs, ys = arr(x), arr(y_ref)
        t0 = time.perf_counter()
        c.lib.qf_controller_step(c.buf, ptr(xs), ptr(ys))
        times.append(time.perf_counter() - t0)
    t = np.array(times) * 1e6
    p10, median, p90 = np.percentile(t, (10, 50, 90))
    print(f"C controller step ({variant or 'paper'}): median {median:.1f} us, 10-90 % "
          f"{p10:.1f}-{p90:.1f} us, max {t.max():.1f} us over {len(t)} steps")
    assert median < 5000
