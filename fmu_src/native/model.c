/* The quadrotor model and controller of quad-fmu; see model.h. */
#include "model.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

/* ---- vehicle ------------------------------------------------------------------------- */

double qf_hover_speed(const qf_vehicle *p)
{
    double mg = p->m * p->g;
    return sqrt((mg > 0.0 ? mg : 0.0) / (4.0 * p->b));
}

int qf_vehicle_check(const qf_vehicle *p, char *msg, size_t size)
{
    const char *names[] = {"b", "l", "d", "m", "g", "Ix", "Iy", "Iz", "w_max"};
    const double values[] = {p->b, p->l, p->d, p->m, p->g, p->Ix, p->Iy, p->Iz, p->w_max};
    for (int i = 0; i < 9; ++i) {
        if (!isfinite(values[i])) {
            snprintf(msg, size, "%s must be finite, got %.17g", names[i], values[i]);
            return -1;
        }
        if (i != 4 && values[i] <= 0.0) {
            snprintf(msg, size, "%s must be positive, got %.17g", names[i], values[i]);
            return -1;
        }
    }
    /* The rotor map (eq. 4) and the dynamics divide by these. */
    const char *rnames[] = {"b", "b * l", "d", "m", "Ix", "Iy", "Iz"};
    const double rvalues[] = {p->b, p->b * p->l, p->d, p->m, p->Ix, p->Iy, p->Iz};
    for (int i = 0; i < 7; ++i) {
        double v = rvalues[i];
        if (!(isfinite(v) && v > 0.0 && isfinite(1.0 / v))) {
            snprintf(msg, size, "%s = %.17g is out of range: it and its reciprocal must be "
                     "positive and finite", rnames[i], v);
            return -1;
        }
    }
    const char *gnames[] = {"(Iy - Iz) / Ix", "(Iz - Ix) / Iy", "(Ix - Iy) / Iz"};
    const double gvalues[] = {(p->Iy - p->Iz) / p->Ix, (p->Iz - p->Ix) / p->Iy,
                              (p->Ix - p->Iy) / p->Iz};
    for (int i = 0; i < 3; ++i) {
        if (!isfinite(gvalues[i])) {
            snprintf(msg, size, "%s overflows (Ix = %.17g, Iy = %.17g, Iz = %.17g): the "
                     "inertias are out of range", gnames[i], p->Ix, p->Iy, p->Iz);
            return -1;
        }
    }
    double hover = qf_hover_speed(p);
    if (!isfinite(hover)) {
        snprintf(msg, size, "the hover rotor speed sqrt(m g / (4 b)) overflows (m = %.17g, "
                 "g = %.17g, b = %.17g)", p->m, p->g, p->b);
        return -1;
    }
    if (p->w_max <= hover) {
        snprintf(msg, size, "w_max must exceed the hover rotor speed %.6g rad/s = "
                 "sqrt(m g / (4 b)) with m = %.17g, g = %.17g, b = %.17g; got %.17g",
                 hover, p->m, p->g, p->b, p->w_max);
        return -1;
    }
    return 0;
}

/* ---- eq. 5 and eq. 4 ------------------------------------------------------------------ */

void qf_f(const double *x, const double *u, const qf_vehicle *p, const double *force,
          double *xdot)
{
    double phi = x[QF_PHI], th = x[QF_THETA], psi = x[QF_PSI];
    double phid = x[QF_PHI_DOT], thd = x[QF_THETA_DOT], psid = x[QF_PSI_DOT];
    double cph = cos(phi), sph = sin(phi), cth = cos(th), sth = sin(th);
    double cps = cos(psi), sps = sin(psi);
    double a = u[0] / p->m;
    double ax = a * (cph * sth * cps + sph * sps);
    double ay = a * (cph * sth * sps - sph * cps);
    double az = a * cph * cth - p->g;
    if (force != NULL) {
        ax += force[0] / p->m;
        ay += force[1] / p->m;
        az += force[2] / p->m;
    }
    xdot[0] = x[QF_X_DOT];  xdot[1] = ax;
    xdot[2] = x[QF_Y_DOT];  xdot[3] = ay;
    xdot[4] = x[QF_Z_DOT];  xdot[5] = az;
    xdot[6] = phid;  xdot[7] = (p->Iy - p->Iz) / p->Ix * thd * psid + u[1] / p->Ix;
    xdot[8] = thd;   xdot[9] = (p->Iz - p->Ix) / p->Iy * phid * psid + u[2] / p->Iy;
    xdot[10] = psid; xdot[11] = (p->Ix - p->Iy) / p->Iz * phid * thd + u[3] / p->Iz;
}

