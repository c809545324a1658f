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

/* ---- tuned weights: quad_fmu.weights ------------------------------------------------- */

static const char *const TUNING_NAMES[QF_N_TUNING] = {
    "w_xy", "zeta_xy", "attitude_ratio", "w_z", "zeta_z", "w_psi", "zeta_psi",
    "tilt_length", "yaw_length", "authority_angle"};

/* weights.pair: s^2 + 2 zeta w s + w^2, highest power first */
static void pair(double w, double zeta, double *D)
{
    D[0] = 1.0;
    D[1] = 2.0 * zeta * w;
    D[2] = w * w;
}

/* numpy.convolve of a (na) and b (nb) into c (na + nb - 1): c_j = sum_i a_i b_(j-i),
 * summed in increasing i as numpy does. */
static void convolve(int na, const double *a, int nb, const double *b, double *c)
{
    for (int j = 0; j < na + nb - 1; ++j) {
        double sum = 0.0;
        for (int i = (j - nb + 1 > 0 ? j - nb + 1 : 0); i <= j && i < na; ++i)
            sum += a[i] * b[j - i];
        c[j] = sum;
    }
}

/* weights.even_part: gamma_0 .. gamma_n with D(s) D(-s) = sum_k gamma_k (-s^2)^k, for D
 * of degree n <= 4 (highest power first). */
static void even_part(int n, const double *D, double *gamma)
{
    double a[5], a_neg[5], prod[9];
    for (int k = 0; k <= n; ++k) {
        a[k] = D[n - k];                        /* a_k: coefficient of s^k */
        a_neg[k] = k % 2 ? -a[k] : a[k];        /* D(-s) */
    }
    convolve(n + 1, a, n + 1, a_neg, prod);     /* the odd powers vanish */
    for (int k = 0; k <= n; ++k)                /* s^(2k) = (-1)^k (-s^2)^k */
        gamma[k] = k % 2 ? -prod[2 * k] : prod[2 * k];
}

/* weights.chain_weights: q_k = r gamma_k / c_k^2 onto the chain's states (gains NULL:
 * c_k = 1); -1 if some q_k is not positive. (gamma_n = 1 exactly: D is monic.) */
static int chain_weights(int n, const double *D, double r, const double *gains,
                         const int *states, double *q)
{
    double gamma[5];
    even_part(n, D, gamma);
    for (int k = 0; k < n; ++k) {
        double qk = r * gamma[k];
        if (gains != NULL) qk = qk / (gains[k] * gains[k]);
        if (!(qk > 0.0)) return -1;
        q[states[k]] = qk;
    }
    return 0;
}

/* weights.design with rotor limits: the roll/pitch pair (and with it w_xy) and the yaw
 * pair held at most sqrt(alpha / authority_angle), alpha of weights.torque_authority. */
static void authority_bound(const qf_vehicle *p, double *t)
{
    double hover = qf_hover_speed(p), hover2 = hover * hover;
    double up = p->w_max * p->w_max - hover2;
    double delta = up < hover2 ? up : hover2;
    double alpha_tilt = 2.0 * p->l * p->b * delta / (p->Ix > p->Iy ? p->Ix : p->Iy);
    double alpha_yaw = 4.0 * p->d * delta / p->Iz;
    double attitude = sqrt(alpha_tilt / t[QF_AUTHORITY_ANGLE]);
    if (attitude < t[QF_ATTITUDE_RATIO] * t[QF_W_XY])
        t[QF_W_XY] = attitude / t[QF_ATTITUDE_RATIO];
    double yaw = sqrt(alpha_yaw / t[QF_AUTHORITY_ANGLE]);
    if (yaw < t[QF_W_PSI]) t[QF_W_PSI] = yaw;
}

