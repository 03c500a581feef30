/* What the FMI 2.0 and FMI 3.0 layers (fmi2_cosim.c, fmi3_cosim.c) share, in neither version's
 * types: the instance phases, the log categories, the variable lookup and the FMU-state snapshot.
 *
 * A snapshot is a header (magic, version, data size, time, phase) followed by the model's flat
 * data block (model.h). Each layer has its own magic, so neither reads the other's states.
 */
#ifndef FMI_CORE_H
#define FMI_CORE_H

#include <stddef.h>

#include "model.h"

/* The phases of an instance; ST_STEP is FMI 2.0's "step complete" and FMI 3.0's Step Mode. */
typedef enum {
    ST_INSTANTIATED,
    ST_INITIALIZATION,
    ST_STEP,
    ST_TERMINATED,
    ST_ERROR
} FmuPhase;

#define PH(p) (1u << (p))
#define ANY_ALIVE (PH(ST_INSTANTIATED) | PH(ST_INITIALIZATION) | PH(ST_STEP) | PH(ST_TERMINATED))

enum { CAT_EVENTS = 1u, CAT_WARNING = 2u, CAT_ERROR = 4u, CAT_CALLS = 8u, CAT_ALL = 15u };

/* The log category names, in the order of the CAT_ bits; and the name of one bit. */
extern const char *const fmu_category_names[4];
const char *fmu_category_name(unsigned category);

/* The variable of value reference vr, or NULL (binary search of the sorted table). */
const ModelVariable *fmu_find_var(unsigned vr);

/* Bring the outputs up to date when *stale: a preview before initialization ends. */
void fmu_refresh_outputs(void *data, FmuPhase phase, int *stale);

/* Bytes of one snapshot. */
size_t fmu_snapshot_size(void);
/* Write the snapshot of (time, phase, data) to dst (fmu_snapshot_size() bytes). */
void fmu_snapshot_write(void *dst, unsigned magic, double time, FmuPhase phase, const void *data);
/* 0 when src holds a snapshot of this model made by the layer of this magic; else 1, with the
 * reason in why. */
int fmu_snapshot_invalid(const void *src, size_t size, unsigned magic, char *why, size_t why_size);
/* Read a checked snapshot into (time, phase, data). */
void fmu_snapshot_read(const void *src, double *time, FmuPhase *phase, void *data);

#endif
