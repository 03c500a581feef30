/* The control cascade in plain C: see cascade.h. Each function names the reference it
 * transcribes; the expressions keep the reference's operand order and grouping. */
#include <math.h>
#include <stddef.h>

#include "cascade.h"
#include "pyfloat.h"

/* kinematics.euler_rates */
static void euler_rates(double phi, double theta, double p, double q, double r, double out[3])
{
    double sphi = sin(phi), cphi = cos(phi), ctheta = cos(theta);
    double tq = q * sphi + r * cphi;
    out[0] = p + tq * tan(theta);
    out[1] = q * cphi - r * sphi;
    out[2] = tq / ctheta;
}

/* position.tilt_from_virtual */
static void tilt_from_virtual(double u_x, double u_y, double psi, double *phi, double *theta)
{
    double c = cos(psi), s = sin(psi);
    double sphi = c * u_y - s * u_x, stheta;
    *phi = asin(py_max(-1.0, py_min(1.0, sphi)));
    stheta = -(c * u_x + s * u_y) / cos(*phi);
    *theta = asin(py_max(-1.0, py_min(1.0, stheta)));
}

/* One axis of PositionController.law: the desired acceleration and whether v_c saturated. */
static double axis_law(const qc_axis *a, double e, double v, double vd, double accd, double integral, int *sat)
{
    double v_c = vd - (a->k2 * e + a->c1 * (a->k1 * e + a->k2 * integral)) / a->k1;
    if (-a->vmax <= v_c && v_c <= a->vmax) {
        *sat = 0;
        return accd - a->ke * e - a->kv * (v - vd) - a->ki * integral;
    }
    *sat = 1;
    return -a->c2 * (v - (v_c > 0.0 ? a->vmax : -a->vmax));
}

/* PositionController.law: in = x, y, z, vx, vy, vz, phi, theta, xd, yd, zd, vxd, vyd, vzd,
 * axd, ayd, azd, psi_d; out = U1, phi_d, theta_d */
void qc_position_law(qc_position *p, const double in[18], double dt, double out[3])
{
    double ix = p->integral[0], iy = p->integral[1], iz = p->integral[2];
    double ex = in[0] - in[8], ey = in[1] - in[9], ez = in[2] - in[10];
    int sx, sy, sz, thrust_sat, tilt_sat;
    double ax = axis_law(&p->axis[0], ex, in[3], in[11], in[14], ix, &sx);
    double ay = axis_law(&p->axis[1], ey, in[4], in[12], in[15], iy, &sy);
    double az = axis_law(&p->axis[2], ez, in[5], in[13], in[16], iz, &sz);
    double m = p->m, cc, u1_req, u1, u_x, u_y, h, phi_d, theta_d, lim;
    cc = py_max(cos(in[6]) * cos(in[7]), p->cos_tilt);
    u1_req = m * (p->g - az) / cc;
    u1 = py_min(py_max(u1_req, p->thrust_min), p->thrust_max);
    thrust_sat = u1 != u1_req;
    u_x = m * ax / u1;
    u_y = m * ay / u1;
    h = py_hypot(u_x, u_y);
    tilt_sat = h > p->sin_tilt;
    if (tilt_sat) {
        double scale = p->sin_tilt / h;
        u_x *= scale;
        u_y *= scale;
    }
    tilt_from_virtual(u_x, u_y, in[17], &phi_d, &theta_d);
    lim = p->integral_limit;
    if (!(sx || tilt_sat))
        p->integral[0] = py_min(py_max(ix + ex * dt, -lim), lim);
    if (!(sy || tilt_sat))
        p->integral[1] = py_min(py_max(iy + ey * dt, -lim), lim);
    if (!(sz || thrust_sat))
        p->integral[2] = py_min(py_max(iz + ez * dt, -lim), lim);
    p->sat[0] = sx;
    p->sat[1] = sy;
    p->sat[2] = sz;
    p->sat[3] = thrust_sat;
    p->sat[4] = tilt_sat;
    out[0] = u1;
    out[1] = phi_d;
    out[2] = theta_d;
}

/* backstepping.wrap_angle */
static inline double wrap_angle(double angle) { return py_mod(angle + QC_PI, 2.0 * QC_PI) - QC_PI; }