int qf_tuned_weights(const qf_vehicle *p, const double *targets, int rotor_limits,
                     double *q, double *r, char *msg, size_t size)
{
    double t[QF_N_TUNING];
    for (int i = 0; i < QF_N_TUNING; ++i) {
        t[i] = targets[i];
        if (!(isfinite(t[i]) && t[i] > 0.0)) {
            snprintf(msg, size, "%s must be positive and finite, got %.17g", TUNING_NAMES[i],
                     t[i]);
            return -1;
        }
    }
    if (rotor_limits) authority_bound(p, t);
    const double G[QF_NU] = {1.0 / p->m, 1.0 / p->Ix, 1.0 / p->Iy, 1.0 / p->Iz};
    const double rn[QF_NU] = {1.0, t[QF_TILT_LENGTH] * t[QF_TILT_LENGTH],
                              t[QF_TILT_LENGTH] * t[QF_TILT_LENGTH],
                              t[QF_YAW_LENGTH] * t[QF_YAW_LENGTH]};
    if (!(isfinite(rn[1]) && isfinite(rn[3]))) {    /* Python's float ** 2 raises there */
        snprintf(msg, size, "tilt_length or yaw_length is so large that its square "
                 "overflows");
        return -1;
    }
    double D_z[3], D_psi[3], outer[3], attitude[3], D_xy[5];
    pair(t[QF_W_Z], t[QF_ZETA_Z], D_z);
    pair(t[QF_W_PSI], t[QF_ZETA_PSI], D_psi);
    pair(t[QF_W_XY], t[QF_ZETA_XY], outer);
    pair(t[QF_ATTITUDE_RATIO] * t[QF_W_XY], t[QF_ZETA_XY], attitude);
    convolve(3, outer, 3, attitude, D_xy);
    /* The chains: states from the output down, gains c_k from the last integrator. */
    const double xy_gains[4] = {p->g, p->g, 1.0, 1.0};
    static const int X_CHAIN[4] = {QF_X, QF_X_DOT, QF_THETA, QF_THETA_DOT};
    static const int Y_CHAIN[4] = {QF_Y, QF_Y_DOT, QF_PHI, QF_PHI_DOT};
    static const int Z_CHAIN[2] = {QF_Z, QF_Z_DOT};
    static const int PSI_CHAIN[2] = {QF_PSI, QF_PSI_DOT};
    const struct {
        int n;
        const double *D, *gains;
        double r;
        const int *states;
        int zeta;
    } chains[4] = {{4, D_xy, xy_gains, rn[2], X_CHAIN, QF_ZETA_XY},
                   {4, D_xy, xy_gains, rn[1], Y_CHAIN, QF_ZETA_XY},
                   {2, D_z, NULL, rn[0], Z_CHAIN, QF_ZETA_Z},
                   {2, D_psi, NULL, rn[3], PSI_CHAIN, QF_ZETA_PSI}};
    for (int c = 0; c < 4; ++c) {
        if (chain_weights(chains[c].n, chains[c].D, chains[c].r, chains[c].gains,
                          chains[c].states, q) != 0) {
            snprintf(msg, size, "%s = %.17g is too low: these poles need a non-positive "
                     "weight; the damping must exceed 1/sqrt(2)", TUNING_NAMES[chains[c].zeta],
                     t[chains[c].zeta]);
            return -1;
        }
    }
    for (int i = 0; i < QF_NU; ++i) r[i] = G[i] * rn[i] * G[i];   /* R_phys = G R_norm G */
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
        double tol = QF_ENVELOPE_TOLERANCE * top;
        if (!(w2[i] >= -tol && w2[i] <= top + tol)) saturated = 1;    /* also nan */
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

void qf_largest_entries(const double *x, const char *const *names, int skip_zeros,
                        char *out, size_t size)
{
    /* The order of Python's sorted(..., key=-|v|), which is stable: of equal
     * magnitudes the earlier entry first. */
    int used[QF_NX] = {0};
    size_t len = 0;
    out[0] = '\0';
    for (int k = 0; k < 3; ++k) {
        int best = -1;
        for (int i = 0; i < QF_NX; ++i)
            if (!used[i] && (best < 0 || fabs(x[i]) > fabs(x[best]))) best = i;
        used[best] = 1;
        if (skip_zeros && x[best] == 0.0) continue;
        int n = snprintf(out + len, size - len, "%s%s=%.17g", len ? ", " : "", names[best],
                         x[best]);
        if (n < 0 || (size_t)n >= size - len) return;      /* truncated: keep what fits */
        len += (size_t)n;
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
            /* The parameters of the overflowed state's equation (eq. 5). */
            char coefficients[128];
            if (j < 6)
                snprintf(coefficients, sizeof coefficients, "m=%.17g, g=%.17g", s->p.m, s->p.g);
            else
                snprintf(coefficients, sizeof coefficients, "Ix=%.17g, Iy=%.17g, Iz=%.17g",
                         s->p.Ix, s->p.Iy, s->p.Iz);
            char start[256];
            qf_largest_entries(s->x, STATE_NAMES, 1, start, sizeof start);
            snprintf(msg, size, "%s overflowed over the step of %.17g s with inputs u1=%.17g, "
                     "u2=%.17g, u3=%.17g, u4=%.17g, Fx_ext=%.17g, Fy_ext=%.17g, Fz_ext=%.17g, "
                     "%s%s%s; step refused", STATE_NAMES[j], h, u[0], u[1], u[2], u[3],
                     s->force[0], s->force[1], s->force[2], coefficients,
                     start[0] ? ", from a state whose largest entries are " : "", start);
            return -1;
        }
    }
    if (lagged(s))
        for (int i = 0; i < 4; ++i)
            s->w[i] = s->w_cmd[i] + (s->w[i] - s->w_cmd[i]) * exp(-h / s->tau_motor);
    memcpy(s->x, x, sizeof x);
    return 0;
}

/* ---- controller: the additions' building blocks ---------------------------------------- */

void qf_additions_defaults(qf_additions *a)
{
    a->delta = 0.01;
    a->feedforward = 0;
    a->step_threshold = QF_DEFAULT_STEP_THRESHOLD;
    a->observer_gain = 0.0;
    a->integral_gain = 0.0;
    a->computation_delay = 1;
    a->thrust_floor = 0.0;
    a->limiter = 0;
    a->governor = 0;
    a->governor_horizon = 1.0;
    a->governor_points = 20;
    a->step_rate_x = a->step_rate_y = a->step_rate_z = a->step_rate_psi = 0.0;
}

static const char *const STEP_RATE_NAMES[QF_NY] = {"step_rate_x", "step_rate_y",
                                                   "step_rate_z", "step_rate_psi"};

static void step_rates(const qf_additions *a, double *rates)
{
    rates[0] = a->step_rate_x;
    rates[1] = a->step_rate_y;
    rates[2] = a->step_rate_z;
    rates[3] = a->step_rate_psi;
}

/* RecedingHorizonController.shapes: some step rate > 0, and no rotor limits. */
static int shapes(const qf_controller *c)
{
    if (c->rotor_limits) return 0;
    for (int i = 0; i < QF_NY; ++i)
        if (c->shaper_rate[i] > 0.0) return 1;
    return 0;
}

int qf_check_step_size(const qf_controller *c, double h, int differences, char *msg,
                       size_t size)
{
    const qf_additions *a = &c->add;
    const char *users[3 + QF_NY];
    int n = 0;
    if (a->feedforward && differences) users[n++] = "feedforward";
    if (a->observer_gain > 0.0) users[n++] = "observer_gain";
    if (a->integral_gain > 0.0) users[n++] = "integral_gain";
    if (shapes(c))
        for (int i = 0; i < QF_NY; ++i)
            if (c->shaper_rate[i] > 0.0) users[n++] = STEP_RATE_NAMES[i];
    if (n == 0 || fabs(h - a->delta) <= QF_PERIOD_TOLERANCE * a->delta) return 0;
    char list[128] = "";
    for (int i = 0; i < n; ++i) {
        if (i) strcat(list, ", ");
        strcat(list, users[i]);
    }
    snprintf(msg, size, "communication step size %.17g s differs from delta = %.17g s, the "
             "sampling period that %s assume; set the parameter delta to the communication "
             "step", h, a->delta, list);
    return -1;
}