void qf_rotor_maps(const qf_vehicle *p, double *M, double *Minv)
{
    double b = p->b, bl = p->b * p->l, d = p->d;
    const double m[16] = {b, b, b, b, 0.0, -bl, 0.0, bl, -bl, 0.0, bl, 0.0, d, -d, d, -d};
    double a = 0.25 / b, c = 0.5 / bl, e = 0.25 / d;
    const double mi[16] = {a, 0.0, -c, e, a, -c, 0.0, -e, a, 0.0, c, e, a, c, 0.0, -e};
    memcpy(M, m, sizeof m);
    memcpy(Minv, mi, sizeof mi);
}

void qf_mat4_vec(const double *a, const double *x, double *y)
{
    for (int i = 0; i < 4; ++i)
        y[i] = a[4 * i] * x[0] + a[4 * i + 1] * x[1] + a[4 * i + 2] * x[2]
             + a[4 * i + 3] * x[3];
}

int qf_rotor_speeds(const double *Minv, const double *w_max, const double *u, double *w)
{
    double w2[4];
    int saturated = 0;
    qf_mat4_vec(Minv, u, w2);
    for (int i = 0; i < 4; ++i) {
        double top = w_max[i] * w_max[i], c = w2[i];
        if (c < 0.0) c = 0.0;
        else if (c > top) c = top;
        if (c != w2[i]) saturated = 1;       /* also nan */
        w[i] = sqrt(c);
    }
    return saturated;
}

/* ---- linear models -------------------------------------------------------------------- */

static void base(const qf_vehicle *p, double *A, double *B)
{
    memset(A, 0, sizeof(double) * QF_NX * QF_NX);
    memset(B, 0, sizeof(double) * QF_NX * QF_NU);
    for (int k = 0; k < 6; ++k) A[(2 * k) * QF_NX + 2 * k + 1] = 1.0;
    B[QF_PHI_DOT * QF_NU + 1] = 1.0 / p->Ix;
    B[QF_THETA_DOT * QF_NU + 2] = 1.0 / p->Iy;
    B[QF_PSI_DOT * QF_NU + 3] = 1.0 / p->Iz;
}

#define AE(r, c) A[(r) * QF_NX + (c)]
#define BE(r, c) B[(r) * QF_NU + (c)]

static void gravity(const qf_vehicle *p, double *e)
{
    memset(e, 0, sizeof(double) * QF_NX);
    e[QF_Z_DOT] = -p->g;
}

void qf_bl1(const double *x, const double *u, const qf_vehicle *p, int literal,
            double *A, double *B, double *e)
{
    double cph = cos(x[QF_PHI]), sph = sin(x[QF_PHI]), cth = cos(x[QF_THETA]);
    double sth = sin(x[QF_THETA]), cps = cos(x[QF_PSI]), sps = sin(x[QF_PSI]);
    double a = u[0] / p->m;
    base(p, A, B);
    AE(QF_X_DOT, QF_PHI) = a * (-sph * sth * cps + cph * sps);
    AE(QF_X_DOT, QF_THETA) = a * cph * cth * cps;
    AE(QF_X_DOT, QF_PSI) = a * (-cph * sth * sps + sph * cps);
    AE(QF_Y_DOT, QF_PHI) = a * (-sph * sth * sps - cph * cps);
    AE(QF_Y_DOT, QF_THETA) = a * cph * cth * sps;
    AE(QF_Y_DOT, QF_PSI) = a * (cph * sth * cps + sph * sps);
    AE(QF_Z_DOT, QF_PHI) = -a * sph * cth;
    AE(QF_Z_DOT, QF_THETA) = -a * cph * sth;
    double k_phi = (p->Iy - p->Iz) / p->Ix, k_th = (p->Iz - p->Ix) / p->Iy;
    double k_psi = (p->Ix - p->Iy) / p->Iz;
    AE(QF_PHI_DOT, QF_THETA_DOT) = k_phi * x[QF_PSI_DOT];
    AE(QF_PHI_DOT, QF_PSI_DOT) = k_phi * x[QF_THETA_DOT];
    AE(QF_THETA_DOT, QF_PHI_DOT) = k_th * x[QF_PSI_DOT];
    AE(QF_THETA_DOT, QF_PSI_DOT) = k_th * x[QF_PHI_DOT];
    AE(QF_PSI_DOT, QF_PHI_DOT) = k_psi * x[QF_THETA_DOT];
    AE(QF_PSI_DOT, QF_THETA_DOT) = k_psi * x[QF_PHI_DOT];
    BE(QF_X_DOT, 0) = (cph * sth * cps + sph * sps) / p->m;
    BE(QF_Y_DOT, 0) = (cph * sth * sps - sph * cps) / p->m;
    BE(QF_Z_DOT, 0) = cph * cth / p->m;
    if (literal) {
        memset(e, 0, sizeof(double) * QF_NX);
        return;
    }
    /* e = f(x, u) - A x - B u */
    qf_f(x, u, p, NULL, e);
    for (int i = 0; i < QF_NX; ++i) {
        double ax = 0.0, bu = 0.0;
        for (int j = 0; j < QF_NX; ++j) ax += AE(i, j) * x[j];
        for (int j = 0; j < QF_NU; ++j) bu += BE(i, j) * u[j];
        e[i] = e[i] - ax - bu;
    }
}

