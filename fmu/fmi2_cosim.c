/* FMI 2.0 co-simulation plumbing around any model that implements model.h.
 *
 * State machine, logging through the importer's callback, variable access by value reference,
 * FMU state get/set/serialize. Knows nothing of the physics. Every instance owns its own
 * model data: there is no global mutable state, so many instances can live in one process.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "fmi_core.h"
#include "model.h"




typedef struct {
    fmi2CallbackFunctions cb;
    char *name;
    int logging_on;
    unsigned categories;
    FmuPhase phase;
    double time;
    int outputs_stale;
    void *data;
    char *resources; /* native path of the resources folder, or NULL */
} Instance;

/* An FMU state snapshot; serialized as header + time + phase + model data. */
#define SNAPSHOT_MAGIC 0x51434653u /* "QCSF" */

static void log_msg(const Instance *in, fmi2Status status, unsigned category, const char *fmt, ...)
{
    char buf[1024];
    const char *cat = fmu_category_name(category);
    va_list ap;
    if (!in->cb.logger) return;
    /* errors are always reported: they are the reason a call failed, not debug output */
    if (category != CAT_ERROR && (!in->logging_on || !(in->categories & category))) return;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    /* the message goes through "%s" so a '%' in it (or in a name) is never a format */
    in->cb.logger(in->cb.componentEnvironment, in->name, status, cat, "%s", buf);
}

static fmi2Status fail(Instance *in, const char *fmt, ...)
{
    char buf[1024];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    in->phase = ST_ERROR;
    log_msg(in, fmi2Error, CAT_ERROR, "%s", buf);
    return fmi2Error;
}

static const char *phase_name(FmuPhase p)
{
    switch (p) {
    case ST_INSTANTIATED: return "Instantiated";
    case ST_INITIALIZATION: return "Initialization Mode";
    case ST_STEP: return "Step Complete";
    case ST_TERMINATED: return "Terminated";
    default: return "Error";
    }
}

/* 0 when the call is allowed in the current phase (mask of FmuPhase bits), else logs. */
static int not_allowed(Instance *in, const char *fn, unsigned mask)
{
    if (mask & (1u << in->phase)) return 0;
    fail(in, "%s is not allowed in %s", fn, phase_name(in->phase));
    return 1;
}


static const ModelVariable *find_var(unsigned vr) { return fmu_find_var(vr); }

static void *alloc(const Instance *in, size_t n)
{
    return in->cb.allocateMemory ? in->cb.allocateMemory(n, 1) : calloc(n, 1);
}

static void release(const Instance *in, void *p)
{
    if (!p) return;
    if (in->cb.freeMemory) in->cb.freeMemory(p);
    else free(p);
}

static void refresh_outputs(Instance *in) { fmu_refresh_outputs(in->data, in->phase, &in->outputs_stale); }

/* ---- common functions ---- */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    Instance *in = (Instance *)c;
    size_t i, k;
    unsigned mask = 0;
    if (!in) return fmi2Error;
    if (nCategories == 0) {
        in->logging_on = loggingOn;
        in->categories = CAT_ALL;
        return fmi2OK;
    }
    for (i = 0; i < nCategories; i++) {
        for (k = 0; k < 4; k++)
            if (categories[i] && strcmp(categories[i], fmu_category_names[k]) == 0) break;
        if (k == 4)
            return fail(in, "fmi2SetDebugLogging: unknown log category \"%s\"; known: logEvents, "
                            "logStatusWarning, logStatusError, logCalls",
                        categories[i] ? categories[i] : "(null)");
        mask |= 1u << k;
    }
    if (loggingOn) {
        in->logging_on = 1;
        in->categories |= mask;
    } else {
        in->categories &= ~mask;
    }
    return fmi2OK;
}

