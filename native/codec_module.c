/* quadcosim.core.link._codec: the CPython face of hil_codec.c (the compiled MAVLink codec).
 *
 * Each function takes and returns what its Python reference in quadcosim.core.link.framing /
 * messages takes and returns (plain floats, ints, bytes), so quadcosim.core.link.fast can put
 * it in the reference's place; the tests check both give the same bytes and counters.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <structmember.h>

#include "codec_api.h"
#include "hil_codec.h"

/* -- Encoder ------------------------------------------------------------------------------- */

typedef struct {
    PyObject_HEAD
    qc_encoder enc;
} EncoderObject;

static PyTypeObject EncoderType;

/* *out = int(obj) (as Python's int() takes it) when in lo..hi; else -1 with the exception set. */
static int int_in_range(PyObject *obj, const char *name, long lo, long hi, long *out)
{
    PyObject *as_int = PyNumber_Long(obj);
    long v;
    if (as_int == NULL)
        return -1;
    v = PyLong_AsLong(as_int);
    Py_DECREF(as_int);
    if (v == -1 && PyErr_Occurred())
        return -1;
    if (v < lo || v > hi) {
        PyErr_Format(PyExc_ValueError, "%s must be in %ld..%ld, got %R", name, lo, hi, obj);
        return -1;
    }
    *out = v;
    return 0;
}

static int Encoder_init(EncoderObject *self, PyObject *args, PyObject *kwds)
{
    static char *names[] = {"sysid", "compid", NULL};
    PyObject *sysid_obj, *compid_obj;
    long sysid, compid;
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "OO", names, &sysid_obj, &compid_obj))
        return -1;
    /* int(sysid), int(compid), as the reference takes them */
    if (int_in_range(sysid_obj, "sysid", 1, 255, &sysid) || int_in_range(compid_obj, "compid", 0, 255, &compid))
        return -1;
    self->enc.sysid = (uint8_t)sysid;
    self->enc.compid = (uint8_t)compid;
    self->enc.seq = 0;
    return 0;
}

static PyObject *Encoder_get_sysid(EncoderObject *self, void *closure) { return PyLong_FromLong(self->enc.sysid); }
static PyObject *Encoder_get_compid(EncoderObject *self, void *closure) { return PyLong_FromLong(self->enc.compid); }
static PyObject *Encoder_get_seq(EncoderObject *self, void *closure) { return PyLong_FromLong(self->enc.seq); }

static int Encoder_set_seq(EncoderObject *self, PyObject *value, void *closure)
{
    long seq;
    if (value == NULL) {
        PyErr_SetString(PyExc_AttributeError, "seq cannot be deleted");
        return -1;
    }
    seq = PyLong_AsLong(value);
    if (seq == -1 && PyErr_Occurred())
        return -1;
    if (seq < 0 || seq > 255) {
        PyErr_Format(PyExc_ValueError, "seq must be in 0..255, got %ld", seq);
        return -1;
    }
    self->enc.seq = (uint8_t)seq;
    return 0;
}

static PyObject *frame_result(int n, const uint8_t *out)
{
    if (n >= 0)
        return PyBytes_FromStringAndSize((const char *)out, n);
    switch (n) {
    case QC_ERR_FLOAT_OVERFLOW:
        PyErr_SetString(PyExc_OverflowError, "float too large to pack with f format");
        break;
    case QC_ERR_INT_OVERFLOW:
        PyErr_SetString(PyExc_OverflowError, "cannot convert float infinity to integer");
        break;
    case QC_ERR_LENGTH:
        PyErr_SetString(PyExc_ValueError, "payload longer than 255 bytes");
        break;
    default:
        PyErr_SetString(PyExc_KeyError, "message id not in the common dialect");
    }
    return NULL;
}

static PyObject *Encoder_frame(EncoderObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    Py_buffer view;
    long msgid;
    uint8_t out[QC_FRAME_MAX];
    int n;
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "frame(msgid, payload)");
        return NULL;
    }
    msgid = PyLong_AsLong(args[0]);
    if (msgid == -1 && PyErr_Occurred())
        return NULL;
    if (PyObject_GetBuffer(args[1], &view, PyBUF_SIMPLE) < 0)
        return NULL;
    n = msgid < 0 || msgid > 0xFFFFFF ? QC_ERR_UNKNOWN_MSG
                                      : qc_frame(&self->enc, (uint32_t)msgid, view.buf, (size_t)view.len, out);
    PyBuffer_Release(&view);
    if (n == QC_ERR_UNKNOWN_MSG) {
        PyErr_SetObject(PyExc_KeyError, args[0]);
        return NULL;
    }
    return frame_result(n, out);
}

