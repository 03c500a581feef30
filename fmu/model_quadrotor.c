/* Binds the quadrotor physics (quadrotor.c) to the generic FMI layer's model interface (model.h).
 *
 * model_variables.h is generated from variables.py by build.py, together with
 * modelDescription.xml, so value references, start values and the XML cannot disagree.
 */
#include <stddef.h>
#include <stdio.h>
#include <string.h>

#include "model.h"
#include "quadrotor.h"

typedef struct {
    QuadParams p;
    QuadInputs u;
    QuadState s;
    QuadOutputs y;
    QuadConst c;
} ModelData;

#include "model_table.h"

void model_defaults(void *data, const char *resources)
{
    ModelData *d = (ModelData *)data;
    (void)resources; /* the plant has none */
    memset(d, 0, sizeof *d);
    MODEL_SET_STARTS(d);
}

static void start_state(ModelData *d)
{
    quad_prepare(&d->p, &d->c);
    quad_initial_state(&d->p, &d->s);
    quad_outputs(&d->p, &d->c, &d->u, &d->s, &d->y);
}

void model_preview(void *data) { start_state((ModelData *)data); }

int model_initialize(void *data, char *msg, size_t msg_size)
{
    ModelData *d = (ModelData *)data;
    if (quad_check_params(&d->p, msg, msg_size)) return MODEL_ERROR;
    start_state(d);
    return MODEL_OK;
}

int model_check_input(const void *data, const ModelVariable *v, double value, char *msg,
                      size_t msg_size)
{
    const ModelData *d = (const ModelData *)data;
    const size_t first = offsetof(ModelData, u.omega_cmd[0]);
    const size_t last = offsetof(ModelData, u.omega_cmd[3]);
    if (v->offset >= first && v->offset <= last && (value < 0.0 || value > d->p.omega_max)) {
        snprintf(msg, msg_size,
                 "%s = %g rad/s is outside [0, omega_max = %g rad/s]: the rotor is driven at "
                 "the clamped value",
                 v->name, value, d->p.omega_max);
        return MODEL_WARNING;
    }
    return MODEL_OK;
}

int model_step(void *data, double h, char *msg, size_t msg_size)
{
    ModelData *d = (ModelData *)data;
    if (quad_advance(&d->p, &d->c, &d->u, &d->s, h)) {
        snprintf(msg, msg_size,
                 "the state became non-finite (the vehicle diverged): check the parameters, "
                 "inputs and dt_internal");
        return MODEL_ERROR;
    }
    quad_outputs(&d->p, &d->c, &d->u, &d->s, &d->y);
    return MODEL_OK;
}

void model_outputs(void *data)
{
    ModelData *d = (ModelData *)data;
    quad_outputs(&d->p, &d->c, &d->u, &d->s, &d->y);
}
