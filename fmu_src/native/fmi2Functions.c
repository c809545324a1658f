/* The FMI 2.0 co-simulation interface of both quad-fmu native FMUs.
 *
 * One file for QuadrotorPlant and RHCController: config.h (generated from the
 * variable table by quad_fmu.fmi.native.config_header) says which model this
 * FMU is (QF_ROLE_PLANT or QF_ROLE_CONTROLLER) and holds its variables. The
 * rules are those of the pythonfmu slaves (fmu_src/slave_base.py):
 *
 * - values live in one array indexed by value reference; parameters are applied
 *   by fmi2ExitInitializationMode, which checks them with the rules of
 *   build_plant / build_controller and VehicleParams (fmi2Error naming the
 *   parameter and the rule) and, with the controller's tuned_weights true,
 *   computes its Q and R (qf_tuned_weights); after it they are fixed (setting one:
 *   fmi2Error);
 * - the state machine of FMI 2.0 co-simulation (section 4.2.4): every call is taken
 *   only in the states the standard allows it in (Instantiated, InitializationMode,
 *   StepComplete, Terminated), otherwise fmi2Error naming the call and the state; an
 *   fmi2Error leaves the instance in the state it was in (the standard lets a host
 *   only reset, free, restore or read it then; the FMU keeps answering the other
 *   calls by the same rules);
 * - the FMU keeps its own clock: fmi2ExitInitializationMode sets it to the
 *   startTime of fmi2SetupExperiment, each step must start where the last one ended
 *   (currentCommunicationPoint equal to the FMU's time within a millionth of the
 *   step: a gap, or a step back without fmi2SetFMUstate, is fmi2Error) and may not
 *   pass a defined stopTime;
 * - fmi2DoStep refuses a non-finite input or step size and a step the plant
 *   cannot take (fmi2Error, naming the variable), leaving the state as it was;
 * - all state is in one instance struct (allocated by fmi2Instantiate, freed by
 *   fmi2FreeInstance); an FMU state is a copy of its qf_state part (with the state
 *   machine's state and the clock), and its serialization those bytes behind a header
 *   (same build; one layout on every platform) that carries their checksum: bytes
 *   changed on the way back are refused, never read.
 * Every refused call logs through the host's logger and returns fmi2Error; the
 * instance stays in its state (fmi2Reset and fmi2FreeInstance work in every state,
 * fmi2Terminate in StepComplete).
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "config.h"
#include "model.h"

#if !defined(QF_ROLE_PLANT) && !defined(QF_ROLE_CONTROLLER)
#error "config.h must define QF_ROLE_PLANT or QF_ROLE_CONTROLLER"
#endif

#define QF_MSG 1024

/* The states of the FMI 2.0 co-simulation state machine a call can find an instance in
 * (StepInProgress, StepFailed and StepCanceled never arise: steps are synchronous and
 * a refused step leaves the instance in StepComplete). */
enum { QF_INSTANTIATED, QF_INITIALIZATION_MODE, QF_STEP_COMPLETE, QF_TERMINATED, QF_PHASES };
static const char *const QF_PHASE_NAMES[QF_PHASES] = {
    "Instantiated", "InitializationMode", "StepComplete", "Terminated"};
#define IN(phase) (1u << (phase))
#define QF_READABLE (IN(QF_INITIALIZATION_MODE) | IN(QF_STEP_COMPLETE) | IN(QF_TERMINATED))
#define QF_SETTABLE (IN(QF_INSTANTIATED) | IN(QF_INITIALIZATION_MODE) | IN(QF_STEP_COMPLETE))
#define QF_SERIAL_MAGIC 0x554d4651u /* "QFMU" */
#define QF_SERIAL_VERSION 7u      /* 7: fixed-width counters, one layout on every platform */

/* Everything an FMU state holds; tag (QF_STATE_TAG) first, so that a state of
 * another FMU handed to fmi2SetFMUstate is recognized and refused. */
typedef struct {
    unsigned tag;
    double values[QF_N_VARIABLES];
    int phase;                  /* QF_INSTANTIATED .. QF_TERMINATED */
    double time;                /* the FMU's clock: where the next step starts */
#ifdef QF_ROLE_PLANT
    qf_plant core;
#else
    qf_controller core;
#endif
} qf_state;

#ifdef QF_ROLE_PLANT
#define QF_STATE_TAG (0x51465000u ^ (unsigned)sizeof(qf_state))   /* "QFP" */
#else
#define QF_STATE_TAG (0x51464300u ^ (unsigned)sizeof(qf_state))   /* "QFC" */
#endif

typedef struct {
    unsigned magic, version, size, n_variables;
    char model[16];
    unsigned long long checksum;    /* checksum() of the qf_state bytes behind it */
} qf_serial_header;

typedef struct {
    fmi2CallbackFunctions cb;
    char *instance_name;
    char *resource_path;
    unsigned log_mask;          /* bit k: QF_LOG_CATEGORIES[k] is logged */
    double start_time, stop_time;   /* fmi2SetupExperiment's */
    int stop_defined;
    qf_state s;
} qf_instance;

/* ---- logging -------------------------------------------------------------------------- */

/* Every category on; with loggingOn false at instantiation, all but the debug messages. */
#define QF_LOG_EVERY ((1u << QF_N_LOG_CATEGORIES) - 1u)
#define QF_LOG_DEFAULT (QF_LOG_EVERY & ~(1u << QF_LOG_ALL))

static int log_category_index(const char *name)
{
    for (int k = 0; k < QF_N_LOG_CATEGORIES; ++k)
        if (strcmp(QF_LOG_CATEGORIES[k], name) == 0) return k;
    return -1;
}

/* The category of a message of this status: logStatus<status>, logAll for OK. */
static int log_category_of(fmi2Status status)
{
    static const char *const NAMES[] = {"logAll", "logStatusWarning", "logStatusDiscard",
                                        "logStatusError", "logStatusFatal"};
    int k = (unsigned)status < 5u ? log_category_index(NAMES[status]) : -1;
    return k < 0 ? QF_LOG_ALL : k;
}

