/* A minimal FMI 2.0 co-simulation host with no Python: loads the two native quad-fmu
 * FMUs' linux64 binaries with dlopen (or the win64 ones with LoadLibrary), runs the paper's Fig. 3 closed loop (Jacobi,
 * delta = 0.01 s, 20 s) with plain FMI 2.0 calls, checks that every output settles at
 * its reference, then checks that bad inputs and parameters give fmi2Error (never a
 * crash), that two instances in the same state serialize it to the same bytes, and that
 * the instances stay usable for reset/terminate/free.
 *
 *   host PLANT.so CONTROLLER.so PLANT_GUID CONTROLLER_GUID RESOURCE_URI
 *
 * Exit status 0 on success. The value references are fixed by the variable table
 * (index in quad_fmu.fmi.slaves.variables); the test checks them against the model
 * descriptions before it runs the host.
 */
#ifdef _WIN32
/* The same host for the win64 binaries (run under Wine on Linux). */
#include <windows.h>
#define RTLD_NOW 0
#define RTLD_LOCAL 0
static void *dlopen(const char *path, int flags) { (void)flags; return (void *)LoadLibraryA(path); }
static void *dlsym(void *h, const char *name) { return (void *)GetProcAddress((HMODULE)h, name); }
static int dlclose(void *h) { return FreeLibrary((HMODULE)h) ? 0 : 1; }
static const char *dlerror(void) { return "LoadLibrary failed"; }
#else
#include <dlfcn.h>
#endif
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "fmi2Functions.h"

typedef struct {
    void *handle;
    fmi2InstantiateTYPE *instantiate;
    fmi2FreeInstanceTYPE *free_instance;
    fmi2SetupExperimentTYPE *setup;
    fmi2EnterInitializationModeTYPE *enter_init;
    fmi2ExitInitializationModeTYPE *exit_init;
    fmi2TerminateTYPE *terminate;
    fmi2ResetTYPE *reset;
    fmi2GetRealTYPE *get_real;
    fmi2SetRealTYPE *set_real;
    fmi2GetIntegerTYPE *get_integer;
    fmi2SetIntegerTYPE *set_integer;
    fmi2DoStepTYPE *do_step;
    fmi2GetFMUstateTYPE *get_state;
    fmi2SetFMUstateTYPE *set_state;
    fmi2FreeFMUstateTYPE *free_state;
    fmi2SerializedFMUstateSizeTYPE *serialized_size;
    fmi2SerializeFMUstateTYPE *serialize;
    fmi2DeSerializeFMUstateTYPE *deserialize;
} fmu;

static int errors_logged = 0;

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    va_list ap;
    (void)env;
    if (status == fmi2Error) ++errors_logged;
    fprintf(stderr, "[%s %d %s] ", name, (int)status, category);
    va_start(ap, message);
    vfprintf(stderr, message, ap);
    va_end(ap);
    fputc('\n', stderr);
}

static void *sym(void *h, const char *name)
{
    void *p = dlsym(h, name);
    if (p == NULL) {
        fprintf(stderr, "missing %s\n", name);
        exit(2);
    }
    return p;
}

