/* quadcosim.controller.autopilot._team: the controller's per-step work for a whole team in one
 * compiled call (see quadcosim.controller.autopilot.compiled_team for its use).
 *
 * For each vehicle whose link the poller reports ready it reads the socket once, takes the bytes
 * if they are a run of whole frames of the vehicle (hil_codec's whole_frames test), follows the
 * frame sets as HilClient.feed does, decodes the state (ODOMETRY or HIL_STATE_QUATERNION), and,
 * when the set is the one of the step being answered, runs the vehicle's cascade (the qc_cascade
 * inside its Cascade object, reached through the cascade module's capsule: no copy), encodes
 * HIL_ACTUATOR_CONTROLS (and HEARTBEAT when due) with the vehicle's own Encoder (the codec
 * module's capsule: the same sequence numbers), sends the answer in one write and keeps the
 * control row (ControlLog's row) until Python hands the rows to the spool.
 *
 * Anything unusual is not handled here: the vehicle is handed back to Python with what is left
 * to do (read the link, feed these bytes, run the whole answer, send these bytes, send these
 * rotor speeds) and the Python reference does it on the link state this module mirrors
 * (export/adopt, the HilClient fields). Nothing here changes a number or a byte: the reference's
 * paths give the same, and the tests fly both.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <errno.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/types.h>

#include "cascade_api.h"
#include "codec_api.h"
#include "hil_codec.h"

#define RECV_SIZE 65536
#define ROW_WIDTH 16
#define MAX_FRAMES 32
#define PAYLOAD_MAX 256
#define ANSWER_MAX (2 * QC_FRAME_MAX)

/* MAV_MODE_FLAG_HIL_ENABLED | (MAV_MODE_FLAG_SAFETY_ARMED when armed), as the codec's quad encoder */
#define MODE_HIL 32
#define MODE_ARMED 128

/* what Python is handed back for a vehicle (the kinds of serve's list) */
enum {
    K_READ = 0,     /* read the link in Python (end of stream, an error, the parser holds bytes) */
    K_FEED = 1,     /* feed these bytes (read here, not a plain run of frame sets) */
    K_ANSWER = 2,   /* answer the vehicle in Python (the cascade wants its reference) */
    K_CONTROLS = 3, /* send these rotor speeds through the checked path, then write the row */
    K_SEND = 4,     /* send these bytes (the rest of an answer), then write the row */
    K_LOCKSTEP = 5, /* a set of neither this step nor the next: the lockstep is broken */
};

static const qc_codec_api *codec_api;
static const qc_cascade_api *cascade_api;

typedef struct {
    uint8_t data[PAYLOAD_MAX];
    int len; /* 0: none; full length of the message otherwise */
    int fresh; /* changed since the last export */
} payload_t;

typedef struct {
    int fd;
    uint8_t sysid;
    int odometry;
    double omega_max;
    qc_geo geo;
    qc_encoder *enc;
    qc_cascade *casc;
    /* the link state, as HilClient's fields */
    long long time_usec, sensor_usec, state_usec, odometry_usec, answered_usec, hb_next;
    int have_values;
    double values[13];
    double good[4];
    uint8_t last_answer[ANSWER_MAX];
    int last_len;
    int pending_repeat, parser_pending;
    payload_t sensor, state, odo, gps;
    /* counters since the last export (added to HilClient's there) */
    long long n_frame_sets, n_answers, n_heartbeats, n_frames;
    /* control rows not yet in the spool */
    double *rows;
    size_t nrows, cap;
    /* the cascade's 11 floats of the last answer (for the hooks) */
    double out[11];
} vehicle_t;

typedef struct {
    PyObject_HEAD
    Py_ssize_t n;
    vehicle_t *v;
    PyObject *keep; /* the encoders and cascades whose state is used */
    int *by_fd;     /* fd -> vehicle index, -1 */
    int fd_cap;
    double dt;
    long long dt_usec;
    long every;
    int lockstep;
    /* the heartbeat (custom_mode, type, autopilot, base_mode armed / disarmed, system_status, version) */
    unsigned long hb[7];
    /* the step being answered */
    long long t_step;
    int step_ready;
    double *refs; /* n x 11 */
    unsigned char *armed;
    double mode;
    Py_ssize_t answered;
    long long sets_completed;
    /* the vehicles answered here since the last take_answered(), in order (for the hooks) */
    Py_ssize_t *done;
    Py_ssize_t ndone, done_cap;
    int track; /* keep the list (a run with step hooks) */
    uint8_t buf[RECV_SIZE];
} TeamObject;

/* -- the frames of one chunk ----------------------------------------------------------------- */

typedef struct {
    uint32_t msgid;
    uint8_t payload[PAYLOAD_MAX];
    int full;
} frame_t;

typedef struct {
    frame_t *f;
    int n;
} collect_t;

static int accept_link(void *ctx, uint32_t msgid)
{
    (void)ctx;
    return msgid == QC_MSG_HIL_SENSOR || msgid == QC_MSG_HIL_STATE_QUATERNION || msgid == QC_MSG_HIL_GPS
           || msgid == QC_MSG_HEARTBEAT || msgid == QC_MSG_ODOMETRY;
}