/* qf_additions_check, with tau_motor's rule where __post_init__ has it if tau_motor is
 * not NULL. */
static int check_parameters(const qf_additions *a, const double *tau_motor, char *msg,
                            size_t size)
{
    const char *names[2] = {"delta", "governor_horizon"};
    const double values[2] = {a->delta, a->governor_horizon};
    for (int i = 0; i < 2; ++i) {
        if (!(isfinite(values[i]) && values[i] > 0.0)) {
            snprintf(msg, size, "%s must be positive and finite, got %.17g", names[i],
                     values[i]);
            return -1;
        }
    }
    if (!(a->observer_gain >= 0.0 && a->observer_gain <= 1.0)) {
        snprintf(msg, size, "observer_gain must be in [0, 1], got %.17g", a->observer_gain);
        return -1;
    }
    if (!(isfinite(a->integral_gain) && a->integral_gain >= 0.0)) {
        snprintf(msg, size, "integral_gain must be >= 0, got %.17g", a->integral_gain);
        return -1;
    }
    if (tau_motor != NULL && !(isfinite(*tau_motor) && *tau_motor >= 0.0)) {
        snprintf(msg, size, "tau_motor must be finite and >= 0, got %.17g", *tau_motor);
        return -1;
    }
    if (!(a->thrust_floor >= 0.0 && a->thrust_floor <= 1.0)) {
        snprintf(msg, size, "thrust_floor must be in [0, 1], got %.17g", a->thrust_floor);
        return -1;
    }
    if (a->governor_points < 1 || a->governor_points > QF_GOVERNOR_POINTS_MAX) {
        snprintf(msg, size, "governor_points must be in [1, %d], got %d",
                 QF_GOVERNOR_POINTS_MAX, a->governor_points);
        return -1;
    }
    if (!(isfinite(a->step_threshold) && a->step_threshold > 0.0)) {
        snprintf(msg, size, "step_threshold must be positive and finite, got %.17g",
                 a->step_threshold);
        return -1;
    }
    double rates[QF_NY];
    step_rates(a, rates);
    for (int i = 0; i < QF_NY; ++i) {
        if (!(rates[i] >= 0.0 && rates[i] <= QF_STEP_RATE_MAX)) {
            snprintf(msg, size, "%s must be in [0, %g] 1/s, got %.17g", STEP_RATE_NAMES[i],
                     QF_STEP_RATE_MAX, rates[i]);
            return -1;
        }
    }
    return 0;
}

int qf_additions_check(const qf_additions *a, char *msg, size_t size)
{
    return check_parameters(a, NULL, msg, size);
}

int qf_parameters_check(const qf_additions *a, double tau_motor, char *msg, size_t size)
{
    return check_parameters(a, &tau_motor, msg, size);
}

int qf_additions_on(const qf_additions *a)
{
    return a->feedforward || a->observer_gain > 0.0 || a->integral_gain > 0.0
        || a->thrust_floor > 0.0 || a->governor;
}

/* rotor_map.priority_scales: the largest s in [0, 1] for which some t in [0, 1] keeps
 * 0 <= base + s tilt + t yaw <= top, and the largest such t (same arithmetic). */
static void priority_scales(const double *base, const double *tilt, const double *yaw,
                            const double *top, double *s_out, double *t_out)
{
    double la[5] = {0.0}, lc[5] = {0.0}, ue[5] = {1.0}, uf[5] = {0.0};
    int nl = 1, nu = 1;
    double s = 1.0;
    for (int i = 0; i < 4; ++i) {
        double b = base[i], p = tilt[i], q = yaw[i], hi = top[i];
        if (q > 0.0) {
            la[nl] = -b / q; lc[nl++] = -p / q;
            ue[nu] = (hi - b) / q; uf[nu++] = -p / q;
        } else if (q < 0.0) {
            la[nl] = (hi - b) / q; lc[nl++] = -p / q;
            ue[nu] = -b / q; uf[nu++] = -p / q;
        } else if (p > 0.0) {
            double r = (hi - b) / p;
            if (r < s) s = r;
        } else if (p < 0.0) {
            double r = -b / p;
            if (r < s) s = r;
        }
    }
    for (int i = 0; i < nl; ++i)
        for (int j = 0; j < nu; ++j)
            if (lc[i] > uf[j]) {
                double r = (ue[j] - la[i]) / (lc[i] - uf[j]);
                if (r < s) s = r;
            }
    if (0.0 > s) s = 0.0;
    double t = ue[0] + uf[0] * s;
    for (int j = 1; j < nu; ++j) {
        double v = ue[j] + uf[j] * s;
        if (v < t) t = v;
    }
    t = 0.0 > t ? 0.0 : t;
    *s_out = s;
    *t_out = t > 1.0 ? 1.0 : t;
}

