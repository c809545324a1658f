/* The quadrotor model and the receding-horizon controller of quad-fmu, in C99.
 *
 * A line-by-line twin of the Python reference library:
 *   qf_f                   quad_fmu.dynamics.f (eq. 5, with an external force)
 *   qf_rotor_maps          quad_fmu.rotor_map (eq. 4: M, its closed-form inverse)
 *   qf_bl1/qf_bl2/qf_sdc   quad_fmu.linear_models
 *   qf_plant_*             quad_fmu.plant.Actuator + Plant (RK4, inner steps, refusals)
 *   qf_controller_*        quad_fmu.controller.RecedingHorizonController
 *   qf_vehicle_check       the rules of quad_fmu.params.VehicleParams
 * Every function works on structs the caller owns; nothing allocates, nothing is
 * global. Errors come back as a return code and a message in a caller's buffer.
 */
#ifndef QF_MODEL_H
#define QF_MODEL_H

#include <stddef.h>

#include "linalg.h"

#define QF_NX 12
#define QF_NU 4
#define QF_NY 4

/* quad_fmu.names.State */
enum { QF_X, QF_X_DOT, QF_Y, QF_Y_DOT, QF_Z, QF_Z_DOT, QF_PHI, QF_PHI_DOT, QF_THETA,
       QF_THETA_DOT, QF_PSI, QF_PSI_DOT };

/* quad_fmu.controller.Status */
enum { QF_OK = 0, QF_SATURATED = 1, QF_SINGULAR_F_HELD = 2, QF_RICCATI_FAILED_HELD = 3 };

/* quad_fmu.fmi.slaves.variables.MODEL_CODES */
enum { QF_BL1 = 1, QF_BL2 = 2, QF_SDC = 3 };

typedef struct {
    double b, l, d, m, g, Ix, Iy, Iz, w_max;
} qf_vehicle;

/* 0 if p obeys VehicleParams' rules (w_max given), else -1 with the message. */
int qf_vehicle_check(const qf_vehicle *p, char *msg, size_t size);
double qf_hover_speed(const qf_vehicle *p);

/* eq. 5: xdot = f(x, u) (+ force / m if force != NULL) */
void qf_f(const double *x, const double *u, const qf_vehicle *p, const double *force,
          double *xdot);
/* M (u = M w^2) and M^-1, row-major 4 x 4 */
void qf_rotor_maps(const qf_vehicle *p, double *M, double *Minv);
/* y = a x for a 4 x 4 */
void qf_mat4_vec(const double *a, const double *x, double *y);
/* Rotor speeds for u clipped to [0, w_max_i]; returns 1 if clipped (saturated). */
int qf_rotor_speeds(const double *Minv, const double *w_max, const double *u, double *w);

/* x_dot = A x + B u + e; A 12 x 12, B 12 x 4, e 12, row-major */
void qf_bl1(const double *x, const double *u, const qf_vehicle *p, int literal,
            double *A, double *B, double *e);
void qf_bl2(const double *x, const double *u, const qf_vehicle *p, double *A, double *B,
            double *e);
void qf_sdc(const double *x, const double *u, const qf_vehicle *p, double *A, double *B,
            double *e);

/* ---- plant: quad_fmu.plant ---------------------------------------------------------- */
#define QF_DEFAULT_MAX_STEP 0.005
#define QF_MAX_INNER_STEPS 100000

typedef struct {
    /* parameters */
    qf_vehicle p;
    int rotor_limits;
    double tau_motor;
    double w_max[QF_NU];
    double x0[QF_NX];
    double max_step;
    double M[16], Minv[16];
    /* state */
    double x[QF_NX];
    double force[3];
    double w[QF_NU], w_cmd[QF_NU], u_cmd[QF_NU];
} qf_plant;

/* Set up from the parameters (validated by the caller with qf_plant_check) and reset. */
void qf_plant_init(qf_plant *s, const qf_vehicle *p, int rotor_limits, double tau_motor,
                   const double *w_max, const double *x0, double max_step);
void qf_plant_reset(qf_plant *s);
/* Actuator.command plus the force (force may be NULL: unchanged). */
void qf_plant_set_input(qf_plant *s, const double *u, const double *force);
/* Plant.advance: 0, or -1 with the message (the state is then unchanged). */
int qf_plant_advance(qf_plant *s, double h, char *msg, size_t size);

/* ---- controller: quad_fmu.controller --------------------------------------------------
 * One step is the pipeline linearize -> F test -> steady state -> Riccati gain ->
 * control law -> rotor limits (qf_controller_step in model.c, each stage a
 * function). The additions planned on the Python side (feedforward, observer,
 * thrust floor, governor) go in as further stages and parameters of this struct. */
typedef struct {
    double cond_F, riccati_residual, worst_riccati_residual;
    long steps, saturated, singular_F, riccati_failed;
} qf_diagnostics;

typedef struct {
    /* parameters */
    qf_vehicle p;
    int model, literal, rotor_limits;
    double w_max[QF_NU];
    double cond_max;
    double M[16], Minv[16];
    /* state */
    qf_riccati riccati;
    double u[QF_NU], w[QF_NU];
    int status;
    qf_diagnostics diag;
    /* the last step's intermediate results (for tests and diagnostics) */
    double x_s[QF_NX], u_s[QF_NU];
    int method;
} qf_controller;

/* q (12) and r (4): the diagonals of Q and R. 0, or -1 (bad sizes/R). */
int qf_controller_init(qf_controller *c, const qf_vehicle *p, int model, const double *q,
                       const double *r, int rotor_limits, const double *w_max, int literal,
                       double cond_max, int warm_start);
/* Same, with full Q (12 x 12) and R (4 x 4) matrices. */
int qf_controller_init_full(qf_controller *c, const qf_vehicle *p, int model, const double *Q,
                            const double *R, int rotor_limits, const double *w_max,
                            int literal, double cond_max, int warm_start);
void qf_controller_reset(qf_controller *c);
/* One control step from the measured x (12) and the reference y_ref (4), both
 * finite (the caller checks). Returns the status; c->u, c->w hold the control. */
int qf_controller_step(qf_controller *c, const double *x, const double *y_ref);
long qf_controller_held(const qf_controller *c);

#endif
