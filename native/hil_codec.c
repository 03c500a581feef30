/* The HIL link's MAVLink codec on pymavlink's generated C headers (see hil_codec.h).
 *
 * Every expression that turns an SI value into a wire field is the Python reference's
 * (quadcosim.core.link.messages), operation for operation: the scalings, Python's round (half
 * to even) and clamp_int, `%` on floats and integers, and float32 conversion with Python's
 * overflow check (struct's 'f' refuses a finite value that rounds to infinity).
 */
#include <math.h>
#include <string.h>

#include "common/mavlink.h"

#include "hil_codec.h"
#include "pyfloat.h"

#define GAUSS 1e-4
#define CELSIUS_ZERO 273.15
#define GRAVITY 9.80665
#define I32_LO (-2147483648.0)
#define I32_HI 2147483647.0

int qc_message_info(uint32_t msgid, uint8_t *crc_extra, uint8_t *length)
{
    const mavlink_msg_entry_t *e = mavlink_get_msg_entry(msgid);
    if (e == NULL)
        return 0;
    *crc_extra = e->crc_extra;
    *length = e->max_msg_len;
    return 1;
}

uint16_t qc_crc(const uint8_t *data, size_t n, int extra)
{
    uint16_t crc;
    crc_init(&crc);
    for (size_t i = 0; i < n; i++)
        crc_accumulate(data[i], &crc);
    if (extra >= 0)
        crc_accumulate((uint8_t)extra, &crc);
    return crc;
}

/* -- Python's conversions ----------------------------------------------------------------- */

/* struct.pack('f', x): C's rounding to float32, refusing a finite x that overflows. */
static inline float f32(double x, int *err)
{
    float y = (float)x;
    if (isinf(y) && !isinf(x))
        *err = QC_ERR_FLOAT_OVERFLOW;
    return y;
}

/* messages.clamp_int: nearest integer within [lo, hi] (NaN -> 0). */
static inline double clamp_int(double value, double lo, double hi)
{
    if (lo < value && value < hi)
        return py_round(value);
    if (value != value)
        return 0.0;
    return value >= hi ? hi : lo;
}

/* messages._u16_or_unknown */
static inline double u16_or_unknown(double value, double scale, int *err)
{
    double r;
    if (!isfinite(value) || value < 0.0)
        return 65535.0;
    r = value * scale;
    if (isinf(r)) { /* round(inf) raises */
        *err = QC_ERR_INT_OVERFLOW;
        return 0.0;
    }
    r = py_round(r);
    return r < 65534.0 ? r : 65534.0;
}

/* int(round(x)) % m of the reference (x finite; m > 0): the remainder of the rounded double,
 * exact as a double since it is an integer. */
static inline double round_mod(double x, double m, int *err)
{
    if (isinf(x)) {
        *err = QC_ERR_INT_OVERFLOW;
        return 0.0;
    }
    return py_mod(py_round(x), m);
}

static int finish(mavlink_message_t *msg, uint8_t *out)
{
    return (int)mavlink_msg_to_send_buffer(out, msg);
}

static mavlink_status_t status_of(const qc_encoder *enc)
{
    mavlink_status_t st;
    memset(&st, 0, sizeof st);
    st.current_tx_seq = enc->seq;
    return st;
}

/* -- encoding ---------------------------------------------------------------------------- */

int qc_frame(qc_encoder *enc, uint32_t msgid, const uint8_t *payload, size_t len, uint8_t *out)
{
    const mavlink_msg_entry_t *e = mavlink_get_msg_entry(msgid);
    mavlink_message_t msg;
    mavlink_status_t st;
    if (e == NULL)
        return QC_ERR_UNKNOWN_MSG;
    if (len > MAVLINK_MAX_PAYLOAD_LEN)
        return QC_ERR_LENGTH;
    st = status_of(enc);
    memset(&msg, 0, sizeof msg);
    memcpy(_MAV_PAYLOAD_NON_CONST(&msg), payload, len);
    msg.msgid = msgid;
    mavlink_finalize_message_buffer(&msg, enc->sysid, enc->compid, &st, e->min_msg_len, (uint8_t)len, e->crc_extra);
    enc->seq = st.current_tx_seq;
    return finish(&msg, out);
}