void qf_desaturate(const double *M, const double *Minv_num, const double *w_max,
                   double b, const double *u, double *u_out)
{
    double top[4], lowest, u1, v[4], base[4], tilt[4], yaw[4], w2[4];
    for (int i = 0; i < 4; ++i) top[i] = w_max[i] * w_max[i];
    lowest = top[0];
    for (int i = 1; i < 4; ++i) if (top[i] < lowest) lowest = top[i];
    /* thrust alone, clipped to what the rotors give (all four equal) */
    u1 = 0.0 > u[0] ? 0.0 : u[0];
    if (4.0 * b * lowest < u1) u1 = 4.0 * b * lowest;
    v[0] = u1; v[1] = v[2] = v[3] = 0.0;
    qf_mat4_vec(Minv_num, v, base);
    v[0] = 0.0; v[1] = u[1]; v[2] = u[2];
    qf_mat4_vec(Minv_num, v, tilt);
    v[1] = v[2] = 0.0; v[3] = u[3];
    qf_mat4_vec(Minv_num, v, yaw);
    double s, t;
    priority_scales(base, tilt, yaw, top, &s, &t);
    for (int i = 0; i < 4; ++i) {
        double c = base[i] + s * tilt[i] + t * yaw[i];
        w2[i] = c < 0.0 ? 0.0 : c > top[i] ? top[i] : c;
    }
    qf_mat4_vec(M, w2, u_out);
}

/* governor.largest_fraction, one constraint at a time (no array of the prediction). */
typedef struct {
    int outside, moving;
    double kmin;
} qf_fraction;

static void fraction_add(qf_fraction *f, double a, double b, double top)
{
    double room = b > 0.0 ? top - a : a, speed = fabs(b);
    if (speed == 0.0) return;                /* a nan b moves: its ratio is nan */
    if (room < 0.0) f->outside = 1;          /* already outside, moving further out */
    double r = room / speed;
    if (!f->moving) {
        f->kmin = r;
        f->moving = 1;
    } else if (r < f->kmin || isnan(r)) {
        f->kmin = r;                         /* np.min, nan propagating */
    }
}

static double fraction_result(const qf_fraction *f)
{
    if (f->outside) return 0.0;
    if (!f->moving) return 1.0;
    double k = f->kmin;
    if (!(k >= 0.0)) return 0.0;             /* nan: no prediction, so no move */
    return 1.0 < k ? 1.0 : k;
}

double qf_largest_fraction(int count, const double *a, const double *b, const double *top)
{
    qf_fraction f = {0, 0, 0.0};
    for (int i = 0; i < count; ++i) fraction_add(&f, a[i], b[i], top[i % 4]);
    return fraction_result(&f);
}

/* acc (n) = sum_k a[k] b[k][:], k ascending from +0.0 */
static inline void row_times(int n, const double *a, const double *b, double *acc)
{
    for (int j = 0; j < n; ++j) acc[j] = 0.0;
    for (int k = 0; k < n; ++k) {
        double f = a[k];
        const double *bk = b + k * n;
        for (int j = 0; j < n; ++j) acc[j] += f * bk[j];
    }
}

static void matmul(int n, const double *a, const double *b, double *c)
{
    /* Each entry sums over k in ascending order from 0.0, as a dot product would,
     * but a row of c at a time in a local accumulator: contiguous inner loops, and at
     * the model's order QF_NX a constant length the compiler unrolls into registers.
     * The same sums bit for bit at any order. (linalg.c's products have runtime
     * inner sizes and strides; through them this governor's transition, ten of these
     * products a step, takes 5 % more instructions of a tuned step.) */
    for (int i = 0; i < n; ++i) {
        double acc[QF_NMAX];
        if (n == QF_NX)
            row_times(QF_NX, a + i * QF_NX, b, acc);
        else
            row_times(n, a + i * n, b, acc);
        memcpy(c + i * n, acc, sizeof(double) * (size_t)n);
    }
}

void qf_closed_loop_transition(int n, int m, const double *A, const double *B,
                               const double *K, double h, double *Phi)
{
    /* Mx zeroed: gcc cannot see that n > 0 writes every entry qf_norm1 reads */
    double Mx[QF_NMAX * QF_NMAX] = {0}, T[QF_NMAX * QF_NMAX], P[QF_NMAX * QF_NMAX];
    for (int i = 0; i < n; ++i)
        for (int j = 0; j < n; ++j) {
            double bk = 0.0;
            for (int l = 0; l < m; ++l) bk += B[i * m + l] * K[l * n + j];
            Mx[i * n + j] = (A[i * n + j] - bk) * h;
        }
    double norm = qf_norm1(n, Mx);
    if (!isfinite(norm)) {                   /* (A - B K) h overflowed */
        for (int i = 0; i < n * n; ++i) Phi[i] = NAN;
        return;
    }
    int s = 0;
    if (norm > 0.5) {
        s = (int)ceil(log2(norm / 0.5));
        if (s < 0) s = 0;
    }
    double scale = ldexp(1.0, s);
    for (int i = 0; i < n * n; ++i) Mx[i] = Mx[i] / scale;
    /* degree-8 Taylor by Horner: T = I + M/8, then T = I + M T / k, k = 7 .. 1 */
    for (int i = 0; i < n * n; ++i) T[i] = Mx[i] / 8.0;
    for (int i = 0; i < n; ++i) T[i * n + i] += 1.0;
    for (int k = 7; k >= 1; --k) {
        matmul(n, Mx, T, P);
        for (int i = 0; i < n * n; ++i) T[i] = P[i] / (double)k;
        for (int i = 0; i < n; ++i) T[i * n + i] += 1.0;
    }
    for (int k = 0; k < s; ++k) {
        matmul(n, T, T, P);
        memcpy(T, P, sizeof(double) * n * n);
    }
    memcpy(Phi, T, sizeof(double) * n * n);
}

/* ---- controller ----------------------------------------------------------------------- */

#define NF (QF_NX + QF_NY)

static const int OUTPUT_ROWS[QF_NY] = {QF_X, QF_Y, QF_Z, QF_PSI};
static const int OUTPUT_RATE_ROWS[QF_NY] = {QF_X_DOT, QF_Y_DOT, QF_Z_DOT, QF_PSI_DOT};
static const int RATE_ROWS[6] = {QF_X_DOT, QF_Y_DOT, QF_Z_DOT, QF_PHI_DOT, QF_THETA_DOT,
                                 QF_PSI_DOT};