/* A message of status Error or Fatal always reaches the logger (it says why a call
 * failed); the others if their category or logAll is on. */
static void log_msg(const qf_instance *inst, fmi2Status status, const char *fmt, ...)
{
    char msg[QF_MSG];
    va_list ap;
    if (inst == NULL || inst->cb.logger == NULL) return;
    int category = log_category_of(status);
    if (status != fmi2Error && status != fmi2Fatal
            && !(inst->log_mask & ((1u << category) | (1u << QF_LOG_ALL)))) return;
    char escaped[2 * QF_MSG];
    size_t k = 0;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    /* The message is the format itself ('%' doubled), with no arguments: hosts such
     * as FMPy cannot pass variadic arguments on to their own logger. */
    for (const char *p = msg; *p && k + 2 < sizeof escaped; ++p) {
        if (*p == '%') escaped[k++] = '%';
        escaped[k++] = *p;
    }
    escaped[k] = '\0';
    inst->cb.logger(inst->cb.componentEnvironment, inst->instance_name, status,
                    QF_LOG_CATEGORIES[category], escaped);
}

static char *copy_string(const char *text)
{
    size_t n = strlen(text) + 1;
    char *out = malloc(n);
    if (out != NULL) memcpy(out, text, n);
    return out;
}

/* file:/path, file:///path, file://localhost/path -> path, percent-decoded. */
static char *resource_path(const char *uri)
{
    const char *p;
    if (uri == NULL) return NULL;
    if (strncmp(uri, "file:///", 8) == 0) p = uri + 7;
    else if (strncmp(uri, "file://localhost/", 17) == 0) p = uri + 16;
    else if (strncmp(uri, "file:/", 6) == 0) p = uri + 5;
    else return NULL;
#ifdef _WIN32
    if (p[0] == '/' && p[1] != '\0' && p[2] == ':') ++p;   /* /C:/... -> C:/... */
#endif
    char *out = malloc(strlen(p) + 1), *q = out;
    if (out == NULL) return NULL;
    while (*p) {
        if (p[0] == '%' && p[1] && p[2]) {
            char hex[3] = {p[1], p[2], 0};
            *q++ = (char)strtol(hex, NULL, 16);
            p += 3;
        } else {
            *q++ = *p++;
        }
    }
    *q = '\0';
    return out;
}

/* ---- the model behind the variables ----------------------------------------------------- */

static const fmi2ValueReference STATE_VR[QF_NX] = {
    VR_x, VR_x_dot, VR_y, VR_y_dot, VR_z, VR_z_dot, VR_phi, VR_phi_dot, VR_theta,
    VR_theta_dot, VR_psi, VR_psi_dot};

static void vehicle(const double *v, qf_vehicle *p)
{
    p->b = v[VR_b]; p->l = v[VR_l]; p->d = v[VR_d]; p->m = v[VR_m]; p->g = v[VR_g];
    p->Ix = v[VR_Ix]; p->Iy = v[VR_Iy]; p->Iz = v[VR_Iz]; p->w_max = v[VR_w_max];
}

/* SlaveBase._check_finite, then the model's rules, then SlaveBase._check_bounds. */
static int check_finite(const double *v, char *msg, size_t size)
{
    for (int i = 0; i < QF_N_VARIABLES; ++i) {
        const qf_variable *var = &QF_VARIABLES[i];
        if (var->causality == QF_PARAMETER && var->type != QF_BOOLEAN && !isfinite(v[i])) {
            snprintf(msg, size, "%s must be finite, got %.17g", var->name, v[i]);
            return -1;
        }
    }
    return 0;
}

static int check_bounds(const double *v, char *msg, size_t size)
{
    for (int i = 0; i < QF_N_VARIABLES; ++i) {
        const qf_variable *var = &QF_VARIABLES[i];
        if (var->causality != QF_PARAMETER || var->type == QF_BOOLEAN) continue;
        if (var->has_min && v[i] < var->min) {
            snprintf(msg, size, "%s must be >= %.17g, got %.17g", var->name, var->min, v[i]);
            return -1;
        }
        if (var->has_max && v[i] > var->max) {
            snprintf(msg, size, "%s must be <= %.17g, got %.17g", var->name, var->max, v[i]);
            return -1;
        }
    }
    return 0;
}

#ifdef QF_ROLE_PLANT

static const fmi2ValueReference FRACTION_VR[4] = {
    VR_rotor_fraction1, VR_rotor_fraction2, VR_rotor_fraction3, VR_rotor_fraction4};
static const fmi2ValueReference START_VR[QF_NX] = {
    VR_x_start, VR_x_dot_start, VR_y_start, VR_y_dot_start, VR_z_start, VR_z_dot_start,
    VR_phi_start, VR_phi_dot_start, VR_theta_start, VR_theta_dot_start, VR_psi_start,
    VR_psi_dot_start};
static const fmi2ValueReference REAL_INPUT_VR[7] = {
    VR_u1, VR_u2, VR_u3, VR_u4, VR_Fx_ext, VR_Fy_ext, VR_Fz_ext};
#define N_REAL_INPUTS 7