static PyGetSetDef Encoder_getset[] = {
    {"sysid", (getter)Encoder_get_sysid, NULL, "Source system id", NULL},
    {"compid", (getter)Encoder_get_compid, NULL, "Source component id", NULL},
    {"seq", (getter)Encoder_get_seq, (setter)Encoder_set_seq, "Sequence number of the next frame", NULL},
    {NULL},
};

static PyMethodDef Encoder_methods[] = {
    {"frame", (PyCFunction)(void (*)(void))Encoder_frame, METH_FASTCALL,
     "frame(msgid, payload): the payload in an unsigned MAVLink 2 frame with the next sequence number"},
    {NULL},
};

static PyTypeObject EncoderType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "quadcosim.core.link._codec.Encoder",
    .tp_basicsize = sizeof(EncoderObject),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "Encoder(sysid, compid): packs MAVLink 2 frames for one source, numbering them in sequence",
    .tp_init = (initproc)Encoder_init,
    .tp_new = PyType_GenericNew,
    .tp_getset = Encoder_getset,
    .tp_methods = Encoder_methods,
};

/* -- argument helpers ---------------------------------------------------------------------- */

/* The encoder state of obj: the compiled Encoder's own, or, for any other object with the
 * reference Encoder's attributes (sysid, compid, seq), a copy in *tmp that encoder_done writes
 * back (so the reference's Encoder may be handed to the compiled functions too). */
static qc_encoder *encoder_of(PyObject *obj, qc_encoder *tmp)
{
    static const char *names[] = {"sysid", "compid", "seq"};
    uint8_t *slot[] = {&tmp->sysid, &tmp->compid, &tmp->seq};
    if (PyObject_TypeCheck(obj, &EncoderType))
        return &((EncoderObject *)obj)->enc;
    for (int i = 0; i < 3; i++) {
        PyObject *v = PyObject_GetAttrString(obj, names[i]);
        long x;
        if (v == NULL)
            return NULL;
        x = PyLong_AsLong(v);
        Py_DECREF(v);
        if (x == -1 && PyErr_Occurred())
            return NULL;
        *slot[i] = (uint8_t)x;
    }
    return tmp;
}

/* After encoding with encoder_of's state: the frame (or NULL on error), the reference
 * Encoder's seq written back when its copy was used. */
static PyObject *encoder_done(PyObject *obj, qc_encoder *enc, qc_encoder *tmp, PyObject *frame)
{
    if (frame != NULL && enc == tmp) {
        PyObject *seq = PyLong_FromLong(tmp->seq);
        if (seq == NULL || PyObject_SetAttrString(obj, "seq", seq) < 0) {
            Py_XDECREF(seq);
            Py_DECREF(frame);
            return NULL;
        }
        Py_DECREF(seq);
    }
    return frame;
}

static int doubles(PyObject *const *args, Py_ssize_t n, double *out)
{
    for (Py_ssize_t i = 0; i < n; i++) {
        out[i] = PyFloat_AsDouble(args[i]);
        if (out[i] == -1.0 && PyErr_Occurred())
            return -1;
    }
    return 0;
}

static int sequence_doubles(PyObject *seq, Py_ssize_t want, double *out, const char *what)
{
    PyObject *fast = PySequence_Fast(seq, what);
    int rc;
    if (fast == NULL)
        return -1;
    if (PySequence_Fast_GET_SIZE(fast) != want) {
        PyErr_Format(PyExc_ValueError, "%s: expected %zd values, got %zd", what, want, PySequence_Fast_GET_SIZE(fast));
        Py_DECREF(fast);
        return -1;
    }
    rc = doubles(PySequence_Fast_ITEMS(fast), want, out);
    Py_DECREF(fast);
    return rc;
}

static int u64(PyObject *obj, uint64_t *out)
{
    unsigned long long v = PyLong_AsUnsignedLongLong(obj);
    if (v == (unsigned long long)-1 && PyErr_Occurred())
        return -1;
    *out = v;
    return 0;
}

static int uint_in(PyObject *obj, unsigned long max, unsigned long *out)
{
    unsigned long long v = PyLong_AsUnsignedLongLong(obj);
    if (v == (unsigned long long)-1 && PyErr_Occurred())
        return -1;
    if (v > max) {
        PyErr_Format(PyExc_OverflowError, "%llu does not fit its field (at most %lu)", v, max);
        return -1;
    }
    *out = (unsigned long)v;
    return 0;
}

static int geo_of(PyObject *obj, qc_geo *geo)
{
    static const char *names[] = {"lat", "lon", "alt", "rn", "re"};
    double *slot[] = {&geo->lat, &geo->lon, &geo->alt, &geo->rn, &geo->re};
    for (int i = 0; i < 5; i++) {
        PyObject *v = PyObject_GetAttrString(obj, names[i]);
        if (v == NULL)
            return -1;
        *slot[i] = PyFloat_AsDouble(v);
        Py_DECREF(v);
        if (*slot[i] == -1.0 && PyErr_Occurred())
            return -1;
    }
    return 0;
}