static int hex_digit(char c)
{
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

/* The native path of fmuResourceLocation, a file URI ("file:///p", "file://localhost/p" or
 * "file:/p", percent-encoded), without its trailing '/', in a buffer from the importer's
 * allocator; NULL for anything else (no location, another scheme, a remote host). */
static char *resource_dir(Instance *in, const char *uri)
{
    const char *p;
    char *out, *w;
    size_t n;
    if (!uri || strncmp(uri, "file:", 5) != 0) return NULL;
    p = uri + 5;
    if (strncmp(p, "//", 2) == 0) {
        p += 2;
        if (strncmp(p, "localhost/", 10) == 0) p += 9;
        else if (*p != '/') return NULL;
    }
    n = strlen(p);
    out = (char *)alloc(in, n + 1);
    if (!out) return NULL;
    for (w = out; *p; p++) {
        int hi, lo;
        if (*p == '%' && (hi = hex_digit(p[1])) >= 0 && (lo = hex_digit(p[2])) >= 0) {
            *w++ = (char)(hi * 16 + lo);
            p += 2;
        } else {
            *w++ = *p;
        }
    }
    *w = '\0';
    while (w > out + 1 && w[-1] == '/') *--w = '\0';
    return out;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn)
{
    Instance tmp, *in;
    const char *name = instanceName ? instanceName : "";
    (void)visible;
    memset(&tmp, 0, sizeof tmp);
    if (functions) tmp.cb = *functions;
    tmp.name = (char *)name;
    tmp.logging_on = 1;
    tmp.categories = CAT_ALL;
    if (fmuType != fmi2CoSimulation) {
        log_msg(&tmp, fmi2Error, CAT_ERROR,
                "fmi2Instantiate: %s implements co-simulation only (fmuType = fmi2CoSimulation)",
                model_identifier);
        return NULL;
    }
    if (!fmuGUID || strcmp(fmuGUID, model_guid) != 0) {
        log_msg(&tmp, fmi2Error, CAT_ERROR,
                "fmi2Instantiate: GUID \"%s\" does not match this binary's \"%s\": the "
                "modelDescription.xml and binary come from different builds",
                fmuGUID ? fmuGUID : "(null)", model_guid);
        return NULL;
    }
    in = (Instance *)alloc(&tmp, sizeof *in);
    if (!in) return NULL;
    *in = tmp;
    in->name = (char *)alloc(&tmp, strlen(name) + 1);
    in->data = alloc(&tmp, model_data_size());
    if (!in->name || !in->data) {
        release(&tmp, in->name);
        release(&tmp, in->data);
        release(&tmp, in);
        return NULL;
    }
    memcpy(in->name, name, strlen(name) + 1);
    in->logging_on = loggingOn;
    in->categories = CAT_ALL;
    in->phase = ST_INSTANTIATED;
    in->time = 0.0;
    in->resources = resource_dir(&tmp, fmuResourceLocation);
    model_defaults(in->data, in->resources);
    in->outputs_stale = 1;
    log_msg(in, fmi2OK, CAT_EVENTS, "instantiated %s (resources: %s)", model_identifier,
            in->resources ? in->resources : "none given");
    return in;
}

void fmi2FreeInstance(fmi2Component c)
{
    Instance *in = (Instance *)c;
    Instance copy;
    if (!in) return;
    copy = *in;
    release(&copy, in->resources);
    release(&copy, in->data);
    release(&copy, in->name);
    release(&copy, in);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    Instance *in = (Instance *)c;
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    if (!in) return fmi2Error;
    if (not_allowed(in, "fmi2SetupExperiment", PH(ST_INSTANTIATED))) return fmi2Error;
    if (!isfinite(startTime)) return fail(in, "fmi2SetupExperiment: startTime is not finite");
    in->time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    Instance *in = (Instance *)c;
    if (!in) return fmi2Error;
    if (not_allowed(in, "fmi2EnterInitializationMode", PH(ST_INSTANTIATED))) return fmi2Error;
    in->phase = ST_INITIALIZATION;
    in->outputs_stale = 1;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    Instance *in = (Instance *)c;
    char msg[512];
    if (!in) return fmi2Error;
    if (not_allowed(in, "fmi2ExitInitializationMode", PH(ST_INITIALIZATION))) return fmi2Error;
    msg[0] = '\0';
    if (model_initialize(in->data, msg, sizeof msg) != MODEL_OK)
        return fail(in, "fmi2ExitInitializationMode: %s", msg);
    in->phase = ST_STEP;
    in->outputs_stale = 0;
    log_msg(in, fmi2OK, CAT_EVENTS, "initialized at t = %g s", in->time);
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    Instance *in = (Instance *)c;
    if (!in) return fmi2Error;
    if (not_allowed(in, "fmi2Terminate", PH(ST_STEP))) return fmi2Error;
    in->phase = ST_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c)
{
    Instance *in = (Instance *)c;
    if (!in) return fmi2Error;
    model_defaults(in->data, in->resources);
    in->phase = ST_INSTANTIATED;
    in->time = 0.0;
    in->outputs_stale = 1;
    return fmi2OK;
}

/* ---- variable access ---- */

static const ModelVariable *lookup(Instance *in, const char *fn, fmi2ValueReference vr,
                                   ModelVarType type)
{
    static const char *const type_names[] = {"Real", "Integer", "Boolean"};
    const ModelVariable *v = find_var(vr);
    if (!v) {
        fail(in, "%s: unknown value reference %u", fn, (unsigned)vr);
        return NULL;
    }
    if (v->type != type) {
        fail(in, "%s: value reference %u (%s) is a %s, not a %s", fn, (unsigned)vr, v->name,
             type_names[v->type], type_names[type]);
        return NULL;
    }
    return v;
}

static int check_settable(Instance *in, const char *fn, const ModelVariable *v)
{
    if (v->causality == MV_OUTPUT) {
        fail(in, "%s: %s is an output and cannot be set", fn, v->name);
        return 1;
    }
    if (v->causality == MV_PARAMETER && in->phase != ST_INSTANTIATED &&
        in->phase != ST_INITIALIZATION) {
        fail(in, "%s: parameter %s is fixed: set it before fmi2ExitInitializationMode", fn,
             v->name);
        return 1;
    }
    return 0;
}

#define GET_SET_PHASES (ANY_ALIVE | PH(ST_ERROR))
#define SET_PHASES (PH(ST_INSTANTIATED) | PH(ST_INITIALIZATION) | PH(ST_STEP))

static fmi2Status get_values(fmi2Component c, const char *fn, const fmi2ValueReference vr[],
                             size_t nvr, ModelVarType type, void *value)
{
    Instance *in = (Instance *)c;
    size_t i;
    if (!in) return fmi2Error;
    if (not_allowed(in, fn, GET_SET_PHASES)) return fmi2Error;
    if (nvr > 0 && (!vr || !value)) return fail(in, "%s: NULL array", fn);
    refresh_outputs(in);
    for (i = 0; i < nvr; i++) {
        const ModelVariable *v = lookup(in, fn, vr[i], type);
        const char *src;
        if (!v) return fmi2Error;
        src = (const char *)in->data + v->offset;
        if (type == MV_REAL) memcpy((fmi2Real *)value + i, src, sizeof(double));
        else {
            int x;
            memcpy(&x, src, sizeof x);
            if (type == MV_INTEGER) ((fmi2Integer *)value)[i] = x;
            else ((fmi2Boolean *)value)[i] = x ? fmi2True : fmi2False;
        }
    }
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    return get_values(c, "fmi2GetReal", vr, nvr, MV_REAL, value);
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[])
{
    return get_values(c, "fmi2GetInteger", vr, nvr, MV_INTEGER, value);
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[])
{
    return get_values(c, "fmi2GetBoolean", vr, nvr, MV_BOOLEAN, value);
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[])
{
    Instance *in = (Instance *)c;
    (void)value;
    if (!in) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    return fail(in, "fmi2GetString: unknown value reference %u (this FMU has no String variables)",
                (unsigned)vr[0]);
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[])
{
    Instance *in = (Instance *)c;
    fmi2Status status = fmi2OK;
    size_t i;
    if (!in) return fmi2Error;
    if (not_allowed(in, "fmi2SetReal", SET_PHASES)) return fmi2Error;
    if (nvr > 0 && (!vr || !value)) return fail(in, "fmi2SetReal: NULL array");
    for (i = 0; i < nvr; i++) {
        const ModelVariable *v = lookup(in, "fmi2SetReal", vr[i], MV_REAL);
        char msg[512];
        if (!v || check_settable(in, "fmi2SetReal", v)) return fmi2Error;
        if (!isfinite(value[i]))
            return fail(in, "fmi2SetReal: %s = %g is not finite: give a finite value", v->name,
                        value[i]);
        if (v->causality == MV_INPUT &&
            model_check_input(in->data, v, value[i], msg, sizeof msg) != MODEL_OK) {
            log_msg(in, fmi2Warning, CAT_WARNING, "fmi2SetReal: %s", msg);
            status = fmi2Warning;
        }
        memcpy((char *)in->data + v->offset, &value[i], sizeof(double));
    }
    in->outputs_stale = 1;
    return status;
}

static fmi2Status set_ints(fmi2Component c, const char *fn, const fmi2ValueReference vr[],
                           size_t nvr, ModelVarType type, const int value[])
{
    Instance *in = (Instance *)c;
    size_t i;
    if (!in) return fmi2Error;
    if (not_allowed(in, fn, SET_PHASES)) return fmi2Error;
    if (nvr > 0 && (!vr || !value)) return fail(in, "%s: NULL array", fn);
    for (i = 0; i < nvr; i++) {
        const ModelVariable *v = lookup(in, fn, vr[i], type);
        int x = value[i];
        if (!v || check_settable(in, fn, v)) return fmi2Error;
        if (type == MV_BOOLEAN) x = x ? 1 : 0;
        memcpy((char *)in->data + v->offset, &x, sizeof x);
    }
    in->outputs_stale = 1;
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[])
{
    return set_ints(c, "fmi2SetInteger", vr, nvr, MV_INTEGER, value);
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[])
{
    return set_ints(c, "fmi2SetBoolean", vr, nvr, MV_BOOLEAN, value);
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[])
{
    Instance *in = (Instance *)c;
    (void)value;
    if (!in) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    return fail(in, "fmi2SetString: unknown value reference %u (this FMU has no String variables)",
                (unsigned)vr[0]);
}

/* ---- FMU state ---- */

static size_t snapshot_size(void) { return fmu_snapshot_size(); }

static void write_snapshot(const Instance *in, void *dst)
{
    fmu_snapshot_write(dst, SNAPSHOT_MAGIC, in->time, in->phase, in->data);
}

/* Checks a snapshot's header; 0 when it fits this binary. */
static int snapshot_invalid(Instance *in, const char *fn, const void *src, size_t size)
{
    char why[256];
    if (!fmu_snapshot_invalid(src, size, SNAPSHOT_MAGIC, why, sizeof why)) return 0;
    fail(in, "%s: %s", fn, why);
    return 1;
}

static void read_snapshot(Instance *in, const void *src)
{
    fmu_snapshot_read(src, &in->time, &in->phase, in->data);
    in->outputs_stale = 1;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    Instance *in = (Instance *)c;
    if (!in) return fmi2Error;
    if (not_allowed(in, "fmi2GetFMUstate", ANY_ALIVE)) return fmi2Error;
    if (!FMUstate) return fail(in, "fmi2GetFMUstate: NULL pointer");
    if (!*FMUstate) {
        *FMUstate = alloc(in, snapshot_size());
        if (!*FMUstate) return fail(in, "fmi2GetFMUstate: out of memory");
    }
    write_snapshot(in, *FMUstate);
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    Instance *in = (Instance *)c;
    if (!in) return fmi2Error;
    if (not_allowed(in, "fmi2SetFMUstate", ANY_ALIVE)) return fmi2Error;
    if (!FMUstate) return fail(in, "fmi2SetFMUstate: NULL state");
    if (snapshot_invalid(in, "fmi2SetFMUstate", FMUstate, snapshot_size())) return fmi2Error;
    read_snapshot(in, FMUstate);
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    Instance *in = (Instance *)c;
    if (!in) return fmi2Error;
    if (FMUstate && *FMUstate) {
        release(in, *FMUstate);
        *FMUstate = NULL;
    }
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size)
{
    Instance *in = (Instance *)c;
    if (!in) return fmi2Error;
    if (!FMUstate || !size) return fail(in, "fmi2SerializedFMUstateSize: NULL argument");
    *size = snapshot_size();
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[],
                                 size_t size)
{
    Instance *in = (Instance *)c;
    if (!in) return fmi2Error;
    if (!FMUstate || !serializedState) return fail(in, "fmi2SerializeFMUstate: NULL argument");
    if (size < snapshot_size())
        return fail(in, "fmi2SerializeFMUstate: buffer of %lu bytes, %lu needed",
                    (unsigned long)size, (unsigned long)snapshot_size());
    memcpy(serializedState, FMUstate, snapshot_size());
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate)
{
    Instance *in = (Instance *)c;
    if (!in) return fmi2Error;
    if (!serializedState || !FMUstate) return fail(in, "fmi2DeSerializeFMUstate: NULL argument");
    if (snapshot_invalid(in, "fmi2DeSerializeFMUstate", serializedState, size)) return fmi2Error;
    if (!*FMUstate) {
        *FMUstate = alloc(in, snapshot_size());
        if (!*FMUstate) return fail(in, "fmi2DeSerializeFMUstate: out of memory");
    }
    memcpy(*FMUstate, serializedState, snapshot_size());
    return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[])
{
    Instance *in = (Instance *)c;
    (void)vUnknown_ref, (void)nUnknown, (void)vKnown_ref, (void)nKnown, (void)dvKnown,
        (void)dvUnknown;
    if (!in) return fmi2Error;
    return fail(in, "fmi2GetDirectionalDerivative: not provided "
                    "(providesDirectionalDerivative = false)");
}

/* ---- co-simulation ---- */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    Instance *in = (Instance *)c;
    (void)vr, (void)nvr, (void)order, (void)value;
    if (!in) return fmi2Error;
    return fail(in, "fmi2SetRealInputDerivatives: inputs are held constant over a step "
                    "(canInterpolateInputs = false)");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[], fmi2Real value[])
{
    Instance *in = (Instance *)c;
    (void)vr, (void)nvr, (void)order, (void)value;
    if (!in) return fmi2Error;
    return fail(in, "fmi2GetRealOutputDerivatives: not provided (maxOutputDerivativeOrder = 0)");
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    Instance *in = (Instance *)c;
    const double tc = currentCommunicationPoint, h = communicationStepSize;
    char msg[512];
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!in) return fmi2Error;
    if (not_allowed(in, "fmi2DoStep", PH(ST_STEP))) return fmi2Error;
    if (!isfinite(h) || h < 0.0)
        return fail(in, "fmi2DoStep: communicationStepSize = %g s: must be finite and >= 0", h);
    if (!isfinite(tc) || fabs(tc - in->time) > 1e-9 * (1.0 + fabs(in->time)))
        return fail(in, "fmi2DoStep: currentCommunicationPoint = %.17g s but the FMU is at %.17g s",
                    tc, in->time);
    msg[0] = '\0';
    if (model_step(in->data, h, msg, sizeof msg) != MODEL_OK)
        return fail(in, "fmi2DoStep at t = %g s: %s", tc, msg);
    in->time = tc + h;
    in->outputs_stale = 0;
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c)
{
    Instance *in = (Instance *)c;
    if (!in) return fmi2Error;
    return fail(in, "fmi2CancelStep: doStep is synchronous here, there is nothing to cancel");
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    (void)c, (void)s, (void)value;
    return fmi2Discard;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    Instance *in = (Instance *)c;
    if (!in || !value) return fmi2Error;
    if (s == fmi2LastSuccessfulTime) {
        *value = in->time;
        return fmi2OK;
    }
    return fmi2Discard;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    (void)c, (void)s, (void)value;
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    (void)c;
    if (!value) return fmi2Error;
    if (s == fmi2Terminated) {
        *value = fmi2False;
        return fmi2OK;
    }
    return fmi2Discard;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    (void)c, (void)s, (void)value;
    return fmi2Discard;
}
