/* One vehicle's control cascade in plain C (no Python API): the integral-backstepping position
 * law, the backstepping or ANFIS attitude law, the plus-layout mixer.
 *
 * The reference is quadcosim.controller.laws (position.py, attitude.py, anfis_controller.py,
 * mixer.py, cascade.py): this code performs the same floating-point operations in the same
 * order, so for finite inputs it gives the same bits (the tests compare both on recorded and
 * fuzzed inputs). Anything out of the ordinary — a non-finite state, reference or output, a
 * bad step — is not handled here: qc_cascade_step says QC_CASCADE_REFERENCE and the caller
 * runs the reference, which raises with its own message.
 *
 * Units: SI; NED world, FRD body, ZYX Euler angles (see the reference's docstrings).
 */
#ifndef QC_CASCADE_H
#define QC_CASCADE_H

#define QC_ANFIS_MAX_MF 8

enum { QC_CASCADE_OK = 0, QC_CASCADE_REFERENCE = 1 };

/* One axis of the position law: backstepping gains and the derived coefficients
 * (PositionController._consts: k1, k2, c1, c2, K_e, K_v, K_i, v_max). */
typedef struct {
    double k1, k2, c1, c2, ke, kv, ki, vmax;
} qc_axis;

typedef struct {
    qc_axis axis[3];
    double m, g, sin_tilt, cos_tilt, thrust_min, thrust_max, integral_limit;
    double integral[3]; /* [m s] */
    int sat[5];         /* velocity x, y, z, thrust, tilt */
} qc_position;

/* BacksteppingAttitude: the reduced model's coefficients, the gains, the gyroscopic estimate. */
typedef struct {
    double a1, a2, a3, a4, a5, b1, b2, b3;
    double alpha[6];
    int gyro_compensation;
    double omega_r;
} qc_backstepping;

/* One ANFIS channel (anfis_controller._Channel): per MF (centre, 1 / width, slope) of each
 * input, and the consequents (p, q, r) of rule (i, j). */
typedef struct {
    int n;
    double mf1[QC_ANFIS_MAX_MF][3], mf2[QC_ANFIS_MAX_MF][3];
    double rows[QC_ANFIS_MAX_MF][QC_ANFIS_MAX_MF][3];
} qc_anfis_channel;

typedef struct {
    qc_anfis_channel ch[3]; /* roll, pitch, yaw */
    double limits[3];
    long long clamped;
} qc_anfis;

enum { QC_INNER_BACKSTEPPING = 0, QC_INNER_ANFIS = 1 };

typedef struct {
    qc_position pos;
    int inner;
    qc_backstepping bs;
    qc_anfis anfis;
    double b, d, omega_max; /* mixer */
    int outer_divisor, feeds_omega_r;
    long long count;
    int held_valid;
    double held[7]; /* U1, phi_d, theta_d, psi_d, dphi_d, dtheta_d, dpsi_d */
} qc_cascade;

/* Cascade.step_floats: s = t, x, y, z, vx, vy, vz, phi, theta, psi, p, q, r; ref = x, y, z,
 * vx, vy, vz, ax, ay, az, psi_d, dpsi_d; out = phi_d, theta_d, psi_d, U1, U2, U3, U4,
 * Omega1..4. Returns QC_CASCADE_OK, or QC_CASCADE_REFERENCE with the cascade unchanged. */
int qc_cascade_step(qc_cascade *c, const double s[13], const double ref[11], double dt, double out[11]);

/* mixer.mix_plus_values's rotor speeds (any finite controls, the rare scaled case included). */
void qc_mix_plus(double u1, double u2, double u3, double u4, double b, double d, double omega_max, double w[4]);
/* ... and mixer._mix's achieved controls (U1..U4) and clip flags (thrust, roll, pitch, yaw). */
void qc_mix_plus_full(double u1, double u2, double u3, double u4, double b, double d, double omega_max, double w[4],
                      double achieved[4], int clipped[4]);

/* The laws alone (for tests): PositionController.law, BacksteppingAttitude.law, AnfisAttitudeController.law
 * (returns QC_CASCADE_REFERENCE when an ANFIS output is not finite). */
void qc_position_law(qc_position *p, const double in[18], double dt, double out[3]);
void qc_backstepping_law(const qc_backstepping *b, const double in[12], double out[3]);
int qc_anfis_law(qc_anfis *a, const double in[12], double out[3]);

#endif