static int check_nargs(Py_ssize_t nargs, Py_ssize_t lo, Py_ssize_t hi, const char *usage)
{
    if (nargs < lo || nargs > hi) {
        PyErr_Format(PyExc_TypeError, "%s", usage);
        return -1;
    }
    return 0;
}

/* -- encoders ------------------------------------------------------------------------------ */

static PyObject *encode_hil_sensor_values(PyObject *m, PyObject *const *args, Py_ssize_t nargs)
{
    qc_encoder *enc, tmp;
    uint64_t t;
    double v[13];
    unsigned long fields, sid = 0;
    uint8_t out[QC_FRAME_MAX];
    if (check_nargs(nargs, 4, 5, "encode_hil_sensor_values(enc, time_usec, values, fields_updated, sensor_id=0)") < 0)
        return NULL;
    if ((enc = encoder_of(args[0], &tmp)) == NULL || u64(args[1], &t) < 0 || sequence_doubles(args[2], 13, v, "HIL_SENSOR values") < 0
        || uint_in(args[3], 0xFFFFFFFFul, &fields) < 0 || (nargs == 5 && uint_in(args[4], 255, &sid) < 0))
        return NULL;
    return encoder_done(args[0], enc, &tmp, frame_result(qc_encode_hil_sensor(enc, t, v, (uint32_t)fields, (uint8_t)sid, out), out));
}

static PyObject *encode_hil_state_fields(PyObject *m, PyObject *const *args, Py_ssize_t nargs)
{
    qc_encoder *enc, tmp;
    qc_geo geo;
    uint64_t t;
    double s[18];
    uint8_t out[QC_FRAME_MAX];
    if (check_nargs(nargs, 21, 21, "encode_hil_state_fields(enc, geo, time_usec, qw, qx, qy, qz, p, q, r, x, y, z, vn, ve, vd, "
                                   "ind_airspeed, true_airspeed, ax, ay, az)") < 0)
        return NULL;
    if ((enc = encoder_of(args[0], &tmp)) == NULL || geo_of(args[1], &geo) < 0 || u64(args[2], &t) < 0 || doubles(args + 3, 18, s) < 0)
        return NULL;
    return encoder_done(args[0], enc, &tmp, frame_result(qc_encode_hil_state(enc, &geo, t, s, out), out));
}

static PyObject *encode_odometry_fields(PyObject *m, PyObject *const *args, Py_ssize_t nargs)
{
    qc_encoder *enc, tmp;
    uint64_t t;
    double s[13];
    uint8_t out[QC_FRAME_MAX];
    if (check_nargs(nargs, 15, 15, "encode_odometry_fields(enc, time_usec, x, y, z, qw, qx, qy, qz, vn, ve, vd, p, q, r)") < 0)
        return NULL;
    if ((enc = encoder_of(args[0], &tmp)) == NULL || u64(args[1], &t) < 0 || doubles(args + 2, 13, s) < 0)
        return NULL;
    return encoder_done(args[0], enc, &tmp, frame_result(qc_encode_odometry(enc, t, s, out), out));
}

static PyObject *encode_hil_gps_values(PyObject *m, PyObject *const *args, Py_ssize_t nargs)
{
    qc_encoder *enc, tmp;
    qc_gps g;
    double d[10];
    unsigned long fix, sats, sid;
    uint8_t out[QC_FRAME_MAX];
    if (check_nargs(nargs, 15, 15, "encode_hil_gps_values(enc, time_usec, lat, lon, alt, vn, ve, vd, eph, epv, cog, yaw, fix_type, "
                                   "satellites_visible, sensor_id)") < 0)
        return NULL;
    if ((enc = encoder_of(args[0], &tmp)) == NULL || u64(args[1], &g.time_usec) < 0 || doubles(args + 2, 10, d) < 0
        || uint_in(args[12], 255, &fix) < 0 || uint_in(args[13], 255, &sats) < 0 || uint_in(args[14], 255, &sid) < 0)
        return NULL;
    g.lat = d[0];
    g.lon = d[1];
    g.alt = d[2];
    g.vn = d[3];
    g.ve = d[4];
    g.vd = d[5];
    g.eph = d[6];
    g.epv = d[7];
    g.cog = d[8];
    g.yaw = d[9];
    g.fix_type = (uint8_t)fix;
    g.satellites_visible = (uint8_t)sats;
    g.sensor_id = (uint8_t)sid;
    return encoder_done(args[0], enc, &tmp, frame_result(qc_encode_hil_gps(enc, &g, out), out));
}

