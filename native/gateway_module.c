/* quadcosim.gateway._gateway: the gateway's per-step work for all the vehicles of a process,
 * compiled.
 *
 * A Core is one vehicle's hot state and work, given to it by quadcosim.gateway.native (which
 * keeps the Python reference, quadcosim.gateway.vehicle.VehicleSim, for everything else):
 * the plant exchange through the FMU's own fmi2SetReal / fmi2DoStep / fmi2GetReal /
 * fmi2GetBoolean (the function pointers and the instance of the binary fmpy loaded), the
 * sensor models, the frames (quadcosim.core.link's compiled codec, sharing the vehicle's
 * Encoder), the tlog records and the telemetry rows. A Fleet serves the poll events of a
 * lockstep loop, and the reads and steps of a real-time one, for every Core in one call: the
 * answers read and checked, the plants stepped, the frames sent.
 *
 * Everything is what the reference does, in the same order, with the same floating-point
 * operations: the telemetry, the tlogs and the bytes on the wire are the same (the tests fly
 * both). What is rare stays Python: an answer that is not the usual one (garbage, a split
 * frame, a heartbeat, a stale, future or out-of-range answer) goes to the vehicle's Python
 * receive(); sensor noise and gusts are drawn from the vehicle's numpy generators; a
 * disturbance schedule is evaluated by its Python object; a failing FMU is reported by the
 * plant's own error builder.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <string.h>
#include <sys/socket.h>

#include "codec_api.h"
#include "hil_codec.h"
#include "pyfloat.h"

static const qc_codec_api *codec_api;

typedef unsigned int fmi2VR;
typedef int (*fmi2SetRealFn)(void *, const fmi2VR *, size_t, const double *);
typedef int (*fmi2GetRealFn)(void *, const fmi2VR *, size_t, double *);
typedef int (*fmi2GetBooleanFn)(void *, const fmi2VR *, size_t, int *);
typedef int (*fmi2DoStepFn)(void *, double, double, int);
#define FMI2_WARNING 1

#define RECV_SIZE 65536
#define LAST_FRAMES_MAX (6 * QC_FRAME_MAX)
#define FIELDS_ACCEL 0x7
#define FIELDS_GYRO 0x38
#define FIELDS_MAG 0x1C0
#define FIELDS_BARO 0x1A00
#define FIELDS_DIFF_PRESSURE 0x400
#define MODE_FLAG_SAFETY_ARMED 128

typedef struct {
    long long period, last;
} schedule_t;

/* _Schedule.due: a new sample period entered */
static inline int due(schedule_t *s, long long t_us)
{
    long long k = t_us / s->period;
    if (k != s->last) {
        s->last = k;
        return 1;
    }
    return 0;
}

typedef struct {
    PyObject_HEAD
    /* Python objects: the vehicle (VehicleSim) and what the rare paths use */
    PyObject *sim, *plant, *encoder, *counters, *parser_counters, *pending, *rng, *exo_before, *exo_after, *wind_now;
    qc_encoder *enc;
    /* time */
    long long step_index, dt_usec, end_step;
    double dt;
    int lockstep;
    /* answers */
    int sysid, answered, motors_cut;
    double command[4], last_applied[4], good[4], omega_max, last_command_wall;
    /* frames */
    qc_geo geo;
    int odometry;
    long long state_every, hb_period, hb_last;
    uint8_t hb[6]; /* type, autopilot, base_mode, system_status, mavlink_version; custom_mode 0 */
    uint32_t hb_custom;
    uint8_t last_frames[LAST_FRAMES_MAX];
    size_t last_frames_len;
    /* sensors (SensorModel) */
    schedule_t imu, mag, baro, gps;
    double last[13];
    int noise;
    double accel_bias[3], gyro_bias[3], mag_bias[3], mag_field[3], baro_bias;
    double accel_std, gyro_std, mag_std, baro_std, gps_h_std, gps_v_std, gps_vel_std, gps_eph, gps_epv;
    int gps_satellites;
    double home_alt, wind[3];
    double isa_p0, isa_t0, isa_lapse, isa_exponent, isa_rho0;
    int i_x, i_y, i_z, i_vx, i_vy, i_vz, i_p, i_q, i_r, i_qw, i_qx, i_qy, i_qz, i_ax, i_ay, i_az;
    /* plant */
    void *component;
    fmi2SetRealFn set_real;
    fmi2GetRealFn get_real;
    fmi2GetBooleanFn get_bool;
    fmi2DoStepFn do_step;
    const fmi2VR *in_vr, *real_vr, *bool_vr;
    double *in_buf, *out_buf;
    size_t n_in, n_real, n_out;
    int bool_slot;
    double time;
    /* telemetry rows: t, outputs, command, every row_every steps */
    long long row_every;
    double *rows;
    size_t rows_len, rows_cap;
    /* tlog */
    FILE *tlog;
    unsigned long long epoch_usec, tlog_records;
    /* link (the server's _Link) */
    int fd, done, outbox_empty;
    double last_send, last_progress;
    long long sent_step;
} CoreObject;

static PyTypeObject CoreType;

/* -- counters of the vehicle (its Python dict) and of its parser ---------------------------- */

static PyObject *k_bytes_in, *k_actuator_received, *k_actuator_accepted, *k_disarmed, *k_steps, *k_sensor_frames,
    *k_frames_sent, *k_frames;

static int incr(PyObject *dict, PyObject *key, long long n)
{
    PyObject *v = PyDict_GetItemWithError(dict, key), *w;
    long long x;
    if (v == NULL) {
        if (!PyErr_Occurred())
            PyErr_SetObject(PyExc_KeyError, key);
        return -1;
    }
    x = PyLong_AsLongLong(v);
    if (x == -1 && PyErr_Occurred())
        return -1;
    w = PyLong_FromLongLong(x + n);
    if (w == NULL)
        return -1;
    x = PyDict_SetItem(dict, key, w);
    Py_DECREF(w);
    return (int)x;
}

static int incr_attr(PyObject *obj, PyObject *name, long long n)
{
    PyObject *v = PyObject_GetAttr(obj, name), *w;
    long long x;
    int rc;
    if (v == NULL)
        return -1;
    x = PyLong_AsLongLong(v);
    Py_DECREF(v);
    if (x == -1 && PyErr_Occurred())
        return -1;
    w = PyLong_FromLongLong(x + n);
    if (w == NULL)
        return -1;
    rc = PyObject_SetAttr(obj, name, w);
    Py_DECREF(w);
    return rc;
}

/* -- tlog and rows ---------------------------------------------------------------------------- */

static int tlog_record(CoreObject *c, long long sim_usec, const uint8_t *frame, size_t n)
{
    uint8_t stamp[8];
    unsigned long long t = c->epoch_usec + (unsigned long long)sim_usec;
    if (c->tlog == NULL)
        return 0;
    for (int i = 0; i < 8; i++)
        stamp[i] = (uint8_t)(t >> (56 - 8 * i)); /* big-endian, as TlogWriter */
    if (fwrite(stamp, 1, 8, c->tlog) != 8 || fwrite(frame, 1, n, c->tlog) != n) {
        PyErr_SetFromErrno(PyExc_OSError);
        return -1;
    }
    c->tlog_records++;
    return 0;
}