/* BacksteppingAttitude.law: in = phi, theta, psi, p, q, r, phi_d, theta_d, psi_d, dphi_d,
 * dtheta_d, dpsi_d; out = U2, U3, U4 */
void qc_backstepping_law(const qc_backstepping *b, const double in[12], double out[3])
{
    const double *al = b->alpha;
    double om = b->gyro_compensation ? b->omega_r : 0.0, er[3];
    double z1, z2, z3, z4, z5, z6;
    euler_rates(in[0], in[1], in[3], in[4], in[5], er);
    z1 = in[6] - in[0];
    z2 = er[0] - in[9] - al[0] * z1;
    z3 = in[7] - in[1];
    z4 = er[1] - in[10] - al[2] * z3;
    z5 = wrap_angle(in[8] - in[2]);
    z6 = er[2] - in[11] - al[4] * z5;
    out[0] = (z1 - b->a1 * er[1] * er[2] - b->a2 * er[1] * om - al[0] * (z2 + al[0] * z1) - al[1] * z2) / b->b1;
    out[1] = (z3 - b->a3 * er[0] * er[2] + b->a4 * er[0] * om - al[2] * (z4 + al[2] * z3) - al[3] * z4) / b->b2;
    out[2] = (z5 - b->a5 * er[0] * er[1] - al[4] * (z6 + al[4] * z5) - al[5] * z6) / b->b3;
}

/* anfis_controller._compile's straight-line channel */
static double anfis_channel(const qc_anfis_channel *ch, double x1, double x2)
{
    double m0[QC_ANFIS_MAX_MF], m1[QC_ANFIS_MAX_MF], s0 = 0.0, s1 = 0.0, num = 0.0, den;
    int n = ch->n;
    for (int j = 0; j < n; j++) {
        double t = (x1 - ch->mf1[j][0]) * ch->mf1[j][1];
        m0[j] = 1.0 / (1.0 + py_pow(t * t, ch->mf1[j][2]));
    }
    for (int j = 0; j < n; j++)
        s0 = s0 + m0[j];
    for (int j = 0; j < n; j++) {
        double t = (x2 - ch->mf2[j][0]) * ch->mf2[j][1];
        m1[j] = 1.0 / (1.0 + py_pow(t * t, ch->mf2[j][2]));
    }
    for (int j = 0; j < n; j++)
        s1 = s1 + m1[j];
    for (int i = 0; i < n; i++) {
        double a = 0.0;
        for (int j = 0; j < n; j++) {
            const double *r = ch->rows[i][j];
            a = a + m1[j] * (r[0] * x1 + r[1] * x2 + r[2]);
        }
        num = num + m0[i] * a;
    }
    den = s0 * s1;
    return den > 0.0 ? num / den : NAN;
}

/* AnfisAttitudeController.law (with _limit's clamping; a non-finite output is the reference's) */
int qc_anfis_law(qc_anfis *a, const double in[12], double out[3])
{
    double er[3], u[3];
    const double *l = a->limits;
    euler_rates(in[0], in[1], in[3], in[4], in[5], er);
    u[0] = anfis_channel(&a->ch[0], in[0] - in[6], er[0] - in[9]);
    u[1] = anfis_channel(&a->ch[1], in[1] - in[7], er[1] - in[10]);
    u[2] = anfis_channel(&a->ch[2], py_mod(in[2] - in[8] + QC_PI, 2.0 * QC_PI) - QC_PI, er[2] - in[11]);
    if (!(-l[0] <= u[0] && u[0] <= l[0] && -l[1] <= u[1] && u[1] <= l[1] && -l[2] <= u[2] && u[2] <= l[2])) {
        for (int k = 0; k < 3; k++)
            if (!isfinite(u[k]))
                return QC_CASCADE_REFERENCE;
        for (int k = 0; k < 3; k++) {
            if (u[k] > l[k] || u[k] < -l[k]) {
                a->clamped++;
                u[k] = u[k] > 0.0 ? l[k] : -l[k];
            }
        }
    }
    out[0] = u[0];
    out[1] = u[1];
    out[2] = u[2];
    return QC_CASCADE_OK;
}