static void load(fmu *f, const char *path)
{
    f->handle = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (f->handle == NULL) {
        fprintf(stderr, "dlopen %s: %s\n", path, dlerror());
        exit(2);
    }
    f->instantiate = (fmi2InstantiateTYPE *)sym(f->handle, "fmi2Instantiate");
    f->free_instance = (fmi2FreeInstanceTYPE *)sym(f->handle, "fmi2FreeInstance");
    f->setup = (fmi2SetupExperimentTYPE *)sym(f->handle, "fmi2SetupExperiment");
    f->enter_init = (fmi2EnterInitializationModeTYPE *)sym(f->handle,
                                                           "fmi2EnterInitializationMode");
    f->exit_init = (fmi2ExitInitializationModeTYPE *)sym(f->handle,
                                                         "fmi2ExitInitializationMode");
    f->terminate = (fmi2TerminateTYPE *)sym(f->handle, "fmi2Terminate");
    f->reset = (fmi2ResetTYPE *)sym(f->handle, "fmi2Reset");
    f->get_real = (fmi2GetRealTYPE *)sym(f->handle, "fmi2GetReal");
    f->set_real = (fmi2SetRealTYPE *)sym(f->handle, "fmi2SetReal");
    f->get_integer = (fmi2GetIntegerTYPE *)sym(f->handle, "fmi2GetInteger");
    f->set_integer = (fmi2SetIntegerTYPE *)sym(f->handle, "fmi2SetInteger");
    f->do_step = (fmi2DoStepTYPE *)sym(f->handle, "fmi2DoStep");
    f->get_state = (fmi2GetFMUstateTYPE *)sym(f->handle, "fmi2GetFMUstate");
    f->set_state = (fmi2SetFMUstateTYPE *)sym(f->handle, "fmi2SetFMUstate");
    f->free_state = (fmi2FreeFMUstateTYPE *)sym(f->handle, "fmi2FreeFMUstate");
    f->serialized_size = (fmi2SerializedFMUstateSizeTYPE *)sym(f->handle,
                                                               "fmi2SerializedFMUstateSize");
    f->serialize = (fmi2SerializeFMUstateTYPE *)sym(f->handle, "fmi2SerializeFMUstate");
    f->deserialize = (fmi2DeSerializeFMUstateTYPE *)sym(f->handle, "fmi2DeSerializeFMUstate");
}

/* The serialized bytes of an instance's current state (malloc'd, *n its size), or NULL. */
static char *serialized(fmu *f, fmi2Component c, size_t *n)
{
    fmi2FMUstate s = NULL;
    char *bytes = NULL;
    if (f->get_state(c, &s) == fmi2OK && f->serialized_size(c, s, n) == fmi2OK
        && (bytes = malloc(*n)) != NULL && f->serialize(c, s, bytes, *n) != fmi2OK) {
        free(bytes);
        bytes = NULL;
    }
    f->free_state(c, &s);
    return bytes;
}

#define CHECK(cond, what) do { if (!(cond)) { fprintf(stderr, "FAILED: %s\n", what); \
    return 1; } } while (0)

/* Value references, the index in the variable table (quad_fmu.fmi.slaves.variables). */
enum { P_U1 = 0, P_X = 7 };                /* plant: u1..u4, Fx..Fz, x..psi_dot, w1..w4 */
enum { C_X = 0, C_REF = 12, C_U1 = 16, C_STATUS = 24 };
static const fmi2CallbackFunctions CALLBACKS = {logger, calloc, free, NULL, NULL};

static int init(fmu *f, fmi2Component c)
{
    return f->setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) == fmi2OK
        && f->enter_init(c) == fmi2OK && f->exit_init(c) == fmi2OK;
}

