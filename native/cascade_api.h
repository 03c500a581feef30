/* The C interface the compiled cascade module (quadcosim.controller.laws._cascade) offers the
 * other compiled modules, through the capsule quadcosim.controller.laws._cascade._C_API: the
 * qc_cascade inside a Cascade object (no copy: the object's own state flies) and the step. */
#ifndef QC_CASCADE_API_H
#define QC_CASCADE_API_H

#include <Python.h>

#include "cascade.h"

#define QC_CASCADE_CAPSULE "quadcosim.controller.laws._cascade._C_API"
#define QC_CASCADE_API_VERSION 1

typedef struct {
    int version;
    /* the qc_cascade of a compiled Cascade (NULL and TypeError for anything else) */
    qc_cascade *(*cascade_state)(PyObject *cascade);
    /* qc_cascade_step of the module's own build */
    int (*step)(qc_cascade *c, const double s[13], const double ref[11], double dt, double out[11]);
} qc_cascade_api;

/* The cascade's interface, importing quadcosim.controller.laws._cascade (NULL and an exception if not). */
static inline const qc_cascade_api *qc_import_cascade_api(void)
{
    const qc_cascade_api *api = (const qc_cascade_api *)PyCapsule_Import(QC_CASCADE_CAPSULE, 0);
    if (api != NULL && api->version != QC_CASCADE_API_VERSION) {
        PyErr_SetString(PyExc_ImportError, "quadcosim.controller.laws._cascade is of another build; reinstall (pip install -e .)");
        return NULL;
    }
    return api;
}

#endif