int qc_encode_hil_sensor(qc_encoder *enc, uint64_t time_usec, const double v[13], uint32_t fields_updated, uint8_t sensor_id,
                         uint8_t *out)
{
    int err = QC_OK;
    mavlink_message_t msg;
    mavlink_status_t st = status_of(enc);
    const double g = GAUSS;
    float ax = f32(v[0], &err), ay = f32(v[1], &err), az = f32(v[2], &err);
    float p = f32(v[3], &err), q = f32(v[4], &err), r = f32(v[5], &err);
    float mx = f32(v[6] / g, &err), my = f32(v[7] / g, &err), mz = f32(v[8] / g, &err);
    float abs_p = f32(v[9] * 0.01, &err), diff_p = f32(v[10] * 0.01, &err), alt = f32(v[11], &err);
    float temp = f32(v[12] - CELSIUS_ZERO, &err);
    if (err)
        return err;
    mavlink_msg_hil_sensor_pack_status(enc->sysid, enc->compid, &st, &msg, time_usec, ax, ay, az, p, q, r, mx, my, mz, abs_p,
                                       diff_p, alt, temp, fields_updated, sensor_id);
    enc->seq = st.current_tx_seq;
    return finish(&msg, out);
}

/* FlatEarth.to_geodetic */
static void to_geodetic(const qc_geo *geo, double x, double y, double z, double *lat, double *lon, double *alt)
{
    double l = geo->lon + py_degrees(y / geo->re);
    if (!(-180.0 <= l && l < 180.0))
        l = py_mod(l + 180.0, 360.0) - 180.0;
    *lat = geo->lat + py_degrees(x / geo->rn);
    *lon = l;
    *alt = geo->alt - z;
}

/* FlatEarth.to_ned */
static void to_ned(const qc_geo *geo, double lat, double lon, double alt, double *x, double *y, double *z)
{
    double dlon = py_mod(lon - geo->lon + 180.0, 360.0) - 180.0;
    *x = py_radians(lat - geo->lat) * geo->rn;
    *y = py_radians(dlon) * geo->re;
    *z = geo->alt - alt;
}

int qc_encode_hil_state(qc_encoder *enc, const qc_geo *geo, uint64_t time_usec, const double s[18], uint8_t *out)
{
    int err = QC_OK;
    mavlink_message_t msg;
    mavlink_status_t st;
    double lat, lon, alt, ias = 0.0, tas = 0.0;
    const double k = 1000.0 / GRAVITY;
    float quat[4];
    float p, q, r;
    to_geodetic(geo, s[7], s[8], s[9], &lat, &lon, &alt);
    quat[0] = f32(s[0], &err);
    quat[1] = f32(s[1], &err);
    quat[2] = f32(s[2], &err);
    quat[3] = f32(s[3], &err);
    p = f32(s[4], &err);
    q = f32(s[5], &err);
    r = f32(s[6], &err);
    if (err)
        return err;
    if (s[13] != 0.0 || s[14] != 0.0 || s[13] != s[13] || s[14] != s[14]) { /* Python truth: NaN is true */
        ias = clamp_int(s[13] * 100.0, 0.0, 65535.0);
        tas = clamp_int(s[14] * 100.0, 0.0, 65535.0);
    }
    st = status_of(enc);
    mavlink_msg_hil_state_quaternion_pack_status(
        enc->sysid, enc->compid, &st, &msg, time_usec, quat, p, q, r, (int32_t)clamp_int(lat * 1e7, I32_LO, I32_HI),
        (int32_t)clamp_int(lon * 1e7, I32_LO, I32_HI), (int32_t)clamp_int(alt * 1e3, I32_LO, I32_HI),
        (int16_t)clamp_int(s[10] * 100.0, -32768.0, 32767.0), (int16_t)clamp_int(s[11] * 100.0, -32768.0, 32767.0),
        (int16_t)clamp_int(s[12] * 100.0, -32768.0, 32767.0), (uint16_t)ias, (uint16_t)tas,
        (int16_t)clamp_int(s[15] * k, -32768.0, 32767.0), (int16_t)clamp_int(s[16] * k, -32768.0, 32767.0),
        (int16_t)clamp_int(s[17] * k, -32768.0, 32767.0));
    enc->seq = st.current_tx_seq;
    return finish(&msg, out);
}