void qf_bl2(const double *x, const double *u, const qf_vehicle *p, double *A, double *B,
            double *e)
{
    (void)u;
    double cph = cos(x[QF_PHI]), sph = sin(x[QF_PHI]), cth = cos(x[QF_THETA]);
    double sth = sin(x[QF_THETA]), cps = cos(x[QF_PSI]), sps = sin(x[QF_PSI]);
    base(p, A, B);
    AE(QF_PHI_DOT, QF_THETA_DOT) = (p->Iy - p->Iz) / p->Ix * x[QF_PSI_DOT];
    AE(QF_THETA_DOT, QF_PSI_DOT) = (p->Iz - p->Ix) / p->Iy * x[QF_PHI_DOT];
    AE(QF_PSI_DOT, QF_PHI_DOT) = (p->Ix - p->Iy) / p->Iz * x[QF_THETA_DOT];
    BE(QF_X_DOT, 0) = (cph * sth * cps + sph * sps) / p->m;
    BE(QF_Y_DOT, 0) = (cph * sth * sps - sph * cps) / p->m;
    BE(QF_Z_DOT, 0) = cph * cth / p->m;
    gravity(p, e);
}

static double sinc(double a)
{
    return fabs(a) > 1e-6 ? sin(a) / a : 1.0 - a * a / 6.0;
}

void qf_sdc(const double *x, const double *u, const qf_vehicle *p, double *A, double *B,
            double *e)
{
    double phi = x[QF_PHI], th = x[QF_THETA];
    double cph = cos(phi), cth = cos(th), cps = cos(x[QF_PSI]), sps = sin(x[QF_PSI]);
    double a = u[0] / p->m, s_phi = sinc(phi), s_th = sinc(th);
    base(p, A, B);
    AE(QF_X_DOT, QF_THETA) = a * cph * cps * s_th;
    AE(QF_X_DOT, QF_PHI) = a * sps * s_phi;
    AE(QF_Y_DOT, QF_THETA) = a * cph * sps * s_th;
    AE(QF_Y_DOT, QF_PHI) = -a * cps * s_phi;
    AE(QF_PHI_DOT, QF_THETA_DOT) = (p->Iy - p->Iz) / p->Ix * x[QF_PSI_DOT];
    AE(QF_THETA_DOT, QF_PSI_DOT) = (p->Iz - p->Ix) / p->Iy * x[QF_PHI_DOT];
    AE(QF_PSI_DOT, QF_PHI_DOT) = (p->Ix - p->Iy) / p->Iz * x[QF_THETA_DOT];
    BE(QF_Z_DOT, 0) = cph * cth / p->m;
    gravity(p, e);
}

/* ---- plant ---------------------------------------------------------------------------- */

static const char *const STATE_NAMES[QF_NX] = {
    "x", "x_dot", "y", "y_dot", "z", "z_dot", "phi", "phi_dot", "theta", "theta_dot", "psi",
    "psi_dot"};

static int lagged(const qf_plant *s)
{
    return s->rotor_limits && s->tau_motor > 0.0;
}

/* Actuator._target */
static void target(const qf_plant *s, const double *u, double *w)
{
    double w2[4];
    qf_mat4_vec(s->Minv, u, w2);
    for (int i = 0; i < 4; ++i) {
        double c = w2[i];
        if (c < 0.0) c = 0.0;
        else if (s->rotor_limits && c > s->w_max[i] * s->w_max[i]) c = s->w_max[i] * s->w_max[i];
        w[i] = sqrt(c);
    }
}