int qf_controller_init_full(qf_controller *c, const qf_vehicle *p, int model, const double *Q,
                            const double *R, int rotor_limits, const double *w_max,
                            int literal, double cond_max, int warm_start,
                            const qf_additions *add)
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
    if (qf_inverse(4, c->M, c->Minv_num) != 0) return -1;   /* desaturate's np.linalg.inv */
    if (add != NULL) c->add = *add;
    else qf_additions_defaults(&c->add);
    /* step_shaper.transition_entries: exp(-x) x^k / k!, the k-th subdiagonal of exp(a J delta)
     * (0 where exp(-x) underflows to 0, so that x^k cannot overflow) */
    step_rates(&c->add, c->shaper_rate);
    for (int i = 0; i < QF_NY; ++i) {
        const double x = c->shaper_rate[i] * c->add.delta, e = exp(-x);
        double factorial = 1.0;
        for (int k = 0; k < QF_SHAPER_ORDER; ++k) {
            if (k > 0) factorial *= k;
            c->shaper_c[i][k] = e == 0.0 ? 0.0 : e * pow(x, k) / factorial;
        }
    }
    if (qf_riccati_init(&c->riccati, QF_NX, QF_NU, Q, R) != 0) return -1;
    c->riccati.warm_start = warm_start ? 1 : 0;
    qf_controller_reset(c);
    return 0;
}

int qf_controller_init(qf_controller *c, const qf_vehicle *p, int model, const double *q,
                       const double *r, int rotor_limits, const double *w_max, int literal,
                       double cond_max, int warm_start, const qf_additions *add)
{
    double Q[QF_NX * QF_NX] = {0}, R[QF_NU * QF_NU] = {0};
    for (int i = 0; i < QF_NX; ++i) Q[i * QF_NX + i] = q[i];
    for (int i = 0; i < QF_NU; ++i) R[i * QF_NU + i] = r[i];
    return qf_controller_init_full(c, p, model, Q, R, rotor_limits, w_max, literal, cond_max,
                                   warm_start, add);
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
    c->have_prev = 0;
    memset(c->ref_prev, 0, sizeof c->ref_prev);
    memset(c->ref_rate, 0, sizeof c->ref_rate);
    memset(c->ref_rate_valid, 0, sizeof c->ref_rate_valid);
    memset(c->d_hat, 0, sizeof c->d_hat);
    c->have_prediction = 0;
    memset(c->prediction, 0, sizeof c->prediction);
    c->have_measured = 0;
    memset(c->measured, 0, sizeof c->measured);
    memset(c->xi, 0, sizeof c->xi);
    c->have_r_c = 0;
    memset(c->r_c, 0, sizeof c->r_c);
    c->kappa = 1.0;
    c->have_shaper_prev = 0;
    memset(c->shaper_prev, 0, sizeof c->shaper_prev);
    memset(c->shaper_z, 0, sizeof c->shaper_z);
    memcpy(c->w_hat, c->w, sizeof c->w_hat);        /* the hover rotor speeds */
}

void qf_controller_set_tau_motor(qf_controller *c, double tau_motor)
{
    c->tau_motor = tau_motor;
}

/* RecedingHorizonController.lags: the observer's prediction runs the motor model. */
static int lags(const qf_controller *c)
{
    return c->tau_motor > 0.0 && c->rotor_limits;
}

/* RecedingHorizonController._lagged_input: the mean over one period of the input that
 * rotors lagging toward w_cmd from w_hat produce (u, 4), and w_hat moved to the period's
 * end. With w(s) = w_cmd + D exp(-s / tau), D = w_hat - w_cmd, the mean of w^2 over
 * [0, delta] is w_cmd^2 + 2 w_cmd D c1 + D^2 c2, c1 = tau (1 - a) / delta,
 * c2 = tau (1 - a^2) / (2 delta), a = exp(-delta / tau); numpy's order of operations. */
static void lagged_input(qf_controller *c, const double *w_cmd, double *u)
{
    const double delta = c->add.delta, tau = c->tau_motor;
    const double a = exp(-delta / tau);
    const double c1 = tau * (1.0 - a) / delta;
    const double c2 = tau * (1.0 - a * a) / (2.0 * delta);
    double mean_square[QF_NU], w_end[QF_NU];
    for (int i = 0; i < QF_NU; ++i) {
        const double D = c->w_hat[i] - w_cmd[i];
        mean_square[i] = w_cmd[i] * w_cmd[i] + 2.0 * c1 * w_cmd[i] * D + c2 * D * D;
        w_end[i] = w_cmd[i] + a * D;
    }
    memcpy(c->w_hat, w_end, sizeof c->w_hat);
    qf_mat4_vec(c->M, mean_square, u);
}

int64_t qf_controller_held(const qf_controller *c)
{
    return c->diag.singular_F + c->diag.riccati_failed;
}

static int hold(qf_controller *c, int status)
{
    if (lags(c)) {                      /* the motors move on over the held period */
        double u[QF_NU];
        lagged_input(c, c->w, u);
    }
    c->status = status;
    return status;
}

static void linearize(const qf_controller *c, const double *x, const double *u_v, double *A,
                      double *B, double *e)
{
    switch (c->model) {
    case QF_BL2: qf_bl2(x, u_v, &c->p, A, B, e); break;
    case QF_SDC: qf_sdc(x, u_v, &c->p, A, B, e); break;
    default: qf_bl1(x, u_v, &c->p, c->literal, A, B, e); break;
    }
}