/* messages._rotate: (a, b, c) by the unit quaternion (body -> NED), or by its inverse. */
static void rotate(double qw, double qx, double qy, double qz, double a, double b, double c, int inverse, double o[3])
{
    double tx, ty, tz;
    if (inverse) {
        qx = -qx;
        qy = -qy;
        qz = -qz;
    }
    tx = 2.0 * (qy * c - qz * b);
    ty = 2.0 * (qz * a - qx * c);
    tz = 2.0 * (qx * b - qy * a);
    o[0] = a + qw * tx + (qy * tz - qz * ty);
    o[1] = b + qw * ty + (qz * tx - qx * tz);
    o[2] = c + qw * tz + (qx * ty - qy * tx);
}

int qc_encode_odometry(qc_encoder *enc, uint64_t time_usec, const double s[13], uint8_t *out)
{
    int err = QC_OK;
    mavlink_message_t msg;
    mavlink_status_t st;
    double uvw[3];
    float quat[4], cov[21];
    float x, y, z, u, v, w, p, q, r;
    rotate(s[3], s[4], s[5], s[6], s[7], s[8], s[9], 1, uvw);
    x = f32(s[0], &err);
    y = f32(s[1], &err);
    z = f32(s[2], &err);
    quat[0] = f32(s[3], &err);
    quat[1] = f32(s[4], &err);
    quat[2] = f32(s[5], &err);
    quat[3] = f32(s[6], &err);
    u = f32(uvw[0], &err);
    v = f32(uvw[1], &err);
    w = f32(uvw[2], &err);
    p = f32(s[10], &err);
    q = f32(s[11], &err);
    r = f32(s[12], &err);
    if (err)
        return err;
    /* covariances unknown: NaN first, the rest unused (messages._UNKNOWN_COVARIANCE) */
    memset(cov, 0, sizeof cov);
    cov[0] = (float)NAN;
    st = status_of(enc);
    mavlink_msg_odometry_pack_status(enc->sysid, enc->compid, &st, &msg, time_usec, MAV_FRAME_LOCAL_NED, MAV_FRAME_BODY_FRD,
                                     x, y, z, quat, u, v, w, p, q, r, cov, cov, 0, MAV_ESTIMATOR_TYPE_UNKNOWN, 100);
    enc->seq = st.current_tx_seq;
    return finish(&msg, out);
}

int qc_encode_hil_gps(qc_encoder *enc, const qc_gps *g, uint8_t *out)
{
    int err = QC_OK;
    mavlink_message_t msg;
    mavlink_status_t st;
    double ground_speed = py_hypot(g->vn, g->ve);
    double cog, yaw, eph, epv, vel;
    if (isfinite(g->cog))
        cog = round_mod(py_degrees(g->cog) * 100.0, 36000.0, &err);
    else
        cog = 65535.0;
    if (isfinite(g->yaw)) {
        yaw = round_mod(py_degrees(g->yaw) * 100.0, 36000.0, &err);
        if (yaw == 0.0)
            yaw = 36000.0; /* 0 means "not available" */
    } else {
        yaw = 0.0;
    }
    eph = u16_or_unknown(g->eph, 100.0, &err);
    epv = u16_or_unknown(g->epv, 100.0, &err);
    vel = u16_or_unknown(ground_speed, 100.0, &err);
    if (err)
        return err;
    st = status_of(enc);
    mavlink_msg_hil_gps_pack_status(enc->sysid, enc->compid, &st, &msg, g->time_usec, g->fix_type,
                                    (int32_t)clamp_int(g->lat * 1e7, I32_LO, I32_HI),
                                    (int32_t)clamp_int(g->lon * 1e7, I32_LO, I32_HI),
                                    (int32_t)clamp_int(g->alt * 1e3, I32_LO, I32_HI), (uint16_t)eph, (uint16_t)epv,
                                    (uint16_t)vel, (int16_t)clamp_int(g->vn * 100.0, -32768.0, 32767.0),
                                    (int16_t)clamp_int(g->ve * 100.0, -32768.0, 32767.0),
                                    (int16_t)clamp_int(g->vd * 100.0, -32768.0, 32767.0), (uint16_t)cog,
                                    g->satellites_visible, g->sensor_id, (uint16_t)yaw);
    enc->seq = st.current_tx_seq;
    return finish(&msg, out);
}