/* quad_fmu.fmi.slaves.variables.build_plant */
static int build(qf_state *s, char *msg, size_t size)
{
    const double *v = s->values;
    qf_vehicle p;
    double w_max[4], x0[QF_NX];
    if (check_finite(v, msg, size)) return -1;
    vehicle(v, &p);
    if (qf_vehicle_check(&p, msg, size)) return -1;
    for (int i = 0; i < 4; ++i) {
        double f = v[FRACTION_VR[i]];
        if (!(f > 0.0 && f <= 1.0)) {
            snprintf(msg, size, "%s must be in (0, 1], got %.17g",
                     QF_VARIABLES[FRACTION_VR[i]].name, f);
            return -1;
        }
        w_max[i] = p.w_max * f;
        if (!(isfinite(w_max[i]) && w_max[i] > 0.0)) {
            snprintf(msg, size, "w_max * %s must be positive and finite, got %.17g",
                     QF_VARIABLES[FRACTION_VR[i]].name, w_max[i]);
            return -1;
        }
    }
    if (!(isfinite(v[VR_tau_motor]) && v[VR_tau_motor] >= 0.0)) {
        snprintf(msg, size, "tau_motor must be finite and >= 0, got %.17g", v[VR_tau_motor]);
        return -1;
    }
    if (!(isfinite(v[VR_max_step]) && v[VR_max_step] > 0.0)) {
        snprintf(msg, size, "max_step must be positive and finite, got %.17g", v[VR_max_step]);
        return -1;
    }
    if (check_bounds(v, msg, size)) return -1;
    for (int i = 0; i < QF_NX; ++i) x0[i] = v[START_VR[i]];
    qf_plant_init(&s->core, &p, v[VR_rotor_limits] != 0.0, v[VR_tau_motor], w_max, x0,
                  v[VR_max_step]);
    return 0;
}

static void publish(qf_state *s)
{
    static const fmi2ValueReference W_VR[4] = {VR_w1, VR_w2, VR_w3, VR_w4};
    for (int i = 0; i < QF_NX; ++i) s->values[STATE_VR[i]] = s->core.x[i];
    for (int i = 0; i < 4; ++i) s->values[W_VR[i]] = s->core.w[i];
}

static int step(qf_state *s, double h, char *msg, size_t size)
{
    double u[4] = {s->values[VR_u1], s->values[VR_u2], s->values[VR_u3], s->values[VR_u4]};
    double force[3] = {s->values[VR_Fx_ext], s->values[VR_Fy_ext], s->values[VR_Fz_ext]};
    qf_plant saved = s->core;
    qf_plant_set_input(&s->core, u, force);
    if (qf_plant_advance(&s->core, h, msg, size) != 0) {
        s->core = saved;               /* the refused step leaves the state as it was */
        int at_start = 0, moved = 0;
        for (int i = 0; i < QF_NX; ++i) {
            at_start |= s->core.x0[i] != 0.0;
            moved |= s->core.x[i] != s->core.x0[i];
        }
        if (at_start && !moved) {
            /* Still at the initial state: name the parameters that set its largest entries. */
            const char *names[QF_NX];
            for (int i = 0; i < QF_NX; ++i) names[i] = QF_VARIABLES[START_VR[i]].name;
            char start[256];
            qf_largest_entries(s->core.x0, names, 0, start, sizeof start);
            size_t len = strlen(msg);
            snprintf(msg + len, size - len, " (the initial state: %s)", start);
        }
        return -1;
    }
    return 0;
}

#else /* QF_ROLE_CONTROLLER */

static const fmi2ValueReference Q_VR[QF_NX] = {
    VR_q1, VR_q2, VR_q3, VR_q4, VR_q5, VR_q6, VR_q7, VR_q8, VR_q9, VR_q10, VR_q11, VR_q12};
static const fmi2ValueReference R_VR[QF_NU] = {VR_r1, VR_r2, VR_r3, VR_r4};
static const fmi2ValueReference REAL_INPUT_VR[24] = {
    VR_x, VR_x_dot, VR_y, VR_y_dot, VR_z, VR_z_dot, VR_phi, VR_phi_dot, VR_theta,
    VR_theta_dot, VR_psi, VR_psi_dot, VR_x_ref, VR_y_ref, VR_z_ref, VR_psi_ref,
    VR_x_ref_dot, VR_y_ref_dot, VR_z_ref_dot, VR_psi_ref_dot,
    VR_x_ref_ddot, VR_y_ref_ddot, VR_z_ref_ddot, VR_psi_ref_ddot};
#define N_REAL_INPUTS 24
static const fmi2ValueReference RATE_VR[QF_NY] = {
    VR_x_ref_dot, VR_y_ref_dot, VR_z_ref_dot, VR_psi_ref_dot};
static const fmi2ValueReference ACCEL_VR[QF_NY] = {
    VR_x_ref_ddot, VR_y_ref_ddot, VR_z_ref_ddot, VR_psi_ref_ddot};

/* The design parameters of the tuned weights, in the order of model.h's QF_W_XY .. */
static const fmi2ValueReference TUNING_VR[QF_N_TUNING] = {
    VR_w_xy, VR_zeta_xy, VR_attitude_ratio, VR_w_z, VR_zeta_z, VR_w_psi, VR_zeta_psi,
    VR_tilt_length, VR_yaw_length, VR_authority_angle};

/* quad_fmu.fmi.slaves.variables.tuned_diagonals: q and r of the vehicle p and the design
 * parameters, with its messages. */
static int tuned_diagonals(const double *v, const qf_vehicle *p, double *q, double *r,
                           char *msg, size_t size)
{
    double targets[QF_N_TUNING];
    char why[QF_MSG / 2];                  /* room for the prefix in msg */
    for (int i = 0; i < QF_N_TUNING; ++i) targets[i] = v[TUNING_VR[i]];
    if (qf_tuned_weights(p, targets, v[VR_rotor_limits] != 0.0, q, r, why, sizeof why) != 0) {
        snprintf(msg, size, "tuned_weights: %s", why);
        return -1;
    }
    for (int i = 0; i < QF_NX + QF_NU; ++i) {
        double w = i < QF_NX ? q[i] : r[i - QF_NX];
        fmi2ValueReference vr = i < QF_NX ? Q_VR[i] : R_VR[i - QF_NX];
        if (!(isfinite(w) && w > 0.0)) {
            snprintf(msg, size, "tuned_weights: %s comes out as %.17g, not positive and "
                     "finite: the vehicle (m, Ix, Iy, Iz, g) and the design parameters are "
                     "out of range together", QF_VARIABLES[vr].name, w);
            return -1;
        }
    }
    return 0;
}

/* quad_fmu.fmi.slaves.variables.build_controller (tau_motor: the controller's model of
 * the motors, set once the controller is set up) */
