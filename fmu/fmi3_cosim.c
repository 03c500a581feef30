/* FMI 3.0 co-simulation plumbing around any model that implements model.h.
 *
 * State machine, logging through the importer's logMessage callback, variable access by value
 * reference (Float64, Int32, Boolean), FMU state get/set/serialize. Knows nothing of the
 * physics. Every instance owns its own model data: there is no global mutable state, so many
 * instances can live in one process. Co-simulation without event mode, early return or
 * intermediate update; every other interface type and function of fmi3Functions.h is exported
 * and answers fmi3Error with the reason.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "fmi_core.h"
#include "model.h"
/* only for MODEL_TIME_VR, the value reference of the independent variable (time) */
#include "model_variables.h"




typedef struct {
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback log;
    char *name;
    int logging_on;
    unsigned categories;
    FmuPhase phase;
    double time;
    int outputs_stale;
    void *data;
    char *resources; /* the resources folder without its trailing separator, or NULL */
} Instance;

/* An FMU state snapshot; serialized as header + time + phase + model data. The magic differs
 * from the FMI 2.0 layer's, so the two layers never read each other's bytes. */
#define SNAPSHOT_MAGIC 0x33434651u /* "QFC3" */

static void log_msg(const Instance *in, fmi3Status status, unsigned category, const char *fmt, ...)
{
    char buf[1024];
    const char *cat = fmu_category_name(category);
    va_list ap;
    if (!in->log) return;
    /* errors are always reported: they are the reason a call failed, not debug output */
    if (category != CAT_ERROR && (!in->logging_on || !(in->categories & category))) return;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    in->log(in->env, status, cat, buf);
}

static fmi3Status fail(Instance *in, const char *fmt, ...)
{
    char buf[1024];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    in->phase = ST_ERROR;
    log_msg(in, fmi3Error, CAT_ERROR, "%s", buf);
    return fmi3Error;
}

/* An unsupported function: fmi3Error (so the Error state, as for any error) with the reason. */
static fmi3Status unsupported(fmi3Instance instance, const char *fn, const char *why)
{
    Instance *in = (Instance *)instance;
    if (!in) return fmi3Error;
    return fail(in, "%s is not supported: %s", fn, why);
}