int qc_encode_heartbeat(qc_encoder *enc, uint32_t custom_mode, uint8_t type, uint8_t autopilot, uint8_t base_mode,
                        uint8_t system_status, uint8_t mavlink_version, uint8_t *out)
{
    /* the generated packer writes MAVLink's own version into mavlink_version; the reference
       packs the value given, so the generated struct is filled and framed as it is */
    mavlink_heartbeat_t hb;
    hb.custom_mode = custom_mode;
    hb.type = type;
    hb.autopilot = autopilot;
    hb.base_mode = base_mode;
    hb.system_status = system_status;
    hb.mavlink_version = mavlink_version;
    return qc_frame(enc, MAVLINK_MSG_ID_HEARTBEAT, (const uint8_t *)&hb, MAVLINK_MSG_ID_HEARTBEAT_LEN, out);
}

int qc_encode_actuator(qc_encoder *enc, uint64_t time_usec, const double controls[16], uint64_t flags, uint8_t mode,
                       uint8_t *out)
{
    int err = QC_OK;
    mavlink_message_t msg;
    mavlink_status_t st;
    float c[16];
    for (int i = 0; i < 16; i++)
        c[i] = f32(controls[i], &err);
    if (err)
        return err;
    st = status_of(enc);
    mavlink_msg_hil_actuator_controls_pack_status(enc->sysid, enc->compid, &st, &msg, time_usec, c, mode, flags);
    enc->seq = st.current_tx_seq;
    return finish(&msg, out);
}

/* -- decoding ---------------------------------------------------------------------------- */

/* A message holding a zero-padded payload, as the generated decoders read one. */
static void message_of(const uint8_t *payload, uint8_t length, mavlink_message_t *msg)
{
    msg->len = length;
    memcpy(_MAV_PAYLOAD_NON_CONST(msg), payload, length);
}

/* messages.euler_of_quaternion */
static void euler_of_quaternion(double w, double x, double y, double z, double e[3])
{
    e[0] = py_atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y));
    e[1] = asin(py_max(-1.0, py_min(1.0, 2.0 * (w * y - z * x))));
    e[2] = py_atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z));
}

void qc_decode_state_values(const uint8_t *payload, const qc_geo *geo, double out[13])
{
    mavlink_message_t msg;
    mavlink_hil_state_quaternion_t s;
    message_of(payload, MAVLINK_MSG_ID_HIL_STATE_QUATERNION_LEN, &msg);
    mavlink_msg_hil_state_quaternion_decode(&msg, &s);
    to_ned(geo, s.lat * 1e-7, s.lon * 1e-7, s.alt * 1e-3, &out[1], &out[2], &out[3]);
    euler_of_quaternion(s.attitude_quaternion[0], s.attitude_quaternion[1], s.attitude_quaternion[2],
                        s.attitude_quaternion[3], &out[7]);
    out[0] = (double)s.time_usec * 1e-6;
    out[4] = s.vx * 0.01;
    out[5] = s.vy * 0.01;
    out[6] = s.vz * 0.01;
    out[10] = s.rollspeed;
    out[11] = s.pitchspeed;
    out[12] = s.yawspeed;
}