static int build(qf_state *s, char *msg, size_t size)
{
    const double *v = s->values;
    qf_vehicle p;
    double q[QF_NX], r[QF_NU], w_max[4];
    int tuned = v[VR_tuned_weights] != 0.0;
    if (check_finite(v, msg, size)) return -1;
    if (!tuned) {                   /* else q1 .. r4 are not used */
        for (int i = 0; i < QF_NX; ++i) {
            q[i] = v[Q_VR[i]];
            if (!(q[i] > 0.0)) {
                snprintf(msg, size, "%s must be positive, got %.17g",
                         QF_VARIABLES[Q_VR[i]].name, q[i]);
                return -1;
            }
        }
        for (int i = 0; i < QF_NU; ++i) {
            r[i] = v[R_VR[i]];
            if (!(r[i] > 0.0)) {
                snprintf(msg, size, "%s must be positive, got %.17g",
                         QF_VARIABLES[R_VR[i]].name, r[i]);
                return -1;
            }
        }
    }
    int model = (int)v[VR_linear_model];
    if (model != QF_BL1 && model != QF_BL2 && model != QF_SDC) {
        snprintf(msg, size, "linear_model must be one of 1 = BL1, 2 = BL2, 3 = SDC, got %d", model);
        return -1;
    }
    vehicle(v, &p);
    if (qf_vehicle_check(&p, msg, size)) return -1;
    /* with tuned_weights, Q and R from the controller's own vehicle */
    if (tuned && tuned_diagonals(v, &p, q, r, msg, size)) return -1;
    int literal = v[VR_literal] != 0.0;
    if (literal && model != QF_BL1) {
        snprintf(msg, size, "literal applies to model BL1 only (linear_model = %d)", model);
        return -1;
    }
    /* RecedingHorizonController.__post_init__'s rules for the additions */
    qf_additions add;
    memset(&add, 0, sizeof add);        /* its padding is copied into the state */
    add.delta = v[VR_delta];
    add.feedforward = v[VR_feedforward] != 0.0;
    add.step_threshold = v[VR_step_threshold];
    add.observer_gain = v[VR_observer_gain];
    add.integral_gain = v[VR_integral_gain];
    add.computation_delay = v[VR_computation_delay] != 0.0;
    add.thrust_floor = v[VR_thrust_floor];
    add.limiter = v[VR_limiter] != 0.0;
    add.governor = v[VR_governor] != 0.0;
    add.governor_horizon = v[VR_governor_horizon];
    add.governor_points = (int)v[VR_governor_points];
    add.step_rate_x = v[VR_step_rate_x];
    add.step_rate_y = v[VR_step_rate_y];
    add.step_rate_z = v[VR_step_rate_z];
    add.step_rate_psi = v[VR_step_rate_psi];
    if (qf_parameters_check(&add, v[VR_tau_motor], msg, size)) return -1;
    if (check_bounds(v, msg, size)) return -1;
    for (int i = 0; i < 4; ++i) w_max[i] = p.w_max;
    if (qf_controller_init(&s->core, &p, model, q, r, v[VR_rotor_limits] != 0.0, w_max,
                           literal, 1e12, 1, &add) != 0) {
        snprintf(msg, size, "the controller could not be set up (R not invertible)");
        return -1;
    }
    qf_controller_set_tau_motor(&s->core, v[VR_tau_motor]);
    return 0;
}

static void publish(qf_state *s)
{
    static const fmi2ValueReference U_VR[4] = {VR_u1, VR_u2, VR_u3, VR_u4};
    static const fmi2ValueReference W_VR[4] = {VR_w1, VR_w2, VR_w3, VR_w4};
    for (int i = 0; i < 4; ++i) {
        s->values[U_VR[i]] = s->core.u[i];
        s->values[W_VR[i]] = s->core.w[i];
    }
    s->values[VR_status] = s->core.status;
    s->values[VR_held_steps] = (double)qf_controller_held(&s->core);
}

static int step(qf_state *s, double h, char *msg, size_t size)
{
    double x[QF_NX], y_ref[QF_NY] = {s->values[VR_x_ref], s->values[VR_y_ref],
                                     s->values[VR_z_ref], s->values[VR_psi_ref]};
    int differences = s->values[VR_reference_derivatives] == 0.0;
    if (qf_check_step_size(&s->core, h, differences, msg, size) != 0) return -1;
    for (int i = 0; i < QF_NX; ++i) x[i] = s->values[STATE_VR[i]];
    if (!differences) {
        double rate[QF_NY], accel[QF_NY];
        for (int i = 0; i < QF_NY; ++i) {
            rate[i] = s->values[RATE_VR[i]];
            accel[i] = s->values[ACCEL_VR[i]];
        }
        qf_controller_step_rates(&s->core, x, y_ref, rate, accel);
    } else {
        qf_controller_step(&s->core, x, y_ref);
    }
    return 0;
}

#endif

/* Back to the state after fmi2Instantiate: start values, default model, not initialized. */
static int reset_state(qf_instance *inst)
{
    char msg[QF_MSG];
    inst->s.tag = QF_STATE_TAG;
    for (int i = 0; i < QF_N_VARIABLES; ++i) inst->s.values[i] = QF_VARIABLES[i].start;
    inst->s.phase = QF_INSTANTIATED;
    inst->s.time = 0.0;
    inst->start_time = inst->stop_time = 0.0;
    inst->stop_defined = 0;
    if (build(&inst->s, msg, sizeof msg) != 0) {
        log_msg(inst, fmi2Error, "default parameters rejected: %s", msg);
        return -1;
    }
    publish(&inst->s);
    return 0;
}

/* 1 if the instance is in one of the states ``phases`` (IN(..) bits), else 0 with the
 * fmi2Error logged: the call, the state it found and the states that allow it. */