/* -- the mixer (plus layout) ------------------------------------------------------------------ */

static inline double clampd(double value, double low, double high)
{
    return value < low ? low : value > high ? high : value;
}

static const double YAW_SIGN[4] = {-1.0, 1.0, -1.0, 1.0};

/* mixer._yaw_bounds */
static void yaw_bounds(const double c[4], double w_max, double lows[4], double highs[4])
{
    for (int j = 0; j < 4; j++) {
        if (YAW_SIGN[j] > 0.0) {
            lows[j] = -4.0 * c[j];
            highs[j] = 4.0 * (w_max - c[j]);
        } else {
            lows[j] = 4.0 * (c[j] - w_max);
            highs[j] = 4.0 * c[j];
        }
    }
}

/* mixer._roll_pitch_parts, plus layout, plus S/4 */
static void rotor_means(double s, double r, double p, double c[4])
{
    double q = 0.25 * s;
    c[0] = q + 0.5 * p;
    c[1] = q + -0.5 * r;
    c[2] = q + -0.5 * p;
    c[3] = q + 0.5 * r;
}

static double max4(const double v[4]) { return py_max(py_max(py_max(v[0], v[1]), v[2]), v[3]); }
static double min4(const double v[4]) { return py_min(py_min(py_min(v[0], v[1]), v[2]), v[3]); }

/* mixer._largest_scale, plus layout */
static double largest_scale(double s, double r, double p, double w_max)
{
    double c0[4], c1[4], lo0[4], hi0[4], lo1[4], hi1[4], k = 1.0;
    for (int j = 0; j < 4; j++)
        c0[j] = 0.25 * s;
    rotor_means(s, r, p, c1);
    yaw_bounds(c0, w_max, lo0, hi0);
    yaw_bounds(c1, w_max, lo1, hi1);
    for (int i = 0; i < 4; i++) {
        for (int j = 0; j < 4; j++) {
            double alpha = lo0[i] - hi0[j];
            double beta = (lo1[i] - hi1[j]) - alpha;
            if (alpha + beta > 0.0 && beta > 0.0)
                k = py_min(k, py_max(0.0, -alpha / beta));
        }
    }
    return k;
}

void qc_mix_plus(double u1, double u2, double u3, double u4, double b, double d, double omega_max, double w[4])
{
    qc_mix_plus_full(u1, u2, u3, u4, b, d, omega_max, w, NULL, NULL);
}

void qc_mix_plus_full(double u1, double u2, double u3, double u4, double b, double d, double omega_max, double w[4],
                      double achieved[4], int clipped[4])
{
    double w_max = omega_max * omega_max, top = 4.0 * w_max;
    double s_req = u1 / b, r_req = u2 / b, p_req = u3 / b, y_req = u4 / d;
    double s = s_req < 0.0 ? 0.0 : s_req > top ? top : s_req;
    double c[4], lows[4], highs[4], y_low, y_high, y;
    rotor_means(s, r_req, p_req, c);
    yaw_bounds(c, w_max, lows, highs);
    y_low = max4(lows);
    y_high = min4(highs);
    if (y_low > y_high) { /* mixer._mix: roll and pitch scaled to fit */
        double k = largest_scale(s, r_req, p_req, w_max);
        rotor_means(s, k * r_req, k * p_req, c);
        yaw_bounds(c, w_max, lows, highs);
        y_low = max4(lows);
        y_high = min4(highs);
        y = y_low <= y_high ? clampd(y_req, y_low, y_high) : 0.5 * (y_low + y_high);
        for (int j = 0; j < 4; j++)
            w[j] = sqrt(clampd(c[j] + 0.25 * YAW_SIGN[j] * y, 0.0, w_max));
        if (achieved != NULL) {
            achieved[0] = b * s;
            achieved[1] = b * (k * r_req);
            achieved[2] = b * (k * p_req);
            achieved[3] = d * y;
            clipped[0] = s != s_req;
            clipped[1] = k * r_req != r_req;
            clipped[2] = k * p_req != p_req;
            clipped[3] = y != y_req;
        }
        return;
    }
    y = y_req < y_low ? y_low : y_req > y_high ? y_high : y_req;
    {
        double qy = 0.25 * y, ny = 0.25 * -1.0 * y, v[4] = {c[0] + ny, c[1] + qy, c[2] + ny, c[3] + qy};
        for (int j = 0; j < 4; j++)
            w[j] = sqrt(v[j] < 0.0 ? 0.0 : v[j] > w_max ? w_max : v[j]);
    }
    if (achieved != NULL) { /* mixer._mix's MixerOutput.achieved and flags */
        achieved[0] = b * s;
        achieved[1] = b * r_req;
        achieved[2] = b * p_req;
        achieved[3] = d * y;
        clipped[0] = s != s_req;
        clipped[1] = 0;
        clipped[2] = 0;
        clipped[3] = y != y_req;
    }
}

