/* A model's identity and variable table for the FMI layers (model.h), from its generated
 * model_variables.h. Include it once, in the model's binding file, after its ModelData type.
 *
 * It defines model_guid, model_identifier, model_variables, model_variable_count and
 * model_data_size, and MODEL_SET_STARTS(d), which writes every start value into *d.
 */
#ifndef MODEL_TABLE_H
#define MODEL_TABLE_H

#include <stddef.h>

#include "model.h"
#include "model_variables.h"

const char model_guid[] = MODEL_GUID_STR;
const char model_identifier[] = MODEL_IDENTIFIER_STR;

#define MODEL_TABLE_ENTRY(vr, type, causality, member, name) \
    {vr, type, causality, offsetof(ModelData, member), name},
const ModelVariable model_variables[] = {MODEL_VARIABLES(MODEL_TABLE_ENTRY)};
#undef MODEL_TABLE_ENTRY
const size_t model_variable_count = sizeof model_variables / sizeof model_variables[0];

size_t model_data_size(void) { return sizeof(ModelData); }

#define MODEL_TABLE_START(member, value) d_->member = value;
#define MODEL_SET_STARTS(d)                  \
    do {                                     \
        ModelData *d_ = (d);                 \
        MODEL_STARTS(MODEL_TABLE_START)      \
    } while (0)

#endif