/* Actuator.applied */
static void applied(const qf_plant *s, double t, double *u)
{
    if (!s->rotor_limits) {
        memcpy(u, s->u_cmd, sizeof s->u_cmd);
        return;
    }
    double w[4], w2[4];
    for (int i = 0; i < 4; ++i) {
        w[i] = lagged(s) ? s->w_cmd[i] + (s->w[i] - s->w_cmd[i]) * exp(-t / s->tau_motor)
                         : s->w_cmd[i];
        w2[i] = w[i] * w[i];
    }
    qf_mat4_vec(s->M, w2, u);
}

void qf_plant_init(qf_plant *s, const qf_vehicle *p, int rotor_limits, double tau_motor,
                   const double *w_max, const double *x0, double max_step)
{
    memset(s, 0, sizeof *s);
    s->p = *p;
    s->rotor_limits = rotor_limits ? 1 : 0;
    s->tau_motor = tau_motor;
    memcpy(s->w_max, w_max, sizeof s->w_max);
    memcpy(s->x0, x0, sizeof s->x0);
    s->max_step = max_step;
    qf_rotor_maps(p, s->M, s->Minv);
    qf_plant_reset(s);
}

void qf_plant_reset(qf_plant *s)
{
    double u[4] = {s->p.m * s->p.g, 0.0, 0.0, 0.0};
    memcpy(s->x, s->x0, sizeof s->x);
    memset(s->force, 0, sizeof s->force);
    target(s, u, s->w);
    memcpy(s->w_cmd, s->w, sizeof s->w);
    if (s->rotor_limits) {
        double w2[4];
        for (int i = 0; i < 4; ++i) w2[i] = s->w[i] * s->w[i];
        qf_mat4_vec(s->M, w2, s->u_cmd);
    } else {
        memcpy(s->u_cmd, u, sizeof u);
    }
}

void qf_plant_set_input(qf_plant *s, const double *u, const double *force)
{
    if (force != NULL) memcpy(s->force, force, sizeof s->force);
    memcpy(s->u_cmd, u, sizeof s->u_cmd);
    target(s, u, s->w_cmd);
    if (!lagged(s)) memcpy(s->w, s->w_cmd, sizeof s->w);
}

static void integrate(const qf_plant *s, double h, long n, double *x)
{
    double hs = h / (double)n, k1[QF_NX], k2[QF_NX], k3[QF_NX], k4[QF_NX], t[QF_NX];
    double u[4], um[4], ue[4];
    const double *force = (s->force[0] != 0.0 || s->force[1] != 0.0 || s->force[2] != 0.0)
                          ? s->force : NULL;
    const qf_vehicle *p = &s->p;
    int lag = lagged(s);
    applied(s, 0.0, u);
    memcpy(um, u, sizeof u);
    memcpy(ue, u, sizeof u);
    for (long i = 0; i < n; ++i) {
        if (lag) {
            double t0 = (double)i * hs;
            applied(s, t0, u);
            applied(s, t0 + 0.5 * hs, um);
            applied(s, t0 + hs, ue);
        }
        qf_f(x, u, p, force, k1);
        for (int j = 0; j < QF_NX; ++j) t[j] = x[j] + 0.5 * hs * k1[j];
        qf_f(t, um, p, force, k2);
        for (int j = 0; j < QF_NX; ++j) t[j] = x[j] + 0.5 * hs * k2[j];
        qf_f(t, um, p, force, k3);
        for (int j = 0; j < QF_NX; ++j) t[j] = x[j] + hs * k3[j];
        qf_f(t, ue, p, force, k4);
        for (int j = 0; j < QF_NX; ++j)
            x[j] = x[j] + hs / 6.0 * (k1[j] + 2.0 * (k2[j] + k3[j]) + k4[j]);
    }
}

