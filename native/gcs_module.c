/* quadcosim.controller.groundstation._gcs: the ground-station links' MAVLink framing in C.
 *
 * pack(msg, seq, sysid, compid) frames a pymavlink message object (any message of the common
 * dialect) as pymavlink's msg.pack(mav) does for an unsigned MAVLink 2 link whose sequence
 * number and ids are those given: the same bytes. The layout (each field's type, array length
 * and wire offset), the CRC-extra byte and the framing are the C headers pymavlink's own
 * generator writes from its common.xml at build time (build/mavlink_c, see setup.py); the
 * values are read from the message's attributes and converted as Python's struct module
 * converts them for pymavlink (floats through PyFloat_AsDouble with struct's float32 overflow
 * check, integers through __index__ with struct's range check, char arrays from the message's
 * raw bytes, padded with zeros or cut, other arrays indexed 0..n-1).
 *
 * Whenever a value is not one struct would take as it is (a float for an integer field, a
 * value out of range, a str where bytes belong, a short array, a message id the dialect does
 * not have …) pack returns None and the caller uses pymavlink's own pack, which then gives
 * pymavlink's bytes or pymavlink's error: this module never decides anything pymavlink would
 * decide otherwise. Signing is left to pymavlink (the caller never asks for a signed frame).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <math.h>
#include <stddef.h> /* offsetof, in the generated message tables */
#include <string.h>

#define MAVLINK_USE_MESSAGE_INFO
#include "common/mavlink.h"

#include "hil_codec.h"

/* msgid -> tuple of the attribute names of the message's fields, in the info's order (a char
 * array's is pymavlink's "_<name>_raw") */
static PyObject *names_cache = NULL;
static PyObject *str_id = NULL;

static PyObject *field_names(const mavlink_message_info_t *info)
{
    PyObject *key = PyLong_FromUnsignedLong(info->msgid), *names;
    if (key == NULL)
        return NULL;
    names = PyDict_GetItemWithError(names_cache, key);
    if (names != NULL || PyErr_Occurred()) {
        Py_DECREF(key);
        return names; /* borrowed */
    }
    names = PyTuple_New(info->num_fields);
    if (names == NULL) {
        Py_DECREF(key);
        return NULL;
    }
    for (unsigned i = 0; i < info->num_fields; i++) {
        const mavlink_field_info_t *f = &info->fields[i];
        PyObject *s = f->type == MAVLINK_TYPE_CHAR && f->array_length > 0 ? PyUnicode_FromFormat("_%s_raw", f->name)
                                                                           : PyUnicode_FromString(f->name);
        if (s == NULL) {
            Py_DECREF(names);
            Py_DECREF(key);
            return NULL;
        }
        PyUnicode_InternInPlace(&s);
        PyTuple_SET_ITEM(names, i, s);
    }
    if (PyDict_SetItem(names_cache, key, names) < 0) {
        Py_DECREF(names);
        Py_DECREF(key);
        return NULL;
    }
    Py_DECREF(names); /* the cache holds it */
    Py_DECREF(key);
    return names;
}

/* One scalar of type t at p, as struct packs it ('<' formats): 0 done, 1 refused (the caller
 * falls back to pymavlink; any Python error is cleared), -1 a Python error to raise. */