static int add_row(CoreObject *c, double t, const double *command)
{
    size_t width = 1 + c->n_out + 4;
    if (c->rows_len + width > c->rows_cap) {
        size_t cap = c->rows_cap ? 2 * c->rows_cap : 256 * width;
        double *p;
        while (cap < c->rows_len + width)
            cap *= 2;
        p = PyMem_Realloc(c->rows, cap * sizeof(double));
        if (p == NULL) {
            PyErr_NoMemory();
            return -1;
        }
        c->rows = p;
        c->rows_cap = cap;
    }
    c->rows[c->rows_len++] = t;
    memcpy(c->rows + c->rows_len, c->out_buf, c->n_out * sizeof(double));
    c->rows_len += c->n_out;
    memcpy(c->rows + c->rows_len, command, 4 * sizeof(double));
    c->rows_len += 4;
    return 0;
}

/* -- noise -------------------------------------------------------------------------------- */

/* rng.standard_normal(n) (n = 0: rng.standard_normal(), one float) into out */
static int normals(CoreObject *c, int n, double *out)
{
    PyObject *r;
    if (n == 0) {
        r = PyObject_CallMethod(c->rng, "standard_normal", NULL);
        if (r == NULL)
            return -1;
        out[0] = PyFloat_AsDouble(r);
        Py_DECREF(r);
        return out[0] == -1.0 && PyErr_Occurred() ? -1 : 0;
    }
    r = PyObject_CallMethod(c->rng, "standard_normal", "i", n);
    if (r == NULL)
        return -1;
    for (int i = 0; i < n; i++) {
        PyObject *idx = PyLong_FromLong(i), *item;
        if (idx == NULL) {
            Py_DECREF(r);
            return -1;
        }
        item = PyObject_GetItem(r, idx);
        Py_DECREF(idx);
        if (item == NULL) {
            Py_DECREF(r);
            return -1;
        }
        out[i] = PyFloat_AsDouble(item);
        Py_DECREF(item);
        if (out[i] == -1.0 && PyErr_Occurred()) {
            Py_DECREF(r);
            return -1;
        }
    }
    Py_DECREF(r);
    return 0;
}

/* -- the sensor models (gateway/sensors.py, expression for expression) ---------------------- */

static inline double isa_temperature(const CoreObject *c, double alt) { return c->isa_t0 - c->isa_lapse * alt; }

static int py_pow_checked(double base, double exponent, double *out)
{
    if (base < 0.0 && exponent != floor(exponent)) {
        PyErr_SetString(PyExc_ValueError, "the ISA atmosphere has no value this high (negative temperature)");
        return -1;
    }
    *out = py_pow(base, exponent);
    return 0;
}

static int sensor_values(CoreObject *c, long long t_us, const double *out, const double wind[3], double *v, uint32_t *fields_out)
{
    uint32_t fields = 0;
    double n[6];
    if (due(&c->imu, t_us)) {
        fields |= FIELDS_ACCEL | FIELDS_GYRO;
        v[0] = out[c->i_ax] + c->accel_bias[0];
        v[1] = out[c->i_ay] + c->accel_bias[1];
        v[2] = out[c->i_az] + c->accel_bias[2];
        v[3] = out[c->i_p] + c->gyro_bias[0];
        v[4] = out[c->i_q] + c->gyro_bias[1];
        v[5] = out[c->i_r] + c->gyro_bias[2];
        if (c->noise) {
            if (normals(c, 6, n) < 0)
                return -1;
            for (int k = 0; k < 3; k++) {
                v[k] += c->accel_std * n[k];
                v[3 + k] += c->gyro_std * n[3 + k];
            }
        }
    }
    if (due(&c->mag, t_us)) {
        double bn = c->mag_field[0], be = c->mag_field[1], bd = c->mag_field[2];
        double qw = out[c->i_qw], qx = out[c->i_qx], qy = out[c->i_qy], qz = out[c->i_qz];
        fields |= FIELDS_MAG;
        v[6] = (1.0 - 2.0 * (qy * qy + qz * qz)) * bn + 2.0 * (qx * qy + qw * qz) * be + 2.0 * (qx * qz - qw * qy) * bd;
        v[7] = 2.0 * (qx * qy - qw * qz) * bn + (1.0 - 2.0 * (qx * qx + qz * qz)) * be + 2.0 * (qy * qz + qw * qx) * bd;
        v[8] = 2.0 * (qx * qz + qw * qy) * bn + 2.0 * (qy * qz - qw * qx) * be + (1.0 - 2.0 * (qx * qx + qy * qy)) * bd;
        for (int k = 0; k < 3; k++)
            v[6 + k] += c->mag_bias[k];
        if (c->noise) {
            if (normals(c, 3, n) < 0)
                return -1;
            for (int k = 0; k < 3; k++)
                v[6 + k] += c->mag_std * n[k];
        }
    }
    if (due(&c->baro, t_us)) {
        double alt = c->home_alt - out[c->i_z], p, ratio, ax, ay, az, u, rho;
        double qw = out[c->i_qw], qx = out[c->i_qx], qy = out[c->i_qy], qz = out[c->i_qz];
        fields |= FIELDS_BARO | FIELDS_DIFF_PRESSURE;
        if (py_pow_checked(isa_temperature(c, alt) / c->isa_t0, c->isa_exponent, &ratio) < 0)
            return -1;
        p = c->isa_p0 * ratio + c->baro_bias;
        if (c->noise) {
            if (normals(c, 0, n) < 0)
                return -1;
            p += c->baro_std * n[0];
        }
        v[9] = p;
        if (!(p > 0.0)) {
            PyErr_Format(PyExc_ValueError, "pressure must be positive, got %R Pa", PyFloat_FromDouble(p));
            return -1;
        }
        if (py_pow_checked(p / c->isa_p0, 1.0 / c->isa_exponent, &ratio) < 0)
            return -1;
        v[11] = (c->isa_t0 / c->isa_lapse) * (1.0 - ratio);
        v[12] = isa_temperature(c, alt);
        ax = out[c->i_vx] - wind[0];
        ay = out[c->i_vy] - wind[1];
        az = out[c->i_vz] - wind[2];
        u = (1.0 - 2.0 * (qy * qy + qz * qz)) * ax + 2.0 * (qx * qy + qw * qz) * ay + 2.0 * (qx * qz - qw * qy) * az;
        if (u > 0.0) {
            if (py_pow_checked(isa_temperature(c, alt) / c->isa_t0, c->isa_exponent - 1.0, &rho) < 0)
                return -1;
            v[10] = 0.5 * (c->isa_rho0 * rho) * u * u;
        } else {
            v[10] = 0.0;
        }
    }
    *fields_out = fields;
    return 0;
}