/* F = [[A, B], [C, 0]], its LU and its 1-norm condition estimate (dgecon's); 0 if usable. */
static int factor_F(qf_controller *c, const double *A, const double *B, double *lu, int *piv)
{
    double F[NF * NF];
    memset(F, 0, sizeof F);
    for (int i = 0; i < QF_NX; ++i) {
        for (int j = 0; j < QF_NX; ++j) F[i * NF + j] = A[i * QF_NX + j];
        for (int j = 0; j < QF_NU; ++j) F[i * NF + QF_NX + j] = B[i * QF_NU + j];
    }
    for (int k = 0; k < QF_NY; ++k) F[(QF_NX + k) * NF + OUTPUT_ROWS[k]] = 1.0;
    memcpy(lu, F, sizeof F);
    int info = qf_lu(NF, lu, piv);
    c->diag.cond_F = info == 0 ? qf_cond1(NF, F, lu, piv) : INFINITY;
    return c->diag.cond_F <= c->cond_max ? 0 : -1;   /* also catches inf and nan */
}

/* The rotor limits (controller.limited_step, with the priority limiter); 0 or -1. */
static int limited(qf_controller *c, const double *u, double *u_out, double *w, int *sat)
{
    for (int i = 0; i < QF_NU; ++i)
        if (!isfinite(u[i])) return -1;
    *sat = qf_rotor_speeds(c->Minv, c->w_max, u, w);
    if (*sat && c->rotor_limits) {
        if (c->add.limiter) {
            qf_desaturate(c->M, c->Minv_num, c->w_max, c->p.b, u, u_out);
            qf_rotor_speeds(c->Minv, c->w_max, u_out, w);
        } else {
            double w2[4];
            for (int i = 0; i < 4; ++i) w2[i] = w[i] * w[i];
            qf_mat4_vec(c->M, w2, u_out);
        }
    } else {
        memcpy(u_out, u, sizeof(double) * QF_NU);
    }
    for (int i = 0; i < QF_NU; ++i)
        if (!isfinite(w[i])) return -1;
    return 0;
}

/* ReferenceDifferentiator.update: rate and acceleration of the sampled reference. */
static void differentiate(qf_controller *c, const double *y, double *rate, double *accel)
{
    const qf_additions *a = &c->add;
    int valid[QF_NY];
    for (int i = 0; i < QF_NY; ++i) {
        if (!c->have_prev) {
            rate[i] = 0.0;
            valid[i] = 0;
        } else {
            double dy = y[i] - c->ref_prev[i];
            valid[i] = fabs(dy) <= a->step_threshold;
            rate[i] = valid[i] ? dy / a->delta : 0.0;
        }
        accel[i] = valid[i] && c->ref_rate_valid[i] ? (rate[i] - c->ref_rate[i]) / a->delta
                                                    : 0.0;
    }
    memcpy(c->ref_prev, y, sizeof c->ref_prev);
    memcpy(c->ref_rate, rate, sizeof c->ref_rate);
    memcpy(c->ref_rate_valid, valid, sizeof c->ref_rate_valid);
    c->have_prev = 1;
}

/* StepShaper.update: the chain advanced over delta, a jump of y added to every state of
 * its output's chain; the offset o and its rate and acceleration. */
static void shape_steps(qf_controller *c, const double *y, double *offset, double *rate,
                        double *accel)
{
    for (int i = 0; i < QF_NY; ++i) {
        double *z = c->shaper_z[i], zn[QF_SHAPER_ORDER];
        for (int r = 0; r < QF_SHAPER_ORDER; ++r) {
            double t = 0.0;
            for (int j = 0; j <= r; ++j) t += c->shaper_c[i][r - j] * z[j];
            zn[r] = t;
        }
        if (c->have_shaper_prev && c->shaper_rate[i] > 0.0) {
            const double dy = y[i] - c->shaper_prev[i];
            if (fabs(dy) > c->add.step_threshold)
                for (int r = 0; r < QF_SHAPER_ORDER; ++r) zn[r] += dy;
        }
        memcpy(z, zn, sizeof zn);
        const double a = c->shaper_rate[i];
        offset[i] = z[3];
        rate[i] = a * (z[2] - z[3]);
        accel[i] = a * a * (z[1] - 2.0 * z[2] + z[3]);
    }
    memcpy(c->shaper_prev, y, sizeof c->shaper_prev);
    c->have_shaper_prev = 1;
}

/* The reference governor (quad_fmu.governor): the largest kappa in [0, 1] keeping the
 * predicted w^2(t_j) = a_j + kappa b_j in [0, w_max^2], t_j = j T / N, j = 0 .. N, with
 * z_j = Phi^j (x - x_s0) and X_j = Phi^j X propagated one interval at a time. */
static double governor_fraction(const qf_controller *c, const double *A, const double *B,
                                const double *K, const double *x, const double *steady,
                                const double *change)
{
    const int n = c->add.governor_points;
    double Phi[QF_NX * QF_NX], z[QF_NX], X[QF_NX], tz[QF_NX], tx[QF_NX], a0[4], b0[4];
    double top[4];
    qf_closed_loop_transition(QF_NX, QF_NU, A, B, K, c->add.governor_horizon / n, Phi);
    for (int i = 0; i < QF_NX; ++i) {
        z[i] = x[i] - steady[i];
        X[i] = change[i];
    }
    qf_mat4_vec(c->Minv, steady + QF_NX, a0);      /* M^-1 u_s0 */
    qf_mat4_vec(c->Minv, change + QF_NX, b0);      /* M^-1 U */
    for (int i = 0; i < 4; ++i) top[i] = c->w_max[i] * c->w_max[i];
    qf_fraction f = {0, 0, 0.0};
    for (int j = 0; j <= n; ++j) {
        if (j > 0) {
            for (int r = 0; r < QF_NX; ++r) {
                double s1 = 0.0, s2 = 0.0;
                for (int k = 0; k < QF_NX; ++k) {
                    s1 += Phi[r * QF_NX + k] * z[k];
                    s2 += Phi[r * QF_NX + k] * X[k];
                }
                tz[r] = s1;
                tx[r] = s2;
            }
            memcpy(z, tz, sizeof z);
            memcpy(X, tx, sizeof X);
        }
        double kz[4], kx[4], mz[4], mx[4];
        for (int i = 0; i < QF_NU; ++i) {
            double s1 = 0.0, s2 = 0.0;
            for (int k = 0; k < QF_NX; ++k) {
                s1 += K[i * QF_NX + k] * z[k];
                s2 += K[i * QF_NX + k] * X[k];
            }
            kz[i] = s1;
            kx[i] = s2;
        }
        qf_mat4_vec(c->Minv, kz, mz);
        qf_mat4_vec(c->Minv, kx, mx);
        for (int i = 0; i < 4; ++i) fraction_add(&f, a0[i] - mz[i], b0[i] + mx[i], top[i]);
    }
    return fraction_result(&f);
}