static int put_scalar(mavlink_message_type_t t, PyObject *v, uint8_t *p)
{
    if (t == MAVLINK_TYPE_FLOAT || t == MAVLINK_TYPE_DOUBLE) {
        double x = PyFloat_AsDouble(v);
        if (x == -1.0 && PyErr_Occurred()) {
            PyErr_Clear();
            return 1;
        }
        if (t == MAVLINK_TYPE_FLOAT) {
            float y = (float)x;
            if (isinf(y) && !isinf(x))
                return 1; /* struct: "float too large to pack with f format" */
            memcpy(p, &y, 4);
        } else {
            memcpy(p, &x, 8);
        }
        return 0;
    }
    if (t == MAVLINK_TYPE_CHAR)
        return 1; /* a single char ('c'): left to pymavlink */
    {
        PyObject *n = PyNumber_Index(v);
        int overflow = 0;
        long long s = 0;
        unsigned long long u = 0;
        if (n == NULL) {
            PyErr_Clear();
            return 1;
        }
        if (t == MAVLINK_TYPE_UINT64_T) {
            u = PyLong_AsUnsignedLongLong(n);
            if (u == (unsigned long long)-1 && PyErr_Occurred()) {
                PyErr_Clear();
                Py_DECREF(n);
                return 1;
            }
        } else {
            s = PyLong_AsLongLongAndOverflow(n, &overflow);
            if (s == -1 && PyErr_Occurred()) {
                PyErr_Clear();
                Py_DECREF(n);
                return 1;
            }
            if (overflow) {
                Py_DECREF(n);
                return 1;
            }
        }
        Py_DECREF(n);
        switch (t) {
        case MAVLINK_TYPE_UINT8_T:
            if (s < 0 || s > 0xFF)
                return 1;
            p[0] = (uint8_t)s;
            return 0;
        case MAVLINK_TYPE_INT8_T:
            if (s < -128 || s > 127)
                return 1;
            p[0] = (uint8_t)(int8_t)s;
            return 0;
        case MAVLINK_TYPE_UINT16_T: {
            uint16_t w;
            if (s < 0 || s > 0xFFFF)
                return 1;
            w = (uint16_t)s;
            memcpy(p, &w, 2);
            return 0;
        }
        case MAVLINK_TYPE_INT16_T: {
            int16_t w;
            if (s < -32768 || s > 32767)
                return 1;
            w = (int16_t)s;
            memcpy(p, &w, 2);
            return 0;
        }
        case MAVLINK_TYPE_UINT32_T: {
            uint32_t w;
            if (s < 0 || s > 0xFFFFFFFFLL)
                return 1;
            w = (uint32_t)s;
            memcpy(p, &w, 4);
            return 0;
        }
        case MAVLINK_TYPE_INT32_T: {
            int32_t w;
            if (s < -2147483648LL || s > 2147483647LL)
                return 1;
            w = (int32_t)s;
            memcpy(p, &w, 4);
            return 0;
        }
        case MAVLINK_TYPE_UINT64_T:
            memcpy(p, &u, 8);
            return 0;
        case MAVLINK_TYPE_INT64_T:
            memcpy(p, &s, 8);
            return 0;
        default:
            return 1;
        }
    }
}

static size_t type_size(mavlink_message_type_t t)
{
    switch (t) {
    case MAVLINK_TYPE_CHAR:
    case MAVLINK_TYPE_UINT8_T:
    case MAVLINK_TYPE_INT8_T:
        return 1;
    case MAVLINK_TYPE_UINT16_T:
    case MAVLINK_TYPE_INT16_T:
        return 2;
    case MAVLINK_TYPE_UINT32_T:
    case MAVLINK_TYPE_INT32_T:
    case MAVLINK_TYPE_FLOAT:
        return 4;
    default:
        return 8;
    }
}

/* One field of the message into the payload: 0 done, 1 refused, -1 error. */
static int put_field(const mavlink_field_info_t *f, PyObject *v, uint8_t *payload, size_t plen)
{
    size_t size = type_size(f->type), n = f->array_length;
    uint8_t *p = payload + f->wire_offset;
    if (f->wire_offset + (n ? n : 1) * size > plen)
        return 1; /* cannot happen with the generated tables */
    if (n == 0)
        return put_scalar(f->type, v, p);
    if (f->type == MAVLINK_TYPE_CHAR) { /* struct's 's': bytes or bytearray, cut or padded with zeros */
        const char *data;
        Py_ssize_t len;
        if (PyBytes_Check(v)) {
            data = PyBytes_AS_STRING(v);
            len = PyBytes_GET_SIZE(v);
        } else if (PyByteArray_Check(v)) {
            data = PyByteArray_AS_STRING(v);
            len = PyByteArray_GET_SIZE(v);
        } else {
            return 1;
        }
        if ((size_t)len > n)
            len = (Py_ssize_t)n;
        memcpy(p, data, (size_t)len);
        memset(p + len, 0, n - (size_t)len);
        return 0;
    }
    /* pymavlink packs v[0], v[1], …, v[n-1] (a longer sequence is cut, a shorter one fails) */
    if (!PySequence_Check(v))
        return 1;
    for (size_t k = 0; k < n; k++) {
        PyObject *item = PySequence_GetItem(v, (Py_ssize_t)k);
        int r;
        if (item == NULL) {
            PyErr_Clear();
            return 1;
        }
        r = put_scalar(f->type, item, p + k * size);
        Py_DECREF(item);
        if (r)
            return r;
    }
    return 0;
}

static int small_int(PyObject *obj, const char *what, long *out)
{
    long v = PyLong_AsLong(obj);
    if (v == -1 && PyErr_Occurred())
        return -1;
    if (v < 0 || v > 255) {
        PyErr_Format(PyExc_ValueError, "%s must be in 0..255, got %ld", what, v);
        return -1;
    }
    *out = v;
    return 0;
}

