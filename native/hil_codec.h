/* The HIL link's MAVLink codec in plain C, on the headers pymavlink's generator writes from its
 * common.xml at build time (message structs, pack/decode functions, CRC-extra table, checksum):
 * nothing here restates a layout or a table.
 *
 * It gives, bit for bit, what the Python reference of quadcosim.core.link (framing.py,
 * messages.py) gives: the same frames for the same values (including Python's rounding and
 * clamping of the integer fields) and the same parser counters on the same bytes. No Python
 * API: the CPython modules wrap it, and a controller FMU can link it as it is.
 *
 * Units are the reference's: SI in every double here, MAVLink units only in the bytes.
 */
#ifndef QC_HIL_CODEC_H
#define QC_HIL_CODEC_H

#include <stddef.h>
#include <stdint.h>

/* Longest frame: header, 255 payload bytes, CRC, signature. */
#define QC_FRAME_MAX 280
#define QC_HEADER_LEN 10
#define QC_CRC_LEN 2
#define QC_SIGNATURE_LEN 13

enum {
    QC_OK = 0,
    QC_ERR_FLOAT_OVERFLOW = -1, /* a finite value too large for a float32 field (Python: OverflowError) */
    QC_ERR_INT_OVERFLOW = -2,   /* an infinite value where an integer is rounded (Python: OverflowError) */
    QC_ERR_UNKNOWN_MSG = -3,    /* a message id not in the dialect (Python: KeyError) */
    QC_ERR_LENGTH = -4,         /* a payload longer than 255 bytes (Python: struct.error) */
};

/* Messages of the link (ids of the common dialect). */
#define QC_MSG_HEARTBEAT 0
#define QC_MSG_HIL_ACTUATOR_CONTROLS 93
#define QC_MSG_HIL_SENSOR 107
#define QC_MSG_HIL_GPS 113
#define QC_MSG_HIL_STATE_QUATERNION 115
#define QC_MSG_ODOMETRY 331

/* One source of frames: its ids and the next sequence number. */
typedef struct {
    uint8_t sysid;
    uint8_t compid;
    uint8_t seq;
} qc_encoder;

/* The flat-earth conversion about a home (quadcosim.core.geo.FlatEarth): lat, lon [deg],
 * alt [m AMSL], metres per radian north (rn) and east (re). */
typedef struct {
    double lat, lon, alt, rn, re;
} qc_geo;

/* HIL_GPS content in SI (quadcosim.core.link.messages.GpsSample). */
typedef struct {
    uint64_t time_usec;
    double lat, lon, alt;  /* deg, deg, m AMSL */
    double vn, ve, vd;     /* m/s NED */
    double eph, epv;       /* -, NaN = unknown */
    double cog, yaw;       /* rad, NaN = unknown */
    uint8_t fix_type, satellites_visible, sensor_id;
} qc_gps;

/* What the framing needs of a message: 1 and its CRC-extra byte and full payload length, or 0
 * when the dialect has no such message. */
int qc_message_info(uint32_t msgid, uint8_t *crc_extra, uint8_t *length);

/* MAVLink's CRC-16/MCRF4XX of data (and the CRC-extra byte when extra >= 0). */
uint16_t qc_crc(const uint8_t *data, size_t n, int extra);

/* -- encoding: each writes one frame to out (QC_FRAME_MAX bytes) and returns its length, or a
 * QC_ERR_* (then nothing was written and the sequence number did not move). */

/* Encoder.frame: the full-length payload of message msgid, trailing zeros stripped (one kept). */
int qc_frame(qc_encoder *enc, uint32_t msgid, const uint8_t *payload, size_t len, uint8_t *out);
/* encode_hil_sensor_values: v = accel (3) [m/s²], gyro (3) [rad/s], mag (3) [T], abs_pressure
 * [Pa], diff_pressure [Pa], pressure_alt [m], temperature [K]. */
int qc_encode_hil_sensor(qc_encoder *enc, uint64_t time_usec, const double v[13], uint32_t fields_updated, uint8_t sensor_id,
                         uint8_t *out);
/* encode_hil_state_fields: s = qw, qx, qy, qz, p, q, r, x, y, z, vn, ve, vd, ind_airspeed,
 * true_airspeed, ax, ay, az (the Python function's argument order). */
