/* What the FMI co-simulation layers (fmi2_cosim.c, fmi3_cosim.c) need from a model.
 *
 * A model keeps all its data in one flat block of plain values (no pointers), so the layer can
 * copy it for fmi2GetFMUstate / fmi3GetFMUState and write it out for serialization without
 * knowing what it holds. Variables are described by a table sorted by value reference.
 * build.py generates model_variables.h (the table as macros, the GUID and, for the FMI 3.0
 * layer, MODEL_TIME_VR, the value reference of the independent variable time).
 */
#ifndef MODEL_H
#define MODEL_H

#include <stddef.h>

typedef enum { MV_REAL = 0, MV_INTEGER = 1, MV_BOOLEAN = 2 } ModelVarType;
typedef enum { MV_PARAMETER = 0, MV_INPUT = 1, MV_OUTPUT = 2 } ModelVarCausality;

typedef struct {
    unsigned int vr;
    ModelVarType type;
    ModelVarCausality causality;
    size_t offset; /* byte offset of the value in the model data: double for Real, int otherwise */
    const char *name;
} ModelVariable;

enum { MODEL_OK = 0, MODEL_WARNING = 1, MODEL_ERROR = 3 };

extern const ModelVariable model_variables[]; /* sorted by vr */
extern const size_t model_variable_count;
extern const char model_guid[];
extern const char model_identifier[];

size_t model_data_size(void);
/* Start values of every variable. resources: the FMU's resources folder as a native path without
 * a trailing separator (from the importer's resource location), or NULL when it gave none. */
void model_defaults(void *data, const char *resources);
/* Outputs from the current (possibly unchecked) start values, for reads in Initialization Mode. */
void model_preview(void *data);
/* End of initialization: check parameters (MODEL_ERROR with a message naming the parameter),
 * derive constants, set the initial state and outputs. */
int model_initialize(void *data, char *msg, size_t msg_size);
/* A new input value; may warn (value kept) with a message. */
int model_check_input(const void *data, const ModelVariable *v, double value, char *msg,
                      size_t msg_size);
/* Advance by h seconds, inputs held, and update the outputs; MODEL_ERROR with a message if
 * the step failed. */
int model_step(void *data, double h, char *msg, size_t msg_size);
/* Recompute outputs after inputs changed. */
void model_outputs(void *data);

#endif