/* numpy.array_equal of two n-vectors: every entry equal (== on doubles, as numpy:
 * -0.0 equals 0.0, a NaN equals nothing; the controller's inputs are finite). */
static int equal_vectors(const double *a, const double *b, int n)
{
    for (int i = 0; i < n; ++i)
        if (!(a[i] == b[i])) return 0;
    return 1;
}

int qf_controller_step(qf_controller *c, const double *x, const double *y_ref)
{
    return qf_controller_step_rates(c, x, y_ref, NULL, NULL);
}

/* _moving_reference of the controller: the feedforward's reference derivatives (the
 * host's where given, accel 0 if not) and the step shaper's shaped reference y - o, its
 * derivatives less o', o''; rate and accel are written only with the feedforward. */
static void moving_reference(qf_controller *c, int shaping, double *y_ref,
                             const double *y_rate, const double *y_accel,
                             double *rate, double *accel)
{
    const qf_additions *a = &c->add;
    if (a->feedforward) {
        differentiate(c, y_ref, rate, accel);
        if (y_rate != NULL)
            for (int i = 0; i < QF_NY; ++i) {
                rate[i] = y_rate[i];
                accel[i] = y_accel != NULL ? y_accel[i] : 0.0;
            }
    }
    if (shaping) {
        double o[QF_NY], o_rate[QF_NY], o_accel[QF_NY];
        shape_steps(c, y_ref, o, o_rate, o_accel);
        for (int i = 0; i < QF_NY; ++i) {
            y_ref[i] = y_ref[i] - o[i];
            if (a->feedforward) {
                rate[i] = rate[i] - o_rate[i];
                accel[i] = accel[i] - o_accel[i];
            }
        }
    }
}

/* _observe: the disturbance observer (the innovation of the last step's prediction
 * moves d_hat; a held measurement, equal to the last one to the bit, is replaced in x
 * by the prediction) and integral action on the output error. */
static void observe(qf_controller *c, double *x, const double *y_ref)
{
    const qf_additions *a = &c->add;
    if (a->observer_gain > 0.0) {
        const int held = c->have_prediction && c->have_measured
            && equal_vectors(x, c->measured, QF_NX);
        memcpy(c->measured, x, sizeof c->measured);
        c->have_measured = 1;
        if (held)
            memcpy(x, c->prediction, sizeof c->prediction);
        else if (c->have_prediction)
            for (int k = 0; k < 6; ++k) {
                int i = RATE_ROWS[k];
                c->d_hat[i] += (a->observer_gain / a->delta) * (x[i] - c->prediction[i]);
            }
    }
    c->have_prediction = 0;
    if (a->integral_gain > 0.0)
        for (int i = 0; i < QF_NY; ++i)
            c->xi[i] += a->integral_gain * a->delta * (y_ref[i] - x[OUTPUT_ROWS[i]]);
}

/* _govern: the reference governor moves r_c toward the reference by kappa, the largest
 * fraction whose predicted rotor squares stay in the envelope, and the steady state
 * (rhs) with it. r_c already at the reference (gap = 0): change = 0, so b = 0 and the
 * fraction is 1 whatever a is; the prediction is skipped. */
static void govern(qf_controller *c, const double *A, const double *B, const double *K,
                   const double *x, double *rhs, const double *change, const double *r_c,
                   const double *gap)
{
    int moved = 0;
    for (int i = 0; i < QF_NY; ++i) moved |= gap[i] != 0.0;
    double kappa = moved ? governor_fraction(c, A, B, K, x, rhs, change) : 1.0;
    c->kappa = kappa;
    for (int i = 0; i < QF_NY; ++i) c->r_c[i] = r_c[i] + kappa * gap[i];
    c->have_r_c = 1;
    for (int i = 0; i < NF; ++i) rhs[i] = rhs[i] + kappa * change[i];
}

/* _predict: the observer's x_hat_(k+1), this model over delta with the control the
 * plant gets (the last one with a computation delay; the mean input of the rotors
 * lagging toward it with the motor model), by a second-order Taylor step. */
static void predict(qf_controller *c, const double *A, const double *B, const double *e,
                    const double *x, const double *u_prev, const double *u_out,
                    const double *w)
{
    const qf_additions *a = &c->add;
    const double *ua = a->computation_delay ? u_prev : u_out;
    double fx[QF_NX], u_lagged[QF_NU];
    if (lags(c)) {      /* the mean input of the rotors lagging toward the applied w */
        lagged_input(c, a->computation_delay ? c->w : w, u_lagged);
        ua = u_lagged;
    }
    for (int i = 0; i < QF_NX; ++i) {
        double ax = 0.0, bu = 0.0;
        for (int j = 0; j < QF_NX; ++j) ax += A[i * QF_NX + j] * x[j];
        for (int j = 0; j < QF_NU; ++j) bu += B[i * QF_NU + j] * ua[j];
        fx[i] = ax + bu + e[i];
    }
    const double h2 = 0.5 * a->delta * a->delta;
    for (int i = 0; i < QF_NX; ++i) {
        double afx = 0.0;
        for (int j = 0; j < QF_NX; ++j) afx += A[i * QF_NX + j] * fx[j];
        c->prediction[i] = x[i] + a->delta * fx[i] + h2 * afx;
    }
    c->have_prediction = 1;
}