static int allowed(const qf_instance *inst, const char *fn, unsigned phases)
{
    char list[128] = "";
    if (phases & IN(inst->s.phase)) return 1;
    for (int k = 0; k < QF_PHASES; ++k)
        if (phases & IN(k)) {
            if (list[0] != '\0') strncat(list, ", ", sizeof list - strlen(list) - 1);
            strncat(list, QF_PHASE_NAMES[k], sizeof list - strlen(list) - 1);
        }
    log_msg(inst, fmi2Error, "%s is not allowed in the state %s (FMI 2.0 co-simulation; "
            "allowed in %s)", fn, QF_PHASE_NAMES[inst->s.phase], list);
    return 0;
}

/* ---- FMI 2.0: common functions ---------------------------------------------------------- */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    qf_instance *inst = c;
    unsigned listed = 0;
    if (inst == NULL) return fmi2Error;
    if (nCategories > 0 && categories == NULL) {
        log_msg(inst, fmi2Error, "fmi2SetDebugLogging: %lu categories and no array of them; "
                "logging unchanged", (unsigned long)nCategories);
        return fmi2Error;
    }
    for (size_t i = 0; i < nCategories; ++i) {
        int k = categories[i] == NULL ? -1 : log_category_index(categories[i]);
        if (k < 0) {
            log_msg(inst, fmi2Error, "fmi2SetDebugLogging: log category %lu (%s) is not one "
                    "of %s; logging unchanged", (unsigned long)i,
                    categories[i] == NULL ? "NULL" : categories[i], QF_LOG_CATEGORY_LIST);
            return fmi2Error;
        }
        listed |= 1u << k;
    }
    if (nCategories == 0)
        inst->log_mask = loggingOn ? QF_LOG_EVERY : 0u;
    else if (loggingOn)
        inst->log_mask = listed;            /* only these */
    else
        inst->log_mask &= ~listed;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn)
{
    qf_instance tmp, *inst;
    (void)visible;
    memset(&tmp, 0, sizeof tmp);
    if (functions != NULL) tmp.cb = *functions;
    tmp.instance_name = (char *)(instanceName ? instanceName : "?");
    if (fmuType != fmi2CoSimulation) {
        log_msg(&tmp, fmi2Error, "fmi2Instantiate: %s supports co-simulation only",
                QF_MODEL_IDENTIFIER);
        return NULL;
    }
    if (QF_GUID[0] != '\0' && (fmuGUID == NULL || strcmp(fmuGUID, QF_GUID) != 0)) {
        log_msg(&tmp, fmi2Error, "fmi2Instantiate: GUID %s is not this build's %s",
                fmuGUID ? fmuGUID : "(null)", QF_GUID);
        return NULL;
    }
    inst = calloc(1, sizeof *inst);
    if (inst == NULL) {
        log_msg(&tmp, fmi2Error, "fmi2Instantiate: out of memory");
        return NULL;
    }
    inst->cb = tmp.cb;
    inst->log_mask = loggingOn ? QF_LOG_EVERY : QF_LOG_DEFAULT;
    inst->instance_name = copy_string(instanceName ? instanceName : QF_MODEL_IDENTIFIER);
    inst->resource_path = resource_path(fmuResourceLocation);
    if (inst->instance_name == NULL || reset_state(inst) != 0) {
        free(inst->instance_name);
        free(inst->resource_path);
        free(inst);
        return NULL;
    }
    if (fmuResourceLocation != NULL && inst->resource_path == NULL)
        log_msg(inst, fmi2Warning, "resource location %s is not a file: URI (unused)",
                fmuResourceLocation);
    return inst;
}

void fmi2FreeInstance(fmi2Component c)
{
    qf_instance *inst = c;
    if (inst == NULL) return;
    free(inst->instance_name);
    free(inst->resource_path);
    free(inst);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    qf_instance *inst = c;
    (void)toleranceDefined; (void)tolerance;        /* fixed-step: no tolerance to keep */
    if (inst == NULL) return fmi2Error;
    if (!allowed(inst, "fmi2SetupExperiment", IN(QF_INSTANTIATED))) return fmi2Error;
    if (!isfinite(startTime)) {
        log_msg(inst, fmi2Error, "fmi2SetupExperiment: startTime must be finite, got %.17g",
                startTime);
        return fmi2Error;
    }
    if (stopTimeDefined && !(isfinite(stopTime) && stopTime >= startTime)) {
        log_msg(inst, fmi2Error, "fmi2SetupExperiment: stopTime must be finite and >= "
                "startTime = %.17g, got %.17g", startTime, stopTime);
        return fmi2Error;
    }
    inst->start_time = startTime;
    inst->stop_defined = stopTimeDefined != fmi2False;
    inst->stop_time = inst->stop_defined ? stopTime : 0.0;
    return fmi2OK;
}

/* A call that only moves the state machine from the states ``from`` to ``to``. */
static fmi2Status transition(fmi2Component c, const char *fn, unsigned from, int to)
{
    qf_instance *inst = c;
    if (inst == NULL) return fmi2Error;
    if (!allowed(inst, fn, from)) return fmi2Error;
    inst->s.phase = to;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    return transition(c, "fmi2EnterInitializationMode", IN(QF_INSTANTIATED),
                      QF_INITIALIZATION_MODE);
}

/* A refused initialization stays in InitializationMode: the parameters it names can be
 * set again and fmi2ExitInitializationMode called again (or the instance reset). */
fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    qf_instance *inst = c;
    char msg[QF_MSG];
    if (inst == NULL) return fmi2Error;
    if (!allowed(inst, "fmi2ExitInitializationMode", IN(QF_INITIALIZATION_MODE)))
        return fmi2Error;
    qf_state *s = &inst->s;
    if (build(s, msg, sizeof msg) != 0) {
        log_msg(inst, fmi2Error, "%s", msg);
        return fmi2Error;
    }
    publish(s);
    s->phase = QF_STEP_COMPLETE;
    s->time = inst->start_time;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    return transition(c, "fmi2Terminate", IN(QF_STEP_COMPLETE), QF_TERMINATED);
}

fmi2Status fmi2Reset(fmi2Component c)
{
    if (c == NULL) return fmi2Error;
    return reset_state(c) == 0 ? fmi2OK : fmi2Error;
}

