/* The formation reference of the paper's free flight (scenario 1) for one vehicle, bound to the
 * generic FMI layer (model.h): the reference FMU FormationReference.
 *
 * A transcription of what quadcosim.controller.team computes for a scenario with a straight
 * path, no obstacles and a rigid formation (triangle or custom offsets): path.py (straight_points,
 * polyline's single Line, Geometry.point_xy, SpeedProfile with its smoothstep speed ramps,
 * PathReference.at_arc), formation.py (rigid_slot, smoothstep5, Blend's polar blend about the
 * leader and _polar_of) and planner.py (the followers' join from their start offsets carried
 * with the leader, _climb, the start yaw). Every expression keeps the Python's operands, order
 * and grouping, and the Python's float operations are C's (pyfloat.h for hypot, atan2, % and
 * radians), so the numbers are TeamPlanner's bit for bit.
 *
 * Time: the layer does not hand the experiment's time to the model, so the model counts it:
 * t = t_start at initialization, and after steps of one size h since time t_k,
 * t = t_k + n*h (a change of the step size starts a new count). The outputs after
 * doStep(tc, h) are the references at tc + h.
 *
 * Units: SI; NED world; angles in rad except path.heading [deg].
 */
#include <math.h>
#include <stddef.h>
#include <stdio.h>
#include <string.h>

#include "model.h"
#include "pyfloat.h"

/* C's pow, called at run time as CPython's float ** calls it: a compiler may fold pow(x, 2.0)
 * into x*x, which differs from the C library's pow in the last bit now and then */
static double (*const volatile runtime_pow)(double, double) = pow;
#define py_pow(x, y) runtime_pow((x), (y))

typedef struct {
    double t_start, x0, y0, heading, length, speed, accel, path_t0, altitude;
    int leader, frame;
    double offset[3], start[3];
    double join_t0, join_T, climb_time, yaw;
} RefParams;

typedef struct {
    double v[12]; /* x, y, z, vx, vy, vz, ax, ay, az, psi, dpsi, t */
} RefOutputs;

/* SpeedProfile and its phases */
typedef struct {
    double t0, s0, v0, cruise, accel, s_end;
    double v, t_up, d_up, t_dn, d_dn;
} Profile;

/* the path: one Line (start, unit tangent, length) flown with a profile at -altitude */
typedef struct {
    double sx, sy, ux, uy, length, z;
    Profile prof;
} Path;

typedef struct {
    RefParams p;
    RefOutputs y;
    Path path;
    double psi_frame;      /* heading of the leader_heading frame (constant on a straight path) */
    double rel[3];         /* start offset from the leader, carried with it until the join */
    double t, seg_t0, seg_h; /* the model's time and its current count of equal steps */
    long long seg_n;
} ModelData;

#include "model_table.h"


void model_defaults(void *data, const char *resources)
{
    ModelData *d = (ModelData *)data;
    (void)resources; /* the reference has none */
    memset(d, 0, sizeof *d);
    MODEL_SET_STARTS(d);
}

/* ---- path.py ------------------------------------------------------------------------------ */

/* SpeedProfile._phases's need(v) */
static void need(const Profile *f, double v, double *t_up, double *d_up, double *t_dn, double *d_dn)
{
    *t_up = 1.5 * fabs(v - f->v0) / f->accel;
    *t_dn = 1.5 * v / f->accel;
    *d_up = 0.5 * (f->v0 + v) * *t_up;
    *d_dn = 0.5 * v * *t_dn;
}

/* SpeedProfile._phases */
static void phases(Profile *f)
{
    double dist = py_max(f->s_end - f->s0, 0.0), v = f->cruise, t_up, d_up, t_dn, d_dn;
    need(f, v, &t_up, &d_up, &t_dn, &d_dn);
    if (d_up + d_dn > dist) {
        double lo = 0.0, hi = v;
        for (int k = 0; k < 60; k++) {
            double mid = 0.5 * (lo + hi), a, b, ta, tb;
            need(f, mid, &ta, &a, &tb, &b);
            if (a + b <= dist) lo = mid;
            else hi = mid;
        }
        v = lo;
        need(f, v, &t_up, &d_up, &t_dn, &d_dn);
    }
    f->v = v;
    f->t_up = t_up;
    f->d_up = d_up;
    f->t_dn = t_dn;
    f->d_dn = d_dn;
}