int qf_plant_advance(qf_plant *s, double h, char *msg, size_t size)
{
    if (!(isfinite(h) && h >= 0.0)) {
        snprintf(msg, size, "step size must be finite and >= 0, got %.17g", h);
        return -1;
    }
    if (h == 0.0) return 0;
    double ratio = h / s->max_step;
    if (!(ratio <= QF_MAX_INNER_STEPS)) {
        snprintf(msg, size, "step size %.17g needs more than %d inner steps of max_step = "
                 "%.17g; use a shorter communication step or a larger max_step", h,
                 QF_MAX_INNER_STEPS, s->max_step);
        return -1;
    }
    long n = (long)ceil(ratio - 1e-9);
    if (n < 1) n = 1;
    double x[QF_NX];
    memcpy(x, s->x, sizeof x);
    integrate(s, h, n, x);
    for (int j = 0; j < QF_NX; ++j) {
        if (!isfinite(x[j])) {
            double u[4];
            applied(s, 0.0, u);
            int translational = j < 6;
            snprintf(msg, size, "%s overflowed over the step of %.17g s with inputs u1=%.17g, "
                     "u2=%.17g, u3=%.17g, u4=%.17g, Fx_ext=%.17g, Fy_ext=%.17g, Fz_ext=%.17g, "
                     "%s; step refused", STATE_NAMES[j], h, u[0], u[1], u[2], u[3],
                     s->force[0], s->force[1], s->force[2],
                     translational ? "m and g of the translational equations"
                                   : "Ix, Iy and Iz of the rotational equations");
            return -1;
        }
    }
    if (lagged(s))
        for (int i = 0; i < 4; ++i)
            s->w[i] = s->w_cmd[i] + (s->w[i] - s->w_cmd[i]) * exp(-h / s->tau_motor);
    memcpy(s->x, x, sizeof x);
    return 0;
}

/* ---- controller ----------------------------------------------------------------------- */

#define NF (QF_NX + QF_NY)

int qf_controller_init_full(qf_controller *c, const qf_vehicle *p, int model, const double *Q,
                            const double *R, int rotor_limits, const double *w_max,
                            int literal, double cond_max, int warm_start)
{
    memset(c, 0, sizeof *c);
    if (model != QF_BL1 && model != QF_BL2 && model != QF_SDC) return -1;
    c->p = *p;
    c->model = model;
    c->literal = literal ? 1 : 0;
    c->rotor_limits = rotor_limits ? 1 : 0;
    memcpy(c->w_max, w_max, sizeof c->w_max);
    c->cond_max = cond_max;
    qf_rotor_maps(p, c->M, c->Minv);
    if (qf_riccati_init(&c->riccati, QF_NX, QF_NU, Q, R) != 0) return -1;
    c->riccati.warm_start = warm_start ? 1 : 0;
    qf_controller_reset(c);
    return 0;
}

int qf_controller_init(qf_controller *c, const qf_vehicle *p, int model, const double *q,
                       const double *r, int rotor_limits, const double *w_max, int literal,
                       double cond_max, int warm_start)
{
    double Q[QF_NX * QF_NX] = {0}, R[QF_NU * QF_NU] = {0};
    for (int i = 0; i < QF_NX; ++i) Q[i * QF_NX + i] = q[i];
    for (int i = 0; i < QF_NU; ++i) R[i * QF_NU + i] = r[i];
    return qf_controller_init_full(c, p, model, Q, R, rotor_limits, w_max, literal, cond_max,
                                   warm_start);
}

void qf_controller_reset(qf_controller *c)
{
    c->u[0] = c->p.m * c->p.g;
    c->u[1] = c->u[2] = c->u[3] = 0.0;
    qf_rotor_speeds(c->Minv, c->w_max, c->u, c->w);
    c->status = QF_OK;
    qf_riccati_reset(&c->riccati);
    memset(&c->diag, 0, sizeof c->diag);
    c->diag.cond_F = NAN;
    c->diag.riccati_residual = NAN;
    c->diag.worst_riccati_residual = 0.0;
    c->method = 0;
}

long qf_controller_held(const qf_controller *c)
{
    return c->diag.singular_F + c->diag.riccati_failed;
}

static int hold(qf_controller *c, int status)
{
    c->status = status;
    return status;
}

static void linearize(const qf_controller *c, const double *x, double *A, double *B, double *e)
{
    switch (c->model) {
    case QF_BL2: qf_bl2(x, c->u, &c->p, A, B, e); break;
    case QF_SDC: qf_sdc(x, c->u, &c->p, A, B, e); break;
    default: qf_bl1(x, c->u, &c->p, c->literal, A, B, e); break;
    }
}