/* SensorModel.gps: 1 and the fix when a reading is due, 0 when not, -1 on error */
static int gps_reading(CoreObject *c, long long t_us, const double *out, qc_gps *g)
{
    double x, y, z, vn, ve, vd, n[6], speed;
    if (!due(&c->gps, t_us))
        return 0;
    x = out[c->i_x];
    y = out[c->i_y];
    z = out[c->i_z];
    vn = out[c->i_vx];
    ve = out[c->i_vy];
    vd = out[c->i_vz];
    if (c->noise) {
        if (normals(c, 6, n) < 0)
            return -1;
        x += c->gps_h_std * n[0];
        y += c->gps_h_std * n[1];
        z += c->gps_v_std * n[2];
        vn += c->gps_vel_std * n[3];
        ve += c->gps_vel_std * n[4];
        vd += c->gps_vel_std * n[5];
    }
    {
        double lon = c->geo.lon + py_degrees(y / c->geo.re);
        if (!(-180.0 <= lon && lon < 180.0))
            lon = py_mod(lon + 180.0, 360.0) - 180.0;
        g->lat = c->geo.lat + py_degrees(x / c->geo.rn);
        g->lon = lon;
        g->alt = c->geo.alt - z;
    }
    speed = py_hypot(vn, ve);
    g->time_usec = (uint64_t)t_us;
    g->vn = vn;
    g->ve = ve;
    g->vd = vd;
    g->eph = c->gps_eph;
    g->epv = c->gps_epv;
    g->fix_type = 3;
    g->satellites_visible = (uint8_t)c->gps_satellites;
    g->cog = speed > 0.05 ? py_mod(py_atan2(ve, vn), 2.0 * QC_PI) : NAN;
    g->yaw = NAN;
    g->sensor_id = 0;
    return 1;
}

static PyObject *encode_error(int n)
{
    if (n == QC_ERR_FLOAT_OVERFLOW)
        PyErr_SetString(PyExc_OverflowError, "float too large to pack with f format");
    else
        PyErr_SetString(PyExc_OverflowError, "cannot convert float infinity to integer");
    return NULL;
}

static int current_wind(CoreObject *c, double wind[3])
{
    PyObject *w;
    if (c->wind_now == Py_None) {
        wind[0] = c->wind[0];
        wind[1] = c->wind[1];
        wind[2] = c->wind[2];
        return 0;
    }
    w = PyObject_CallNoArgs(c->wind_now);
    if (w == NULL)
        return -1;
    for (int k = 0; k < 3; k++) {
        PyObject *item = PySequence_GetItem(w, k);
        if (item == NULL) {
            Py_DECREF(w);
            return -1;
        }
        wind[k] = PyFloat_AsDouble(item);
        Py_DECREF(item);
    }
    Py_DECREF(w);
    return PyErr_Occurred() ? -1 : 0;
}

/* VehicleSim.sensor_frames: the frames of the current time into c->last_frames */
static int make_frames(CoreObject *c)
{
    long long k = c->step_index, t_us = k * c->dt_usec;
    const double *out = c->out_buf;
    double v[13], wind[3];
    uint32_t fields;
    uint8_t *p = c->last_frames;
    int n, count = 0;
    size_t at[6], len[6];
    qc_gps g;
    if (current_wind(c, wind) < 0 || sensor_values(c, t_us, out, wind, c->last, &fields) < 0)
        return -1;
    memcpy(v, c->last, sizeof v);
#define PUT(expr)                                                                                                        \
    do {                                                                                                                 \
        n = (expr);                                                                                                      \
        if (n < 0) {                                                                                                     \
            encode_error(n);                                                                                             \
            return -1;                                                                                                   \
        }                                                                                                                \
        at[count] = (size_t)(p - c->last_frames);                                                                        \
        len[count++] = (size_t)n;                                                                                        \
        p += n;                                                                                                          \
    } while (0)
    PUT(qc_encode_hil_sensor(c->enc, (uint64_t)t_us, v, fields, 0, p));
    if (k % c->state_every == 0) {
        if (c->odometry) {
            double s[13] = {out[c->i_x],  out[c->i_y],  out[c->i_z],  out[c->i_qw], out[c->i_qx], out[c->i_qy], out[c->i_qz],
                            out[c->i_vx], out[c->i_vy], out[c->i_vz], out[c->i_p],  out[c->i_q],  out[c->i_r]};
            PUT(qc_encode_odometry(c->enc, (uint64_t)t_us, s, p));
        }
        {
            double s[18] = {out[c->i_qw], out[c->i_qx], out[c->i_qy], out[c->i_qz], out[c->i_p],  out[c->i_q],
                            out[c->i_r],  out[c->i_x],  out[c->i_y],  out[c->i_z],  out[c->i_vx], out[c->i_vy],
                            out[c->i_vz], 0.0,          0.0,          out[c->i_ax], out[c->i_ay], out[c->i_az]};
            PUT(qc_encode_hil_state(c->enc, &c->geo, (uint64_t)t_us, s, p));
        }
    }
    n = gps_reading(c, t_us, out, &g);
    if (n < 0)
        return -1;
    if (n > 0)
        PUT(qc_encode_hil_gps(c->enc, &g, p));
    {
        long long hb = t_us / c->hb_period;
        if (hb != c->hb_last) {
            c->hb_last = hb;
            PUT(qc_encode_heartbeat(c->enc, c->hb_custom, c->hb[0], c->hb[1], c->hb[2], c->hb[3], c->hb[4], p));
        }
    }
#undef PUT
    for (int i = 0; i < count; i++)
        if (tlog_record(c, t_us, c->last_frames + at[i], len[i]) < 0)
            return -1;
    c->last_frames_len = (size_t)(p - c->last_frames);
    if (incr(c->counters, k_sensor_frames, 1) < 0 || incr(c->counters, k_frames_sent, count) < 0)
        return -1;
    return 0;
}

/* -- the plant ------------------------------------------------------------------------------ */

static int plant_failed(CoreObject *c, const char *function, int status)
{
    PyObject *exc = PyObject_CallMethod(c->plant, "_fail", "si", function, status);
    if (exc != NULL) {
        PyErr_SetObject((PyObject *)Py_TYPE(exc), exc);
        Py_DECREF(exc);
    }
    return -1;
}

static int call_hook(PyObject *hook)
{
    PyObject *r;
    if (hook == Py_None)
        return 0;
    r = PyObject_CallNoArgs(hook);
    if (r == NULL)
        return -1;
    Py_DECREF(r);
    return 0;
}

/* VehicleSim.step */
static int step(CoreObject *c)
{
    long long k = c->step_index;
    int status, b = 0;
    PyObject *t;
    if (c->rows_cap != (size_t)-1 && c->row_every > 0 && k % c->row_every == 0)
        if (add_row(c, (double)(k * c->dt_usec) * 1e-6, c->command) < 0)
            return -1;
    for (int i = 0; i < 4; i++) {
        if (!isfinite(c->command[i])) {
            PyErr_Format(PyExc_ValueError, "rotor commands must be finite, got [%R, %R, %R, %R]", PyFloat_FromDouble(c->command[0]),
                         PyFloat_FromDouble(c->command[1]), PyFloat_FromDouble(c->command[2]), PyFloat_FromDouble(c->command[3]));
            return -1;
        }
    }
    memcpy(c->in_buf, c->command, 4 * sizeof(double));
    memcpy(c->last_applied, c->command, sizeof c->command);
    if (call_hook(c->exo_before) < 0)
        return -1;
    status = c->set_real(c->component, c->in_vr, c->n_in, c->in_buf);
    if (status > FMI2_WARNING)
        return plant_failed(c, "fmi2SetReal", status);
    status = c->do_step(c->component, c->time, c->dt, 1);
    if (status > FMI2_WARNING)
        return plant_failed(c, "fmi2DoStep", status);
    c->time += c->dt;
    t = PyFloat_FromDouble(c->time);
    if (t == NULL || PyObject_SetAttrString(c->plant, "_time", t) < 0) {
        Py_XDECREF(t);
        return -1;
    }
    Py_DECREF(t);
    status = c->get_real(c->component, c->real_vr, c->n_real, c->out_buf);
    if (status > FMI2_WARNING)
        return plant_failed(c, "fmi2GetReal", status);
    status = c->get_bool(c->component, c->bool_vr, 1, &b);
    if (status > FMI2_WARNING)
        return plant_failed(c, "fmi2GetBoolean", status);
    c->out_buf[c->bool_slot] = b ? 1.0 : 0.0;
    if (call_hook(c->exo_after) < 0)
        return -1;
    c->step_index = k + 1;
    c->answered = 0;
    return incr(c->counters, k_steps, 1);
}