/* path._ramp */
static void ramp(double va, double vb, double duration, double tau, double *s, double *sd, double *sdd)
{
    double x = tau / duration, dv = vb - va;
    *s = va * tau + dv * duration * (py_pow(x, 3.0) - 0.5 * py_pow(x, 4.0));
    *sd = va + dv * (3.0 * py_pow(x, 2.0) - 2.0 * py_pow(x, 3.0));
    *sdd = dv * (6.0 * x - 6.0 * py_pow(x, 2.0)) / duration;
}

/* SpeedProfile.__call__: (s, s_dot, s_ddot) at t */
static void profile_at(const Profile *f, double t, double *s, double *sd, double *sdd)
{
    double tau, cruise_len, t_cruise, rs, rsd, rsdd;
    if (t <= f->t0) {
        *s = f->s0 + f->v0 * (t - f->t0);
        *sd = f->v0;
        *sdd = 0.0;
        return;
    }
    tau = t - f->t0;
    if (tau < f->t_up) {
        ramp(f->v0, f->v, f->t_up, tau, &rs, &rsd, &rsdd);
        *s = f->s0 + rs;
        *sd = rsd;
        *sdd = rsdd;
        return;
    }
    cruise_len = f->s_end - f->s0 - f->d_up - f->d_dn;
    t_cruise = f->v > 0.0 ? cruise_len / f->v : 0.0;
    tau -= f->t_up;
    if (tau < t_cruise) {
        *s = f->s0 + f->d_up + f->v * tau;
        *sd = f->v;
        *sdd = 0.0;
        return;
    }
    tau -= t_cruise;
    if (tau < f->t_dn) {
        ramp(f->v, 0.0, f->t_dn, tau, &rs, &rsd, &rsdd);
        *s = f->s0 + f->d_up + cruise_len + rs;
        *sd = rsd;
        *sdd = rsdd;
        return;
    }
    *s = f->s_end;
    *sd = 0.0;
    *sdd = 0.0;
}

/* Geometry.point_xy of a single Line: x, y, t_x, t_y (curvature 0) */
static void point_xy(const Path *g, double s, double *x, double *y, double *tx, double *ty)
{
    double ux = g->ux, uy = g->uy;
    *tx = ux;
    *ty = uy;
    if (s < 0.0) {
        double x0 = g->sx + 0.0 * ux, y0 = g->sy + 0.0 * uy;
        *x = x0 + s * ux;
        *y = y0 + s * uy;
        return;
    }
    if (s > g->length) {
        double xe = g->sx + g->length * ux, ye = g->sy + g->length * uy;
        *x = xe + (s - g->length) * ux;
        *y = ye + (s - g->length) * uy;
        return;
    }
    s = s - 0.0; /* s - offsets[0] */
    *x = g->sx + s * ux;
    *y = g->sy + s * uy;
}

/* PathReference.__call__ (at_arc of the profile's s): the leader's p, v, a */
static void leader_at(const Path *g, double t, double p[3], double v[3], double a[3])
{
    double s, sd, sdd, x, y, tx, ty, kappa = 0.0, k2;
    profile_at(&g->prof, t, &s, &sd, &sdd);
    point_xy(g, s, &x, &y, &tx, &ty);
    k2 = kappa * py_pow(sd, 2.0);
    p[0] = x;
    p[1] = y;
    p[2] = g->z;
    v[0] = tx * sd;
    v[1] = ty * sd;
    v[2] = 0.0;
    a[0] = tx * sdd + k2 * -ty;
    a[1] = ty * sdd + k2 * tx;
    a[2] = 0.0;
}

/* ---- formation.py --------------------------------------------------------------------------- */

/* rigid_slot: the leader's reference plus offset o (world, or the heading frame at psi with
 * rate and acceleration 0, as the planner's heading filter keeps it on a straight path) */
static void rigid_slot(const double lp[3], const double lv[3], const double la[3], const double o[3], int heading_frame,
                       double psi, double p[3], double v[3], double a[3])
{
    if (!heading_frame) {
        for (int k = 0; k < 3; k++) {
            p[k] = lp[k] + o[k];
            v[k] = lv[k];
            a[k] = la[k];
        }
        return;
    }
    {
        double c = cos(psi), s = sin(psi), rate = 0.0, accel = 0.0, r2 = py_pow(rate, 2.0);
        double ro[3] = {c * o[0] - s * o[1], s * o[0] + c * o[1], o[2]};
        double dro[3] = {-s * o[0] - c * o[1], c * o[0] - s * o[1], 0.0};
        double flat[3] = {ro[0], ro[1], 0.0};
        for (int k = 0; k < 3; k++) {
            p[k] = lp[k] + ro[k];
            v[k] = lv[k] + rate * dro[k];
            a[k] = la[k] + accel * dro[k] - r2 * flat[k];
        }
    }
}