/* F = [[A, B], [C, 0]], its LU and the exact 1-norm condition; 0 if usable. */
static int factor_F(qf_controller *c, const double *A, const double *B, double *lu, int *piv)
{
    static const int outputs[QF_NY] = {QF_X, QF_Y, QF_Z, QF_PSI};
    double F[NF * NF];
    memset(F, 0, sizeof F);
    for (int i = 0; i < QF_NX; ++i) {
        for (int j = 0; j < QF_NX; ++j) F[i * NF + j] = A[i * QF_NX + j];
        for (int j = 0; j < QF_NU; ++j) F[i * NF + QF_NX + j] = B[i * QF_NU + j];
    }
    for (int k = 0; k < QF_NY; ++k) F[(QF_NX + k) * NF + outputs[k]] = 1.0;
    memcpy(lu, F, sizeof F);
    int info = qf_lu(NF, lu, piv);
    c->diag.cond_F = info == 0 ? qf_cond1(NF, F, lu, piv) : INFINITY;
    return c->diag.cond_F <= c->cond_max ? 0 : -1;   /* also catches inf and nan */
}

/* The control law and the rotor limits (controller.limited_step); 0 or -1. */
static int limited(qf_controller *c, const double *u, double *u_out, double *w, int *sat)
{
    for (int i = 0; i < QF_NU; ++i)
        if (!isfinite(u[i])) return -1;
    *sat = qf_rotor_speeds(c->Minv, c->w_max, u, w);
    if (*sat && c->rotor_limits) {
        double w2[4];
        for (int i = 0; i < 4; ++i) w2[i] = w[i] * w[i];
        qf_mat4_vec(c->M, w2, u_out);
    } else {
        memcpy(u_out, u, sizeof(double) * QF_NU);
    }
    for (int i = 0; i < QF_NU; ++i)
        if (!isfinite(w[i])) return -1;
    return 0;
}

int qf_controller_step(qf_controller *c, const double *x, const double *y_ref)
{
    double A[QF_NX * QF_NX], B[QF_NX * QF_NU], e[QF_NX], lu[NF * NF], rhs[NF];
    double L[QF_NX * QF_NX], K[QF_NU * QF_NX], u[QF_NU], u_out[QF_NU], w[QF_NU], residual;
    int piv[NF], sat = 0;
    qf_diagnostics *d = &c->diag;
    ++d->steps;
    /* 1. linearize at (x_k, u_v) */
    linearize(c, x, A, B, e);
    /* 2. F and its condition */
    if (factor_F(c, A, B, lu, piv) != 0) {
        ++d->singular_F;
        return hold(c, QF_SINGULAR_F_HELD);
    }
    /* 3. steady state F [x_s; u_s] = [-e; y_d] */
    for (int i = 0; i < QF_NX; ++i) rhs[i] = -e[i];
    for (int i = 0; i < QF_NY; ++i) rhs[QF_NX + i] = y_ref[i];
    qf_lu_solve(NF, lu, piv, rhs);
    for (int i = 0; i < NF; ++i) {
        if (!isfinite(rhs[i])) {
            ++d->singular_F;
            return hold(c, QF_SINGULAR_F_HELD);
        }
    }
    memcpy(c->x_s, rhs, sizeof c->x_s);
    memcpy(c->u_s, rhs + QF_NX, sizeof c->u_s);
    /* 4. Riccati */
    if (qf_riccati_solve(&c->riccati, A, B, L, K, &residual, &c->method) != 0) {
        ++d->riccati_failed;
        d->riccati_residual = NAN;
        return hold(c, QF_RICCATI_FAILED_HELD);
    }
    d->riccati_residual = residual;
    if (residual > d->worst_riccati_residual) d->worst_riccati_residual = residual;
    /* 5. u = u_s - K (x - x_s), then the rotor limits */
    double dx[QF_NX];
    for (int j = 0; j < QF_NX; ++j) dx[j] = x[j] - c->x_s[j];
    for (int i = 0; i < QF_NU; ++i) {
        double t = 0.0;
        for (int j = 0; j < QF_NX; ++j) t += K[i * QF_NX + j] * dx[j];
        u[i] = c->u_s[i] - t;
    }
    if (limited(c, u, u_out, w, &sat) != 0) {
        ++d->riccati_failed;
        return hold(c, QF_RICCATI_FAILED_HELD);
    }
    if (sat) ++d->saturated;
    memcpy(c->u, u_out, sizeof c->u);
    memcpy(c->w, w, sizeof c->w);
    c->status = sat ? QF_SATURATED : QF_OK;
    return c->status;
}