static PyObject *encode_heartbeat_values(PyObject *m, PyObject *const *args, Py_ssize_t nargs)
{
    qc_encoder *enc, tmp;
    unsigned long custom, v[5];
    int n;
    uint8_t out[QC_FRAME_MAX];
    if (check_nargs(nargs, 7, 7, "encode_heartbeat_values(enc, custom_mode, type, autopilot, base_mode, system_status, "
                                 "mavlink_version)") < 0)
        return NULL;
    if ((enc = encoder_of(args[0], &tmp)) == NULL || uint_in(args[1], 0xFFFFFFFFul, &custom) < 0)
        return NULL;
    for (int i = 0; i < 5; i++)
        if (uint_in(args[2 + i], 255, &v[i]) < 0)
            return NULL;
    n = qc_encode_heartbeat(enc, (uint32_t)custom, (uint8_t)v[0], (uint8_t)v[1], (uint8_t)v[2], (uint8_t)v[3], (uint8_t)v[4], out);
    return encoder_done(args[0], enc, &tmp, frame_result(n, out));
}

static PyObject *encode_hil_actuator_values(PyObject *m, PyObject *const *args, Py_ssize_t nargs)
{
    qc_encoder *enc, tmp;
    uint64_t t, flags;
    unsigned long mode;
    double c[16] = {0};
    PyObject *fast;
    Py_ssize_t n;
    uint8_t out[QC_FRAME_MAX];
    if (check_nargs(nargs, 5, 5, "encode_hil_actuator_values(enc, time_usec, controls, flags, mode)") < 0)
        return NULL;
    if ((enc = encoder_of(args[0], &tmp)) == NULL || u64(args[1], &t) < 0 || u64(args[3], &flags) < 0 || uint_in(args[4], 255, &mode) < 0)
        return NULL;
    fast = PySequence_Fast(args[2], "controls must be a sequence");
    if (fast == NULL)
        return NULL;
    n = PySequence_Fast_GET_SIZE(fast);
    if (n > 16) {
        Py_DECREF(fast);
        return PyErr_Format(PyExc_ValueError, "at most 16 controls, got %zd", n);
    }
    if (doubles(PySequence_Fast_ITEMS(fast), n, c) < 0) {
        Py_DECREF(fast);
        return NULL;
    }
    Py_DECREF(fast);
    return encoder_done(args[0], enc, &tmp, frame_result(qc_encode_actuator(enc, t, c, flags, (uint8_t)mode, out), out));
}

/* MAV_MODE_FLAG_HIL_ENABLED | (MAV_MODE_FLAG_SAFETY_ARMED when armed) */
#define MODE_HIL 32
#define MODE_ARMED 128

static PyObject *encode_hil_actuator_quad(PyObject *m, PyObject *const *args, Py_ssize_t nargs)
{
    qc_encoder *enc, tmp;
    uint64_t t;
    double c[16] = {0};
    int armed = 1, lockstep = 1;
    uint8_t out[QC_FRAME_MAX];
    if (check_nargs(nargs, 6, 8, "encode_hil_actuator_quad(enc, time_usec, u1, u2, u3, u4, armed=True, lockstep=True)") < 0)
        return NULL;
    if ((enc = encoder_of(args[0], &tmp)) == NULL || u64(args[1], &t) < 0 || doubles(args + 2, 4, c) < 0)
        return NULL;
    if (nargs > 6 && (armed = PyObject_IsTrue(args[6])) < 0)
        return NULL;
    if (nargs > 7 && (lockstep = PyObject_IsTrue(args[7])) < 0)
        return NULL;
    return encoder_done(args[0], enc, &tmp, frame_result(qc_encode_actuator(enc, t, c, lockstep ? 1 : 0, MODE_HIL | (armed ? MODE_ARMED : 0), out), out));
}

/* -- decoders ------------------------------------------------------------------------------ */

static int payload_of(PyObject *obj, Py_buffer *view, uint32_t msgid)
{
    uint8_t extra, length;
    if (PyObject_GetBuffer(obj, view, PyBUF_SIMPLE) < 0)
        return -1;
    qc_message_info(msgid, &extra, &length);
    if (view->len < length) {
        PyBuffer_Release(view);
        PyErr_Format(PyExc_ValueError, "payload of message %u must be its full %u bytes (zero-padded), got %zd", msgid,
                     length, view->len);
        return -1;
    }
    return 0;
}

static PyObject *tuple_of_doubles(const double *v, Py_ssize_t n)
{
    PyObject *t = PyTuple_New(n);
    if (t == NULL)
        return NULL;
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *f = PyFloat_FromDouble(v[i]);
        if (f == NULL) {
            Py_DECREF(t);
            return NULL;
        }
        PyTuple_SET_ITEM(t, i, f);
    }
    return t;
}