/* smoothstep5 */
static void smoothstep5(double tau, double *lam, double *d1, double *d2)
{
    if (tau <= 0.0) {
        *lam = *d1 = *d2 = 0.0;
        return;
    }
    if (tau >= 1.0) {
        *lam = 1.0;
        *d1 = *d2 = 0.0;
        return;
    }
    *lam = py_pow(tau, 3.0) * (10.0 - 15.0 * tau + 6.0 * py_pow(tau, 2.0));
    *d1 = 30.0 * py_pow(tau, 2.0) * py_pow(1.0 - tau, 2.0);
    *d2 = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau);
}

/* _polar_of: (rho, drho, ddrho, angle, dangle, ddangle); 0 when r is too short for an angle */
static int polar_of(double rx, double ry, double vx, double vy, double ax, double ay, double out[6])
{
    double rho = py_hypot(rx, ry), drho, ddrho, rr, dang, ddang;
    if (rho < 1e-6) return 0;
    drho = (rx * vx + ry * vy) / rho;
    ddrho = (vx * vx + vy * vy + rx * ax + ry * ay - drho * drho) / rho;
    rr = rho * rho;
    dang = (rx * vy - ry * vx) / rr;
    ddang = (rx * ay - ry * ax) / rr - 2.0 * dang * drho / rho;
    out[0] = rho;
    out[1] = drho;
    out[2] = ddrho;
    out[3] = py_atan2(ry, rx);
    out[4] = dang;
    out[5] = ddang;
    return 1;
}

/* Blend._polar_triple of start (a) and target (b) about the leader (c) */
static void polar_blend(double tau, double duration, const double pa[3], const double va[3], const double aa[3],
                        const double pb[3], const double vb[3], const double ab[3], const double pc[3],
                        const double vc[3], const double ac[3], double p[3], double v[3], double a[3])
{
    double lam, d1, d2, ra[6], rb[6];
    double dang, rho, drho, ddrho, ang, w, dw, c, s, radial, tangential;
    smoothstep5(tau, &lam, &d1, &d2);
    d1 /= duration;
    d2 /= py_pow(duration, 2.0);
    p[2] = pa[2] + lam * (pb[2] - pa[2]);
    v[2] = va[2] + lam * (vb[2] - va[2]) + d1 * (pb[2] - pa[2]);
    a[2] = aa[2] + lam * (ab[2] - aa[2]) + 2.0 * d1 * (vb[2] - va[2]) + d2 * (pb[2] - pa[2]);
    if (!polar_of(pa[0] - pc[0], pa[1] - pc[1], va[0] - vc[0], va[1] - vc[1], aa[0] - ac[0], aa[1] - ac[1], ra) ||
        !polar_of(pb[0] - pc[0], pb[1] - pc[1], vb[0] - vc[0], vb[1] - vc[1], ab[0] - ac[0], ab[1] - ac[1], rb)) {
        for (int k = 0; k < 2; k++) { /* an end at the centre has no angle: straight blend */
            p[k] = pa[k] + lam * (pb[k] - pa[k]);
            v[k] = va[k] + lam * (vb[k] - va[k]) + d1 * (pb[k] - pa[k]);
            a[k] = aa[k] + lam * (ab[k] - aa[k]) + 2.0 * d1 * (vb[k] - va[k]) + d2 * (pb[k] - pa[k]);
        }
        return;
    }
    dang = py_mod(rb[3] - ra[3] + QC_PI, 2.0 * QC_PI) - QC_PI;
    rho = ra[0] + lam * (rb[0] - ra[0]);
    drho = ra[1] + lam * (rb[1] - ra[1]) + d1 * (rb[0] - ra[0]);
    ddrho = ra[2] + lam * (rb[2] - ra[2]) + 2.0 * d1 * (rb[1] - ra[1]) + d2 * (rb[0] - ra[0]);
    ang = ra[3] + lam * dang;
    w = ra[4] + lam * (rb[4] - ra[4]) + d1 * dang;
    dw = ra[5] + lam * (rb[5] - ra[5]) + 2.0 * d1 * (rb[4] - ra[4]) + d2 * dang;
    c = cos(ang);
    s = sin(ang);
    radial = ddrho - rho * w * w;
    tangential = 2.0 * drho * w + rho * dw;
    p[0] = pc[0] + rho * c;
    p[1] = pc[1] + rho * s;
    v[0] = vc[0] + drho * c - rho * w * s;
    v[1] = vc[1] + drho * s + rho * w * c;
    a[0] = ac[0] + radial * c - tangential * s;
    a[1] = ac[1] + radial * s + tangential * c;
}