/* -- the cascade (Cascade.step_floats) ---------------------------------------------------------- */

int qc_cascade_step(qc_cascade *c, const double s[13], const double ref[11], double dt, double out[11])
{
    double u[4], w[4], in[18], att[12], sum;
    qc_position saved_pos = c->pos;
    double saved_held[7];
    int saved_valid = c->held_valid;
    long long saved_clamped = c->anfis.clamped;
    if (!(isfinite(dt) && dt > 0.0))
        return QC_CASCADE_REFERENCE;
    sum = s[1] + s[2] + s[3] + s[4] + s[5] + s[6] + s[7] + s[8] + s[9] + s[10] + s[11] + s[12] + s[0];
    if (!isfinite(sum))
        return QC_CASCADE_REFERENCE;
    for (int i = 0; i < 7; i++)
        saved_held[i] = c->held[i];
    if (c->count % c->outer_divisor == 0 || !c->held_valid) {
        double odt = dt * c->outer_divisor;
        double rsum = ref[0] + ref[1] + ref[2] + ref[3] + ref[4] + ref[5] + ref[6] + ref[7] + ref[8] + ref[9] + ref[10];
        if (!isfinite(rsum) || !(isfinite(odt) && odt > 0.0))
            return QC_CASCADE_REFERENCE;
        for (int i = 0; i < 8; i++)
            in[i] = s[1 + i]; /* x .. theta: x y z vx vy vz phi theta */
        for (int i = 0; i < 9; i++)
            in[8 + i] = ref[i];
        in[17] = ref[9];
        qc_position_law(&c->pos, in, odt, u);
        c->held[0] = u[0];
        c->held[1] = u[1];
        c->held[2] = u[2];
        c->held[3] = ref[9];
        c->held[4] = 0.0;
        c->held[5] = 0.0;
        c->held[6] = ref[10];
        c->held_valid = 1;
    }
    att[0] = s[7];
    att[1] = s[8];
    att[2] = s[9];
    att[3] = s[10];
    att[4] = s[11];
    att[5] = s[12];
    for (int i = 0; i < 6; i++)
        att[6 + i] = c->held[1 + i];
    if (c->inner == QC_INNER_ANFIS) {
        if (qc_anfis_law(&c->anfis, att, u + 1) != QC_CASCADE_OK)
            goto reference;
    } else {
        qc_backstepping_law(&c->bs, att, u + 1);
    }
    u[0] = c->held[0];
    if (!isfinite(u[1] + u[2] + u[3]))
        goto reference;
    c->count++;
    qc_mix_plus(u[0], u[1], u[2], u[3], c->b, c->d, c->omega_max, w);
    if (c->feeds_omega_r)
        c->bs.omega_r = w[1] + w[3] - w[0] - w[2];
    out[0] = c->held[1];
    out[1] = c->held[2];
    out[2] = c->held[3];
    out[3] = u[0];
    out[4] = u[1];
    out[5] = u[2];
    out[6] = u[3];
    out[7] = w[0];
    out[8] = w[1];
    out[9] = w[2];
    out[10] = w[3];
    return QC_CASCADE_OK;
reference: /* the reference raises or takes its general path: the state as before the step */
    c->pos = saved_pos;
    for (int i = 0; i < 7; i++)
        c->held[i] = saved_held[i];
    c->held_valid = saved_valid;
    c->anfis.clamped = saved_clamped;
    return QC_CASCADE_REFERENCE;
}