/* ---- values --------------------------------------------------------------------------- */

static fmi2Status check_vr(qf_instance *inst, const char *fn, fmi2ValueReference vr, int type)
{
    static const char *const TYPES[] = {"Real", "Integer", "Boolean"};
    if (vr >= QF_N_VARIABLES) {
        log_msg(inst, fmi2Error, "%s: no variable has value reference %u", fn, (unsigned)vr);
        return fmi2Error;
    }
    if (QF_VARIABLES[vr].type != type) {
        log_msg(inst, fmi2Error, "%s: variable %s (value reference %u) is %s, not %s", fn,
                QF_VARIABLES[vr].name, (unsigned)vr, TYPES[QF_VARIABLES[vr].type],
                TYPES[type]);
        return fmi2Error;
    }
    return fmi2OK;
}

/* A value of an Integer variable as fmi2Integer, saturated (a counter past 2^31 - 1 reads
 * as 2^31 - 1, not as the undefined result of the cast). */
static fmi2Integer int_value(double v)
{
    if (!(v == v)) return 0;
    if (v >= 2147483647.0) return 2147483647;
    if (v <= -2147483648.0) return -2147483647 - 1;
    return (fmi2Integer)v;
}

static fmi2Status get_values(fmi2Component c, const char *fn, const fmi2ValueReference vr[],
                             size_t nvr, int type, fmi2Real *r, fmi2Integer *i, fmi2Boolean *b)
{
    qf_instance *inst = c;
    if (inst == NULL) return fmi2Error;
    if (!allowed(inst, fn, QF_READABLE)) return fmi2Error;
    if (nvr > 0 && (vr == NULL || (r == NULL && i == NULL && b == NULL))) {
        log_msg(inst, fmi2Error, "%s: null array", fn);
        return fmi2Error;
    }
    for (size_t k = 0; k < nvr; ++k) {
        if (check_vr(inst, fn, vr[k], type) != fmi2OK) return fmi2Error;
        double v = inst->s.values[vr[k]];
        if (r) r[k] = v;
        else if (i) i[k] = int_value(v);
        else b[k] = v != 0.0 ? fmi2True : fmi2False;
    }
    return fmi2OK;
}

static fmi2Status set_values(fmi2Component c, const char *fn, const fmi2ValueReference vr[],
                             size_t nvr, int type, const fmi2Real *r, const fmi2Integer *i,
                             const fmi2Boolean *b)
{
    qf_instance *inst = c;
    if (inst == NULL) return fmi2Error;
    if (!allowed(inst, fn, QF_SETTABLE)) return fmi2Error;
    if (nvr > 0 && (vr == NULL || (r == NULL && i == NULL && b == NULL))) {
        log_msg(inst, fmi2Error, "%s: null array", fn);
        return fmi2Error;
    }
    for (size_t k = 0; k < nvr; ++k) {
        if (check_vr(inst, fn, vr[k], type) != fmi2OK) return fmi2Error;
        const qf_variable *var = &QF_VARIABLES[vr[k]];
        double v = r ? r[k] : i ? (double)i[k] : (b[k] ? 1.0 : 0.0);
        if (var->causality == QF_OUTPUT) {
            log_msg(inst, fmi2Error, "%s: %s is an output and cannot be set", fn, var->name);
            return fmi2Error;
        }
        if (var->causality == QF_PARAMETER && inst->s.phase == QF_STEP_COMPLETE) {
            log_msg(inst, fmi2Error, "%s: parameter %s is fixed after initialization "
                    "(variability fixed); the value %.17g is refused", fn, var->name, v);
            return fmi2Error;
        }
        inst->s.values[vr[k]] = v;
    }
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[])
{ return get_values(c, "fmi2GetReal", vr, nvr, QF_REAL, value, NULL, NULL); }

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[])
{ return get_values(c, "fmi2GetInteger", vr, nvr, QF_INTEGER, NULL, value, NULL); }

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[])
{ return get_values(c, "fmi2GetBoolean", vr, nvr, QF_BOOLEAN, NULL, NULL, value); }

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[])
{
    (void)value;
    if (c == NULL) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    log_msg(c, fmi2Error, "fmi2GetString: no variable has value reference %u (no String "
            "variables)", vr ? (unsigned)vr[0] : 0u);
    return fmi2Error;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[])
{ return set_values(c, "fmi2SetReal", vr, nvr, QF_REAL, value, NULL, NULL); }

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[])
{ return set_values(c, "fmi2SetInteger", vr, nvr, QF_INTEGER, NULL, value, NULL); }

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[])
{ return set_values(c, "fmi2SetBoolean", vr, nvr, QF_BOOLEAN, NULL, NULL, value); }

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[])
{
    (void)value;
    if (c == NULL) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    log_msg(c, fmi2Error, "fmi2SetString: no variable has value reference %u (no String "
            "variables)", vr ? (unsigned)vr[0] : 0u);
    return fmi2Error;
}

/* ---- FMU state ------------------------------------------------------------------------ */

/* 1 if a state to overwrite or free is none (NULL) or one of this FMU's; else 0, logged
 * (another FMU's state is another size, which writing this one's into would overrun,
 * and its memory is that FMU's to free: its allocator may not be this one's). */