static PyObject *decode_hil_state_values(PyObject *m, PyObject *const *args, Py_ssize_t nargs)
{
    Py_buffer view;
    qc_geo geo;
    double v[13];
    if (check_nargs(nargs, 2, 2, "decode_hil_state_values(payload, geo)") < 0 || geo_of(args[1], &geo) < 0)
        return NULL;
    if (payload_of(args[0], &view, QC_MSG_HIL_STATE_QUATERNION) < 0)
        return NULL;
    qc_decode_state_values(view.buf, &geo, v);
    PyBuffer_Release(&view);
    return tuple_of_doubles(v, 13);
}

static PyObject *decode_odometry_values(PyObject *m, PyObject *payload)
{
    Py_buffer view;
    double v[13];
    if (payload_of(payload, &view, QC_MSG_ODOMETRY) < 0)
        return NULL;
    qc_decode_odometry_values(view.buf, v);
    PyBuffer_Release(&view);
    return tuple_of_doubles(v, 13);
}

static PyObject *decode_hil_actuator_quad(PyObject *m, PyObject *payload)
{
    Py_buffer view;
    uint64_t t;
    double u[4];
    uint8_t mode;
    if (payload_of(payload, &view, QC_MSG_HIL_ACTUATOR_CONTROLS) < 0)
        return NULL;
    qc_decode_actuator_quad(view.buf, &t, u, &mode);
    PyBuffer_Release(&view);
    return Py_BuildValue("(Kddddi)", (unsigned long long)t, u[0], u[1], u[2], u[3], (int)mode);
}

static PyObject *decode_hil_actuator_values(PyObject *m, PyObject *payload)
{
    Py_buffer view;
    uint64_t t, flags;
    double c[16];
    uint8_t mode;
    PyObject *controls;
    if (payload_of(payload, &view, QC_MSG_HIL_ACTUATOR_CONTROLS) < 0)
        return NULL;
    qc_decode_actuator(view.buf, &t, &flags, c, &mode);
    PyBuffer_Release(&view);
    if ((controls = tuple_of_doubles(c, 16)) == NULL)
        return NULL;
    return Py_BuildValue("(KNiK)", (unsigned long long)t, controls, (int)mode, (unsigned long long)flags);
}

static PyObject *decode_hil_sensor_values(PyObject *m, PyObject *payload)
{
    Py_buffer view;
    uint64_t t;
    double v[13];
    uint32_t fields;
    uint8_t sid;
    PyObject *values;
    if (payload_of(payload, &view, QC_MSG_HIL_SENSOR) < 0)
        return NULL;
    qc_decode_hil_sensor(view.buf, &t, v, &fields, &sid);
    PyBuffer_Release(&view);
    if ((values = tuple_of_doubles(v, 13)) == NULL)
        return NULL;
    return Py_BuildValue("(KNki)", (unsigned long long)t, values, (unsigned long)fields, (int)sid);
}

static PyObject *decode_hil_gps_values(PyObject *m, PyObject *payload)
{
    Py_buffer view;
    qc_gps g;
    if (payload_of(payload, &view, QC_MSG_HIL_GPS) < 0)
        return NULL;
    qc_decode_hil_gps(view.buf, &g);
    PyBuffer_Release(&view);
    return Py_BuildValue("(Kddddddddddiii)", (unsigned long long)g.time_usec, g.lat, g.lon, g.alt, g.vn, g.ve, g.vd, g.eph,
                         g.epv, g.cog, g.yaw, (int)g.fix_type, (int)g.satellites_visible, (int)g.sensor_id);
}

static PyObject *decode_heartbeat_values(PyObject *m, PyObject *payload)
{
    Py_buffer view;
    uint32_t custom;
    uint8_t type, autopilot, base_mode, status, version;
    if (payload_of(payload, &view, QC_MSG_HEARTBEAT) < 0)
        return NULL;
    qc_decode_heartbeat(view.buf, &custom, &type, &autopilot, &base_mode, &status, &version);
    PyBuffer_Release(&view);
    return Py_BuildValue("(iiikii)", (int)type, (int)autopilot, (int)base_mode, (unsigned long)custom, (int)status, (int)version);
}

/* -- readers ------------------------------------------------------------------------------- */