void qc_decode_odometry_values(const uint8_t *payload, double out[13])
{
    mavlink_message_t msg;
    mavlink_odometry_t o;
    double qw, qx, qy, qz;
    message_of(payload, MAVLINK_MSG_ID_ODOMETRY_LEN, &msg);
    mavlink_msg_odometry_decode(&msg, &o);
    qw = o.q[0];
    qx = o.q[1];
    qy = o.q[2];
    qz = o.q[3];
    euler_of_quaternion(qw, qx, qy, qz, &out[7]);
    rotate(qw, qx, qy, qz, o.vx, o.vy, o.vz, 0, &out[4]);
    out[0] = (double)o.time_usec * 1e-6;
    out[1] = o.x;
    out[2] = o.y;
    out[3] = o.z;
    out[10] = o.rollspeed;
    out[11] = o.pitchspeed;
    out[12] = o.yawspeed;
}

void qc_decode_actuator(const uint8_t *payload, uint64_t *time_usec, uint64_t *flags, double controls[16], uint8_t *mode)
{
    mavlink_message_t msg;
    mavlink_hil_actuator_controls_t a;
    message_of(payload, MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS_LEN, &msg);
    mavlink_msg_hil_actuator_controls_decode(&msg, &a);
    *time_usec = a.time_usec;
    *flags = a.flags;
    for (int i = 0; i < 16; i++)
        controls[i] = a.controls[i];
    *mode = a.mode;
}

void qc_decode_actuator_quad(const uint8_t *payload, uint64_t *time_usec, double u[4], uint8_t *mode)
{
    uint64_t flags;
    double c[16];
    qc_decode_actuator(payload, time_usec, &flags, c, mode);
    u[0] = c[0];
    u[1] = c[1];
    u[2] = c[2];
    u[3] = c[3];
}

void qc_decode_hil_sensor(const uint8_t *payload, uint64_t *time_usec, double v[13], uint32_t *fields_updated,
                          uint8_t *sensor_id)
{
    mavlink_message_t msg;
    mavlink_hil_sensor_t s;
    message_of(payload, MAVLINK_MSG_ID_HIL_SENSOR_LEN, &msg);
    mavlink_msg_hil_sensor_decode(&msg, &s);
    *time_usec = s.time_usec;
    v[0] = s.xacc;
    v[1] = s.yacc;
    v[2] = s.zacc;
    v[3] = s.xgyro;
    v[4] = s.ygyro;
    v[5] = s.zgyro;
    v[6] = (double)s.xmag * GAUSS;
    v[7] = (double)s.ymag * GAUSS;
    v[8] = (double)s.zmag * GAUSS;
    v[9] = s.abs_pressure * 100.0;
    v[10] = s.diff_pressure * 100.0;
    v[11] = s.pressure_alt;
    v[12] = s.temperature + CELSIUS_ZERO;
    *fields_updated = s.fields_updated;
    *sensor_id = s.id;
}

void qc_decode_hil_gps(const uint8_t *payload, qc_gps *g)
{
    mavlink_message_t msg;
    mavlink_hil_gps_t s;
    message_of(payload, MAVLINK_MSG_ID_HIL_GPS_LEN, &msg);
    mavlink_msg_hil_gps_decode(&msg, &s);
    g->time_usec = s.time_usec;
    g->lat = s.lat * 1e-7;
    g->lon = s.lon * 1e-7;
    g->alt = s.alt * 1e-3;
    g->vn = s.vn * 0.01;
    g->ve = s.ve * 0.01;
    g->vd = s.vd * 0.01;
    g->eph = s.eph == 0xFFFF ? NAN : s.eph * 0.01;
    g->epv = s.epv == 0xFFFF ? NAN : s.epv * 0.01;
    g->fix_type = s.fix_type;
    g->satellites_visible = s.satellites_visible;
    g->cog = s.cog == 0xFFFF ? NAN : py_radians(s.cog * 0.01);
    g->yaw = s.yaw == 0 ? NAN : py_radians((s.yaw % 36000) * 0.01);
    g->sensor_id = s.id;
}