/* -- answers ------------------------------------------------------------------------------- */

/* The usual answer, applied as VehicleSim.receive / _on_answer do: 1 done, 0 not the usual
 * case (the caller hands the bytes to the vehicle's Python receive), -1 error. */
static int usual_answer(CoreObject *c, const uint8_t *data, size_t n, double now)
{
    uint64_t t_us;
    double u[4];
    uint8_t mode;
    int armed;
    if (PyByteArray_GET_SIZE(c->pending) != 0 || c->motors_cut
        || !qc_full_frame(data, n, (uint8_t)c->sysid, QC_MSG_HIL_ACTUATOR_CONTROLS))
        return 0;
    qc_decode_actuator_quad(data + QC_HEADER_LEN, &t_us, u, &mode);
    armed = (mode & MODE_FLAG_SAFETY_ARMED) != 0;
    if (c->lockstep && (t_us != (uint64_t)(c->step_index * c->dt_usec) || c->answered))
        return 0; /* stale, future or duplicate: counted (and warned about) by Python */
    if (armed && !(0.0 <= u[0] && u[0] <= 1.0 && 0.0 <= u[1] && u[1] <= 1.0 && 0.0 <= u[2] && u[2] <= 1.0 && 0.0 <= u[3]
                   && u[3] <= 1.0))
        return 0; /* clamped or refused: Python warns */
    if (incr(c->counters, k_bytes_in, (long long)n) < 0 || incr_attr(c->parser_counters, k_frames, 1) < 0)
        return -1;
    if (tlog_record(c, c->step_index * c->dt_usec, data, n) < 0 || incr(c->counters, k_actuator_received, 1) < 0)
        return -1;
    if (!armed) {
        if (incr(c->counters, k_disarmed, 1) < 0)
            return -1;
        c->command[0] = c->command[1] = c->command[2] = c->command[3] = 0.0;
    } else {
        double w = c->omega_max;
        for (int i = 0; i < 4; i++) {
            c->good[i] = u[i];
            c->command[i] = u[i] * w;
        }
    }
    if (incr(c->counters, k_actuator_accepted, 1) < 0)
        return -1;
    c->answered = 1;
    c->last_command_wall = now;
    return 1;
}

/* Bytes the compiled path does not take: VehicleSim.receive(data, now), the reference. */
static int python_receive(CoreObject *c, const uint8_t *data, size_t n, double now)
{
    PyObject *r = PyObject_CallMethod(c->sim, "receive", "y#d", (const char *)data, (Py_ssize_t)n, now);
    if (r == NULL)
        return -1;
    Py_DECREF(r);
    return 0;
}

/* -- Core: construction from a spec dict ---------------------------------------------------- */

static int get_double(PyObject *spec, const char *key, double *out)
{
    PyObject *v = PyDict_GetItemString(spec, key);
    if (v == NULL) {
        PyErr_Format(PyExc_KeyError, "core spec has no %s", key);
        return -1;
    }
    *out = PyFloat_AsDouble(v);
    return *out == -1.0 && PyErr_Occurred() ? -1 : 0;
}

static int get_ll(PyObject *spec, const char *key, long long *out)
{
    PyObject *v = PyDict_GetItemString(spec, key);
    if (v == NULL) {
        PyErr_Format(PyExc_KeyError, "core spec has no %s", key);
        return -1;
    }
    *out = PyLong_AsLongLong(v);
    return *out == -1 && PyErr_Occurred() ? -1 : 0;
}

static int get_int(PyObject *spec, const char *key, int *out)
{
    long long v;
    if (get_ll(spec, key, &v) < 0)
        return -1;
    *out = (int)v;
    return 0;
}

static int get_doubles(PyObject *spec, const char *key, double *out, Py_ssize_t n)
{
    PyObject *v = PyDict_GetItemString(spec, key), *fast;
    if (v == NULL) {
        PyErr_Format(PyExc_KeyError, "core spec has no %s", key);
        return -1;
    }
    fast = PySequence_Fast(v, key);
    if (fast == NULL)
        return -1;
    if (PySequence_Fast_GET_SIZE(fast) != n) {
        Py_DECREF(fast);
        PyErr_Format(PyExc_ValueError, "core spec %s: %zd values expected", key, n);
        return -1;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        out[i] = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(fast, i));
        if (out[i] == -1.0 && PyErr_Occurred()) {
            Py_DECREF(fast);
            return -1;
        }
    }
    Py_DECREF(fast);
    return 0;
}

static int get_object(PyObject *spec, const char *key, PyObject **out)
{
    PyObject *v = PyDict_GetItemString(spec, key);
    if (v == NULL) {
        PyErr_Format(PyExc_KeyError, "core spec has no %s", key);
        return -1;
    }
    Py_INCREF(v);
    Py_XSETREF(*out, v);
    return 0;
}

static int get_pointer(PyObject *spec, const char *key, void **out)
{
    PyObject *v = PyDict_GetItemString(spec, key);
    if (v == NULL) {
        PyErr_Format(PyExc_KeyError, "core spec has no %s", key);
        return -1;
    }
    *out = PyLong_AsVoidPtr(v);
    return *out == NULL && PyErr_Occurred() ? -1 : 0;
}