static int collect(void *ctx, uint32_t msgid, const uint8_t *payload, uint8_t plen, uint8_t full)
{
    collect_t *c = (collect_t *)ctx;
    frame_t *f;
    if (c->n >= MAX_FRAMES)
        return -1;
    f = &c->f[c->n++];
    f->msgid = msgid;
    memset(f->payload, 0, sizeof f->payload);
    memcpy(f->payload, payload, plen);
    f->full = full;
    return 0;
}

static long long u64_of(const uint8_t *p)
{
    uint64_t v = 0;
    for (int k = 7; k >= 0; k--)
        v = (v << 8) | p[k];
    return (long long)v; /* time stamps of a run are far below 2^63 */
}

static void keep_payload(payload_t *p, const frame_t *f)
{
    memcpy(p->data, f->payload, (size_t)f->full);
    p->len = f->full;
    p->fresh = 1;
}

/* HilClient.feed on one chunk, if it is a plain run of frame sets: 1 taken (the state moved),
 * 0 not taken (nothing changed; Python feeds it). */
static int take_chunk(TeamObject *self, vehicle_t *v, const uint8_t *data, size_t n)
{
    static frame_t frames[MAX_FRAMES];
    collect_t col = {frames, 0};
    long long sensor_usec = v->sensor_usec, state_usec = v->state_usec, odo_usec = v->odometry_usec, time_usec = v->time_usec;
    const frame_t *last_sensor = NULL, *last_state = NULL, *last_odo = NULL, *last_gps = NULL, *set_odo = NULL,
                  *set_state = NULL;
    int sets = 0, count;
    if (v->parser_pending)
        return 0;
    count = qc_whole_frames(data, n, v->sysid, accept_link, collect, &col);
    if (count < 0)
        return 0;
    for (int k = 0; k < col.n; k++) {
        const frame_t *f = &frames[k];
        if (f->msgid == QC_MSG_HIL_SENSOR) {
            last_sensor = f;
            sensor_usec = u64_of(f->payload);
        } else if (f->msgid == QC_MSG_HIL_STATE_QUATERNION) {
            last_state = f;
            state_usec = u64_of(f->payload);
        } else if (f->msgid == QC_MSG_ODOMETRY) {
            last_odo = f;
            odo_usec = u64_of(f->payload);
            continue;
        } else if (f->msgid == QC_MSG_HIL_GPS) {
            last_gps = f;
            continue;
        } else {
            continue;
        }
        if (sensor_usec == state_usec && sensor_usec >= 0) {
            long long t = sensor_usec;
            sensor_usec = -1;
            state_usec = -2;
            if (t == time_usec)
                return 0; /* a re-sent set: the reference answers it again */
            if (t > time_usec) {
                if (v->odometry && odo_usec != t)
                    return 0; /* a set without its ODOMETRY: the reference counts it */
                time_usec = t;
                set_odo = v->odometry ? last_odo : NULL;
                set_state = last_state;
                sets++;
            }
        }
    }
    /* commit */
    if (set_state != NULL) {
        if (set_odo != NULL)
            qc_decode_odometry_values(set_odo->payload, v->values);
        else
            qc_decode_state_values(set_state->payload, &v->geo, v->values);
        v->have_values = 1;
    }
    if (last_sensor != NULL)
        keep_payload(&v->sensor, last_sensor);
    if (last_state != NULL)
        keep_payload(&v->state, last_state);
    if (last_odo != NULL)
        keep_payload(&v->odo, last_odo);
    if (last_gps != NULL)
        keep_payload(&v->gps, last_gps);
    v->sensor_usec = sensor_usec;
    v->state_usec = state_usec;
    v->odometry_usec = odo_usec;
    v->time_usec = time_usec;
    v->n_frames += col.n;
    v->n_frame_sets += sets;
    self->sets_completed += sets;
    return 1;
}

/* -- the answer ------------------------------------------------------------------------------ */

static int add_row(vehicle_t *v, const double row[ROW_WIDTH])
{
    if (v->nrows == v->cap) {
        size_t cap = v->cap ? 2 * v->cap : 64;
        double *r = (double *)realloc(v->rows, cap * ROW_WIDTH * sizeof(double));
        if (r == NULL)
            return -1;
        v->rows = r;
        v->cap = cap;
    }
    memcpy(v->rows + v->nrows * ROW_WIDTH, row, ROW_WIDTH * sizeof(double));
    v->nrows++;
    return 0;
}

static PyObject *floats_of(const double *x, int n)
{
    PyObject *t = PyTuple_New(n);
    if (t == NULL)
        return NULL;
    for (int k = 0; k < n; k++) {
        PyObject *f = PyFloat_FromDouble(x[k]);
        if (f == NULL) {
            Py_DECREF(t);
            return NULL;
        }
        PyTuple_SET_ITEM(t, k, f);
    }
    return t;
}

