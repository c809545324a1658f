/* The quadrotor model and the receding-horizon controller of quad-fmu, in C99.
 *
 * A line-by-line twin of the Python reference library:
 *   qf_f                   quad_fmu.dynamics.f (eq. 5, with an external force)
 *   qf_rotor_maps          quad_fmu.rotor_map (eq. 4: M, its closed-form inverse)
 *   qf_bl1/qf_bl2/qf_sdc   quad_fmu.linear_models
 *   qf_plant_*             quad_fmu.plant.Actuator + Plant (RK4, inner steps, refusals)
 *   qf_controller_*        quad_fmu.controller.RecedingHorizonController
 *   qf_vehicle_check       the rules of quad_fmu.params.VehicleParams
 *   qf_tuned_weights       quad_fmu.weights.tuned_weights
 * Every function works on structs the caller owns; nothing allocates, nothing is
 * global. Errors come back as a return code and a message in a caller's buffer.
 */
#ifndef QF_MODEL_H
#define QF_MODEL_H

#include <stddef.h>
#include <stdint.h>

#include "linalg.h"
#include "prefix.h"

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

/* ---- tuned weights: quad_fmu.weights ------------------------------------------------
 * The design parameters, in the order of quad_fmu.weights.TUNED_TARGETS (the controller
 * FMU's parameters of the same names). */
enum { QF_W_XY, QF_ZETA_XY, QF_ATTITUDE_RATIO, QF_W_Z, QF_ZETA_Z, QF_W_PSI, QF_ZETA_PSI,
       QF_TILT_LENGTH, QF_YAW_LENGTH, QF_AUTHORITY_ANGLE, QF_N_TUNING };

/* tuned_weights(p, rotor_limits, **targets) with r_norm = None: the diagonals q (12) and
 * r (4) that place the hover closed-loop poles of each chain (uses p's m, Ix, Iy, Iz, g,
 * with rotor_limits also b, l, d, w_max: weights.design's torque-authority bound; p
 * checked by the caller). 0, or -1 with the library's message naming the design parameter (one
 * not positive and finite, or a damping no positive diagonal Q reaches; or a length whose
 * square overflows, where the library raises OverflowError); q and r are then not all
 * written. */
int qf_tuned_weights(const qf_vehicle *p, const double *targets, int rotor_limits,
                     double *q, double *r, char *msg, size_t size);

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
/* A rotor square within this fraction of w_max^2 outside [0, w_max^2] counts as inside
 * (quad_fmu.rotor_map.ENVELOPE_TOLERANCE). */
#define QF_ENVELOPE_TOLERANCE 1e-9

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
/* "name=v, ..." for the three entries of x (12) of largest magnitude, largest first,
 * those that are 0 left out if skip_zeros (the overflow messages name the state a
 * refused step started from). */
void qf_largest_entries(const double *x, const char *const *names, int skip_zeros,
                        char *out, size_t size);

/* ---- controller: quad_fmu.controller --------------------------------------------------
 * One step is the pipeline linearize -> F test -> steady state -> Riccati gain ->
 * (reference governor) -> control law -> rotor limits (qf_controller_step in
 * model.c, each stage a function). The additions beyond the paper (docs section
 * 12: feedforward, disturbance observer, integral action, thrust floor, priority
 * limiter, reference governor) are the parameters of qf_additions, each off by
 * default; with all of them off the step is the paper's. */
typedef struct {
    double cond_F, riccati_residual, worst_riccati_residual;
    int64_t steps, saturated, singular_F, riccati_failed;  /* fixed width: portable states */
} qf_diagnostics;

/* RecedingHorizonController's fields delta .. step_rate_psi (same defaults). */
typedef struct {
    double delta;               /* sampling period [s] the additions assume */
    int feedforward;            /* reference feedforward */
    double step_threshold;      /* per-sample jump the differentiator takes as a step */
    double observer_gain;       /* disturbance observer gain in [0, 1] (0: off) */
    double integral_gain;       /* integral action [1/s] (0: off) */
    int computation_delay;      /* the observer's prediction applies the previous u */
    double thrust_floor;        /* linearization thrust >= thrust_floor m g */
    int limiter;                /* priority limiter instead of per-rotor clipping */
    int governor;               /* reference governor (acts with rotor limits only) */
    double governor_horizon;    /* its prediction horizon [s] */
    int governor_points;        /* its sampled times */
    double step_rate_x, step_rate_y, step_rate_z, step_rate_psi;
                                /* step shaper's rates [1/s] (0: off; no rotor limits) */
} qf_additions;

#define QF_DEFAULT_STEP_THRESHOLD 0.05
/* governor.GOVERNOR_POINTS_MAX: a step costs O(points), so more would stall the host */
#define QF_GOVERNOR_POINTS_MAX 10000

/* The defaults: every addition off (the paper's controller). */
void qf_additions_defaults(qf_additions *a);
/* 0 if a obeys RecedingHorizonController.__post_init__'s rules (and those of
 * ReferenceDifferentiator), else -1 with the same message. */
int qf_additions_check(const qf_additions *a, char *msg, size_t size);
/* The same with the controller's tau_motor (finite and >= 0), checked where
 * __post_init__ checks it (after integral_gain): the first rule broken is the library's. */