static const char *phase_name(FmuPhase p)
{
    switch (p) {
    case ST_INSTANTIATED: return "Instantiated";
    case ST_INITIALIZATION: return "Initialization Mode";
    case ST_STEP: return "Step Mode";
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

static void refresh_outputs(Instance *in) { fmu_refresh_outputs(in->data, in->phase, &in->outputs_stale); }

/* ---- common functions ---- */

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[])
{
    Instance *in = (Instance *)instance;
    size_t i, k;
    unsigned mask = 0;
    if (!in) return fmi3Error;
    if (nCategories == 0) {
        in->logging_on = loggingOn;
        in->categories = CAT_ALL;
        return fmi3OK;
    }
    for (i = 0; i < nCategories; i++) {
        for (k = 0; k < 4; k++)
            if (categories[i] && strcmp(categories[i], fmu_category_names[k]) == 0) break;
        if (k == 4)
            return fail(in, "fmi3SetDebugLogging: unknown log category \"%s\"; known: logEvents, "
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
    return fmi3OK;
}

/* A temporary instance that only logs, for refusals before an instance exists. */
static Instance log_only(fmi3String instanceName, fmi3InstanceEnvironment env,
                         fmi3LogMessageCallback logMessage)
{
    Instance tmp;
    memset(&tmp, 0, sizeof tmp);
    tmp.env = env;
    tmp.log = logMessage;
    tmp.name = (char *)(instanceName ? instanceName : "");
    tmp.logging_on = 1;
    tmp.categories = CAT_ALL;
    return tmp;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage)
{
    Instance tmp = log_only(instanceName, instanceEnvironment, logMessage);
    (void)instantiationToken, (void)resourcePath, (void)visible, (void)loggingOn;
    log_msg(&tmp, fmi3Error, CAT_ERROR,
            "fmi3InstantiateModelExchange: %s implements co-simulation only "
            "(use fmi3InstantiateCoSimulation)", model_identifier);
    return NULL;
}

fmi3Instance fmi3InstantiateScheduledExecution(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
    fmi3LockPreemptionCallback lockPreemption, fmi3UnlockPreemptionCallback unlockPreemption)
{
    Instance tmp = log_only(instanceName, instanceEnvironment, logMessage);
    (void)instantiationToken, (void)resourcePath, (void)visible, (void)loggingOn,
        (void)clockUpdate, (void)lockPreemption, (void)unlockPreemption;
    log_msg(&tmp, fmi3Error, CAT_ERROR,
            "fmi3InstantiateScheduledExecution: %s implements co-simulation only "
            "(use fmi3InstantiateCoSimulation)", model_identifier);
    return NULL;
}

fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
    fmi3Boolean earlyReturnAllowed, const fmi3ValueReference requiredIntermediateVariables[],
    size_t nRequiredIntermediateVariables, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3IntermediateUpdateCallback intermediateUpdate)
{
    Instance tmp = log_only(instanceName, instanceEnvironment, logMessage), *in;
    const char *name = tmp.name;
    (void)visible, (void)earlyReturnAllowed, (void)intermediateUpdate;
    (void)requiredIntermediateVariables;
    if (eventModeUsed) {
        log_msg(&tmp, fmi3Error, CAT_ERROR,
                "fmi3InstantiateCoSimulation: %s has no event mode (hasEventMode = false): "
                "instantiate with eventModeUsed = false", model_identifier);
        return NULL;
    }
    if (nRequiredIntermediateVariables > 0) {
        log_msg(&tmp, fmi3Error, CAT_ERROR,
                "fmi3InstantiateCoSimulation: %s provides no intermediate update "
                "(providesIntermediateUpdate = false): pass no requiredIntermediateVariables",
                model_identifier);
        return NULL;
    }
    if (!instantiationToken || strcmp(instantiationToken, model_guid) != 0) {
        log_msg(&tmp, fmi3Error, CAT_ERROR,
                "fmi3InstantiateCoSimulation: instantiationToken \"%s\" does not match this "
                "binary's \"%s\": the modelDescription.xml and binary come from different builds",
                instantiationToken ? instantiationToken : "(null)", model_guid);
        return NULL;
    }
    in = (Instance *)calloc(1, sizeof *in);
    if (!in) return NULL;
    *in = tmp;
    in->name = (char *)calloc(strlen(name) + 1, 1);
    in->data = calloc(model_data_size(), 1);
    /* FMI 3.0 gives the resources folder as a native path ending in a separator */
    if (resourcePath && *resourcePath) {
        size_t n = strlen(resourcePath);
        while (n > 1 && (resourcePath[n - 1] == '/' || resourcePath[n - 1] == '\\')) n--;
        in->resources = (char *)calloc(n + 1, 1);
        if (in->resources) memcpy(in->resources, resourcePath, n);
    }
    if (!in->name || !in->data || (resourcePath && *resourcePath && !in->resources)) {
        free(in->name);
        free(in->data);
        free(in->resources);
        free(in);
        return NULL;
    }
    memcpy(in->name, name, strlen(name) + 1);
    in->logging_on = loggingOn;
    in->categories = CAT_ALL;
    in->phase = ST_INSTANTIATED;
    in->time = 0.0;
    model_defaults(in->data, in->resources);
    in->outputs_stale = 1;
    log_msg(in, fmi3OK, CAT_EVENTS, "instantiated %s \"%s\" (resources: %s)", model_identifier, in->name,
            in->resources ? in->resources : "none given");
    return in;
}

void fmi3FreeInstance(fmi3Instance instance)
{
    Instance *in = (Instance *)instance;
    if (!in) return;
    free(in->resources);
    free(in->data);
    free(in->name);
    free(in);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime)
{
    Instance *in = (Instance *)instance;
    (void)toleranceDefined, (void)tolerance, (void)stopTimeDefined, (void)stopTime;
    if (!in) return fmi3Error;
    if (not_allowed(in, "fmi3EnterInitializationMode", PH(ST_INSTANTIATED))) return fmi3Error;
    if (!isfinite(startTime))
        return fail(in, "fmi3EnterInitializationMode: startTime is not finite");
    in->time = startTime;
    in->phase = ST_INITIALIZATION;
    in->outputs_stale = 1;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance)
{
    Instance *in = (Instance *)instance;
    char msg[512];
    if (!in) return fmi3Error;
    if (not_allowed(in, "fmi3ExitInitializationMode", PH(ST_INITIALIZATION))) return fmi3Error;
    msg[0] = '\0';
    if (model_initialize(in->data, msg, sizeof msg) != MODEL_OK)
        return fail(in, "fmi3ExitInitializationMode: %s", msg);
    in->phase = ST_STEP;
    in->outputs_stale = 0;
    log_msg(in, fmi3OK, CAT_EVENTS, "initialized at t = %g s", in->time);
    return fmi3OK;
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance)
{
    return unsupported(instance, "fmi3EnterEventMode", "the FMU has no event mode (hasEventMode = false)");
}

fmi3Status fmi3Terminate(fmi3Instance instance)
{
    Instance *in = (Instance *)instance;
    if (!in) return fmi3Error;
    if (not_allowed(in, "fmi3Terminate", PH(ST_STEP))) return fmi3Error;
    in->phase = ST_TERMINATED;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance instance)
{
    Instance *in = (Instance *)instance;
    if (!in) return fmi3Error;
    model_defaults(in->data, in->resources);
    in->phase = ST_INSTANTIATED;
    in->time = 0.0;
    in->outputs_stale = 1;
    return fmi3OK;
}

/* ---- variable access ---- */

static const char *const type_names[] = {"Float64", "Int32", "Boolean"};

static const ModelVariable *lookup(Instance *in, const char *fn, fmi3ValueReference vr,
                                   ModelVarType type)
{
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
        fail(in, "%s: parameter %s is fixed: set it before fmi3ExitInitializationMode", fn,
             v->name);
        return 1;
    }
    return 0;
}

/* All variables are scalars, so nValues must equal nValueReferences. */
static int bad_arrays(Instance *in, const char *fn, const fmi3ValueReference vr[], size_t nvr,
                      const void *values, size_t nValues)
{
    if (nvr > 0 && (!vr || !values)) {
        fail(in, "%s: NULL array", fn);
        return 1;
    }
    if (nValues != nvr) {
        fail(in, "%s: nValues = %lu but %lu value references: every variable of this FMU is a "
                 "scalar", fn, (unsigned long)nValues, (unsigned long)nvr);
        return 1;
    }
    return 0;
}

#define GET_PHASES (ANY_ALIVE | PH(ST_ERROR))
#define SET_PHASES (PH(ST_INSTANTIATED) | PH(ST_INITIALIZATION) | PH(ST_STEP))

static fmi3Status get_values(fmi3Instance instance, const char *fn, const fmi3ValueReference vr[],
                             size_t nvr, ModelVarType type, void *values, size_t nValues)
{
    Instance *in = (Instance *)instance;
    size_t i;
    if (!in) return fmi3Error;
    if (not_allowed(in, fn, GET_PHASES)) return fmi3Error;
    if (bad_arrays(in, fn, vr, nvr, values, nValues)) return fmi3Error;
    refresh_outputs(in);
    for (i = 0; i < nvr; i++) {
        const ModelVariable *v;
        const char *src;
        if (type == MV_REAL && vr[i] == MODEL_TIME_VR) {
            ((fmi3Float64 *)values)[i] = in->time;
            continue;
        }
        v = lookup(in, fn, vr[i], type);
        if (!v) return fmi3Error;
        src = (const char *)in->data + v->offset;
        if (type == MV_REAL) memcpy((fmi3Float64 *)values + i, src, sizeof(double));
        else {
            int x;
            memcpy(&x, src, sizeof x);
            if (type == MV_INTEGER) ((fmi3Int32 *)values)[i] = (fmi3Int32)x;
            else ((fmi3Boolean *)values)[i] = x ? fmi3True : fmi3False;
        }
    }
    return fmi3OK;
}

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Float64 values[], size_t nValues)
{
    return get_values(instance, "fmi3GetFloat64", valueReferences, nValueReferences, MV_REAL,
                      values, nValues);
}

fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Int32 values[], size_t nValues)
{
    return get_values(instance, "fmi3GetInt32", valueReferences, nValueReferences, MV_INTEGER,
                      values, nValues);
}

fmi3Status fmi3GetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Boolean values[], size_t nValues)
{
    return get_values(instance, "fmi3GetBoolean", valueReferences, nValueReferences, MV_BOOLEAN,
                      values, nValues);
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Float64 values[], size_t nValues)
{
    static const char fn[] = "fmi3SetFloat64";
    Instance *in = (Instance *)instance;
    fmi3Status status = fmi3OK;
    size_t i;
    if (!in) return fmi3Error;
    if (not_allowed(in, fn, SET_PHASES)) return fmi3Error;
    if (bad_arrays(in, fn, valueReferences, nValueReferences, values, nValues)) return fmi3Error;
    for (i = 0; i < nValueReferences; i++) {
        const ModelVariable *v;
        char msg[512];
        if (valueReferences[i] == MODEL_TIME_VR)
            return fail(in, "%s: time (value reference %u) is the independent variable and "
                            "cannot be set", fn, (unsigned)MODEL_TIME_VR);
        v = lookup(in, fn, valueReferences[i], MV_REAL);
        if (!v || check_settable(in, fn, v)) return fmi3Error;
        if (!isfinite(values[i]))
            return fail(in, "%s: %s = %g is not finite: give a finite value", fn, v->name,
                        values[i]);
        if (v->causality == MV_INPUT &&
            model_check_input(in->data, v, values[i], msg, sizeof msg) != MODEL_OK) {
            log_msg(in, fmi3Warning, CAT_WARNING, "%s: %s", fn, msg);
            status = fmi3Warning;
        }
        memcpy((char *)in->data + v->offset, &values[i], sizeof(double));
    }
    in->outputs_stale = 1;
    return status;
}