static int hand_back(PyObject *odd, Py_ssize_t i, int kind, PyObject *what)
{
    PyObject *item;
    if (what == NULL)
        return -1;
    item = Py_BuildValue("(niN)", i, kind, what);
    if (item == NULL)
        return -1;
    if (PyList_Append(odd, item) < 0) {
        Py_DECREF(item);
        return -1;
    }
    Py_DECREF(item);
    return 0;
}

/* TeamStep.answer for vehicle i at the step's time (its set of that time is in). */
static int answer(TeamObject *self, Py_ssize_t i, PyObject *odd)
{
    vehicle_t *v = &self->v[i];
    const double *ref = self->refs + 11 * i;
    double out[11], u[16] = {0}, row[ROW_WIDTH], om = v->omega_max;
    int armed = self->armed[i], n = -1, ok;
    long long t = v->time_usec;
    uint8_t frame[ANSWER_MAX];
    if (cascade_api->step(v->casc, v->values, ref, self->dt, out) != QC_CASCADE_OK)
        return hand_back(odd, i, K_ANSWER, Py_BuildValue("()"));
    /* from here on the vehicle is answered (here, or by the checked path Python is handed) */
    memcpy(v->out, out, sizeof out);
    if (self->track) {
        if (self->ndone == self->done_cap) {
            Py_ssize_t cap = 2 * self->done_cap;
            Py_ssize_t *d = (Py_ssize_t *)realloc(self->done, (size_t)cap * sizeof(Py_ssize_t));
            if (d == NULL) {
                PyErr_NoMemory();
                return -1;
            }
            self->done = d;
            self->done_cap = cap;
        }
        self->done[self->ndone++] = i;
    }
    ok = om > 0.0;
    for (int k = 0; ok && k < 4; k++) {
        u[k] = out[7 + k] / om;
        ok = 0.0 <= u[k] && u[k] <= 1.0;
    }
    if (ok)
        n = qc_encode_actuator(v->enc, (uint64_t)t, u, self->lockstep ? 1 : 0, (uint8_t)(MODE_HIL | (armed ? MODE_ARMED : 0)), frame);
    if (!ok || n < 0)
        return hand_back(odd, i, K_CONTROLS, floats_of(out, 11)); /* the checked path clips, refuses, counts */
    if (t >= v->hb_next) {
        int h = qc_encode_heartbeat(v->enc, (uint32_t)self->hb[0], (uint8_t)self->hb[1], (uint8_t)self->hb[2],
                                    (uint8_t)(armed ? self->hb[3] : self->hb[4]), (uint8_t)self->hb[5], (uint8_t)self->hb[6],
                                    frame + n);
        if (h < 0) {
            PyErr_SetString(PyExc_RuntimeError, "heartbeat encoding failed");
            return -1;
        }
        v->hb_next = (t / 1000000 + 1) * 1000000;
        v->n_heartbeats++;
        n += h;
    }
    for (int k = 0; k < 4; k++)
        v->good[k] = u[k];
    memcpy(v->last_answer, frame, (size_t)n);
    v->last_len = n;
    v->answered_usec = t;
    v->pending_repeat = 0;
    v->n_answers++;
    self->answered++;
    if (v->fd >= 0) {
        ssize_t sent;
        int flags = 0;
#ifdef MSG_NOSIGNAL
        flags = MSG_NOSIGNAL;
#endif
        sent = send(v->fd, frame, (size_t)n, flags);
        if (sent != n) {
            PyObject *rest, *vals;
            if (sent < 0)
                sent = 0; /* full buffer or a broken link: the reference's _send waits or names it */
            rest = PyBytes_FromStringAndSize((const char *)frame + sent, n - sent);
            vals = floats_of(out, 11);
            if (rest == NULL || vals == NULL) {
                Py_XDECREF(rest);
                Py_XDECREF(vals);
                return -1;
            }
            return hand_back(odd, i, K_SEND, Py_BuildValue("(NN)", rest, vals));
        }
    } /* else the gateway closed the link after its last set: nobody listens (HilClient._send) */
    if (self->every > 1 && (t / self->dt_usec) % self->every)
        return 0;
    row[0] = (double)t / 1e6;
    row[1] = ref[0];
    row[2] = ref[1];
    row[3] = ref[2];
    memcpy(row + 4, out, sizeof out);
    row[15] = self->mode;
    if (add_row(v, row) < 0) {
        PyErr_NoMemory();
        return -1;
    }
    return 0;
}

/* the vehicle's set is in and not answered: answer it if it is the step's, else check the lockstep
 * (real time: the sets are answered when Python says, answer_fresh) */
static int consider(TeamObject *self, Py_ssize_t i, PyObject *odd)
{
    vehicle_t *v = &self->v[i];
    if (!self->lockstep || !self->step_ready || v->time_usec < 0 || v->time_usec == v->answered_usec)
        return 0;
    if (v->time_usec == self->t_step)
        return answer(self, i, odd);
    if (v->time_usec == self->t_step + self->dt_usec)
        return 0; /* answered already: the gateway sent its next set */
    return hand_back(odd, i, K_LOCKSTEP, Py_BuildValue("()"));
}