static int Core_init(CoreObject *c, PyObject *args, PyObject *kwds)
{
    PyObject *spec, *tlog_path = NULL;
    long long ll;
    double d[6];
    void *ptr;
    if (!PyArg_ParseTuple(args, "O!", &PyDict_Type, &spec))
        return -1;
    if (get_object(spec, "sim", &c->sim) < 0 || get_object(spec, "plant", &c->plant) < 0
        || get_object(spec, "encoder", &c->encoder) < 0 || get_object(spec, "counters", &c->counters) < 0
        || get_object(spec, "parser_counters", &c->parser_counters) < 0 || get_object(spec, "pending", &c->pending) < 0
        || get_object(spec, "rng", &c->rng) < 0 || get_object(spec, "exo_before", &c->exo_before) < 0
        || get_object(spec, "exo_after", &c->exo_after) < 0 || get_object(spec, "wind_now", &c->wind_now) < 0)
        return -1;
    if (!PyByteArray_Check(c->pending) || !PyDict_Check(c->counters)) {
        PyErr_SetString(PyExc_TypeError, "core spec: pending must be the parser's bytearray, counters a dict");
        return -1;
    }
    if ((c->enc = codec_api->encoder_state(c->encoder)) == NULL)
        return -1;
    if (get_ll(spec, "dt_usec", &c->dt_usec) < 0 || get_double(spec, "dt", &c->dt) < 0 || get_int(spec, "lockstep", &c->lockstep) < 0
        || get_int(spec, "sysid", &c->sysid) < 0 || get_double(spec, "omega_max", &c->omega_max) < 0
        || get_doubles(spec, "geo", d, 5) < 0)
        return -1;
    c->geo.lat = d[0];
    c->geo.lon = d[1];
    c->geo.alt = d[2];
    c->geo.rn = d[3];
    c->geo.re = d[4];
    if (get_int(spec, "odometry", &c->odometry) < 0 || get_ll(spec, "state_every", &c->state_every) < 0
        || get_ll(spec, "hb_period", &c->hb_period) < 0 || get_doubles(spec, "heartbeat", d, 6) < 0)
        return -1;
    c->hb_custom = (uint32_t)d[0];
    for (int i = 0; i < 5; i++)
        c->hb[i] = (uint8_t)d[1 + i];
    if (get_ll(spec, "imu_period", &c->imu.period) < 0 || get_ll(spec, "mag_period", &c->mag.period) < 0
        || get_ll(spec, "baro_period", &c->baro.period) < 0 || get_ll(spec, "gps_period", &c->gps.period) < 0)
        return -1;
    c->imu.last = c->mag.last = c->baro.last = c->gps.last = -1;
    if (get_int(spec, "noise", &c->noise) < 0 || get_doubles(spec, "accel_bias", c->accel_bias, 3) < 0
        || get_doubles(spec, "gyro_bias", c->gyro_bias, 3) < 0 || get_doubles(spec, "mag_bias", c->mag_bias, 3) < 0
        || get_doubles(spec, "mag_field", c->mag_field, 3) < 0 || get_double(spec, "baro_bias", &c->baro_bias) < 0
        || get_double(spec, "accel_std", &c->accel_std) < 0 || get_double(spec, "gyro_std", &c->gyro_std) < 0
        || get_double(spec, "mag_std", &c->mag_std) < 0 || get_double(spec, "baro_std", &c->baro_std) < 0
        || get_double(spec, "gps_h_std", &c->gps_h_std) < 0 || get_double(spec, "gps_v_std", &c->gps_v_std) < 0
        || get_double(spec, "gps_vel_std", &c->gps_vel_std) < 0 || get_double(spec, "gps_eph", &c->gps_eph) < 0
        || get_double(spec, "gps_epv", &c->gps_epv) < 0 || get_int(spec, "gps_satellites", &c->gps_satellites) < 0
        || get_double(spec, "home_alt", &c->home_alt) < 0 || get_doubles(spec, "wind", c->wind, 3) < 0
        || get_doubles(spec, "isa", d, 5) < 0)
        return -1;
    c->isa_p0 = d[0];
    c->isa_t0 = d[1];
    c->isa_lapse = d[2];
    c->isa_exponent = d[3];
    c->isa_rho0 = d[4];
    {
        static const char *names[] = {"i_x", "i_y", "i_z", "i_vx", "i_vy", "i_vz", "i_p", "i_q", "i_r", "i_qw", "i_qx",
                                      "i_qy", "i_qz", "i_ax", "i_ay", "i_az"};
        int *slots[] = {&c->i_x, &c->i_y, &c->i_z, &c->i_vx, &c->i_vy, &c->i_vz, &c->i_p, &c->i_q, &c->i_r, &c->i_qw, &c->i_qx,
                        &c->i_qy, &c->i_qz, &c->i_ax, &c->i_ay, &c->i_az};
        for (int i = 0; i < 16; i++)
            if (get_int(spec, names[i], slots[i]) < 0)
                return -1;
    }
    if (get_pointer(spec, "component", &c->component) < 0)
        return -1;
    if (get_pointer(spec, "fmi2SetReal", &ptr) < 0)
        return -1;
    c->set_real = (fmi2SetRealFn)ptr;
    if (get_pointer(spec, "fmi2GetReal", &ptr) < 0)
        return -1;
    c->get_real = (fmi2GetRealFn)ptr;
    if (get_pointer(spec, "fmi2GetBoolean", &ptr) < 0)
        return -1;
    c->get_bool = (fmi2GetBooleanFn)ptr;
    if (get_pointer(spec, "fmi2DoStep", &ptr) < 0)
        return -1;
    c->do_step = (fmi2DoStepFn)ptr;
    if (get_pointer(spec, "in_vr", &ptr) < 0)
        return -1;
    c->in_vr = ptr;
    if (get_pointer(spec, "real_vr", &ptr) < 0)
        return -1;
    c->real_vr = ptr;
    if (get_pointer(spec, "bool_vr", &ptr) < 0)
        return -1;
    c->bool_vr = ptr;
    if (get_pointer(spec, "in_buf", &ptr) < 0)
        return -1;
    c->in_buf = ptr;
    if (get_pointer(spec, "out_buf", &ptr) < 0)
        return -1;
    c->out_buf = ptr;
    if (get_ll(spec, "n_in", &ll) < 0)
        return -1;
    c->n_in = (size_t)ll;
    if (get_ll(spec, "n_real", &ll) < 0)
        return -1;
    c->n_real = (size_t)ll;
    if (get_ll(spec, "n_out", &ll) < 0)
        return -1;
    c->n_out = (size_t)ll;
    if (get_int(spec, "bool_slot", &c->bool_slot) < 0 || get_double(spec, "time", &c->time) < 0
        || get_ll(spec, "row_every", &c->row_every) < 0)
        return -1;
    if (!PyDict_GetItemString(spec, "rows") || !PyObject_IsTrue(PyDict_GetItemString(spec, "rows")))
        c->rows_cap = (size_t)-1; /* no telemetry */
    tlog_path = PyDict_GetItemString(spec, "tlog");
    if (get_ll(spec, "epoch_usec", &ll) < 0)
        return -1;
    c->epoch_usec = (unsigned long long)ll;
    if (tlog_path != NULL && tlog_path != Py_None) {
        PyObject *bytes = NULL;
        if (!PyUnicode_FSConverter(tlog_path, &bytes))
            return -1;
        c->tlog = fopen(PyBytes_AS_STRING(bytes), "wb");
        Py_DECREF(bytes);
        if (c->tlog == NULL) {
            PyErr_SetFromErrnoWithFilenameObject(PyExc_OSError, tlog_path);
            return -1;
        }
        setvbuf(c->tlog, NULL, _IOFBF, 1 << 16);
    }
    c->end_step = -1;
    c->fd = -1;
    c->outbox_empty = 1;
    c->sent_step = -1;
    return 0;
}

static int Core_traverse(CoreObject *c, visitproc visit, void *arg)
{
    Py_VISIT(c->sim);
    Py_VISIT(c->plant);
    Py_VISIT(c->encoder);
    Py_VISIT(c->counters);
    Py_VISIT(c->parser_counters);
    Py_VISIT(c->pending);
    Py_VISIT(c->rng);
    Py_VISIT(c->exo_before);
    Py_VISIT(c->exo_after);
    Py_VISIT(c->wind_now);
    return 0;
}

static int Core_clear(CoreObject *c)
{
    Py_CLEAR(c->sim);
    Py_CLEAR(c->plant);
    Py_CLEAR(c->encoder);
    Py_CLEAR(c->counters);
    Py_CLEAR(c->parser_counters);
    Py_CLEAR(c->pending);
    Py_CLEAR(c->rng);
    Py_CLEAR(c->exo_before);
    Py_CLEAR(c->exo_after);
    Py_CLEAR(c->wind_now);
    return 0;
}