static fmi3Status set_ints(fmi3Instance instance, const char *fn, const fmi3ValueReference vr[],
                           size_t nvr, ModelVarType type, const fmi3Int32 *ints,
                           const fmi3Boolean *bools, size_t nValues)
{
    Instance *in = (Instance *)instance;
    size_t i;
    if (!in) return fmi3Error;
    if (not_allowed(in, fn, SET_PHASES)) return fmi3Error;
    if (bad_arrays(in, fn, vr, nvr, ints ? (const void *)ints : (const void *)bools, nValues))
        return fmi3Error;
    for (i = 0; i < nvr; i++) {
        const ModelVariable *v = lookup(in, fn, vr[i], type);
        int x;
        if (!v || check_settable(in, fn, v)) return fmi3Error;
        x = type == MV_BOOLEAN ? (bools[i] ? 1 : 0) : (int)ints[i];
        memcpy((char *)in->data + v->offset, &x, sizeof x);
    }
    in->outputs_stale = 1;
    return fmi3OK;
}

fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Int32 values[], size_t nValues)
{
    return set_ints(instance, "fmi3SetInt32", valueReferences, nValueReferences, MV_INTEGER,
                    values, NULL, nValues);
}

fmi3Status fmi3SetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Boolean values[], size_t nValues)
{
    return set_ints(instance, "fmi3SetBoolean", valueReferences, nValueReferences, MV_BOOLEAN,
                    NULL, values, nValues);
}