static PyObject *read_actuator_quad(PyObject *m, PyObject *const *args, Py_ssize_t nargs)
{
    Py_buffer view;
    long sysid;
    uint64_t t;
    double u[4];
    uint8_t mode;
    int ok;
    if (check_nargs(nargs, 2, 2, "read_actuator_quad(data, sysid)") < 0)
        return NULL;
    sysid = PyLong_AsLong(args[1]);
    if (sysid == -1 && PyErr_Occurred())
        return NULL;
    if (PyObject_GetBuffer(args[0], &view, PyBUF_SIMPLE) < 0)
        return NULL;
    ok = sysid >= 0 && sysid <= 255 && qc_full_frame(view.buf, (size_t)view.len, (uint8_t)sysid, QC_MSG_HIL_ACTUATOR_CONTROLS);
    if (ok)
        qc_decode_actuator_quad((const uint8_t *)view.buf + QC_HEADER_LEN, &t, u, &mode);
    PyBuffer_Release(&view);
    if (!ok)
        Py_RETURN_NONE;
    return Py_BuildValue("(Kddddi)", (unsigned long long)t, u[0], u[1], u[2], u[3], (int)mode);
}

static PyObject *is_full_frame(PyObject *m, PyObject *const *args, Py_ssize_t nargs)
{
    Py_buffer view;
    long sysid, msgid;
    int ok;
    if (check_nargs(nargs, 3, 3, "is_full_frame(data, sysid, msgid)") < 0)
        return NULL;
    sysid = PyLong_AsLong(args[1]);
    msgid = PyLong_AsLong(args[2]);
    if (PyErr_Occurred())
        return NULL;
    if (PyObject_GetBuffer(args[0], &view, PyBUF_SIMPLE) < 0)
        return NULL;
    ok = sysid >= 0 && sysid <= 255 && msgid >= 0 && msgid <= 0xFFFFFF
         && qc_full_frame(view.buf, (size_t)view.len, (uint8_t)sysid, (uint32_t)msgid);
    PyBuffer_Release(&view);
    return PyBool_FromLong(ok);
}

/* membership of a msgid in a Python container (a dict of the fast path, a frozenset of the parser) */
static int accept_in(void *ctx, uint32_t msgid)
{
    PyObject *key = PyLong_FromUnsignedLong(msgid);
    int r;
    if (key == NULL)
        return 0;
    r = PySequence_Contains((PyObject *)ctx, key);
    Py_DECREF(key);
    if (r < 0) {
        PyErr_Clear();
        return 0;
    }
    return r;
}

static int emit_pair(void *ctx, uint32_t msgid, const uint8_t *payload, uint8_t plen, uint8_t full)
{
    PyObject *out = (PyObject *)ctx, *bytes, *pair;
    bytes = PyBytes_FromStringAndSize(NULL, full);
    if (bytes == NULL)
        return -1;
    memcpy(PyBytes_AS_STRING(bytes), payload, plen);
    memset(PyBytes_AS_STRING(bytes) + plen, 0, (size_t)(full - plen));
    pair = Py_BuildValue("(kN)", (unsigned long)msgid, bytes);
    if (pair == NULL)
        return -1;
    if (PyList_Append(out, pair) < 0) {
        Py_DECREF(pair);
        return -1;
    }
    Py_DECREF(pair);
    return 0;
}

typedef struct {
    PyObject *accepted; /* container of msgids */
    PyObject *out;
} whole_ctx;

static int whole_accept(void *ctx, uint32_t msgid) { return accept_in(((whole_ctx *)ctx)->accepted, msgid); }
static int whole_emit(void *ctx, uint32_t msgid, const uint8_t *payload, uint8_t plen, uint8_t full)
{
    return emit_pair(((whole_ctx *)ctx)->out, msgid, payload, plen, full);
}

static PyObject *whole_frames(PyObject *m, PyObject *const *args, Py_ssize_t nargs)
{
    Py_buffer view;
    long sysid;
    whole_ctx ctx;
    int n;
    if (check_nargs(nargs, 3, 3, "whole_frames(data, sysid, msgids)") < 0)
        return NULL;
    sysid = PyLong_AsLong(args[1]);
    if (sysid == -1 && PyErr_Occurred())
        return NULL;
    if (PyObject_GetBuffer(args[0], &view, PyBUF_SIMPLE) < 0)
        return NULL;
    ctx.accepted = args[2];
    ctx.out = PyList_New(0);
    if (ctx.out == NULL) {
        PyBuffer_Release(&view);
        return NULL;
    }
    n = sysid < 0 || sysid > 255 ? -1 : qc_whole_frames(view.buf, (size_t)view.len, (uint8_t)sysid, whole_accept, whole_emit, &ctx);
    PyBuffer_Release(&view);
    if (n == -2) {
        Py_DECREF(ctx.out);
        return NULL;
    }
    if (n < 0) {
        Py_DECREF(ctx.out);
        Py_RETURN_NONE;
    }
    return ctx.out;
}