/* -- Python face ----------------------------------------------------------------------------- */

static int seq_doubles(PyObject *seq, double *out, Py_ssize_t n, const char *what)
{
    PyObject *fast = PySequence_Fast(seq, what);
    if (fast == NULL)
        return -1;
    if (PySequence_Fast_GET_SIZE(fast) != n) {
        PyErr_Format(PyExc_ValueError, "%s: %zd numbers expected", what, n);
        Py_DECREF(fast);
        return -1;
    }
    for (Py_ssize_t k = 0; k < n; k++) {
        out[k] = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(fast, k));
        if (out[k] == -1.0 && PyErr_Occurred()) {
            Py_DECREF(fast);
            return -1;
        }
    }
    Py_DECREF(fast);
    return 0;
}

static int set_fd(TeamObject *self, Py_ssize_t i, int fd)
{
    vehicle_t *v = &self->v[i];
    if (v->fd >= 0 && v->fd < self->fd_cap && self->by_fd[v->fd] == i)
        self->by_fd[v->fd] = -1;
    v->fd = fd;
    if (fd < 0)
        return 0;
    if (fd >= self->fd_cap) {
        int cap = fd + 64;
        int *t = (int *)realloc(self->by_fd, (size_t)cap * sizeof(int));
        if (t == NULL) {
            PyErr_NoMemory();
            return -1;
        }
        for (int k = self->fd_cap; k < cap; k++)
            t[k] = -1;
        self->by_fd = t;
        self->fd_cap = cap;
    }
    self->by_fd[fd] = (int)i;
    return 0;
}

/* Team(vehicles, dt, dt_usec, every, lockstep, heartbeat): vehicles = one tuple per vehicle
 * (sysid, encoder, cascade core, geo (lat, lon, alt, rn, re), odometry, omega_max) */
static int Team_init(TeamObject *self, PyObject *args, PyObject *kwds)
{
    PyObject *vehicles, *hb, *fast;
    double dt;
    long long dt_usec;
    long every;
    int lockstep;
    (void)kwds;
    if (!PyArg_ParseTuple(args, "OdLlpO", &vehicles, &dt, &dt_usec, &every, &lockstep, &hb))
        return -1;
    if (dt_usec <= 0 || every < 1) {
        PyErr_SetString(PyExc_ValueError, "dt_usec > 0 and every >= 1");
        return -1;
    }
    fast = PySequence_Fast(vehicles, "vehicles must be a sequence");
    if (fast == NULL)
        return -1;
    self->n = PySequence_Fast_GET_SIZE(fast);
    self->v = (vehicle_t *)calloc((size_t)(self->n ? self->n : 1), sizeof(vehicle_t));
    self->refs = (double *)calloc((size_t)(self->n ? self->n : 1) * 11, sizeof(double));
    self->done_cap = self->n ? self->n : 1;
    self->done = (Py_ssize_t *)calloc((size_t)self->done_cap, sizeof(Py_ssize_t));
    self->armed = (unsigned char *)calloc((size_t)(self->n ? self->n : 1), 1);
    self->keep = PyList_New(0);
    if (self->v == NULL || self->refs == NULL || self->armed == NULL || self->done == NULL || self->keep == NULL) {
        Py_DECREF(fast);
        PyErr_NoMemory();
        return -1;
    }
    self->dt = dt;
    self->dt_usec = dt_usec;
    self->every = every;
    self->lockstep = lockstep;
    if (!PyArg_ParseTuple(hb, "kkkkkkk", &self->hb[0], &self->hb[1], &self->hb[2], &self->hb[3], &self->hb[4], &self->hb[5],
                          &self->hb[6])) {
        Py_DECREF(fast);
        return -1;
    }
    for (Py_ssize_t i = 0; i < self->n; i++) {
        vehicle_t *v = &self->v[i];
        PyObject *enc, *core, *geo;
        int sysid, odometry;
        double g[5];
        if (!PyArg_ParseTuple(PySequence_Fast_GET_ITEM(fast, i), "iOOOpd", &sysid, &enc, &core, &geo, &odometry, &v->omega_max)
            || seq_doubles(geo, g, 5, "geo") < 0 || (v->enc = codec_api->encoder_state(enc)) == NULL
            || (v->casc = cascade_api->cascade_state(core)) == NULL || PyList_Append(self->keep, enc) < 0
            || PyList_Append(self->keep, core) < 0) {
            Py_DECREF(fast);
            return -1;
        }
        if (sysid < 0 || sysid > 255) {
            Py_DECREF(fast);
            PyErr_SetString(PyExc_ValueError, "sysid 0..255");
            return -1;
        }
        v->sysid = (uint8_t)sysid;
        v->odometry = odometry;
        v->geo.lat = g[0];
        v->geo.lon = g[1];
        v->geo.alt = g[2];
        v->geo.rn = g[3];
        v->geo.re = g[4];
        v->fd = -1;
        v->time_usec = -1;
        v->sensor_usec = -1;
        v->state_usec = -2;
        v->odometry_usec = -3;
        v->answered_usec = -1;
    }
    Py_DECREF(fast);
    self->t_step = -1;
    return 0;
}