static void Core_dealloc(CoreObject *c)
{
    PyObject_GC_UnTrack(c);
    Core_clear(c);
    if (c->tlog != NULL)
        fclose(c->tlog);
    if (c->rows_cap != (size_t)-1)
        PyMem_Free(c->rows);
    Py_TYPE(c)->tp_free((PyObject *)c);
}

/* -- Core: methods -------------------------------------------------------------------------- */

static PyObject *Core_frames(CoreObject *c, PyObject *unused)
{
    if (make_frames(c) < 0)
        return NULL;
    return PyBytes_FromStringAndSize((const char *)c->last_frames, (Py_ssize_t)c->last_frames_len);
}

static PyObject *Core_step(CoreObject *c, PyObject *unused)
{
    if (step(c) < 0)
        return NULL;
    Py_RETURN_NONE;
}

static PyObject *Core_tlog_write(CoreObject *c, PyObject *args)
{
    long long t;
    Py_buffer view;
    int rc;
    if (!PyArg_ParseTuple(args, "Ly*", &t, &view))
        return NULL;
    rc = tlog_record(c, t, view.buf, (size_t)view.len);
    PyBuffer_Release(&view);
    if (rc < 0)
        return NULL;
    Py_RETURN_NONE;
}

static PyObject *Core_tlog_close(CoreObject *c, PyObject *unused)
{
    if (c->tlog != NULL) {
        int rc = fclose(c->tlog);
        c->tlog = NULL;
        if (rc != 0)
            return PyErr_SetFromErrno(PyExc_OSError);
    }
    Py_RETURN_NONE;
}

/* the telemetry rows made since the last call, as float64 bytes */
static PyObject *Core_take_rows(CoreObject *c, PyObject *unused)
{
    PyObject *b;
    if (c->rows_cap == (size_t)-1)
        return PyBytes_FromStringAndSize(NULL, 0);
    b = PyBytes_FromStringAndSize((const char *)c->rows, (Py_ssize_t)(c->rows_len * sizeof(double)));
    if (b != NULL)
        c->rows_len = 0;
    return b;
}

/* add_row(t, command): a telemetry row of the current outputs (VehicleSim._write_row) */
static PyObject *Core_add_row(CoreObject *c, PyObject *args)
{
    double t, cmd[4];
    if (!PyArg_ParseTuple(args, "d(dddd)", &t, &cmd[0], &cmd[1], &cmd[2], &cmd[3]))
        return NULL;
    if (c->rows_cap != (size_t)-1 && add_row(c, t, cmd) < 0)
        return NULL;
    Py_RETURN_NONE;
}

static PyMethodDef Core_methods[] = {
    {"frames", (PyCFunction)Core_frames, METH_NOARGS, "The sensor frames of the current time (VehicleSim.sensor_frames)"},
    {"step", (PyCFunction)Core_step, METH_NOARGS, "Apply the command and step the plant (VehicleSim.step)"},
    {"tlog_write", (PyCFunction)Core_tlog_write, METH_VARARGS, "tlog_write(sim_time_usec, frame): one tlog record"},
    {"tlog_close", (PyCFunction)Core_tlog_close, METH_NOARGS, "Flush and close the tlog"},
    {"take_rows", (PyCFunction)Core_take_rows, METH_NOARGS, "The telemetry rows made since the last call (float64 bytes)"},
    {"add_row", (PyCFunction)Core_add_row, METH_VARARGS, "add_row(t, command): a row of the current outputs"},
    {NULL},
};

static PyObject *four(const double *v) { return Py_BuildValue("[dddd]", v[0], v[1], v[2], v[3]); }

static int set_four(double *v, PyObject *value)
{
    PyObject *fast;
    if (value == NULL) {
        PyErr_SetString(PyExc_AttributeError, "cannot delete");
        return -1;
    }
    fast = PySequence_Fast(value, "four numbers expected");
    if (fast == NULL)
        return -1;
    if (PySequence_Fast_GET_SIZE(fast) != 4) {
        Py_DECREF(fast);
        PyErr_SetString(PyExc_ValueError, "four numbers expected");
        return -1;
    }
    for (int i = 0; i < 4; i++) {
        double x = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(fast, i));
        if (x == -1.0 && PyErr_Occurred()) {
            Py_DECREF(fast);
            return -1;
        }
        v[i] = x;
    }
    Py_DECREF(fast);
    return 0;
}

#define LL_FIELD(name)                                                                                                   \
    static PyObject *get_##name(CoreObject *c, void *x) { return PyLong_FromLongLong(c->name); }                        \
    static int set_##name(CoreObject *c, PyObject *v, void *x)                                                           \
    {                                                                                                                    \
        long long y;                                                                                                     \
        if (v == NULL) {                                                                                                 \
            PyErr_SetString(PyExc_AttributeError, "cannot delete");                                                      \
            return -1;                                                                                                   \
        }                                                                                                                \
        y = PyLong_AsLongLong(v);                                                                                        \
        if (y == -1 && PyErr_Occurred())                                                                                 \
            return -1;                                                                                                   \
        c->name = y;                                                                                                     \
        return 0;                                                                                                        \
    }
#define BOOL_FIELD(name)                                                                                                 \
    static PyObject *get_##name(CoreObject *c, void *x) { return PyBool_FromLong(c->name); }                            \
    static int set_##name(CoreObject *c, PyObject *v, void *x)                                                           \
    {                                                                                                                    \
        int y;                                                                                                           \
        if (v == NULL) {                                                                                                 \
            PyErr_SetString(PyExc_AttributeError, "cannot delete");                                                      \
            return -1;                                                                                                   \
        }                                                                                                                \
        if ((y = PyObject_IsTrue(v)) < 0)                                                                                \
            return -1;                                                                                                   \
        c->name = y;                                                                                                     \
        return 0;                                                                                                        \
    }
#define DOUBLE_FIELD(name)                                                                                               \
    static PyObject *get_##name(CoreObject *c, void *x) { return PyFloat_FromDouble(c->name); }                         \
    static int set_##name(CoreObject *c, PyObject *v, void *x)                                                           \
    {                                                                                                                    \
        double y;                                                                                                        \
        if (v == NULL) {                                                                                                 \
            PyErr_SetString(PyExc_AttributeError, "cannot delete");                                                      \
            return -1;                                                                                                   \
        }                                                                                                                \
        y = PyFloat_AsDouble(v);                                                                                         \
        if (y == -1.0 && PyErr_Occurred())                                                                               \
            return -1;                                                                                                   \
        c->name = y;                                                                                                     \
        return 0;                                                                                                        \
    }
#define FOUR_FIELD(name)                                                                                                 \
    static PyObject *get_##name(CoreObject *c, void *x) { return four(c->name); }                                        \
    static int set_##name(CoreObject *c, PyObject *v, void *x) { return set_four(c->name, v); }

LL_FIELD(step_index)
LL_FIELD(hb_last)
LL_FIELD(end_step)
LL_FIELD(sent_step)
BOOL_FIELD(answered)
BOOL_FIELD(motors_cut)
BOOL_FIELD(done)
BOOL_FIELD(outbox_empty)
DOUBLE_FIELD(last_command_wall)
DOUBLE_FIELD(last_send)
DOUBLE_FIELD(last_progress)
FOUR_FIELD(command)
FOUR_FIELD(last_applied)
FOUR_FIELD(good)