/* Types this FMU has no variables of: any value reference is unknown. */
static fmi3Status no_such_type(fmi3Instance instance, const char *fn, const char *type,
                               const fmi3ValueReference vr[], size_t nvr)
{
    Instance *in = (Instance *)instance;
    if (!in) return fmi3Error;
    if (nvr == 0) return fmi3OK;
    return fail(in, "%s: unknown value reference %u (this FMU has no %s variables)", fn,
                vr ? (unsigned)vr[0] : 0u, type);
}

#define NO_SUCH_GETTER(fn, ctype, tname)                                                          \
    fmi3Status fn(fmi3Instance instance, const fmi3ValueReference valueReferences[],             \
                  size_t nValueReferences, ctype values[], size_t nValues)                       \
    {                                                                                            \
        (void)values, (void)nValues;                                                             \
        return no_such_type(instance, #fn, tname, valueReferences, nValueReferences);            \
    }
#define NO_SUCH_SETTER(fn, ctype, tname)                                                          \
    fmi3Status fn(fmi3Instance instance, const fmi3ValueReference valueReferences[],             \
                  size_t nValueReferences, const ctype values[], size_t nValues)                 \
    {                                                                                            \
        (void)values, (void)nValues;                                                             \
        return no_such_type(instance, #fn, tname, valueReferences, nValueReferences);            \
    }

NO_SUCH_GETTER(fmi3GetFloat32, fmi3Float32, "Float32")
NO_SUCH_GETTER(fmi3GetInt8, fmi3Int8, "Int8")
NO_SUCH_GETTER(fmi3GetUInt8, fmi3UInt8, "UInt8")
NO_SUCH_GETTER(fmi3GetInt16, fmi3Int16, "Int16")
NO_SUCH_GETTER(fmi3GetUInt16, fmi3UInt16, "UInt16")
NO_SUCH_GETTER(fmi3GetUInt32, fmi3UInt32, "UInt32")
NO_SUCH_GETTER(fmi3GetInt64, fmi3Int64, "Int64")
NO_SUCH_GETTER(fmi3GetUInt64, fmi3UInt64, "UInt64")
NO_SUCH_GETTER(fmi3GetString, fmi3String, "String")
NO_SUCH_SETTER(fmi3SetFloat32, fmi3Float32, "Float32")
NO_SUCH_SETTER(fmi3SetInt8, fmi3Int8, "Int8")
NO_SUCH_SETTER(fmi3SetUInt8, fmi3UInt8, "UInt8")
NO_SUCH_SETTER(fmi3SetInt16, fmi3Int16, "Int16")
NO_SUCH_SETTER(fmi3SetUInt16, fmi3UInt16, "UInt16")
NO_SUCH_SETTER(fmi3SetUInt32, fmi3UInt32, "UInt32")
NO_SUCH_SETTER(fmi3SetInt64, fmi3Int64, "Int64")
NO_SUCH_SETTER(fmi3SetUInt64, fmi3UInt64, "UInt64")
NO_SUCH_SETTER(fmi3SetString, fmi3String, "String")

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, size_t valueSizes[], fmi3Binary values[],
                         size_t nValues)
{
    (void)valueSizes, (void)values, (void)nValues;
    return no_such_type(instance, "fmi3GetBinary", "Binary", valueReferences, nValueReferences);
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, const size_t valueSizes[],
                         const fmi3Binary values[], size_t nValues)
{
    (void)valueSizes, (void)values, (void)nValues;
    return no_such_type(instance, "fmi3SetBinary", "Binary", valueReferences, nValueReferences);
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

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    Instance *in = (Instance *)instance;
    if (!in) return fmi3Error;
    if (not_allowed(in, "fmi3GetFMUState", ANY_ALIVE)) return fmi3Error;
    if (!FMUState) return fail(in, "fmi3GetFMUState: NULL pointer");
    if (!*FMUState) {
        *FMUState = calloc(snapshot_size(), 1);
        if (!*FMUState) return fail(in, "fmi3GetFMUState: out of memory");
    }
    write_snapshot(in, *FMUState);
    return fmi3OK;
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState)
{
    Instance *in = (Instance *)instance;
    if (!in) return fmi3Error;
    if (not_allowed(in, "fmi3SetFMUState", ANY_ALIVE)) return fmi3Error;
    if (!FMUState) return fail(in, "fmi3SetFMUState: NULL state");
    if (snapshot_invalid(in, "fmi3SetFMUState", FMUState, snapshot_size())) return fmi3Error;
    read_snapshot(in, FMUState);
    return fmi3OK;
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    Instance *in = (Instance *)instance;
    if (!in) return fmi3Error;
    if (FMUState && *FMUState) {
        free(*FMUState);
        *FMUState = NULL;
    }
    return fmi3OK;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size)
{
    Instance *in = (Instance *)instance;
    if (!in) return fmi3Error;
    if (!FMUState || !size) return fail(in, "fmi3SerializedFMUStateSize: NULL argument");
    *size = snapshot_size();
    return fmi3OK;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState,
                                 fmi3Byte serializedState[], size_t size)
{
    Instance *in = (Instance *)instance;
    if (!in) return fmi3Error;
    if (!FMUState || !serializedState) return fail(in, "fmi3SerializeFMUState: NULL argument");
    if (size < snapshot_size())
        return fail(in, "fmi3SerializeFMUState: buffer of %lu bytes, %lu needed",
                    (unsigned long)size, (unsigned long)snapshot_size());
    memcpy(serializedState, FMUState, snapshot_size());
    return fmi3OK;
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[],
                                   size_t size, fmi3FMUState *FMUState)
{
    Instance *in = (Instance *)instance;
    if (!in) return fmi3Error;
    if (!serializedState || !FMUState) return fail(in, "fmi3DeserializeFMUState: NULL argument");
    if (snapshot_invalid(in, "fmi3DeserializeFMUState", serializedState, size)) return fmi3Error;
    if (!*FMUState) {
        *FMUState = calloc(snapshot_size(), 1);
        if (!*FMUState) return fail(in, "fmi3DeserializeFMUState: out of memory");
    }
    memcpy(*FMUState, serializedState, snapshot_size());
    return fmi3OK;
}

/* ---- co-simulation ---- */

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime)
{
    Instance *in = (Instance *)instance;
    const double tc = currentCommunicationPoint, h = communicationStepSize;
    char msg[512];
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!in) return fmi3Error;
    if (eventHandlingNeeded) *eventHandlingNeeded = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (earlyReturn) *earlyReturn = fmi3False;
    if (lastSuccessfulTime) *lastSuccessfulTime = in->time;
    if (not_allowed(in, "fmi3DoStep", PH(ST_STEP))) return fmi3Error;
    if (!isfinite(h) || h < 0.0)
        return fail(in, "fmi3DoStep: communicationStepSize = %g s: must be finite and >= 0", h);
    if (!isfinite(tc) || fabs(tc - in->time) > 1e-9 * (1.0 + fabs(in->time)))
        return fail(in, "fmi3DoStep: currentCommunicationPoint = %.17g s but the FMU is at %.17g s",
                    tc, in->time);
    msg[0] = '\0';
    if (model_step(in->data, h, msg, sizeof msg) != MODEL_OK)
        return fail(in, "fmi3DoStep at t = %g s: %s", tc, msg);
    in->time = tc + h;
    in->outputs_stale = 0;
    if (lastSuccessfulTime) *lastSuccessfulTime = in->time;
    return fmi3OK;
}