typedef struct {
    PyObject *accepted; /* frozenset or NULL */
    PyObject *frames;   /* list of (msgid, sysid, compid, seq, payload, raw) */
    PyObject *ignored;  /* list of msgids */
} parse_ctx;

static int parse_accept(void *ctx, uint32_t msgid) { return accept_in(((parse_ctx *)ctx)->accepted, msgid); }

static int parse_frame(void *vctx, const uint8_t *raw, size_t total, int ignored)
{
    parse_ctx *ctx = vctx;
    uint32_t msgid = raw[7] | ((uint32_t)raw[8] << 8) | ((uint32_t)raw[9] << 16);
    uint8_t extra, full, plen = raw[1];
    PyObject *payload, *item;
    if (ignored) {
        PyObject *id = PyLong_FromUnsignedLong(msgid);
        int rc;
        if (id == NULL)
            return -1;
        rc = PyList_Append(ctx->ignored, id);
        Py_DECREF(id);
        return rc;
    }
    qc_message_info(msgid, &extra, &full);
    payload = PyBytes_FromStringAndSize(NULL, full);
    if (payload == NULL)
        return -1;
    memcpy(PyBytes_AS_STRING(payload), raw + QC_HEADER_LEN, plen);
    memset(PyBytes_AS_STRING(payload) + plen, 0, (size_t)(full - plen));
    item = Py_BuildValue("(kiiiNy#)", (unsigned long)msgid, (int)raw[5], (int)raw[6], (int)raw[4], payload, (const char *)raw,
                         (Py_ssize_t)total);
    if (item == NULL)
        return -1;
    if (PyList_Append(ctx->frames, item) < 0) {
        Py_DECREF(item);
        return -1;
    }
    Py_DECREF(item);
    return 0;
}

/* parse(buf, bad_end, accept_sysid, accept_msgids) -> (frames, consumed, bad_end, counts, ignored):
 * one FrameParser.feed over the pending bytes; counts are the counters' increments (frames,
 * bytes_skipped, bad_crc, truncated, unknown_id, bad_header, wrong_sysid). */
static PyObject *parse(PyObject *m, PyObject *const *args, Py_ssize_t nargs)
{
    Py_buffer view;
    long bad_end, consumed;
    qc_parser_counters c = {0};
    qc_parser_sink sink;
    parse_ctx ctx;
    if (check_nargs(nargs, 4, 4, "parse(buf, bad_end, accept_sysid, accept_msgids)") < 0)
        return NULL;
    bad_end = PyLong_AsLong(args[1]);
    if (bad_end == -1 && PyErr_Occurred())
        return NULL;
    sink.accept_sysid = -1;
    if (args[2] != Py_None) {
        long s = PyLong_AsLong(args[2]);
        if (s == -1 && PyErr_Occurred())
            return NULL;
        sink.accept_sysid = s < 0 || s > 255 ? 1000 : (int)s; /* an id no frame has: every frame is another system's */
    }
    ctx.accepted = args[3] == Py_None ? NULL : args[3];
    sink.accept = ctx.accepted == NULL ? NULL : parse_accept;
    sink.frame = parse_frame;
    sink.ctx = &ctx;
    if (PyObject_GetBuffer(args[0], &view, PyBUF_SIMPLE) < 0)
        return NULL;
    ctx.frames = PyList_New(0);
    ctx.ignored = PyList_New(0);
    if (ctx.frames == NULL || ctx.ignored == NULL) {
        PyBuffer_Release(&view);
        Py_XDECREF(ctx.frames);
        Py_XDECREF(ctx.ignored);
        return NULL;
    }
    consumed = qc_parse(view.buf, (size_t)view.len, &bad_end, &c, &sink);
    PyBuffer_Release(&view);
    if (consumed < 0) {
        Py_DECREF(ctx.frames);
        Py_DECREF(ctx.ignored);
        return NULL;
    }
    return Py_BuildValue("(Nll(LLLLLLL)N)", ctx.frames, consumed, bad_end, c.frames, c.bytes_skipped, c.bad_crc, c.truncated,
                         c.unknown_id, c.bad_header, c.wrong_sysid, ctx.ignored);
}

/* -- the dialect and the CRC ------------------------------------------------------------------ */

static PyObject *message_info(PyObject *m, PyObject *arg)
{
    long msgid = PyLong_AsLong(arg);
    uint8_t extra, length;
    if (msgid == -1 && PyErr_Occurred())
        return NULL;
    if (msgid < 0 || msgid > 0xFFFFFF || !qc_message_info((uint32_t)msgid, &extra, &length))
        Py_RETURN_NONE;
    return Py_BuildValue("(ii)", (int)extra, (int)length);
}