/* Step 3: the steady state F [x_s; u_s] = [x_dot_des - e; y_ref + xi] (the paper:
 * [-e; y_ref]) in rhs; with the governor, for its reference r_c, and its change per unit
 * kappa F [X; U] = [0; gap] in change. Nonzero where F's solution is not finite. */
static int steady_state(qf_controller *c, int extended, int governs, const double *lu,
                        const int *piv, const double *e, const double *x,
                        const double *y_ref, const double *rate, const double *accel,
                        double *rhs, double *change, double *r_c, double *gap)
{
    for (int i = 0; i < QF_NX; ++i) rhs[i] = -e[i];
    if (extended && c->add.feedforward)
        for (int i = 0; i < QF_NY; ++i) {
            rhs[OUTPUT_ROWS[i]] += rate[i];
            rhs[OUTPUT_RATE_ROWS[i]] += accel[i];
        }
    for (int i = 0; i < QF_NY; ++i) rhs[QF_NX + i] = extended ? y_ref[i] + c->xi[i] : y_ref[i];
    if (governs) {
        for (int i = 0; i < QF_NY; ++i) {
            r_c[i] = c->have_r_c ? c->r_c[i] : x[OUTPUT_ROWS[i]] + c->xi[i];
            gap[i] = rhs[QF_NX + i] - r_c[i];
            rhs[QF_NX + i] = r_c[i];
        }
        memset(change, 0, NF * sizeof *change);
        for (int i = 0; i < QF_NY; ++i) change[QF_NX + i] = gap[i];
        qf_lu_solve(NF, lu, piv, change);
    }
    qf_lu_solve(NF, lu, piv, rhs);
    for (int i = 0; i < NF; ++i)
        if (!isfinite(rhs[i])) return 1;
    return 0;
}

int qf_controller_step_rates(qf_controller *c, const double *x_in, const double *y_in,
                             const double *y_rate, const double *y_accel)
{
    double x[QF_NX];     /* the measurement, or the observer's prediction for a held one */
    double A[QF_NX * QF_NX], B[QF_NX * QF_NU], e[QF_NX], lu[NF * NF], rhs[NF], change[NF];
    double L[QF_NX * QF_NX], K[QF_NU * QF_NX], u[QF_NU], u_out[QF_NU], w[QF_NU], residual;
    double u_prev[QF_NU], u_v[QF_NU], rate[QF_NY], accel[QF_NY], r_c[QF_NY], gap[QF_NY];
    double y_ref[QF_NY];      /* the reference, or with the step shaper its shaped value */
    int piv[NF], sat = 0;
    const qf_additions *a = &c->add;
    const int shaping = shapes(c);
    const int extended = qf_additions_on(a) || shaping;
    /* the governor keeps the rotor envelope, so it acts only with rotor limits */
    const int governs = extended && a->governor && c->rotor_limits;
    qf_diagnostics *d = &c->diag;
    ++d->steps;
    memcpy(x, x_in, sizeof x);
    memcpy(y_ref, y_in, sizeof y_ref);
    memcpy(u_prev, c->u, sizeof u_prev);
    memcpy(u_v, c->u, sizeof u_v);
    if (extended) {
        moving_reference(c, shaping, y_ref, y_rate, y_accel, rate, accel);
        observe(c, x, y_ref);
        if (a->thrust_floor > 0.0 && u_v[0] < a->thrust_floor * c->p.m * c->p.g)
            u_v[0] = a->thrust_floor * c->p.m * c->p.g;
    }
    /* 1. linearize at (x_k, u_v) */
    linearize(c, x, u_v, A, B, e);
    if (extended)
        for (int i = 0; i < QF_NX; ++i) e[i] = e[i] + c->d_hat[i];
    /* 2. F and its condition */
    if (factor_F(c, A, B, lu, piv) != 0) {
        ++d->singular_F;
        return hold(c, QF_SINGULAR_F_HELD);
    }
    /* 3. the steady state (and the governor's change per unit kappa) */
    if (steady_state(c, extended, governs, lu, piv, e, x, y_ref, rate, accel, rhs, change,
                     r_c, gap) != 0) {
        ++d->singular_F;
        return hold(c, QF_SINGULAR_F_HELD);
    }
    /* 4. Riccati */
    if (qf_riccati_solve(&c->riccati, A, B, L, K, &residual, &c->method) != 0) {
        ++d->riccati_failed;
        d->riccati_residual = NAN;
        return hold(c, QF_RICCATI_FAILED_HELD);
    }
    d->riccati_residual = residual;
    if (residual > d->worst_riccati_residual) d->worst_riccati_residual = residual;
    /* 4b. the reference governor moves r_c toward the reference by kappa */
    if (governs) govern(c, A, B, K, x, rhs, change, r_c, gap);
    memcpy(c->x_s, rhs, sizeof c->x_s);
    memcpy(c->u_s, rhs + QF_NX, sizeof c->u_s);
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
    /* 6. the observer's prediction x_hat_(k+1) */
    if (extended && a->observer_gain > 0.0) predict(c, A, B, e, x, u_prev, u_out, w);
    memcpy(c->u, u_out, sizeof c->u);
    memcpy(c->w, w, sizeof c->w);
    c->status = sat ? QF_SATURATED : QF_OK;
    return c->status;
}
