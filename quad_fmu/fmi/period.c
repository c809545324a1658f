/* One communication period of the closed loop of two FMI 2.0 co-simulation FMUs (a
 * plant and a controller), for the master's per-period path (quad_fmu/fmi/lean.py, which compiles this file once):
 * the FMI calls of a period in one call from Python, through the FMUs' own function
 * pointers, so that the master pays one crossing from Python a period instead of one
 * per FMI call. The master keeps everything else: the reference, the force, the sensor,
 * the stop test and the record. The calls and their order are those of
 * quad_fmu.closed_loop.run_closed_loop under either algorithm. */
#include <stddef.h>

typedef int (*qf_get_real)(void *, const unsigned int *, size_t, double *);
typedef int (*qf_set_real)(void *, const unsigned int *, size_t, const double *);
typedef int (*qf_get_integer)(void *, const unsigned int *, size_t, int *);
typedef int (*qf_do_step)(void *, double, double, int);

/* One FMU: its instance, its four functions, and the value references and buffers of
 * its Real outputs, its Integer outputs and the Real inputs the loop sets. */
typedef struct {
    void *component;
    qf_get_real get_real;
    qf_set_real set_real;
    qf_get_integer get_integer;
    qf_do_step do_step;
    const unsigned int *out_vr; size_t n_out; double *out;
    const unsigned int *int_vr; size_t n_int; int *ints;
    const unsigned int *in_vr; size_t n_in; double *in;
} qf_unit;

/* The loop: the plant's state outputs go to the controller's first n_x inputs (unless
 * the master sets them itself: a sensor), the controller's command outputs to the
 * plant's first n_u inputs; the master writes the other inputs (reference, force)
 * before each period. A failed call leaves its code (QF_CALL_*) and status here. */
typedef struct {
    qf_unit plant, controller;
    const size_t *state_at; size_t n_x;
    const size_t *u_at; size_t n_u;
    double h;
    int gauss_seidel;
    int x_from_master;
    int failed_call, failed_status;
} qf_loop;

enum { QF_CALL_NONE, QF_CALL_PLANT_GET_REAL, QF_CALL_PLANT_SET_REAL, QF_CALL_PLANT_DO_STEP,
       QF_CALL_CONTROLLER_GET_REAL, QF_CALL_CONTROLLER_GET_INTEGER,
       QF_CALL_CONTROLLER_SET_REAL, QF_CALL_CONTROLLER_DO_STEP };

#define QF_WARNING 1
#define CALL(expr, code) do { int s_ = (expr); if (s_ > QF_WARNING) { \
    L->failed_call = (code); L->failed_status = s_; return (code); } } while (0)

#if defined(_WIN32)
#define QF_EXPORT __declspec(dllexport)
#else
#define QF_EXPORT __attribute__((visibility("default")))
#endif

static int read_controller(qf_loop *L)
{
    qf_unit *c = &L->controller;
    CALL(c->get_real(c->component, c->out_vr, c->n_out, c->out), QF_CALL_CONTROLLER_GET_REAL);
    if (c->n_int)
        CALL(c->get_integer(c->component, c->int_vr, c->n_int, c->ints),
             QF_CALL_CONTROLLER_GET_INTEGER);
    return 0;
}

static int read_plant(qf_loop *L)
{
    qf_unit *p = &L->plant;
    CALL(p->get_real(p->component, p->out_vr, p->n_out, p->out), QF_CALL_PLANT_GET_REAL);
    return 0;
}

static int set_plant(qf_loop *L)
{
    qf_unit *p = &L->plant, *c = &L->controller;
    for (size_t i = 0; i < L->n_u; ++i) p->in[i] = c->out[L->u_at[i]];
    CALL(p->set_real(p->component, p->in_vr, p->n_in, p->in), QF_CALL_PLANT_SET_REAL);
    return 0;
}

static int step_controller(qf_loop *L, double t)
{
    qf_unit *p = &L->plant, *c = &L->controller;
    if (!L->x_from_master)
        for (size_t i = 0; i < L->n_x; ++i) c->in[i] = p->out[L->state_at[i]];
    CALL(c->set_real(c->component, c->in_vr, c->n_in, c->in), QF_CALL_CONTROLLER_SET_REAL);
    CALL(c->do_step(c->component, t, L->h, 1), QF_CALL_CONTROLLER_DO_STEP);
    return 0;
}

/* The reads of the first point: the controller, then the plant. 0, or the failed
 * call's code. */
QF_EXPORT int qf_loop_read(qf_loop *L)
{
    int code;
    L->failed_call = QF_CALL_NONE;
    if ((code = read_controller(L)) != 0) return code;
    return read_plant(L);
}

/* The period from t to t + h, and the reads at t + h. Jacobi: the plant's inputs, the
 * controller's inputs and step, the plant's step, then both read. Gauss-Seidel: the
 * controller's inputs and step, the controller read (its outputs of the row at t), the
 * plant's inputs and step, the plant read. 0, or the failed call's code. */
QF_EXPORT int qf_loop_advance(qf_loop *L, double t)
{
    int code;
    qf_unit *p = &L->plant;
    L->failed_call = QF_CALL_NONE;
    if (L->gauss_seidel) {
        if ((code = step_controller(L, t)) != 0) return code;
        if ((code = read_controller(L)) != 0) return code;
        if ((code = set_plant(L)) != 0) return code;
        CALL(p->do_step(p->component, t, L->h, 1), QF_CALL_PLANT_DO_STEP);
        return read_plant(L);
    }
    if ((code = set_plant(L)) != 0) return code;
    if ((code = step_controller(L, t)) != 0) return code;
    CALL(p->do_step(p->component, t, L->h, 1), QF_CALL_PLANT_DO_STEP);
    if ((code = read_controller(L)) != 0) return code;
    return read_plant(L);
}