static PyObject *get_last_frames(CoreObject *c, void *x)
{
    return PyBytes_FromStringAndSize((const char *)c->last_frames, (Py_ssize_t)c->last_frames_len);
}

static PyObject *get_tlog_records(CoreObject *c, void *x) { return PyLong_FromUnsignedLongLong(c->tlog_records); }

#define GS(name) {#name, (getter)get_##name, (setter)set_##name, NULL, NULL}
static PyGetSetDef Core_getset[] = {
    GS(step_index), GS(hb_last), GS(end_step), GS(sent_step), GS(answered), GS(motors_cut), GS(done), GS(outbox_empty),
    GS(last_command_wall), GS(last_send), GS(last_progress), GS(command), GS(last_applied), GS(good),
    {"last_frames", (getter)get_last_frames, NULL, "The frames of the last frames() call", NULL},
    {"tlog_records", (getter)get_tlog_records, NULL, "Records written to the tlog", NULL},
    {NULL},
};

static PyTypeObject CoreType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "quadcosim.gateway._gateway.Core",
    .tp_basicsize = sizeof(CoreObject),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_GC,
    .tp_doc = "Core(spec): one vehicle's per-step work, compiled (see quadcosim.gateway.native)",
    .tp_init = (initproc)Core_init,
    .tp_new = PyType_GenericNew,
    .tp_traverse = (traverseproc)Core_traverse,
    .tp_clear = (inquiry)Core_clear,
    .tp_dealloc = (destructor)Core_dealloc,
    .tp_methods = Core_methods,
    .tp_getset = Core_getset,
};

/* -- Fleet: the poll events of every vehicle in one call ------------------------------------ */

typedef struct {
    PyObject_HEAD
    PyObject *cores; /* list of Core (index = link index) */
    int *by_fd;      /* fd -> link index, -1 none */
    int n_fd;
    uint8_t *buf;    /* RECV_SIZE */
} FleetObject;

static int Fleet_init(FleetObject *f, PyObject *args, PyObject *kwds)
{
    PyObject *cores;
    if (!PyArg_ParseTuple(args, "O!", &PyList_Type, &cores))
        return -1;
    for (Py_ssize_t i = 0; i < PyList_GET_SIZE(cores); i++)
        if (!PyObject_TypeCheck(PyList_GET_ITEM(cores, i), &CoreType)) {
            PyErr_SetString(PyExc_TypeError, "Fleet(cores): a list of Core");
            return -1;
        }
    Py_INCREF(cores);
    Py_XSETREF(f->cores, cores);
    if (f->buf == NULL && (f->buf = PyMem_Malloc(RECV_SIZE)) == NULL) {
        PyErr_NoMemory();
        return -1;
    }
    return 0;
}

static int Fleet_traverse(FleetObject *f, visitproc visit, void *arg)
{
    Py_VISIT(f->cores);
    return 0;
}

static int Fleet_clear(FleetObject *f)
{
    Py_CLEAR(f->cores);
    return 0;
}

static void Fleet_dealloc(FleetObject *f)
{
    PyObject_GC_UnTrack(f);
    Fleet_clear(f);
    PyMem_Free(f->by_fd);
    PyMem_Free(f->buf);
    Py_TYPE(f)->tp_free((PyObject *)f);
}

/* set_fd(index, fd): link index now reads and writes fd (-1: no autopilot connected) */
static PyObject *Fleet_set_fd(FleetObject *f, PyObject *args)
{
    int index, fd;
    CoreObject *c;
    if (!PyArg_ParseTuple(args, "ii", &index, &fd))
        return NULL;
    if (index < 0 || index >= PyList_GET_SIZE(f->cores))
        return PyErr_Format(PyExc_IndexError, "no link %d", index);
    c = (CoreObject *)PyList_GET_ITEM(f->cores, index);
    if (c->fd >= 0 && c->fd < f->n_fd && f->by_fd[c->fd] == index)
        f->by_fd[c->fd] = -1;
    c->fd = fd;
    if (fd >= 0) {
        if (fd >= f->n_fd) {
            int n = fd + 64;
            int *p = PyMem_Realloc(f->by_fd, (size_t)n * sizeof(int));
            if (p == NULL)
                return PyErr_NoMemory();
            for (int i = f->n_fd; i < n; i++)
                p[i] = -1;
            f->by_fd = p;
            f->n_fd = n;
        }
        f->by_fd[fd] = index;
    }
    Py_RETURN_NONE;
}

static int append(PyObject *list, PyObject *item)
{
    int rc;
    if (item == NULL)
        return -1;
    rc = PyList_Append(list, item);
    Py_DECREF(item);
    return rc;
}

/* Send the vehicle's frames as _Server._send does: 0 sent whole, else a slow item appended */
static int send_frames(CoreObject *c, int index, double now, PyObject *slow)
{
    ssize_t n = send(c->fd, c->last_frames, c->last_frames_len, MSG_NOSIGNAL | MSG_DONTWAIT);
    if (n < 0) {
        if (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR)
            n = 0;
        else
            return append(slow, Py_BuildValue("(sii)", "send_error", index, errno));
    }
    c->last_send = now;
    if ((size_t)n < c->last_frames_len)
        return append(slow, Py_BuildValue("(siy#)", "outbox", index, (const char *)c->last_frames + n,
                                          (Py_ssize_t)(c->last_frames_len - (size_t)n)));
    return 0;
}

/* One vehicle's lockstep work once its answer may be in: step, frames, send (run_lockstep) */
static int lockstep_advance(CoreObject *c, int index, double now, PyObject *slow, int *newly_done)
{
    if (!c->answered || c->done)
        return 0;
    if (step(c) < 0)
        return -1;
    c->last_progress = now;
    c->sent_step = c->step_index;
    if (make_frames(c) < 0)
        return -1;
    if (c->fd >= 0 && c->outbox_empty) {
        if (send_frames(c, index, now, slow) < 0)
            return -1;
    } else if (append(slow, Py_BuildValue("(siy#)", "send", index, (const char *)c->last_frames,
                                         (Py_ssize_t)c->last_frames_len)) < 0) {
        return -1;
    }
    if (c->end_step >= 0 && c->step_index >= c->end_step) {
        c->done = 1;
        (*newly_done)++;
    }
    return 0;
}

/* Read once from the vehicle's socket and take what came: 1 read something, 0 nothing, -1 error */
static int read_link(FleetObject *f, CoreObject *c, int index, double now, PyObject *slow)
{
    ssize_t n = recv(c->fd, f->buf, RECV_SIZE, MSG_DONTWAIT);
    int r;
    if (n < 0) {
        if (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR)
            return 0;
        return append(slow, Py_BuildValue("(sii)", "closed", index, errno)) < 0 ? -1 : 1;
    }
    if (n == 0)
        return append(slow, Py_BuildValue("(sii)", "closed", index, 0)) < 0 ? -1 : 1;
    if (c->done) /* past the end: counted, never flown (the reference's _read) */
        return append(slow, Py_BuildValue("(siy#)", "after_end", index, (const char *)f->buf, (Py_ssize_t)n)) < 0 ? -1 : 1;
    r = usual_answer(c, f->buf, (size_t)n, now);
    if (r < 0)
        return -1;
    if (r == 0 && python_receive(c, f->buf, (size_t)n, now) < 0)
        return -1;
    return 1;
}