void qc_decode_heartbeat(const uint8_t *payload, uint32_t *custom_mode, uint8_t *type, uint8_t *autopilot,
                         uint8_t *base_mode, uint8_t *system_status, uint8_t *mavlink_version)
{
    mavlink_message_t msg;
    mavlink_heartbeat_t hb;
    message_of(payload, MAVLINK_MSG_ID_HEARTBEAT_LEN, &msg);
    mavlink_msg_heartbeat_decode(&msg, &hb);
    *custom_mode = hb.custom_mode;
    *type = hb.type;
    *autopilot = hb.autopilot;
    *base_mode = hb.base_mode;
    *system_status = hb.system_status;
    *mavlink_version = hb.mavlink_version;
}

/* -- reading frames ---------------------------------------------------------------------- */

/* The wire CRC of the frame whose bytes after the start byte up to the CRC are body[0:n]. */
static inline int crc_ok(const uint8_t *body, size_t n, uint8_t extra)
{
    uint16_t crc = qc_crc(body, n, extra);
    return body[n] == (uint8_t)(crc & 0xFF) && body[n + 1] == (uint8_t)(crc >> 8);
}

int qc_full_frame(const uint8_t *data, size_t n, uint8_t sysid, uint32_t msgid)
{
    uint8_t extra, length;
    if (!qc_message_info(msgid, &extra, &length))
        return 0;
    if (n != (size_t)QC_HEADER_LEN + length + QC_CRC_LEN || data[0] != MAVLINK_STX || data[1] != length || data[2] != 0)
        return 0;
    if (data[5] != sysid || data[7] != (msgid & 0xFF) || data[8] != ((msgid >> 8) & 0xFF) || data[9] != ((msgid >> 16) & 0xFF))
        return 0;
    return crc_ok(data + 1, QC_HEADER_LEN - 1 + length, extra);
}

int qc_whole_frames(const uint8_t *data, size_t n, uint8_t sysid, qc_accept_fn accept, qc_emit_fn emit, void *ctx)
{
    size_t i = 0;
    int count = 0;
    /* check every frame first: a chunk is taken whole or not at all */
    while (i < n) {
        uint32_t msgid;
        uint8_t extra, length, plen;
        size_t end;
        if (n - i < 12 || data[i] != MAVLINK_STX || data[i + 2] != 0 || data[i + 5] != sysid)
            return -1;
        msgid = data[i + 7] | ((uint32_t)data[i + 8] << 8) | ((uint32_t)data[i + 9] << 16);
        if (!accept(ctx, msgid) || !qc_message_info(msgid, &extra, &length))
            return -1;
        plen = data[i + 1];
        end = i + QC_HEADER_LEN + plen;
        if (plen > length || end + QC_CRC_LEN > n)
            return -1;
        if (!crc_ok(data + i + 1, QC_HEADER_LEN - 1 + plen, extra))
            return -1;
        i = end + QC_CRC_LEN;
        count++;
    }
    for (i = 0; i < n;) {
        uint32_t msgid = data[i + 7] | ((uint32_t)data[i + 8] << 8) | ((uint32_t)data[i + 9] << 16);
        uint8_t extra, length, plen = data[i + 1];
        qc_message_info(msgid, &extra, &length);
        if (emit(ctx, msgid, data + i + QC_HEADER_LEN, plen, length) < 0)
            return -2;
        i += QC_HEADER_LEN + plen + QC_CRC_LEN;
    }
    return count;
}

enum { ST_OK, ST_NEED_MORE, ST_BAD_CRC, ST_BAD_ID, ST_BAD_HEADER };

/* FrameParser._check: the status of the candidate at buf[i] (a start byte) and its length. */
static int check(const uint8_t *buf, size_t i, size_t n, size_t *total)
{
    uint8_t plen, iflags, extra, length;
    uint32_t msgid;
    *total = 0;
    if (n - i < QC_HEADER_LEN)
        return ST_NEED_MORE;
    plen = buf[i + 1];
    iflags = buf[i + 2];
    if (iflags & ~MAVLINK_IFLAG_SIGNED)
        return ST_BAD_HEADER;
    msgid = buf[i + 7] | ((uint32_t)buf[i + 8] << 8) | ((uint32_t)buf[i + 9] << 16);
    if (!qc_message_info(msgid, &extra, &length))
        return ST_BAD_ID;
    if (plen > length)
        return ST_BAD_HEADER;
    *total = QC_HEADER_LEN + plen + QC_CRC_LEN + ((iflags & MAVLINK_IFLAG_SIGNED) ? QC_SIGNATURE_LEN : 0);
    if (n - i < *total)
        return ST_NEED_MORE;
    if (!crc_ok(buf + i + 1, QC_HEADER_LEN - 1 + plen, extra))
        return ST_BAD_CRC;
    return ST_OK;
}

