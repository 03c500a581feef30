/* The C interface the compiled codec module (quadcosim.core.link._codec) offers the other
 * compiled modules, through the capsule quadcosim.core.link._codec._C_API. */
#ifndef QC_CODEC_API_H
#define QC_CODEC_API_H

#include <Python.h>

#include "hil_codec.h"

#define QC_CODEC_CAPSULE "quadcosim.core.link._codec._C_API"
#define QC_CODEC_API_VERSION 1

typedef struct {
    int version;
    /* the frame source state of a compiled Encoder (NULL and TypeError for anything else) */
    qc_encoder *(*encoder_state)(PyObject *encoder);
} qc_codec_api;

/* The codec's interface, importing quadcosim.core.link._codec (NULL and an exception if not). */
static inline const qc_codec_api *qc_import_codec_api(void)
{
    const qc_codec_api *api = (const qc_codec_api *)PyCapsule_Import(QC_CODEC_CAPSULE, 0);
    if (api != NULL && api->version != QC_CODEC_API_VERSION) {
        PyErr_SetString(PyExc_ImportError, "quadcosim.core.link._codec is of another build; reinstall (pip install -e .)");
        return NULL;
    }
    return api;
}

#endif