/* service(events, now) -> (slow, newly_done): one lockstep loop pass over poll events */
static PyObject *Fleet_service(FleetObject *f, PyObject *args)
{
    PyObject *events, *slow, *fast;
    double now;
    int newly_done = 0;
    if (!PyArg_ParseTuple(args, "Od", &events, &now))
        return NULL;
    fast = PySequence_Fast(events, "events must be a sequence");
    if (fast == NULL)
        return NULL;
    slow = PyList_New(0);
    if (slow == NULL) {
        Py_DECREF(fast);
        return NULL;
    }
    for (Py_ssize_t i = 0; i < PySequence_Fast_GET_SIZE(fast); i++) {
        PyObject *ev = PySequence_Fast_GET_ITEM(fast, i);
        long fd, mask;
        int index;
        CoreObject *c;
        if (!PyTuple_Check(ev) || PyTuple_GET_SIZE(ev) != 2)
            goto fail_type;
        fd = PyLong_AsLong(PyTuple_GET_ITEM(ev, 0));
        mask = PyLong_AsLong(PyTuple_GET_ITEM(ev, 1));
        if (PyErr_Occurred())
            goto fail;
        index = fd >= 0 && fd < f->n_fd ? f->by_fd[fd] : -1;
        if (mask != 1 /* POLLIN alone */ || index < 0) {
            if (append(slow, Py_BuildValue("(sOO)", "event", PyTuple_GET_ITEM(ev, 0), PyTuple_GET_ITEM(ev, 1))) < 0)
                goto fail;
            continue;
        }
        c = (CoreObject *)PyList_GET_ITEM(f->cores, index);
        if (read_link(f, c, index, now, slow) < 0)
            goto fail;
        if (c->fd >= 0 && lockstep_advance(c, index, now, slow, &newly_done) < 0)
            goto fail;
    }
    Py_DECREF(fast);
    return Py_BuildValue("(Ni)", slow, newly_done);
fail_type:
    PyErr_SetString(PyExc_TypeError, "events are (fd, mask) pairs");
fail:
    Py_DECREF(fast);
    Py_DECREF(slow);
    return NULL;
}

/* read_all(now) -> slow: real time, each connected vehicle's socket read once (its answers) */
static PyObject *Fleet_read_all(FleetObject *f, PyObject *args)
{
    double now;
    PyObject *slow;
    if (!PyArg_ParseTuple(args, "d", &now))
        return NULL;
    if ((slow = PyList_New(0)) == NULL)
        return NULL;
    for (Py_ssize_t i = 0; i < PyList_GET_SIZE(f->cores); i++) {
        CoreObject *c = (CoreObject *)PyList_GET_ITEM(f->cores, i);
        if (c->fd >= 0 && read_link(f, c, (int)i, now, slow) < 0) {
            Py_DECREF(slow);
            return NULL;
        }
    }
    return slow;
}

/* step_all(now) -> slow: real time, every vehicle not done stepped and its frames sent
 * (run_realtime; the caller has cut the motors of silent vehicles); frames are made for all
 * first and sent after, in one burst */
static PyObject *Fleet_step_all(FleetObject *f, PyObject *args)
{
    double now;
    PyObject *slow;
    Py_ssize_t n = PyList_GET_SIZE(f->cores);
    if (!PyArg_ParseTuple(args, "d", &now))
        return NULL;
    if ((slow = PyList_New(0)) == NULL)
        return NULL;
    for (Py_ssize_t i = 0; i < n; i++) {
        CoreObject *c = (CoreObject *)PyList_GET_ITEM(f->cores, i);
        if (c->done)
            continue;
        if (step(c) < 0 || make_frames(c) < 0)
            goto fail;
        if (c->end_step >= 0 && c->step_index >= c->end_step)
            c->done = 2; /* done after this send */
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        CoreObject *c = (CoreObject *)PyList_GET_ITEM(f->cores, i);
        if (c->done == 1)
            continue;
        if (c->done == 2)
            c->done = 1;
        if (c->fd >= 0 && c->outbox_empty) {
            if (send_frames(c, (int)i, now, slow) < 0)
                goto fail;
        } else if (c->fd >= 0 && append(slow, Py_BuildValue("(siy#)", "send", (int)i, (const char *)c->last_frames,
                                                            (Py_ssize_t)c->last_frames_len)) < 0) {
            goto fail;
        }
    }
    return slow;
fail:
    Py_DECREF(slow);
    return NULL;
}

static PyMethodDef Fleet_methods[] = {
    {"set_fd", (PyCFunction)Fleet_set_fd, METH_VARARGS, "set_fd(index, fd): the link's socket (-1: none)"},
    {"service", (PyCFunction)Fleet_service, METH_VARARGS, "service(events, now) -> (slow, newly_done): lockstep events"},
    {"read_all", (PyCFunction)Fleet_read_all, METH_VARARGS, "read_all(now) -> slow: real time, every socket read once"},
    {"step_all", (PyCFunction)Fleet_step_all, METH_VARARGS, "step_all(now) -> slow: real time, every vehicle stepped"},
    {NULL},
};

static PyTypeObject FleetType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "quadcosim.gateway._gateway.Fleet",
    .tp_basicsize = sizeof(FleetObject),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_GC,
    .tp_doc = "Fleet(cores): serves the poll events of every vehicle of a gateway process in one call",
    .tp_init = (initproc)Fleet_init,
    .tp_new = PyType_GenericNew,
    .tp_traverse = (traverseproc)Fleet_traverse,
    .tp_clear = (inquiry)Fleet_clear,
    .tp_dealloc = (destructor)Fleet_dealloc,
    .tp_methods = Fleet_methods,
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "quadcosim.gateway._gateway",
    "The gateway's per-step work for every vehicle of a process, compiled (see quadcosim.gateway.native)", -1, NULL,
};

PyMODINIT_FUNC PyInit__gateway(void)
{
    PyObject *mod;
    codec_api = qc_import_codec_api();
    if (codec_api == NULL)
        return NULL;
#define KEY(var, text)                                                                                                   \
    if ((var = PyUnicode_InternFromString(text)) == NULL)                                                                \
        return NULL;
    KEY(k_bytes_in, "bytes_in")
    KEY(k_actuator_received, "actuator_received")
    KEY(k_actuator_accepted, "actuator_accepted")
    KEY(k_disarmed, "disarmed_answers")
    KEY(k_steps, "steps")
    KEY(k_sensor_frames, "sensor_frames")
    KEY(k_frames_sent, "frames_sent")
    KEY(k_frames, "frames")
#undef KEY
    if (PyType_Ready(&CoreType) < 0 || PyType_Ready(&FleetType) < 0)
        return NULL;
    mod = PyModule_Create(&module);
    if (mod == NULL)
        return NULL;
    Py_INCREF(&CoreType);
    Py_INCREF(&FleetType);
    if (PyModule_AddObject(mod, "Core", (PyObject *)&CoreType) < 0 || PyModule_AddObject(mod, "Fleet", (PyObject *)&FleetType) < 0) {
        Py_DECREF(mod);
        return NULL;
    }
    return mod;
}