/* FrameParser._settle_bad(at): with at >= 0 a valid frame starts there. */
static void settle(long *bad_end, qc_parser_counters *c, long at)
{
    if (*bad_end >= 0) {
        if (at >= 0 && at < *bad_end)
            c->truncated++;
        else
            c->bad_crc++;
        *bad_end = -1;
    }
}

void qc_parser_settle(long *bad_end, qc_parser_counters *c) { settle(bad_end, c, -1); }

static const uint8_t *find_stx(const uint8_t *buf, size_t from, size_t n)
{
    return from < n ? memchr(buf + from, MAVLINK_STX, n - from) : NULL;
}

/* FrameParser._lookahead: the first start byte from `start` on that begins a valid frame. */
static long lookahead(const uint8_t *buf, size_t start, size_t n)
{
    const uint8_t *p = find_stx(buf, start, n);
    while (p != NULL) {
        size_t k = (size_t)(p - buf), total;
        if (check(buf, k, n, &total) == ST_OK)
            return (long)k;
        p = find_stx(buf, k + 1, n);
    }
    return -1;
}

/* FrameParser._emit */
static int emit_frame(const uint8_t *buf, size_t i, size_t total, long *bad_end, qc_parser_counters *c,
                      const qc_parser_sink *sink)
{
    uint8_t sysid = buf[i + 5];
    uint32_t msgid = buf[i + 7] | ((uint32_t)buf[i + 8] << 8) | ((uint32_t)buf[i + 9] << 16);
    settle(bad_end, c, (long)i);
    if (sink->accept_sysid >= 0 && sysid != sink->accept_sysid) {
        c->wrong_sysid++;
        return 0;
    }
    if (sink->accept != NULL && !sink->accept(sink->ctx, msgid))
        return sink->frame(sink->ctx, buf + i, total, 1);
    c->frames++;
    return sink->frame(sink->ctx, buf + i, total, 0);
}

long qc_parse(const uint8_t *buf, size_t n, long *bad_end, qc_parser_counters *c, const qc_parser_sink *sink)
{
    size_t i = 0;
    while (i < n) {
        const uint8_t *p = find_stx(buf, i, n);
        size_t j = p != NULL ? (size_t)(p - buf) : n, total;
        int status, inside;
        if (j > i) {
            if ((long)j > *bad_end)
                c->bytes_skipped += (long long)j - (long long)((long)i > *bad_end ? (long)i : *bad_end);
            i = j;
            if (i >= n)
                break;
        }
        status = check(buf, i, n, &total);
        if (status == ST_OK) {
            if (emit_frame(buf, i, total, bad_end, c, sink) < 0)
                return -1;
            i += total;
            continue;
        }
        inside = (long)i < *bad_end;
        if (status == ST_NEED_MORE) {
            long k = lookahead(buf, i + 1, n);
            if (k < 0)
                break; /* wait for more bytes */
            if (!inside)
                c->truncated++;
            i = (size_t)k;
        } else if (status == ST_BAD_CRC) {
            if (!inside) {
                settle(bad_end, c, -1);
                *bad_end = (long)(i + total);
            }
            i++;
        } else {
            if (!inside) {
                c->unknown_id += status == ST_BAD_ID;
                c->bad_header += status == ST_BAD_HEADER;
            }
            i++;
        }
    }
    if (*bad_end >= 0) {
        if (*bad_end <= (long)i)
            settle(bad_end, c, -1);
        else
            *bad_end -= (long)i;
    }
    return (long)i;
}