int qf_parameters_check(const qf_additions *a, double tau_motor, char *msg, size_t size);
/* True if some addition changing the step is on, the step shaper aside (it acts only
 * without rotor limits: RecedingHorizonController.additions is this or the shaper). */
int qf_additions_on(const qf_additions *a);
/* quad_fmu.step_shaper.ORDER: first-order lags of a shaped step; STEP_RATE_MAX [1/s]. */
#define QF_SHAPER_ORDER 4
#define QF_STEP_RATE_MAX 1e4

/* quad_fmu.rotor_map.desaturate: the priority limiter. Minv_num is M^-1 by LU (as
 * np.linalg.inv), w_max the four limits; u_out producible by rotors in [0, w_max]. */
void qf_desaturate(const double *M, const double *Minv_num, const double *w_max,
                   double b, const double *u, double *u_out);
/* quad_fmu.governor.largest_fraction over one constraint set, streamed: see model.c. */
double qf_largest_fraction(int count, const double *a, const double *b, const double *top);
/* quad_fmu.governor.closed_loop_transition: exp((A - B K) h), n x n, m inputs. */
void qf_closed_loop_transition(int n, int m, const double *A, const double *B,
                               const double *K, double h, double *Phi);

typedef struct {
    /* parameters */
    qf_vehicle p;
    int model, literal, rotor_limits;
    double w_max[QF_NU];
    double cond_max;
    double M[16], Minv[16], Minv_num[16];
    qf_additions add;
    double tau_motor;           /* the motors' time constant [s] the observer's prediction
                                 * assumes with rotor limits (0: none; set it with
                                 * qf_controller_set_tau_motor) */
    /* state */
    qf_riccati riccati;
    double u[QF_NU], w[QF_NU];
    int status;
    qf_diagnostics diag;
    /* the additions' state (ReferenceDifferentiator, observer, integrator, governor) */
    int have_prev;                                  /* differentiator: a sample seen */
    double ref_prev[QF_NY], ref_rate[QF_NY];
    int ref_rate_valid[QF_NY];
    double d_hat[QF_NX];                            /* disturbance estimate (rate rows) */
    int have_prediction;
    double prediction[QF_NX];                       /* x_hat_(k+1) */
    int have_measured;
    double measured[QF_NX];                         /* the last measurement (observer) */
    double xi[QF_NY];                               /* integral-action state */
    int have_r_c;
    double r_c[QF_NY];                              /* the governor's reference */
    double kappa;                                   /* the governor's last fraction */
    int have_shaper_prev;                           /* step shaper: a sample seen */
    double shaper_prev[QF_NY];
    double shaper_z[QF_NY][QF_SHAPER_ORDER];        /* per output, the chain's states */
    /* the step shaper's rates and its transition's entries exp(-x) x^k / k! */
    double shaper_rate[QF_NY], shaper_c[QF_NY][QF_SHAPER_ORDER];
    double w_hat[QF_NU];        /* the motors' speeds as the controller models them */
    /* the last step's intermediate results (for tests and diagnostics) */
    double x_s[QF_NX], u_s[QF_NU];
    int method;
} qf_controller;

/* q (12) and r (4): the diagonals of Q and R; add: the additions (NULL: all off,
 * else checked by the caller with qf_additions_check). 0, or -1 (bad sizes/R). */
int qf_controller_init(qf_controller *c, const qf_vehicle *p, int model, const double *q,
                       const double *r, int rotor_limits, const double *w_max, int literal,
                       double cond_max, int warm_start, const qf_additions *add);
/* Same, with full Q (12 x 12) and R (4 x 4) matrices. */
int qf_controller_init_full(qf_controller *c, const qf_vehicle *p, int model, const double *Q,
                            const double *R, int rotor_limits, const double *w_max,
                            int literal, double cond_max, int warm_start,
                            const qf_additions *add);
void qf_controller_reset(qf_controller *c);
/* RecedingHorizonController's tau_motor (0 after qf_controller_init*; checked by the caller
 * with qf_parameters_check). With rotor limits and tau_motor > 0 the observer's prediction
 * applies the mean over delta of what rotors lagging from w_hat toward the command produce
 * (RecedingHorizonController._lagged_input), and a held step moves w_hat on. */
void qf_controller_set_tau_motor(qf_controller *c, double tau_motor);
/* One control step from the measured x (12) and the reference y_ref (4), both
 * finite (the caller checks). Returns the status; c->u, c->w hold the control. */
int qf_controller_step(qf_controller *c, const double *x, const double *y_ref);
/* The same with the reference's velocity y_rate (4) and acceleration y_accel (4)
 * from the host, both finite, used by the feedforward instead of the backward
 * differences (RecedingHorizonController.step's y_ref_rate, y_ref_accel); y_rate
 * NULL: the differences; y_accel NULL: acceleration 0. */
int qf_controller_step_rates(qf_controller *c, const double *x, const double *y_ref,
                             const double *y_rate, const double *y_accel);
int64_t qf_controller_held(const qf_controller *c);
/* RecedingHorizonController.check_step_size: 0 if steps of h seconds suit the additions
 * on (differences: the feedforward differences the reference), else -1 with the same
 * message. */
#define QF_PERIOD_TOLERANCE 1e-6
int qf_check_step_size(const qf_controller *c, double h, int differences, char *msg,
                       size_t size);

#endif