static PyObject *pack(PyObject *m, PyObject *const *args, Py_ssize_t nargs)
{
    PyObject *msg, *idobj, *names;
    long msgid, seq, sysid, compid;
    const mavlink_message_info_t *info;
    uint8_t crc_extra, length;
    uint8_t payload[MAVLINK_MAX_PAYLOAD_LEN];
    uint8_t out[QC_FRAME_MAX];
    qc_encoder enc;
    int n;
    if (nargs != 4) {
        PyErr_SetString(PyExc_TypeError, "pack(msg, seq, sysid, compid)");
        return NULL;
    }
    msg = args[0];
    if (small_int(args[1], "seq", &seq) < 0 || small_int(args[2], "sysid", &sysid) < 0
        || small_int(args[3], "compid", &compid) < 0)
        return NULL;
    /* the message id is the class's "id" (an instance may have a field of that name: STATUSTEXT) */
    idobj = PyObject_GetAttr((PyObject *)Py_TYPE(msg), str_id);
    if (idobj == NULL) {
        PyErr_Clear();
        Py_RETURN_NONE;
    }
    msgid = PyLong_Check(idobj) ? PyLong_AsLong(idobj) : -1;
    Py_DECREF(idobj);
    if (msgid == -1 && PyErr_Occurred())
        PyErr_Clear();
    if (msgid < 0 || msgid > 0xFFFFFF)
        Py_RETURN_NONE;
    info = mavlink_get_message_info_by_id((uint32_t)msgid);
    if (info == NULL || !qc_message_info((uint32_t)msgid, &crc_extra, &length) || length > sizeof payload)
        Py_RETURN_NONE;
    if ((names = field_names(info)) == NULL)
        return NULL;
    memset(payload, 0, sizeof payload);
    for (unsigned i = 0; i < info->num_fields; i++) {
        PyObject *v = PyObject_GetAttr(msg, PyTuple_GET_ITEM(names, i));
        int r;
        if (v == NULL) {
            PyErr_Clear();
            Py_RETURN_NONE;
        }
        r = put_field(&info->fields[i], v, payload, length);
        Py_DECREF(v);
        if (r < 0)
            return NULL;
        if (r > 0)
            Py_RETURN_NONE;
    }
    enc.sysid = (uint8_t)sysid;
    enc.compid = (uint8_t)compid;
    enc.seq = (uint8_t)seq;
    n = qc_frame(&enc, (uint32_t)msgid, payload, length, out);
    if (n < 0)
        Py_RETURN_NONE;
    return PyBytes_FromStringAndSize((const char *)out, n);
}

static PyObject *fields(PyObject *m, PyObject *arg)
{
    /* (name, type, array_length, wire_offset) of each field of message `arg`, in the info's
     * order, or None: what the tests compare with pymavlink's own tables */
    long msgid = PyLong_AsLong(arg);
    const mavlink_message_info_t *info;
    PyObject *out;
    if (msgid == -1 && PyErr_Occurred())
        return NULL;
    info = msgid < 0 ? NULL : mavlink_get_message_info_by_id((uint32_t)msgid);
    if (info == NULL)
        Py_RETURN_NONE;
    out = PyTuple_New(info->num_fields);
    if (out == NULL)
        return NULL;
    for (unsigned i = 0; i < info->num_fields; i++) {
        const mavlink_field_info_t *f = &info->fields[i];
        PyObject *t = Py_BuildValue("(siII)", f->name, (int)f->type, f->array_length, f->wire_offset);
        if (t == NULL) {
            Py_DECREF(out);
            return NULL;
        }
        PyTuple_SET_ITEM(out, i, t);
    }
    return out;
}

static PyMethodDef methods[] = {
    {"pack", (PyCFunction)(void (*)(void))pack, METH_FASTCALL,
     "pack(msg, seq, sysid, compid) -> bytes or None: pymavlink's msg.pack(mav) of an unsigned MAVLink 2 link"},
    {"fields", fields, METH_O, "fields(msgid) -> the generated layout of a message, or None"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_gcs", "The ground-station links' MAVLink framing on the generated C headers.", -1, methods,
};

PyMODINIT_FUNC PyInit__gcs(void)
{
    PyObject *mod;
    if (names_cache == NULL && (names_cache = PyDict_New()) == NULL)
        return NULL;
    if (str_id == NULL && (str_id = PyUnicode_InternFromString("id")) == NULL)
        return NULL;
    mod = PyModule_Create(&module);
    return mod;
}