static void Team_dealloc(TeamObject *self)
{
    if (self->v != NULL)
        for (Py_ssize_t i = 0; i < self->n; i++)
            free(self->v[i].rows);
    free(self->v);
    free(self->refs);
    free(self->done);
    free(self->armed);
    free(self->by_fd);
    Py_XDECREF(self->keep);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static int index_of(TeamObject *self, PyObject *obj, Py_ssize_t *i)
{
    *i = PyLong_AsSsize_t(obj);
    if (*i == -1 && PyErr_Occurred())
        return -1;
    if (*i < 0 || *i >= self->n) {
        PyErr_SetString(PyExc_IndexError, "vehicle index out of range");
        return -1;
    }
    return 0;
}

/* adopt(i, fd, time_usec, sensor_usec, state_usec, odometry_usec, answered_usec, hb_next, values or
 * None, good, last_answer, pending_repeat, parser_pending): HilClient's link state into here */
static PyObject *Team_adopt(TeamObject *self, PyObject *args)
{
    Py_ssize_t i;
    int fd, pending_repeat, parser_pending;
    long long t, s, st, o, a, hb;
    PyObject *values, *good;
    Py_buffer last;
    vehicle_t *v;
    int was, now;
    if (!PyArg_ParseTuple(args, "niLLLLLLOOy*pp", &i, &fd, &t, &s, &st, &o, &a, &hb, &values, &good, &last, &pending_repeat,
                          &parser_pending))
        return NULL;
    if (i < 0 || i >= self->n || last.len > ANSWER_MAX) {
        PyBuffer_Release(&last);
        return PyErr_Format(PyExc_ValueError, "adopt: bad vehicle index or answer");
    }
    v = &self->v[i];
    if ((values != Py_None && seq_doubles(values, v->values, 13, "values") < 0) || seq_doubles(good, v->good, 4, "good") < 0
        || set_fd(self, i, fd) < 0) {
        PyBuffer_Release(&last);
        return NULL;
    }
    was = self->step_ready && v->answered_usec == self->t_step;
    v->have_values = values != Py_None;
    v->time_usec = t;
    v->sensor_usec = s;
    v->state_usec = st;
    v->odometry_usec = o;
    v->answered_usec = a;
    v->hb_next = hb;
    memcpy(v->last_answer, last.buf, (size_t)last.len);
    v->last_len = (int)last.len;
    PyBuffer_Release(&last);
    v->pending_repeat = pending_repeat;
    v->parser_pending = parser_pending;
    now = self->step_ready && v->answered_usec == self->t_step;
    self->answered += now - was;
    Py_RETURN_NONE;
}

static PyObject *payload_or_none(payload_t *p)
{
    if (!p->fresh || p->len == 0)
        Py_RETURN_NONE;
    p->fresh = 0;
    return PyBytes_FromStringAndSize((const char *)p->data, p->len);
}

/* export(i) -> (time_usec, sensor_usec, state_usec, odometry_usec, answered_usec, hb_next, values or
 * None, good, last_answer, pending_repeat, (frame_sets, answers, heartbeats, frames) since the last
 * export, (sensor, state, odometry, gps payloads received since, or None)) */
static PyObject *Team_export(TeamObject *self, PyObject *arg)
{
    Py_ssize_t i;
    vehicle_t *v;
    PyObject *values, *r;
    if (index_of(self, arg, &i) < 0)
        return NULL;
    v = &self->v[i];
    if (v->have_values) {
        values = floats_of(v->values, 13);
        if (values == NULL)
            return NULL;
    } else {
        values = Py_None;
        Py_INCREF(values);
    }
    r = Py_BuildValue("(LLLLLLN[dddd]y#N(LLLL)(NNNN))", v->time_usec, v->sensor_usec, v->state_usec, v->odometry_usec,
                      v->answered_usec, v->hb_next, values, v->good[0], v->good[1], v->good[2], v->good[3],
                      (const char *)v->last_answer, (Py_ssize_t)v->last_len, PyBool_FromLong(v->pending_repeat),
                      v->n_frame_sets, v->n_answers, v->n_heartbeats, v->n_frames, payload_or_none(&v->sensor),
                      payload_or_none(&v->state), payload_or_none(&v->odo), payload_or_none(&v->gps));
    if (r != NULL)
        v->n_frame_sets = v->n_answers = v->n_heartbeats = v->n_frames = 0;
    return r;
}

/* set_step(t_usec, refs, armed, mode): the step to answer; refs n x 11 float64 (C-contiguous
 * buffer) or n sequences of 11 numbers; armed a sequence of n truth values; mode the row's label */
static PyObject *Team_set_step(TeamObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    long long t;
    Py_buffer view;
    PyObject *fast;
    if (nargs != 4)
        return PyErr_Format(PyExc_TypeError, "set_step(t_usec, refs, armed, mode)");
    t = PyLong_AsLongLong(args[0]);
    if (t == -1 && PyErr_Occurred())
        return NULL;
    if (PyObject_CheckBuffer(args[1]) && PyObject_GetBuffer(args[1], &view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) == 0) {
        int good = view.len == (Py_ssize_t)(self->n * 11 * sizeof(double)) && view.itemsize == sizeof(double)
                   && (view.format == NULL || strcmp(view.format, "d") == 0 || strcmp(view.format, "<d") == 0
                       || strcmp(view.format, "=d") == 0);
        if (good)
            memcpy(self->refs, view.buf, (size_t)view.len);
        PyBuffer_Release(&view);
        if (!good)
            return PyErr_Format(PyExc_ValueError, "refs: %zd x 11 float64 expected", self->n);
    } else {
        PyErr_Clear();
        fast = PySequence_Fast(args[1], "refs must be n rows of 11 numbers");
        if (fast == NULL)
            return NULL;
        if (PySequence_Fast_GET_SIZE(fast) != self->n) {
            Py_DECREF(fast);
            return PyErr_Format(PyExc_ValueError, "refs: %zd rows expected", self->n);
        }
        for (Py_ssize_t i = 0; i < self->n; i++)
            if (seq_doubles(PySequence_Fast_GET_ITEM(fast, i), self->refs + 11 * i, 11, "reference") < 0) {
                Py_DECREF(fast);
                return NULL;
            }
        Py_DECREF(fast);
    }
    fast = PySequence_Fast(args[2], "armed must be a sequence");
    if (fast == NULL)
        return NULL;
    if (PySequence_Fast_GET_SIZE(fast) != self->n) {
        Py_DECREF(fast);
        return PyErr_Format(PyExc_ValueError, "armed: %zd flags expected", self->n);
    }
    for (Py_ssize_t i = 0; i < self->n; i++) {
        int b = PyObject_IsTrue(PySequence_Fast_GET_ITEM(fast, i));
        if (b < 0) {
            Py_DECREF(fast);
            return NULL;
        }
        self->armed[i] = (unsigned char)b;
    }
    Py_DECREF(fast);
    self->mode = PyFloat_AsDouble(args[3]);
    if (self->mode == -1.0 && PyErr_Occurred())
        return NULL;
    self->t_step = t;
    self->step_ready = 1;
    self->answered = 0;
    for (Py_ssize_t i = 0; i < self->n; i++)
        if (self->v[i].answered_usec == t)
            self->answered++;
    Py_RETURN_NONE;
}

/* read one ready link: 0 done, -1 error (exception set) */
static int serve_fd(TeamObject *self, Py_ssize_t i, PyObject *odd)
{
    vehicle_t *v = &self->v[i];
    ssize_t got;
    if (v->fd < 0)
        return 0;
    if (v->parser_pending)
        return hand_back(odd, i, K_READ, Py_BuildValue("()"));
    got = recv(v->fd, self->buf, RECV_SIZE, 0);
    if (got < 0) {
        if (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR)
            return 0;
        return hand_back(odd, i, K_READ, Py_BuildValue("()")); /* the reference reads and names it */
    }
    if (got == 0 || got == RECV_SIZE)
        /* the end of the link (the reference closes it and decides), or more than one read holds */
        return hand_back(odd, i, got == 0 ? K_READ : K_FEED,
                         got == 0 ? Py_BuildValue("()") : PyBytes_FromStringAndSize((const char *)self->buf, got));
    if (!take_chunk(self, v, self->buf, (size_t)got))
        return hand_back(odd, i, K_FEED, PyBytes_FromStringAndSize((const char *)self->buf, got));
    return consider(self, i, odd);
}

/* serve(events) -> [(i, kind, what)]: read the links of the poll events (fd, mask) and answer the
 * sets of the step that are in; serve(None): answer every vehicle whose set of the step is in.
 * What is left for Python comes back as (vehicle, kind, what) (the K_* kinds). */
static PyObject *Team_serve(TeamObject *self, PyObject *events)
{
    PyObject *odd = PyList_New(0);
    if (odd == NULL)
        return NULL;
    if (events == Py_None) {
        for (Py_ssize_t i = 0; i < self->n; i++)
            if (consider(self, i, odd) < 0) {
                Py_DECREF(odd);
                return NULL;
            }
        return odd;
    }
    if (!PyList_Check(events)) {
        Py_DECREF(odd);
        return PyErr_Format(PyExc_TypeError, "serve(events: list of (fd, mask) or None)");
    }
    for (Py_ssize_t k = 0; k < PyList_GET_SIZE(events); k++) {
        PyObject *ev = PyList_GET_ITEM(events, k);
        long fd;
        if (!PyTuple_Check(ev) || PyTuple_GET_SIZE(ev) < 1) {
            Py_DECREF(odd);
            return PyErr_Format(PyExc_TypeError, "an event is (fd, mask)");
        }
        fd = PyLong_AsLong(PyTuple_GET_ITEM(ev, 0));
        if (fd == -1 && PyErr_Occurred()) {
            Py_DECREF(odd);
            return NULL;
        }
        if (fd < 0 || fd >= self->fd_cap || self->by_fd[fd] < 0)
            continue;
        if (serve_fd(self, self->by_fd[fd], odd) < 0) {
            Py_DECREF(odd);
            return NULL;
        }
    }
    return odd;
}

/* take_rows() -> [(i, bytes)]: the control rows kept since the last call (float64, 16 a row) */
static PyObject *Team_take_rows(TeamObject *self, PyObject *unused)
{
    PyObject *out = PyList_New(0);
    (void)unused;
    if (out == NULL)
        return NULL;
    for (Py_ssize_t i = 0; i < self->n; i++) {
        vehicle_t *v = &self->v[i];
        PyObject *item;
        if (v->nrows == 0)
            continue;
        item = Py_BuildValue("(ny#)", i, (const char *)v->rows, (Py_ssize_t)(v->nrows * ROW_WIDTH * sizeof(double)));
        if (item == NULL || PyList_Append(out, item) < 0) {
            Py_XDECREF(item);
            Py_DECREF(out);
            return NULL;
        }
        Py_DECREF(item);
        v->nrows = 0;
    }
    return out;
}

/* take_rows_of(i) -> bytes: vehicle i's rows kept */
static PyObject *Team_take_rows_of(TeamObject *self, PyObject *arg)
{
    Py_ssize_t i;
    PyObject *b;
    if (index_of(self, arg, &i) < 0)
        return NULL;
    b = PyBytes_FromStringAndSize((const char *)self->v[i].rows, (Py_ssize_t)(self->v[i].nrows * ROW_WIDTH * sizeof(double)));
    if (b != NULL)
        self->v[i].nrows = 0;
    return b;
}

static int is_fresh(const vehicle_t *v)
{
    return v->time_usec >= 0 && v->time_usec != v->answered_usec;
}

/* answer_fresh() -> [(i, kind, what)]: real time: answer every vehicle whose set waits, with the
 * step's references (set_step), in index order; what is left for Python as serve's list */
static PyObject *Team_answer_fresh(TeamObject *self, PyObject *unused)
{
    PyObject *odd = PyList_New(0);
    (void)unused;
    if (odd == NULL)
        return NULL;
    if (!self->step_ready) {
        Py_DECREF(odd);
        return PyErr_Format(PyExc_RuntimeError, "answer_fresh before set_step");
    }
    for (Py_ssize_t i = 0; i < self->n; i++)
        if (is_fresh(&self->v[i]) && answer(self, i, odd) < 0) {
            Py_DECREF(odd);
            return NULL;
        }
    return odd;
}

/* counts() -> (fresh, with_values, latest_fresh_usec): how many sets wait, how many vehicles have
 * a state at all, the latest time among the waiting sets (-1 without) */
static PyObject *Team_counts(TeamObject *self, PyObject *unused)
{
    Py_ssize_t fresh = 0, have = 0;
    long long latest = -1;
    (void)unused;
    for (Py_ssize_t i = 0; i < self->n; i++) {
        const vehicle_t *v = &self->v[i];
        have += v->have_values != 0;
        if (is_fresh(v)) {
            fresh++;
            if (v->time_usec > latest)
                latest = v->time_usec;
        }
    }
    return Py_BuildValue("(nnL)", fresh, have, latest);
}

/* take_answered() -> [(i, state 13 floats, cascade 11 floats)]: the vehicles answered here (or
 * handed to the checked path) since the last call, in order, for the step hooks */
static PyObject *Team_take_answered(TeamObject *self, PyObject *unused)
{
    PyObject *out = PyList_New(self->ndone);
    (void)unused;
    if (out == NULL)
        return NULL;
    for (Py_ssize_t k = 0; k < self->ndone; k++) {
        vehicle_t *v = &self->v[self->done[k]];
        PyObject *item = Py_BuildValue("(nNN)", self->done[k], floats_of(v->values, 13), floats_of(v->out, 11));
        if (item == NULL) {
            Py_DECREF(out);
            return NULL;
        }
        PyList_SET_ITEM(out, k, item);
    }
    self->ndone = 0;
    return out;
}

static PyObject *Team_fresh(TeamObject *self, PyObject *arg)
{
    Py_ssize_t i;
    if (index_of(self, arg, &i) < 0)
        return NULL;
    return PyBool_FromLong(self->v[i].time_usec >= 0 && self->v[i].time_usec != self->v[i].answered_usec);
}

static PyObject *Team_time_usec(TeamObject *self, PyObject *arg)
{
    Py_ssize_t i;
    if (index_of(self, arg, &i) < 0)
        return NULL;
    return PyLong_FromLongLong(self->v[i].time_usec);
}

/* values(i) -> the 13 floats of the latest state, or None */
static PyObject *Team_values(TeamObject *self, PyObject *arg)
{
    Py_ssize_t i;
    if (index_of(self, arg, &i) < 0)
        return NULL;
    if (!self->v[i].have_values)
        Py_RETURN_NONE;
    return floats_of(self->v[i].values, 13);
}

/* unanswered() -> indices whose set of the step is not answered (for messages) */
static PyObject *Team_unanswered(TeamObject *self, PyObject *unused)
{
    PyObject *out = PyList_New(0);
    (void)unused;
    if (out == NULL)
        return NULL;
    for (Py_ssize_t i = 0; i < self->n; i++)
        if (!(self->step_ready && self->v[i].answered_usec == self->t_step)) {
            PyObject *k = PyLong_FromSsize_t(i);
            if (k == NULL || PyList_Append(out, k) < 0) {
                Py_XDECREF(k);
                Py_DECREF(out);
                return NULL;
            }
            Py_DECREF(k);
        }
    return out;
}

static PyObject *Team_get_answered(TeamObject *self, void *c)
{
    (void)c;
    return PyLong_FromSsize_t(self->answered);
}

static PyObject *Team_get_track(TeamObject *self, void *c)
{
    (void)c;
    return PyBool_FromLong(self->track);
}

static int Team_set_track(TeamObject *self, PyObject *value, void *c)
{
    int b;
    (void)c;
    if (value == NULL || (b = PyObject_IsTrue(value)) < 0) {
        if (!PyErr_Occurred())
            PyErr_SetString(PyExc_TypeError, "track_answers is a truth value");
        return -1;
    }
    self->track = b;
    self->ndone = 0;
    return 0;
}

static PyObject *Team_get_sets(TeamObject *self, void *c)
{
    (void)c;
    return PyLong_FromLongLong(self->sets_completed);
}

static PyGetSetDef Team_getset[] = {
    {"answered", (getter)Team_get_answered, NULL, "Vehicles answered for the step set last", NULL},
    {"sets_completed", (getter)Team_get_sets, NULL, "Frame sets completed here so far", NULL},
    {"track_answers", (getter)Team_get_track, (setter)Team_set_track, "Keep the answered vehicles for take_answered", NULL},
    {NULL},
};

static PyMethodDef Team_methods[] = {
    {"adopt", (PyCFunction)Team_adopt, METH_VARARGS, "adopt(i, fd, ...): a HilClient's link state into the team"},
    {"export", (PyCFunction)Team_export, METH_O, "export(i): vehicle i's link state and counters since"},
    {"set_step", (PyCFunction)(void (*)(void))Team_set_step, METH_FASTCALL, "set_step(t_usec, refs, armed, mode)"},
    {"serve", (PyCFunction)Team_serve, METH_O, "serve(events or None) -> [(i, kind, what)]"},
    {"take_rows", (PyCFunction)Team_take_rows, METH_NOARGS, "take_rows() -> [(i, bytes)]"},
    {"take_rows_of", (PyCFunction)Team_take_rows_of, METH_O, "take_rows_of(i) -> bytes"},
    {"fresh", (PyCFunction)Team_fresh, METH_O, "fresh(i): a set waits for its answer"},
    {"time_usec", (PyCFunction)Team_time_usec, METH_O, "time_usec(i) of the latest set"},
    {"values", (PyCFunction)Team_values, METH_O, "values(i): the latest state's 13 floats, or None"},
    {"unanswered", (PyCFunction)Team_unanswered, METH_NOARGS, "indices not answered for the step"},
    {"answer_fresh", (PyCFunction)Team_answer_fresh, METH_NOARGS, "real time: answer every waiting set -> [(i, kind, what)]"},
    {"counts", (PyCFunction)Team_counts, METH_NOARGS, "(fresh, with values, latest fresh time [us])"},
    {"take_answered", (PyCFunction)Team_take_answered, METH_NOARGS, "[(i, state, cascade floats)] answered since"},
    {NULL},
};

static PyTypeObject TeamType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "quadcosim.controller.autopilot._team.Team",
    .tp_basicsize = sizeof(TeamObject),
    .tp_dealloc = (destructor)Team_dealloc,
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "Team(vehicles, dt, dt_usec, every, lockstep, heartbeat): a team's links and cascades in one compiled step",
    .tp_init = (initproc)Team_init,
    .tp_new = PyType_GenericNew,
    .tp_methods = Team_methods,
    .tp_getset = Team_getset,
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "quadcosim.controller.autopilot._team",
    "The controller's per-step work for a whole team in one compiled call (see quadcosim.controller.autopilot.compiled_team)",
    -1, NULL, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__team(void)
{
    PyObject *mod;
    codec_api = qc_import_codec_api();
    if (codec_api == NULL)
        return NULL;
    cascade_api = qc_import_cascade_api();
    if (cascade_api == NULL)
        return NULL;
    if (PyType_Ready(&TeamType) < 0)
        return NULL;
    mod = PyModule_Create(&module);
    if (mod == NULL)
        return NULL;
    Py_INCREF(&TeamType);
    if (PyModule_AddObject(mod, "Team", (PyObject *)&TeamType) < 0) {
        Py_DECREF(&TeamType);
        Py_DECREF(mod);
        return NULL;
    }
    return mod;
}