/* ---- planner.py ----------------------------------------------------------------------------- */

/* The vehicle's (p, v, a) at t: TeamPlanner._references for a free flight */
static void reference_at(const ModelData *d, double t, double out[12])
{
    const RefParams *q = &d->p;
    double lp[3], lv[3], la[3], p[3], v[3], a[3];
    leader_at(&d->path, t, lp, lv, la);
    if (q->leader) {
        memcpy(p, lp, sizeof p);
        memcpy(v, lv, sizeof v);
        memcpy(a, la, sizeof a);
    } else {
        double tau = q->join_T > 0.0 ? (t - q->join_t0) / q->join_T : 1.0;
        if (tau >= 1.0) { /* in the slot (Blend: the target b) */
            rigid_slot(lp, lv, la, q->offset, q->frame == 1, d->psi_frame, p, v, a);
        } else if (tau <= 0.0) { /* the start offset carried with the leader (Blend: a) */
            rigid_slot(lp, lv, la, d->rel, 0, 0.0, p, v, a);
        } else {
            double pa[3], va[3], aa[3], pb[3], vb[3], ab[3];
            rigid_slot(lp, lv, la, d->rel, 0, 0.0, pa, va, aa);
            rigid_slot(lp, lv, la, q->offset, q->frame == 1, d->psi_frame, pb, vb, ab);
            polar_blend(tau, q->join_T, pa, va, aa, pb, vb, ab, lp, lv, la, p, v, a);
        }
    }
    if (q->climb_time > 0.0) { /* _climb */
        double lam, d1, d2;
        smoothstep5(t / q->climb_time, &lam, &d1, &d2);
        if (lam < 1.0) {
            double z0 = q->start[2], zf = p[2], vzf = v[2], azf = a[2];
            d1 /= q->climb_time;
            d2 /= py_pow(q->climb_time, 2.0);
            p[2] = z0 + lam * (zf - z0);
            v[2] = lam * vzf + d1 * (zf - z0);
            a[2] = lam * azf + 2.0 * d1 * vzf + d2 * (zf - z0);
        }
    }
    for (int k = 0; k < 3; k++) {
        out[k] = p[k];
        out[3 + k] = v[k];
        out[6 + k] = a[k];
    }
    out[9] = q->yaw;
    out[10] = 0.0;
    out[11] = t;
}

/* The path (straight_points, polyline, leader_path) and the join's start offset. */
static void derive(ModelData *d)
{
    const RefParams *q = &d->p;
    Path *g = &d->path;
    double h = py_radians(q->heading), x1, y1, lp[3], lv[3], la[3], s, sd, sdd, x, y, tx, ty;
    double zf = -q->altitude;
    x1 = q->x0 + q->length * cos(h);
    y1 = q->y0 + q->length * sin(h);
    g->sx = q->x0;
    g->sy = q->y0;
    g->length = py_hypot(q->x0 - x1, q->y0 - y1); /* math.dist */
    g->ux = (x1 - q->x0) / g->length;
    g->uy = (y1 - q->y0) / g->length;
    g->z = -q->altitude;
    g->prof.t0 = q->path_t0;
    g->prof.s0 = 0.0;
    g->prof.v0 = 0.0;
    g->prof.cruise = q->speed;
    g->prof.accel = q->accel;
    g->prof.s_end = g->length;
    phases(&g->prof);
    /* the heading frame's angle: the path's tangent at t = 0 */
    profile_at(&g->prof, 0.0, &s, &sd, &sdd);
    point_xy(g, s, &x, &y, &tx, &ty);
    d->psi_frame = py_atan2(ty, tx);
    leader_at(g, 0.0, lp, lv, la);
    d->rel[0] = q->start[0] - lp[0];
    d->rel[1] = q->start[1] - lp[1];
    d->rel[2] = zf - lp[2];
}