fmi3Status fmi3EnterStepMode(fmi3Instance instance)
{
    return unsupported(instance, "fmi3EnterStepMode",
                       "the FMU has no event mode (hasEventMode = false); fmi3ExitInitializationMode "
                       "enters Step Mode");
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                    size_t nValueReferences, const fmi3Int32 orders[],
                                    fmi3Float64 values[], size_t nValues)
{
    (void)valueReferences, (void)nValueReferences, (void)orders, (void)values, (void)nValues;
    return unsupported(instance, "fmi3GetOutputDerivatives", "maxOutputDerivativeOrder = 0");
}

/* ---- not supported: other interface types, clocks, derivatives, dependencies ---- */

#define NO_CLOCKS "the FMU has no clocks"
#define NO_ME "the FMU implements co-simulation only (no model exchange)"
#define NO_SE "the FMU implements co-simulation only (no scheduled execution)"

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Clock values[])
{
    (void)valueReferences, (void)nValueReferences, (void)values;
    return unsupported(instance, "fmi3GetClock", NO_CLOCKS);
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Clock values[])
{
    (void)valueReferences, (void)nValueReferences, (void)values;
    return unsupported(instance, "fmi3SetClock", NO_CLOCKS);
}

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance,
                                               fmi3ValueReference valueReference,
                                               size_t *nDependencies)
{
    (void)valueReference, (void)nDependencies;
    return unsupported(instance, "fmi3GetNumberOfVariableDependencies",
                       "the modelDescription.xml declares the dependencies (every output depends "
                       "on every input and parameter)");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[],
                                       fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[],
                                       fmi3DependencyKind dependencyKinds[], size_t nDependencies)
{
    (void)dependent, (void)elementIndicesOfDependent, (void)independents,
        (void)elementIndicesOfIndependents, (void)dependencyKinds, (void)nDependencies;
    return unsupported(instance, "fmi3GetVariableDependencies",
                       "the modelDescription.xml declares the dependencies (every output depends "
                       "on every input and parameter)");
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                        size_t nUnknowns, const fmi3ValueReference knowns[],
                                        size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                        fmi3Float64 sensitivity[], size_t nSensitivity)
{
    (void)unknowns, (void)nUnknowns, (void)knowns, (void)nKnowns, (void)seed, (void)nSeed,
        (void)sensitivity, (void)nSensitivity;
    return unsupported(instance, "fmi3GetDirectionalDerivative",
                       "providesDirectionalDerivatives = false");
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                    size_t nUnknowns, const fmi3ValueReference knowns[],
                                    size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                    fmi3Float64 sensitivity[], size_t nSensitivity)
{
    (void)unknowns, (void)nUnknowns, (void)knowns, (void)nKnowns, (void)seed, (void)nSeed,
        (void)sensitivity, (void)nSensitivity;
    return unsupported(instance, "fmi3GetAdjointDerivative", "providesAdjointDerivatives = false");
}

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance)
{
    return unsupported(instance, "fmi3EnterConfigurationMode", "the FMU has no structural parameters");
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance)
{
    return unsupported(instance, "fmi3ExitConfigurationMode", "the FMU has no structural parameters");
}

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, fmi3Float64 intervals[],
                                  fmi3IntervalQualifier qualifiers[])
{
    (void)valueReferences, (void)nValueReferences, (void)intervals, (void)qualifiers;
    return unsupported(instance, "fmi3GetIntervalDecimal", NO_CLOCKS);
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, fmi3UInt64 counters[],
                                   fmi3UInt64 resolutions[], fmi3IntervalQualifier qualifiers[])
{
    (void)valueReferences, (void)nValueReferences, (void)counters, (void)resolutions,
        (void)qualifiers;
    return unsupported(instance, "fmi3GetIntervalFraction", NO_CLOCKS);
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, fmi3Float64 shifts[])
{
    (void)valueReferences, (void)nValueReferences, (void)shifts;
    return unsupported(instance, "fmi3GetShiftDecimal", NO_CLOCKS);
}

fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, fmi3UInt64 counters[],
                                fmi3UInt64 resolutions[])
{
    (void)valueReferences, (void)nValueReferences, (void)counters, (void)resolutions;
    return unsupported(instance, "fmi3GetShiftFraction", NO_CLOCKS);
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, const fmi3Float64 intervals[])
{
    (void)valueReferences, (void)nValueReferences, (void)intervals;
    return unsupported(instance, "fmi3SetIntervalDecimal", NO_CLOCKS);
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, const fmi3UInt64 counters[],
                                   const fmi3UInt64 resolutions[])
{
    (void)valueReferences, (void)nValueReferences, (void)counters, (void)resolutions;
    return unsupported(instance, "fmi3SetIntervalFraction", NO_CLOCKS);
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, const fmi3Float64 shifts[])
{
    (void)valueReferences, (void)nValueReferences, (void)shifts;
    return unsupported(instance, "fmi3SetShiftDecimal", NO_CLOCKS);
}

fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, const fmi3UInt64 counters[],
                                const fmi3UInt64 resolutions[])
{
    (void)valueReferences, (void)nValueReferences, (void)counters, (void)resolutions;
    return unsupported(instance, "fmi3SetShiftFraction", NO_CLOCKS);
}

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance)
{
    return unsupported(instance, "fmi3EvaluateDiscreteStates", "providesEvaluateDiscreteStates = false");
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation,
                                    fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged,
                                    fmi3Boolean *nextEventTimeDefined, fmi3Float64 *nextEventTime)
{
    (void)discreteStatesNeedUpdate, (void)terminateSimulation,
        (void)nominalsOfContinuousStatesChanged, (void)valuesOfContinuousStatesChanged,
        (void)nextEventTimeDefined, (void)nextEventTime;
    return unsupported(instance, "fmi3UpdateDiscreteStates",
                       "the FMU has no event mode (hasEventMode = false)");
}

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance)
{
    return unsupported(instance, "fmi3EnterContinuousTimeMode", NO_ME);
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance,
                                       fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation)
{
    (void)noSetFMUStatePriorToCurrentPoint, (void)enterEventMode, (void)terminateSimulation;
    return unsupported(instance, "fmi3CompletedIntegratorStep", NO_ME);
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time)
{
    (void)time;
    return unsupported(instance, "fmi3SetTime", NO_ME);
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates)
{
    (void)continuousStates, (void)nContinuousStates;
    return unsupported(instance, "fmi3SetContinuousStates", NO_ME);
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates)
{
    (void)derivatives, (void)nContinuousStates;
    return unsupported(instance, "fmi3GetContinuousStateDerivatives", NO_ME);
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[],
                                  size_t nEventIndicators)
{
    (void)eventIndicators, (void)nEventIndicators;
    return unsupported(instance, "fmi3GetEventIndicators", NO_ME);
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[],
                                   size_t nContinuousStates)
{
    (void)continuousStates, (void)nContinuousStates;
    return unsupported(instance, "fmi3GetContinuousStates", NO_ME);
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[],
                                             size_t nContinuousStates)
{
    (void)nominals, (void)nContinuousStates;
    return unsupported(instance, "fmi3GetNominalsOfContinuousStates", NO_ME);
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators)
{
    (void)nEventIndicators;
    return unsupported(instance, "fmi3GetNumberOfEventIndicators", NO_ME);
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates)
{
    (void)nContinuousStates;
    return unsupported(instance, "fmi3GetNumberOfContinuousStates", NO_ME);
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime)
{
    (void)clockReference, (void)activationTime;
    return unsupported(instance, "fmi3ActivateModelPartition", NO_SE);
}