static int own_state(const qf_instance *inst, const char *fn, const void *state,
                     const char *what)
{
    if (state == NULL || ((const qf_state *)state)->tag == QF_STATE_TAG) return 1;
    log_msg(inst, fmi2Error, "%s: the state to %s is not a state of %s (from another "
            "FMU?); nothing done", fn, what, QF_MODEL_IDENTIFIER);
    return 0;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    qf_instance *inst = c;
    if (inst == NULL || FMUstate == NULL) return fmi2Error;
    if (!own_state(inst, "fmi2GetFMUstate", *FMUstate, "overwrite")) return fmi2Error;
    qf_state *copy = *FMUstate != NULL ? (qf_state *)*FMUstate : malloc(sizeof *copy);
    if (copy == NULL) {
        log_msg(inst, fmi2Error, "fmi2GetFMUstate: out of memory");
        return fmi2Error;
    }
    *copy = inst->s;
    *FMUstate = copy;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    qf_instance *inst = c;
    if (inst == NULL) return fmi2Error;
    if (FMUstate == NULL) {
        log_msg(inst, fmi2Error, "fmi2SetFMUstate: null state");
        return fmi2Error;
    }
    if (((const qf_state *)FMUstate)->tag != QF_STATE_TAG) {
        log_msg(inst, fmi2Error, "fmi2SetFMUstate: not a state of %s (from another FMU?); "
                "the instance is unchanged", QF_MODEL_IDENTIFIER);
        return fmi2Error;
    }
    inst->s = *(const qf_state *)FMUstate;
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    if (c == NULL) return fmi2Error;
    if (FMUstate != NULL) {
        if (!own_state(c, "fmi2FreeFMUstate", *FMUstate, "free")) return fmi2Error;
        free(*FMUstate);
        *FMUstate = NULL;
    }
    return fmi2OK;
}

/* FNV-1a (64 bits) of n bytes: a serialized state damaged on its way back (a file cut
 * short, a flipped bit) no longer matches the checksum written beside it. */
static unsigned long long checksum(const unsigned char *p, size_t n)
{
    unsigned long long h = 14695981039346656037ull;
    for (size_t k = 0; k < n; ++k) {
        h ^= p[k];
        h *= 1099511628211ull;
    }
    return h;
}

static void serial_header(qf_serial_header *h)
{
    memset(h, 0, sizeof *h);
    h->magic = QF_SERIAL_MAGIC;
    h->version = QF_SERIAL_VERSION;
    h->size = (unsigned)sizeof(qf_state);
    h->n_variables = QF_N_VARIABLES;
    strncpy(h->model, QF_MODEL_IDENTIFIER, sizeof h->model - 1);
}

/* The fields of a state that size its arrays and loops hold values this build can
 * make; else -1 with the field named. The checksum already refuses damaged bytes;
 * this keeps bytes written to match it from reaching memory out of bounds. */
static int state_sound(const qf_state *s, char *msg, size_t size)
{
    if (s->phase < QF_INSTANTIATED || s->phase >= QF_PHASES || !isfinite(s->time)) {
        snprintf(msg, size, "its state machine state is %d, its time %g", s->phase, s->time);
        return -1;
    }
#ifdef QF_ROLE_CONTROLLER
    const qf_riccati *r = &s->core.riccati;
    if (s->phase < QF_STEP_COMPLETE) return 0;  /* the core is built by initialization */
    if (r->n != QF_NX || r->m != QF_NU || r->have < 0 || r->have > QF_RICCATI_KEPT
            || r->max_iter < 1 || r->max_iter > 100) {
        snprintf(msg, size, "its Riccati solver has n = %d, m = %d, have = %d, max_iter = %d",
                 r->n, r->m, r->have, r->max_iter);
        return -1;
    }
    if (qf_parameters_check(&s->core.add, s->core.tau_motor, msg, size) != 0) return -1;
#endif
    return 0;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size)
{
    (void)FMUstate;
    if (c == NULL || size == NULL) return fmi2Error;
    *size = sizeof(qf_serial_header) + sizeof(qf_state);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate,
                                 fmi2Byte serializedState[], size_t size)
{
    qf_serial_header h;
    if (c == NULL || FMUstate == NULL || serializedState == NULL) return fmi2Error;
    if (size < sizeof h + sizeof(qf_state)) {
        log_msg(c, fmi2Error, "fmi2SerializeFMUstate: buffer of %lu bytes, %lu needed",
                (unsigned long)size, (unsigned long)(sizeof h + sizeof(qf_state)));
        return fmi2Error;
    }
    if (((const qf_state *)FMUstate)->tag != QF_STATE_TAG) {
        log_msg(c, fmi2Error, "fmi2SerializeFMUstate: not a state of %s (from another FMU?)",
                QF_MODEL_IDENTIFIER);
        return fmi2Error;
    }
    serial_header(&h);
    h.checksum = checksum((const unsigned char *)FMUstate, sizeof(qf_state));
    memcpy(serializedState, &h, sizeof h);
    memcpy(serializedState + sizeof h, FMUstate, sizeof(qf_state));
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[],
                                   size_t size, fmi2FMUstate *FMUstate)
{
    qf_serial_header h, expected;
    qf_state *state;
    char msg[QF_MSG];
    if (c == NULL || FMUstate == NULL) return fmi2Error;
    if (!own_state(c, "fmi2DeSerializeFMUstate", *FMUstate, "overwrite")) return fmi2Error;
    serial_header(&expected);
    if (serializedState == NULL || size != sizeof h + sizeof(qf_state)) {
        log_msg(c, fmi2Error, "fmi2DeSerializeFMUstate: %lu bytes are not a serialized state "
                "of this %s build (%lu bytes)", (unsigned long)size, QF_MODEL_IDENTIFIER,
                (unsigned long)(sizeof h + sizeof(qf_state)));
        return fmi2Error;
    }
    memcpy(&h, serializedState, sizeof h);
    expected.checksum = h.checksum;
    unsigned tag;
    memcpy(&tag, serializedState + sizeof h, sizeof tag);
    if (memcmp(&h, &expected, sizeof h) != 0 || tag != QF_STATE_TAG) {
        log_msg(c, fmi2Error, "fmi2DeSerializeFMUstate: not a serialized state of this %s "
                "build", QF_MODEL_IDENTIFIER);
        return fmi2Error;
    }
    if (checksum((const unsigned char *)serializedState + sizeof h, sizeof(qf_state))
            != h.checksum) {
        log_msg(c, fmi2Error, "fmi2DeSerializeFMUstate: the serialized state was changed "
                "after fmi2SerializeFMUstate wrote it (its checksum does not match); "
                "nothing restored");
        return fmi2Error;
    }
    state = malloc(sizeof *state);
    if (state == NULL) {
        log_msg(c, fmi2Error, "fmi2DeSerializeFMUstate: out of memory");
        return fmi2Error;
    }
    memcpy(state, serializedState + sizeof h, sizeof *state);
    if (state_sound(state, msg, sizeof msg) != 0) {
        log_msg(c, fmi2Error, "fmi2DeSerializeFMUstate: not a serialized state this %s "
                "build makes (%s); nothing restored", QF_MODEL_IDENTIFIER, msg);
        free(state);
        return fmi2Error;
    }
    if (*FMUstate != NULL) {
        memcpy(*FMUstate, state, sizeof *state);
        free(state);
    } else {
        *FMUstate = state;
    }
    return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[])
{
    (void)vUnknown_ref; (void)nUnknown; (void)vKnown_ref; (void)nKnown; (void)dvKnown;
    (void)dvUnknown;
    log_msg(c, fmi2Error, "fmi2GetDirectionalDerivative: not provided");
    return fmi2Error;
}