int qc_encode_hil_state(qc_encoder *enc, const qc_geo *geo, uint64_t time_usec, const double s[18], uint8_t *out);
/* encode_odometry_fields: s = x, y, z, qw, qx, qy, qz, vn, ve, vd, p, q, r. */
int qc_encode_odometry(qc_encoder *enc, uint64_t time_usec, const double s[13], uint8_t *out);
int qc_encode_hil_gps(qc_encoder *enc, const qc_gps *g, uint8_t *out);
int qc_encode_heartbeat(qc_encoder *enc, uint32_t custom_mode, uint8_t type, uint8_t autopilot, uint8_t base_mode,
                        uint8_t system_status, uint8_t mavlink_version, uint8_t *out);
/* encode_hil_actuator_controls with the 16 controls, flags and mode given. */
int qc_encode_actuator(qc_encoder *enc, uint64_t time_usec, const double controls[16], uint64_t flags, uint8_t mode,
                       uint8_t *out);

/* -- decoding a zero-padded payload (as the framing's readers deliver it) */

/* decode_hil_state_values: t [s], x, y, z, vn, ve, vd, phi, theta, psi, p, q, r. */
void qc_decode_state_values(const uint8_t *payload, const qc_geo *geo, double out[13]);
/* decode_odometry_values (twist in body FRD): the same 13 values. */
void qc_decode_odometry_values(const uint8_t *payload, double out[13]);
/* decode_hil_actuator_quad: time_usec, controls 0..3, mode. */
void qc_decode_actuator_quad(const uint8_t *payload, uint64_t *time_usec, double u[4], uint8_t *mode);
/* decode_hil_actuator_controls: time_usec, flags, 16 controls, mode. */
void qc_decode_actuator(const uint8_t *payload, uint64_t *time_usec, uint64_t *flags, double controls[16], uint8_t *mode);
/* decode_hil_sensor in SI: v as qc_encode_hil_sensor takes it. */
void qc_decode_hil_sensor(const uint8_t *payload, uint64_t *time_usec, double v[13], uint32_t *fields_updated,
                          uint8_t *sensor_id);
void qc_decode_hil_gps(const uint8_t *payload, qc_gps *g);
void qc_decode_heartbeat(const uint8_t *payload, uint32_t *custom_mode, uint8_t *type, uint8_t *autopilot,
                         uint8_t *base_mode, uint8_t *system_status, uint8_t *mavlink_version);

/* -- reading frames */

/* 1 if data is exactly one valid, unsigned frame of msgid from sysid at the message's full
 * length (FullFrameReader's test), else 0. */
int qc_full_frame(const uint8_t *data, size_t n, uint8_t sysid, uint32_t msgid);

/* whole_frames: walks data as a run of valid, unsigned frames of sysid whose ids pass accept;
 * calls emit(ctx, msgid, payload, plen, full) for each (payload as received, full its message's
 * full length) after checking all; returns the number of frames, or -1 when data is not such a
 * run (nothing emitted). */
typedef int (*qc_accept_fn)(void *ctx, uint32_t msgid);
typedef int (*qc_emit_fn)(void *ctx, uint32_t msgid, const uint8_t *payload, uint8_t plen, uint8_t full);
int qc_whole_frames(const uint8_t *data, size_t n, uint8_t sysid, qc_accept_fn accept, qc_emit_fn emit, void *ctx);

/* The resynchronising parser (FrameParser): counters it keeps. */
typedef struct {
    long long frames, bytes_skipped, bad_crc, truncated, unknown_id, bad_header, wrong_sysid;
} qc_parser_counters;

/* What the parser delivers or drops, as FrameParser._emit sorts it. */
typedef struct {
    int accept_sysid;         /* -1: any */
    qc_accept_fn accept;      /* NULL: any message */
    /* a valid frame: delivered (ignored = 0) or dropped because of its message id (ignored = 1);
     * frames of another system are only counted */
    int (*frame)(void *ctx, const uint8_t *raw, size_t total, int ignored);
    void *ctx;
} qc_parser_sink;

/* One FrameParser.feed over the pending bytes buf[0:n]: delivers the frames through sink,
 * updates the counters and *bad_end (the end of a bad-CRC candidate not yet counted, -1 for
 * none, relative to buf); returns how many bytes are consumed (the caller drops them), or -1
 * when the sink failed. */
long qc_parse(const uint8_t *buf, size_t n, long *bad_end, qc_parser_counters *c, const qc_parser_sink *sink);
/* FrameParser.reset's settling of a pending bad-CRC candidate. */
void qc_parser_settle(long *bad_end, qc_parser_counters *c);

#endif
