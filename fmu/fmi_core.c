/* The shared part of the FMI layers: see fmi_core.h. */
#include "fmi_core.h"

#include <stdio.h>
#include <string.h>

#define SNAPSHOT_VERSION 1u

typedef struct {
    unsigned magic;
    unsigned version;
    unsigned long long data_size;
    double time;
    int phase;
} SnapshotHeader;

const char *const fmu_category_names[4] = {"logEvents", "logStatusWarning", "logStatusError", "logCalls"};

const char *fmu_category_name(unsigned category)
{
    if (category == CAT_WARNING) return fmu_category_names[1];
    if (category == CAT_ERROR) return fmu_category_names[2];
    if (category == CAT_CALLS) return fmu_category_names[3];
    return fmu_category_names[0];
}

const ModelVariable *fmu_find_var(unsigned vr)
{
    size_t lo = 0, hi = model_variable_count;
    while (lo < hi) {
        const size_t mid = lo + (hi - lo) / 2;
        if (model_variables[mid].vr == vr) return &model_variables[mid];
        if (model_variables[mid].vr < vr) lo = mid + 1;
        else hi = mid;
    }
    return NULL;
}

void fmu_refresh_outputs(void *data, FmuPhase phase, int *stale)
{
    if (!*stale) return;
    if (phase == ST_INSTANTIATED || phase == ST_INITIALIZATION) model_preview(data);
    else model_outputs(data);
    *stale = 0;
}

size_t fmu_snapshot_size(void) { return sizeof(SnapshotHeader) + model_data_size(); }

void fmu_snapshot_write(void *dst, unsigned magic, double time, FmuPhase phase, const void *data)
{
    SnapshotHeader h;
    memset(&h, 0, sizeof h); /* padding bytes too, so equal states serialize to equal bytes */
    h.magic = magic;
    h.version = SNAPSHOT_VERSION;
    h.data_size = model_data_size();
    h.time = time;
    h.phase = (int)phase;
    memcpy(dst, &h, sizeof h);
    memcpy((char *)dst + sizeof h, data, model_data_size());
}

int fmu_snapshot_invalid(const void *src, size_t size, unsigned magic, char *why, size_t why_size)
{
    SnapshotHeader h;
    if (size != fmu_snapshot_size()) {
        snprintf(why, why_size, "state of %lu bytes, this FMU's states have %lu bytes", (unsigned long)size,
                 (unsigned long)fmu_snapshot_size());
        return 1;
    }
    memcpy(&h, src, sizeof h);
    if (h.magic != magic || h.version != SNAPSHOT_VERSION || h.data_size != model_data_size()) {
        snprintf(why, why_size, "the bytes are not a state of this FMU (wrong magic, version or size)");
        return 1;
    }
    if (h.phase != ST_INSTANTIATED && h.phase != ST_INITIALIZATION && h.phase != ST_STEP &&
        h.phase != ST_TERMINATED) {
        snprintf(why, why_size, "the state records an invalid phase %d", h.phase);
        return 1;
    }
    return 0;
}

void fmu_snapshot_read(const void *src, double *time, FmuPhase *phase, void *data)
{
    SnapshotHeader h;
    memcpy(&h, src, sizeof h);
    *time = h.time;
    *phase = (FmuPhase)h.phase;
    memcpy(data, (const char *)src + sizeof h, model_data_size());
}