/* ---- co-simulation -------------------------------------------------------------------- */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[])
{
    (void)vr; (void)nvr; (void)order; (void)value;
    log_msg(c, fmi2Error, "fmi2SetRealInputDerivatives: inputs are held, not interpolated");
    return fmi2Error;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[])
{
    (void)vr; (void)nvr; (void)order; (void)value;
    log_msg(c, fmi2Error, "fmi2GetRealOutputDerivatives: not provided");
    return fmi2Error;
}

/* Two times the same for a step of h: within a millionth of the step (a master's step
 * sizes may be off by that much: the controller takes a step of delta to 1e-9), or to
 * rounding (a master's t0 + k h and the FMU's sum of its steps differ by a few units in
 * the last place, more than a millionth of a short step at a large time). */
static int same_time(double a, double b, double h)
{
    return fabs(a - b) <= 1e-6 * h + 1024.0 * 2.220446049250313e-16
                                     * fmax(1.0, fmax(fabs(a), fabs(b)));
}

/* 0 if a step of h from t starts at the FMU's time and ends by a defined stopTime; else
 * -1 with the fmi2Error logged. */
static int check_clock(const qf_instance *inst, double t, double h)
{
    if (!same_time(t, inst->s.time, h)) {
        log_msg(inst, fmi2Error, "fmi2DoStep: currentCommunicationPoint %.17g is not the "
                "FMU's time %.17g: a step starts where the last one ended (startTime "
                "first; fmi2SetFMUstate goes back to the time of the state it sets)", t,
                inst->s.time);
        return -1;
    }
    if (!isfinite(t + h)) {             /* the clock stays finite: a state keeps it */
        log_msg(inst, fmi2Error, "fmi2DoStep: the step from %.17g by the step size %.17g "
                "ends at a time that is not finite", t, h);
        return -1;
    }
    if (inst->stop_defined && t + h > inst->stop_time
            && !same_time(t + h, inst->stop_time, h)) {
        log_msg(inst, fmi2Error, "fmi2DoStep: the step from %.17g by %.17g ends past the "
                "stopTime %.17g of fmi2SetupExperiment", t, h, inst->stop_time);
        return -1;
    }
    return 0;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    qf_instance *inst = c;
    char msg[QF_MSG];
    double t = currentCommunicationPoint, h = communicationStepSize;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (inst == NULL) return fmi2Error;
    qf_state *s = &inst->s;
    if (s->phase < QF_STEP_COMPLETE) {
        log_msg(inst, fmi2Error, "doStep before a successful initialization: call "
                "fmi2ExitInitializationMode first (and fix the parameters it reported)");
        return fmi2Error;
    }
    if (!allowed(inst, "fmi2DoStep", IN(QF_STEP_COMPLETE))) return fmi2Error;
    if (!(isfinite(h) && h >= 0.0)) {
        log_msg(inst, fmi2Error, "communication step size must be finite and >= 0, got %.17g",
                h);
        return fmi2Error;
    }
    if (check_clock(inst, t, h) != 0) return fmi2Error;
    for (int k = 0; k < N_REAL_INPUTS; ++k) {
        double v = s->values[REAL_INPUT_VR[k]];
        if (!isfinite(v)) {
            log_msg(inst, fmi2Error, "input %s must be finite, got %g; step from t = %.17g "
                    "refused", QF_VARIABLES[REAL_INPUT_VR[k]].name, v, t);
            return fmi2Error;
        }
    }
    if (step(s, h, msg, sizeof msg) != 0) {
        log_msg(inst, fmi2Error, "%s; step from t = %.17g refused", msg, t);
        return fmi2Error;
    }
    s->time = t + h;                    /* the master's time, to keep rounding from drifting */
    publish(s);
#ifdef QF_ROLE_CONTROLLER
    if (s->core.status == QF_SINGULAR_F_HELD || s->core.status == QF_RICCATI_FAILED_HELD)
        log_msg(inst, fmi2OK, "t = %.17g: the last control held (%s); held steps so far: %lld",
                t, s->core.status == QF_SINGULAR_F_HELD
                       ? "F singular or too ill-conditioned for the steady state"
                       : "no stabilizing Riccati solution, or the control not finite",
                (long long)qf_controller_held(&s->core));
#endif
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c)
{
    log_msg(c, fmi2Error, "fmi2CancelStep: steps are synchronous");
    return fmi2Error;
}

static fmi2Status no_status(fmi2Component c, const char *fn)
{
    log_msg(c, fmi2Error, "%s: steps are synchronous, there is no pending status", fn);
    return fmi2Error;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{ (void)s; (void)value; return no_status(c, "fmi2GetStatus"); }
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{ (void)s; (void)value; return no_status(c, "fmi2GetRealStatus"); }
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{ (void)s; (void)value; return no_status(c, "fmi2GetIntegerStatus"); }
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{ (void)s; (void)value; return no_status(c, "fmi2GetBooleanStatus"); }
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{ (void)s; (void)value; return no_status(c, "fmi2GetStringStatus"); }
