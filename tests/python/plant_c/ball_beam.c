/* A ball and beam plant written by hand against the official FMI 2.0 headers (those
 * fmpy ships), not by this project: the test that compiles it checks that the harness
 * runs a plant FMU it did not make. Co-Simulation, one input, its own integrator.
 *
 *   r'' = 5/7 (r a'^2 - g sin a),  a' = K V     (r ball position, a beam angle)
 *
 * integrated by classical RK4 with NSUB fixed sub-steps per fmi2DoStep. Parameters:
 * r0 (initial position), fail_at (fmi2DoStep returns fmi2Error from this time on),
 * nan_at (the outputs are NaN from this time on); both off when negative.
 *
 * Value references: 0 V (input), 1 r, 2 a (outputs), 3 v (local), 4 r0, 5 fail_at,
 * 6 nan_at (parameters), 7 steps (Integer output: fmi2DoStep calls so far).
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#define NSUB 8
#define K 0.44
#define G 9.80665

typedef struct {
    double V, r, a, v, r0, fail_at, nan_at;
    int steps;
    double time;
    fmi2CallbackFunctions cb;
    char name[64];
} Plant;

static void say(Plant *p, fmi2Status s, const char *msg) {
    if (p->cb.logger) p->cb.logger(p->cb.componentEnvironment, p->name, s, "logStatusError", "%s", msg);
}

static void deriv(double V, const double x[3], double dx[3]) {
    double adot = K * V;
    dx[0] = x[1];
    dx[1] = 5.0 / 7.0 * (x[0] * adot * adot - G * sin(x[2]));
    dx[2] = adot;
}

static void rk4(Plant *p, double h) {
    double x[3] = {p->r, p->v, p->a}, k1[3], k2[3], k3[3], k4[3], t[3];
    int i;
    deriv(p->V, x, k1);
    for (i = 0; i < 3; i++) t[i] = x[i] + 0.5 * h * k1[i];
    deriv(p->V, t, k2);
    for (i = 0; i < 3; i++) t[i] = x[i] + 0.5 * h * k2[i];
    deriv(p->V, t, k3);
    for (i = 0; i < 3; i++) t[i] = x[i] + h * k3[i];
    deriv(p->V, t, k4);
    for (i = 0; i < 3; i++) x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    p->r = x[0];
    p->v = x[1];
    p->a = x[2];
}

static double *real_ref(Plant *p, fmi2ValueReference vr) {
    switch (vr) {
    case 0: return &p->V;
    case 1: return &p->r;
    case 2: return &p->a;
    case 3: return &p->v;
    case 4: return &p->r0;
    case 5: return &p->fail_at;
    case 6: return &p->nan_at;
    default: return NULL;
    }
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) {
    (void)c; (void)on; (void)n; (void)cat;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String res,
                              const fmi2CallbackFunctions *f, fmi2Boolean vis, fmi2Boolean log) {
    Plant *p;
    (void)res; (void)vis; (void)log;
    if (type != fmi2CoSimulation || strcmp(guid, "{8c4e810f-3df3-4a00-8276-176fa3c9f000}") != 0) return NULL;
    p = calloc(1, sizeof(Plant));
    if (!p) return NULL;
    if (f) p->cb = *f;
    snprintf(p->name, sizeof p->name, "%s", name ? name : "plant");
    p->fail_at = -1.0;
    p->nan_at = -1.0;
    return p;
}

void fmi2FreeInstance(fmi2Component c) { free(c); }

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tol_def, fmi2Real tol, fmi2Real t0,
                               fmi2Boolean stop_def, fmi2Real stop) {
    (void)tol_def; (void)tol; (void)stop_def; (void)stop;
    ((Plant *)c)->time = t0;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Plant *p = c;
    p->r = p->r0;
    p->v = 0.0;
    p->a = 0.0;
    return fmi2OK;
}
fmi2Status fmi2Terminate(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) { (void)c; return fmi2Error; }

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real value[]) {
    Plant *p = c;
    size_t i;
    for (i = 0; i < n; i++) {
        double *x = real_ref(p, vr[i]);
        if (!x) return fmi2Error;
        value[i] = *x;
        if (p->nan_at >= 0.0 && p->time >= p->nan_at && (vr[i] == 1 || vr[i] == 2)) value[i] = NAN;
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real value[]) {
    Plant *p = c;
    size_t i;
    for (i = 0; i < n; i++) {
        double *x = real_ref(p, vr[i]);
        if (!x || vr[i] == 1 || vr[i] == 2 || vr[i] == 3) return fmi2Error;
        *x = value[i];
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer value[]) {
    size_t i;
    for (i = 0; i < n; i++) {
        if (vr[i] != 7) return fmi2Error;
        value[i] = ((Plant *)c)->steps;
    }
    return fmi2OK;
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean value[]) {
    (void)c; (void)vr; (void)value;
    return n ? fmi2Error : fmi2OK;
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String value[]) {
    (void)c; (void)vr; (void)value;
    return n ? fmi2Error : fmi2OK;
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer value[]) {
    (void)c; (void)vr; (void)value;
    return n ? fmi2Error : fmi2OK;
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean value[]) {
    (void)c; (void)vr; (void)value;
    return n ? fmi2Error : fmi2OK;
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String value[]) {
    (void)c; (void)vr; (void)value;
    return n ? fmi2Error : fmi2OK;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)c; (void)s; return fmi2Error; }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { (void)c; (void)s; return fmi2Error; }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)c; (void)s; return fmi2Error; }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) { (void)c; (void)s; (void)n; return fmi2Error; }
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) { (void)c; (void)s; (void)b; (void)n; return fmi2Error; }
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s) { (void)c; (void)b; (void)n; (void)s; return fmi2Error; }
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[], fmi2Real dz[]) {
    (void)c; (void)u; (void)nu; (void)z; (void)nz; (void)dv; (void)dz;
    return fmi2Error;
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer o[], const fmi2Real v[]) {
    (void)c; (void)vr; (void)n; (void)o; (void)v;
    return fmi2Error;
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer o[], fmi2Real v[]) {
    (void)c; (void)vr; (void)n; (void)o; (void)v;
    return fmi2Error;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_prior) {
    Plant *p = c;
    int i;
    (void)no_prior;
    if (p->fail_at >= 0.0 && t >= p->fail_at) {
        say(p, fmi2Error, "the beam motor tripped (fail_at reached)");
        return fmi2Error;
    }
    for (i = 0; i < NSUB; i++) rk4(p, h / NSUB);
    p->time = t + h;
    p->steps++;
    return fmi2OK;
}
fmi2Status fmi2CancelStep(fmi2Component c) { (void)c; return fmi2Error; }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v) { (void)c; (void)k; (void)v; return fmi2Error; }
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) { (void)c; (void)k; (void)v; return fmi2Error; }
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v) { (void)c; (void)k; (void)v; return fmi2Error; }
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v) { (void)c; (void)k; (void)v; return fmi2Error; }
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v) { (void)c; (void)k; (void)v; return fmi2Error; }