static void start_time(ModelData *d)
{
    derive(d);
    d->t = d->p.t_start;
    d->seg_t0 = d->t;
    d->seg_h = 0.0;
    d->seg_n = 0;
    reference_at(d, d->t, d->y.v);
}

void model_preview(void *data) { start_time((ModelData *)data); }

static int check_params(const RefParams *q, char *msg, size_t n)
{
    const struct {
        const char *name;
        double value, low;
        int strict;
        const char *unit;
    } rows[] = {
        {"path.length", q->length, 1e-6, 0, "m"},   {"path.speed", q->speed, 0.0, 1, "m/s"},
        {"path.acceleration", q->accel, 0.0, 1, "m/s2"}, {"path.start_time", q->path_t0, 0.0, 0, "s"},
        {"join_duration", q->join_T, 0.0, 0, "s"},  {"climb_time", q->climb_time, 0.0, 0, "s"},
    };
    const struct {
        const char *name;
        double value;
    } finite[] = {{"t_start", q->t_start}, {"path.x0", q->x0},   {"path.y0", q->y0},   {"path.heading", q->heading},
                  {"altitude", q->altitude}, {"offset_x", q->offset[0]}, {"offset_y", q->offset[1]},
                  {"offset_z", q->offset[2]}, {"start_x", q->start[0]}, {"start_y", q->start[1]},
                  {"start_z", q->start[2]}, {"join_start", q->join_t0}, {"yaw", q->yaw}};
    for (size_t k = 0; k < sizeof finite / sizeof finite[0]; k++)
        if (!isfinite(finite[k].value)) {
            snprintf(msg, n, "%s = %g must be finite", finite[k].name, finite[k].value);
            return 1;
        }
    for (size_t k = 0; k < sizeof rows / sizeof rows[0]; k++)
        if (!(isfinite(rows[k].value) && (rows[k].strict ? rows[k].value > rows[k].low : rows[k].value >= rows[k].low))) {
            snprintf(msg, n, "%s = %g %s must be finite and %s %g", rows[k].name, rows[k].value, rows[k].unit,
                     rows[k].strict ? ">" : ">=", rows[k].low);
            return 1;
        }
    if (q->frame != 0 && q->frame != 1) {
        snprintf(msg, n, "frame = %d: allowed 0 (world) or 1 (leader_heading)", q->frame);
        return 1;
    }
    return 0;
}

static int check_outputs(const ModelData *d, char *msg, size_t n)
{
    static const char *const names[12] = {"x_ref", "y_ref", "z_ref", "vx_ref", "vy_ref", "vz_ref",
                                          "ax_ref", "ay_ref", "az_ref", "psi_ref", "dpsi_ref", "t_ref"};
    for (int k = 0; k < 12; k++)
        if (!isfinite(d->y.v[k])) {
            snprintf(msg, n, "%s is not finite at t = %g s: check the path and join parameters", names[k], d->t);
            return 1;
        }
    return 0;
}

int model_initialize(void *data, char *msg, size_t msg_size)
{
    ModelData *d = (ModelData *)data;
    if (check_params(&d->p, msg, msg_size)) return MODEL_ERROR;
    start_time(d);
    return check_outputs(d, msg, msg_size) ? MODEL_ERROR : MODEL_OK;
}

int model_check_input(const void *data, const ModelVariable *v, double value, char *msg, size_t msg_size)
{
    (void)data, (void)v, (void)value, (void)msg, (void)msg_size;
    return MODEL_OK; /* no inputs */
}

int model_step(void *data, double h, char *msg, size_t msg_size)
{
    ModelData *d = (ModelData *)data;
    if (h == 0.0) return MODEL_OK;
    if (d->seg_n > 0 && h != d->seg_h) {
        d->seg_t0 = d->t;
        d->seg_n = 0;
    }
    d->seg_h = h;
    d->seg_n++;
    d->t = d->seg_t0 + (double)d->seg_n * h;
    reference_at(d, d->t, d->y.v);
    return check_outputs(d, msg, msg_size) ? MODEL_ERROR : MODEL_OK;
}

/* No inputs: the outputs change only with the time. */
void model_outputs(void *data) { (void)data; }