int main(int argc, char **argv)
{
    fmu plant, ctrl;
    if (argc != 6) {
        fprintf(stderr, "usage: host PLANT.so CONTROLLER.so PLANT_GUID CONTROLLER_GUID "
                "RESOURCE_URI\n");
        return 2;
    }
    load(&plant, argv[1]);
    load(&ctrl, argv[2]);
    fmi2Component p = plant.instantiate("plant", fmi2CoSimulation, argv[3], argv[5],
                                        &CALLBACKS, fmi2False, fmi2False);
    fmi2Component c = ctrl.instantiate("controller", fmi2CoSimulation, argv[4], "file:/tmp",
                                       &CALLBACKS, fmi2False, fmi2False);
    CHECK(p != NULL && c != NULL, "instantiate");
    CHECK(plant.instantiate("bad", fmi2CoSimulation, "{not-the-guid}", argv[5], &CALLBACKS,
                            fmi2False, fmi2False) == NULL, "a wrong GUID is refused");
    CHECK(init(&plant, p) && init(&ctrl, c), "initialize");

    fmi2ValueReference p_u[4] = {P_U1, P_U1 + 1, P_U1 + 2, P_U1 + 3}, p_x[12], c_x[12];
    fmi2ValueReference c_ref[4] = {C_REF, C_REF + 1, C_REF + 2, C_REF + 3};
    fmi2ValueReference c_u[4] = {C_U1, C_U1 + 1, C_U1 + 2, C_U1 + 3}, c_status = C_STATUS;
    for (int i = 0; i < 12; ++i) { p_x[i] = P_X + i; c_x[i] = C_X + i; }

    const double delta = 0.01;
    const int n = 2000;
    double x[12], u[4], r[4];
    int saturated = 0;
    struct timespec t0, t1;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (int k = 0; k < n; ++k) {
        double t = k * delta;
        r[0] = t >= 1.0 ? 1.0 : 0.0; r[1] = t >= 2.0 ? 1.0 : 0.0;
        r[2] = t >= 3.0 ? 1.0 : 0.0; r[3] = t >= 4.0 ? 0.8 : 0.0;
        CHECK(plant.get_real(p, p_x, 12, x) == fmi2OK, "plant get");
        CHECK(ctrl.get_real(c, c_u, 4, u) == fmi2OK, "controller get");
        /* Jacobi: both step from the values at t_k */
        CHECK(plant.set_real(p, p_u, 4, u) == fmi2OK, "plant set");
        CHECK(ctrl.set_real(c, c_x, 12, x) == fmi2OK, "controller set x");
        CHECK(ctrl.set_real(c, c_ref, 4, r) == fmi2OK, "controller set ref");
        CHECK(ctrl.do_step(c, t, delta, fmi2True) == fmi2OK, "controller step");
        CHECK(plant.do_step(p, t, delta, fmi2True) == fmi2OK, "plant step");
        fmi2Integer status;
        CHECK(ctrl.get_integer(c, &c_status, 1, &status) == fmi2OK, "status");
        CHECK(status == 0 || status == 1, "status OK or SATURATED");
        saturated += status == 1;
    }
    clock_gettime(CLOCK_MONOTONIC, &t1);
    double wall = (double)(t1.tv_sec - t0.tv_sec) + 1e-9 * (double)(t1.tv_nsec - t0.tv_nsec);
    plant.get_real(p, p_x, 12, x);
    double err = fmax(fmax(fabs(x[0] - 1.0), fabs(x[2] - 1.0)),
                      fmax(fabs(x[4] - 1.0), fabs(x[10] - 0.8)));
    printf("closed loop: %d steps, %d saturated, final error %.3g, wall %.4f s, real-time "
           "factor %.0f\n", n, saturated, err, wall, n * delta / wall);
    CHECK(err < 1e-6, "every output settles at its reference");

    /* FMU state: save, step, restore, step again: the same result */
    fmi2FMUstate s = NULL;
    double a[12], b[12];
    CHECK(plant.get_state(p, &s) == fmi2OK, "get state");
    plant.do_step(p, 20.0, delta, fmi2True);
    plant.get_real(p, p_x, 12, a);
    CHECK(plant.set_state(p, s) == fmi2OK, "set state");
    plant.do_step(p, 20.0, delta, fmi2True);
    plant.get_real(p, p_x, 12, b);
    CHECK(memcmp(a, b, sizeof a) == 0, "restored state steps the same");
    plant.free_state(p, &s);

    /* bad calls: fmi2Error and a logged message, never a crash */
    int before = errors_logged;
    double nan_u[4] = {NAN, 0.0, 0.0, 0.0};
    plant.set_real(p, p_u, 4, nan_u);
    CHECK(plant.do_step(p, 20.01, delta, fmi2True) == fmi2Error, "NaN input refused");
    CHECK(ctrl.do_step(c, 20.0, -1.0, fmi2True) == fmi2Error, "negative step refused");
    fmi2ValueReference bad = 100000;
    CHECK(plant.get_real(p, &bad, 1, a) == fmi2Error, "unknown value reference");
    CHECK(plant.set_real(p, p_x, 1, a) == fmi2Error, "setting an output");
    CHECK(ctrl.get_real(c, &c_status, 1, a) == fmi2Error, "wrong type");
    CHECK(errors_logged == before + 5, "every refusal logged once");
    /* reset, an invalid parameter, then a valid initialization again */
    CHECK(ctrl.reset(c) == fmi2OK, "reset");
    fmi2ValueReference model_vr = 26;       /* controller "linear_model" */
    fmi2Integer four = 4;
    ctrl.setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0);
    ctrl.enter_init(c);
    CHECK(ctrl.set_integer(c, &model_vr, 1, &four) == fmi2OK, "set linear_model");
    CHECK(ctrl.exit_init(c) == fmi2Error, "linear_model = 4 refused");
    CHECK(ctrl.do_step(c, 0.0, delta, fmi2True) == fmi2Error, "no step uninitialized");
    CHECK(ctrl.reset(c) == fmi2OK && init(&ctrl, c), "reset and initialize again");

    /* Serialized states: two instances in the same state give the same bytes (no byte
     * of them left uninitialized: valgrind sees the checksum read every one), and the
     * bytes, deserialized into the other instance, step it as the first. */
    fmi2Component c2 = ctrl.instantiate("controller2", fmi2CoSimulation, argv[4],
                                        "file:/tmp", &CALLBACKS, fmi2False, fmi2False);
    CHECK(c2 != NULL && init(&ctrl, c2), "a second controller");
    size_t n1 = 0, n2 = 0;
    char *bytes1 = serialized(&ctrl, c, &n1), *bytes2 = serialized(&ctrl, c2, &n2);
    CHECK(bytes1 != NULL && bytes2 != NULL, "serialize both");
    CHECK(n1 == n2 && memcmp(bytes1, bytes2, n1) == 0, "equal states, equal bytes");
    double x1[12] = {0.3, 0.0, -0.2, 0.0, 1.0, 0.0, 0.05, 0.0, -0.04, 0.0, 0.2, 0.0};
    CHECK(ctrl.do_step(c2, 0.0, delta, fmi2True) == fmi2OK, "step the second");
    fmi2FMUstate back = NULL;
    CHECK(ctrl.deserialize(c2, bytes1, n1, &back) == fmi2OK
          && ctrl.set_state(c2, back) == fmi2OK, "deserialize into the second");
    ctrl.free_state(c2, &back);
    double u1[4], u2[4];
    CHECK(ctrl.set_real(c, c_x, 12, x1) == fmi2OK && ctrl.set_real(c2, c_x, 12, x1) == fmi2OK
          && ctrl.do_step(c, 0.0, delta, fmi2True) == fmi2OK
          && ctrl.do_step(c2, 0.0, delta, fmi2True) == fmi2OK
          && ctrl.get_real(c, c_u, 4, u1) == fmi2OK && ctrl.get_real(c2, c_u, 4, u2) == fmi2OK,
          "both step");
    CHECK(memcmp(u1, u2, sizeof u1) == 0, "the deserialized state steps as the original");
    free(bytes1);
    free(bytes2);
    ctrl.terminate(c2);
    ctrl.free_instance(c2);
    CHECK(ctrl.reset(c) == fmi2OK && init(&ctrl, c), "reset and initialize again");
    CHECK(ctrl.do_step(c, 0.0, delta, fmi2True) == fmi2OK, "steps again");

    plant.terminate(p);
    ctrl.terminate(c);
    plant.free_instance(p);
    ctrl.free_instance(c);
    dlclose(plant.handle);
    dlclose(ctrl.handle);
    printf("host: all checks passed\n");
    return 0;
}