static PyObject *crc(PyObject *m, PyObject *const *args, Py_ssize_t nargs)
{
    Py_buffer view;
    long extra = -1;
    uint16_t c;
    if (check_nargs(nargs, 1, 2, "crc(data, extra=None)") < 0)
        return NULL;
    if (nargs == 2 && args[1] != Py_None) {
        extra = PyLong_AsLong(args[1]);
        if (extra == -1 && PyErr_Occurred())
            return NULL;
        if (extra < 0 || extra > 255)
            return PyErr_Format(PyExc_ValueError, "extra must be a byte, got %ld", extra);
    }
    if (PyObject_GetBuffer(args[0], &view, PyBUF_SIMPLE) < 0)
        return NULL;
    c = qc_crc(view.buf, (size_t)view.len, (int)extra);
    PyBuffer_Release(&view);
    return PyLong_FromLong(c);
}

static PyMethodDef methods[] = {
    {"encode_hil_sensor_values", (PyCFunction)(void (*)(void))encode_hil_sensor_values, METH_FASTCALL, NULL},
    {"encode_hil_state_fields", (PyCFunction)(void (*)(void))encode_hil_state_fields, METH_FASTCALL, NULL},
    {"encode_odometry_fields", (PyCFunction)(void (*)(void))encode_odometry_fields, METH_FASTCALL, NULL},
    {"encode_hil_gps_values", (PyCFunction)(void (*)(void))encode_hil_gps_values, METH_FASTCALL, NULL},
    {"encode_heartbeat_values", (PyCFunction)(void (*)(void))encode_heartbeat_values, METH_FASTCALL, NULL},
    {"encode_hil_actuator_values", (PyCFunction)(void (*)(void))encode_hil_actuator_values, METH_FASTCALL, NULL},
    {"encode_hil_actuator_quad", (PyCFunction)(void (*)(void))encode_hil_actuator_quad, METH_FASTCALL, NULL},
    {"decode_hil_state_values", (PyCFunction)(void (*)(void))decode_hil_state_values, METH_FASTCALL, NULL},
    {"decode_odometry_values", decode_odometry_values, METH_O, NULL},
    {"decode_hil_actuator_quad", decode_hil_actuator_quad, METH_O, NULL},
    {"decode_hil_actuator_values", decode_hil_actuator_values, METH_O, NULL},
    {"decode_hil_sensor_values", decode_hil_sensor_values, METH_O, NULL},
    {"decode_hil_gps_values", decode_hil_gps_values, METH_O, NULL},
    {"decode_heartbeat_values", decode_heartbeat_values, METH_O, NULL},
    {"read_actuator_quad", (PyCFunction)(void (*)(void))read_actuator_quad, METH_FASTCALL, NULL},
    {"is_full_frame", (PyCFunction)(void (*)(void))is_full_frame, METH_FASTCALL, NULL},
    {"whole_frames", (PyCFunction)(void (*)(void))whole_frames, METH_FASTCALL, NULL},
    {"parse", (PyCFunction)(void (*)(void))parse, METH_FASTCALL, NULL},
    {"message_info", message_info, METH_O, NULL},
    {"crc", (PyCFunction)(void (*)(void))crc, METH_FASTCALL, NULL},
    {NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "quadcosim.core.link._codec",
    "The HIL link's MAVLink codec compiled from pymavlink's generated C headers (see quadcosim.core.link.fast)", -1, methods,
};

/* What the other compiled modules take from this one (see codec_api.h): the state of an
 * Encoder, so that frames they write take the same sequence numbers as frames written here. */
static qc_encoder *encoder_state(PyObject *obj)
{
    if (!PyObject_TypeCheck(obj, &EncoderType)) {
        PyErr_Format(PyExc_TypeError, "expected a compiled Encoder (quadcosim.core.link.fast.Encoder), got %.100s",
                     Py_TYPE(obj)->tp_name);
        return NULL;
    }
    return &((EncoderObject *)obj)->enc;
}

static qc_codec_api api = {QC_CODEC_API_VERSION, encoder_state};

PyMODINIT_FUNC PyInit__codec(void)
{
    PyObject *mod, *capsule;
    if (PyType_Ready(&EncoderType) < 0)
        return NULL;
    mod = PyModule_Create(&module);
    if (mod == NULL)
        return NULL;
    Py_INCREF(&EncoderType);
    if (PyModule_AddObject(mod, "Encoder", (PyObject *)&EncoderType) < 0) {
        Py_DECREF(&EncoderType);
        Py_DECREF(mod);
        return NULL;
    }
    capsule = PyCapsule_New(&api, QC_CODEC_CAPSULE, NULL);
    if (capsule == NULL || PyModule_AddObject(mod, "_C_API", capsule) < 0) {
        Py_XDECREF(capsule);
        Py_DECREF(mod);
        return NULL;
    }
    return mod;
}
