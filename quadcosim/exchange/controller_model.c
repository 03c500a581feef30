/* Binds one vehicle's control cascade (native/cascade.c) to the generic FMI layer (model.h):
 * the controller FMU QuadrotorController.
 *
 * Parameters are the user-facing gains, limits, nominal vehicle and ANFIS systems; at the end
 * of initialization they are turned into the cascade's constants (qc_cascade) by the same
 * floating-point operations as the Python laws perform (PositionController's gains setter and
 * AxisGains.coefficients, ReducedModel.from_params, AnfisAttitudeController's limits and
 * _Channel), so the compiled constants are those of quadcosim.controller.laws.native._constants
 * bit for bit, and every step gives Cascade.step_floats's numbers.
 *
 * Co-simulation semantics: doStep(tc, h) runs one cascade step with dt = h on the inputs set
 * before the call (the state and reference at tc); its rotor commands are the outputs after
 * the call. Before the first step the outputs are what that step would command for the inputs
 * set so far (a preview that changes no state). A step of h = 0 changes nothing.
 *
 * model_variables.h is generated from controller_variables.py by quadcosim.fmu.build.
 */
#include <math.h>
#include <stddef.h>
#include <stdio.h>
#include <string.h>

#include "anfis_resources.h"
#include "cascade.h"
#include "model.h"
#include "pyfloat.h"

/* C's pow, called at run time as CPython's float ** calls it: a compiler may fold pow(x, 2.0)
 * into x*x, which differs from the C library's pow in the last bit now and then */
static double (*const volatile runtime_pow)(double, double) = pow;

typedef struct {
    double xy[4], z[4]; /* k1, k2, c1, c2 of the x/y and the z axes */
    double v_max[3];
    double tilt_max, thrust_min_fraction, thrust_max_fraction, integral_limit;
    double alpha[6];
    int gyro_compensation;
    double m, Ixx, Iyy, Izz, l, b, d, Jr, g, omega_max;
    int outer_divisor, inner, n_mf;
    double premise[3][2][QC_ANFIS_MAX_MF][3];                  /* channel, input, MF: a, b, c */
    double consequent[3][QC_ANFIS_MAX_MF][QC_ANFIS_MAX_MF][3]; /* channel, MF i, MF j: p, q, r */
} CtrlParams;

typedef struct {
    double s[13];   /* t (unused by the laws), x, y, z, vx, vy, vz, phi, theta, psi, p, q, r */
    double ref[11]; /* x, y, z, vx, vy, vz, ax, ay, az, psi, dpsi */
} CtrlInputs;

typedef struct {
    double v[11]; /* phi_d, theta_d, psi_d, U1, U2, U3, U4, Omega1..4 (Cascade.step_floats) */
} CtrlOutputs;

typedef struct {
    CtrlParams p;
    CtrlInputs u;
    CtrlOutputs y;
    qc_cascade c;
    int table_n_mf;        /* MFs per input the variable table holds (anfis.n_mf's start value) */
    int resource_error;    /* a resource file could not be used: resource_msg says why */
    char resource_msg[480];
} ModelData;

#include "model_table.h"

static const char *const CHANNEL[3] = {"roll", "pitch", "yaw"};


/* The user's systems from the FMU's resources folder (where the importer says it is, else found
 * from this library's own path) replace the start values. */
static void load_resources(ModelData *d, const char *resources)
{
    char dir[4096];
    if (resources) {
        if (strlen(resources) >= sizeof dir) return;
        strcpy(dir, resources);
    } else if (!qcr_resources_dir(dir, sizeof dir)) {
        return;
    }
    for (int k = 0; k < 3; k++) {
        qcr_system sys;
        int rc;
        memset(&sys, 0, sizeof sys);
        rc = qcr_load(dir, CHANNEL[k], d->table_n_mf, &sys, d->resource_msg, sizeof d->resource_msg);
        if (rc < 0) {
            d->resource_error = 1;
            return;
        }
        if (rc > 0) {
            memcpy(d->p.premise[k], sys.premise, sizeof sys.premise);
            memcpy(d->p.consequent[k], sys.consequent, sizeof sys.consequent);
        }
    }
}

void model_defaults(void *data, const char *resources)
{
    ModelData *d = (ModelData *)data;
    memset(d, 0, sizeof *d);
    MODEL_SET_STARTS(d);
    d->table_n_mf = d->p.n_mf;
    load_resources(d, resources);
}

/* The cascade's constants from the parameters (the Python objects' own operations), its
 * state reset (integrals, hold, gyroscopic estimate, clamp count). */
static void derive(const CtrlParams *p, qc_cascade *c)
{
    const double *gains[3] = {p->xy, p->xy, p->z};
    double full, hover, om2;
    memset(c, 0, sizeof *c);
    for (int a = 0; a < 3; a++) { /* PositionController.gains setter, AxisGains.coefficients */
        qc_axis *x = &c->pos.axis[a];
        double k1 = gains[a][0], k2 = gains[a][1], c1 = gains[a][2], c2 = gains[a][3];
        x->k1 = k1;
        x->k2 = k2;
        x->c1 = c1;
        x->c2 = c2;
        x->ke = k1 * k1 + c1 * k2 / k1 + c1 * c2 + c2 * k2 / k1;
        x->kv = c1 + c2 + k2 / k1;
        x->ki = k1 * k2 + c1 * c2 * k2 / k1;
        x->vmax = p->v_max[a];
    }
    om2 = runtime_pow(p->omega_max, 2.0); /* omega_max**2 */
    full = 4.0 * p->b * om2;
    hover = p->m * p->g;
    c->pos.m = p->m;
    c->pos.g = p->g;
    c->pos.sin_tilt = sin(p->tilt_max);
    c->pos.cos_tilt = cos(p->tilt_max);
    c->pos.thrust_min = p->thrust_min_fraction * hover;
    c->pos.thrust_max = p->thrust_max_fraction * full;
    c->pos.integral_limit = p->integral_limit;
    /* ReducedModel.from_params */
    c->bs.a1 = (p->Iyy - p->Izz) / p->Ixx;
    c->bs.a2 = p->Jr / p->Ixx;
    c->bs.a3 = (p->Izz - p->Ixx) / p->Iyy;
    c->bs.a4 = p->Jr / p->Iyy;
    c->bs.a5 = (p->Ixx - p->Iyy) / p->Izz;
    c->bs.b1 = p->l / p->Ixx;
    c->bs.b2 = p->l / p->Iyy;
    c->bs.b3 = 1.0 / p->Izz;
    for (int k = 0; k < 6; k++) c->bs.alpha[k] = p->alpha[k];
    c->bs.gyro_compensation = p->gyro_compensation != 0;
    /* AnfisAttitudeController: limits and the channels' (centre, 1 / width, slope) form */
    c->anfis.limits[0] = p->b * om2;
    c->anfis.limits[1] = p->b * om2;
    c->anfis.limits[2] = 2.0 * p->d * om2;
    for (int k = 0; k < 3; k++) {
        qc_anfis_channel *ch = &c->anfis.ch[k];
        int n = p->n_mf < 1 ? 1 : p->n_mf > QC_ANFIS_MAX_MF ? QC_ANFIS_MAX_MF : p->n_mf;
        ch->n = n;
        for (int j = 0; j < n; j++) {
            ch->mf1[j][0] = p->premise[k][0][j][2];
            ch->mf1[j][1] = 1.0 / p->premise[k][0][j][0];
            ch->mf1[j][2] = p->premise[k][0][j][1];
            ch->mf2[j][0] = p->premise[k][1][j][2];
            ch->mf2[j][1] = 1.0 / p->premise[k][1][j][0];
            ch->mf2[j][2] = p->premise[k][1][j][1];
        }
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++)
                for (int v = 0; v < 3; v++) ch->rows[i][j][v] = p->consequent[k][i][j][v];
    }
    c->inner = p->inner == QC_INNER_ANFIS ? QC_INNER_ANFIS : QC_INNER_BACKSTEPPING;
    c->feeds_omega_r = c->inner == QC_INNER_BACKSTEPPING; /* only the backstepping law has omega_r */
    c->b = p->b;
    c->d = p->d;
    c->omega_max = p->omega_max;
    c->outer_divisor = p->outer_divisor < 1 ? 1 : p->outer_divisor;
}

/* The outputs the next step would give for the current inputs, on a copy (no state changes;
 * the outer loop's dt only moves the error integrals, which the copy drops). */
static void preview(ModelData *d)
{
    qc_cascade c;
    double out[11];
    derive(&d->p, &c);
    if (qc_cascade_step(&c, d->u.s, d->u.ref, 1.0, out) == QC_CASCADE_OK) memcpy(d->y.v, out, sizeof out);
    else memset(d->y.v, 0, sizeof d->y.v);
}

void model_preview(void *data) { preview((ModelData *)data); }

static int bad_real(double v, double low, int strict, const char *name, const char *unit, char *msg, size_t n)
{
    if (isfinite(v) && (strict ? v > low : v >= low)) return 0;
    snprintf(msg, n, "%s = %g%s%s must be finite and %s %g", name, v, unit[0] ? " " : "", unit, strict ? ">" : ">=",
             low);
    return 1;
}

static int check_params(const ModelData *d, char *msg, size_t n)
{
    const CtrlParams *p = &d->p;
    static const char *const gain_names[4] = {"k1", "k2", "c1", "c2"};
    static const char *const axis_names[3] = {"x", "y", "z"};
    char name[64];
    double full, hover;
    if (d->resource_error) {
        snprintf(msg, n, "%s", d->resource_msg);
        return 1;
    }
    for (int a = 0; a < 2; a++) {
        const double *g = a ? p->z : p->xy;
        for (int k = 0; k < 4; k++) {
            snprintf(name, sizeof name, "position.%s.%s", a ? "z" : "xy", gain_names[k]);
            if (bad_real(g[k], 0.0, k != 1, name, k ? "1/s" : "", msg, n)) return 1;
        }
    }
    for (int a = 0; a < 3; a++) {
        snprintf(name, sizeof name, "position.v_max_%s", axis_names[a]);
        if (bad_real(p->v_max[a], 0.0, 1, name, "m/s", msg, n)) return 1;
    }
    if (!(0.0 < p->tilt_max && p->tilt_max < py_radians(80.0))) {
        snprintf(msg, n, "position.tilt_max = %g rad must be in (0, 80 deg = %.6g rad)", p->tilt_max, py_radians(80.0));
        return 1;
    }
    if (!(0.0 <= p->thrust_min_fraction && p->thrust_min_fraction < 1.0)) {
        snprintf(msg, n, "position.thrust_min_fraction = %g must be in [0, 1)", p->thrust_min_fraction);
        return 1;
    }
    if (!(0.0 < p->thrust_max_fraction && p->thrust_max_fraction <= 1.0)) {
        snprintf(msg, n, "position.thrust_max_fraction = %g must be in (0, 1]", p->thrust_max_fraction);
        return 1;
    }
    if (bad_real(p->integral_limit, 0.0, 0, "position.integral_limit", "m.s", msg, n)) return 1;
    for (int k = 0; k < 6; k++) {
        snprintf(name, sizeof name, "attitude.alpha%d", k + 1);
        if (bad_real(p->alpha[k], 0.0, 1, name, "1/s", msg, n)) return 1;
    }
    if (bad_real(p->m, 0.0, 1, "m", "kg", msg, n) || bad_real(p->Ixx, 0.0, 1, "Ixx", "kg.m2", msg, n) ||
        bad_real(p->Iyy, 0.0, 1, "Iyy", "kg.m2", msg, n) || bad_real(p->Izz, 0.0, 1, "Izz", "kg.m2", msg, n) ||
        bad_real(p->l, 0.0, 1, "l", "m", msg, n) || bad_real(p->b, 0.0, 1, "b", "N.s2", msg, n) ||
        bad_real(p->d, 0.0, 1, "d", "N.m.s2", msg, n) || bad_real(p->Jr, 0.0, 0, "Jr", "kg.m2", msg, n) ||
        bad_real(p->g, 0.0, 0, "g", "m/s2", msg, n) || bad_real(p->omega_max, 0.0, 1, "omega_max", "rad/s", msg, n))
        return 1;
    full = 4.0 * p->b * runtime_pow(p->omega_max, 2.0);
    hover = p->m * p->g;
    if (!(p->thrust_max_fraction * full > hover)) {
        snprintf(msg, n, "the thrust limit %.3g N (position.thrust_max_fraction * 4*b*omega_max^2) cannot hover "
                 "m*g = %.3g N: raise omega_max or position.thrust_max_fraction", p->thrust_max_fraction * full, hover);
        return 1;
    }
    if (p->outer_divisor < 1) {
        snprintf(msg, n, "outer_divisor = %d must be an integer >= 1", p->outer_divisor);
        return 1;
    }
    if (p->inner != QC_INNER_BACKSTEPPING && p->inner != QC_INNER_ANFIS) {
        snprintf(msg, n, "inner = %d: allowed 0 (backstepping) or 1 (ANFIS)", p->inner);
        return 1;
    }
    if (p->n_mf != d->table_n_mf) {
        snprintf(msg, n, "anfis.n_mf = %d: this FMU's variable table holds %d MFs per input (the shipped systems'); "
                 "a system of another size needs an FMU built for it", p->n_mf, d->table_n_mf);
        return 1;
    }
    if (p->inner == QC_INNER_ANFIS) {
        for (int k = 0; k < 3; k++) {
            for (int i = 0; i < 2; i++)
                for (int j = 0; j < p->n_mf; j++) {
                    const double *mf = p->premise[k][i][j];
                    for (int v = 0; v < 2; v++) {
                        snprintf(name, sizeof name, "anfis.%s.mf%d[%d].%c", CHANNEL[k], i + 1, j + 1, v ? 'b' : 'a');
                        if (bad_real(mf[v], 0.0, 1, name, "", msg, n)) return 1;
                    }
                    if (!isfinite(mf[2])) {
                        snprintf(msg, n, "anfis.%s.mf%d[%d].c = %g must be finite", CHANNEL[k], i + 1, j + 1, mf[2]);
                        return 1;
                    }
                }
            for (int i = 0; i < p->n_mf; i++)
                for (int j = 0; j < p->n_mf; j++)
                    for (int v = 0; v < 3; v++)
                        if (!isfinite(p->consequent[k][i][j][v])) {
                            snprintf(msg, n, "anfis.%s.rule[%d,%d].%c = %g must be finite", CHANNEL[k], i + 1, j + 1,
                                     "pqr"[v], p->consequent[k][i][j][v]);
                            return 1;
                        }
        }
    }
    return 0;
}

int model_initialize(void *data, char *msg, size_t msg_size)
{
    ModelData *d = (ModelData *)data;
    if (check_params(d, msg, msg_size)) return MODEL_ERROR;
    derive(&d->p, &d->c);
    preview(d);
    return MODEL_OK;
}

int model_check_input(const void *data, const ModelVariable *v, double value, char *msg, size_t msg_size)
{
    (void)data, (void)v, (void)value, (void)msg, (void)msg_size;
    return MODEL_OK; /* any finite value is taken (the layer refuses non-finite ones) */
}

static const char *const STATE_NAME[13] = {"t", "x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi", "p", "q", "r"};
static const char *const REF_NAME[11] = {"x_ref", "y_ref", "z_ref", "vx_ref", "vy_ref", "vz_ref",
                                         "ax_ref", "ay_ref", "az_ref", "psi_ref", "dpsi_ref"};

/* Why the cascade could not step (it names the input or the control that is not finite). */
static void diagnose(const ModelData *d, double h, char *msg, size_t n)
{
    qc_cascade c = d->c;
    const double *s = d->u.s, *ref = d->u.ref;
    double sum = 0.0, rsum = 0.0, in[18], att[12], u[4];
    int big = 1, rbig = 0;
    for (int i = 1; i < 13; i++) {
        sum += s[i];
        if (fabs(s[i]) > fabs(s[big])) big = i;
    }
    for (int i = 0; i < 11; i++) {
        rsum += ref[i];
        if (fabs(ref[i]) > fabs(ref[rbig])) rbig = i;
    }
    if (!isfinite(sum)) {
        snprintf(msg, n, "the state inputs overflow (%s = %g is the largest): not a vehicle's state", STATE_NAME[big],
                 s[big]);
        return;
    }
    if (!isfinite(rsum) || !isfinite(h * c.outer_divisor)) {
        snprintf(msg, n, "the reference inputs overflow (%s = %g is the largest): not a reference", REF_NAME[rbig],
                 ref[rbig]);
        return;
    }
    for (int i = 0; i < 8; i++) in[i] = s[1 + i];
    for (int i = 0; i < 9; i++) in[8 + i] = ref[i];
    in[17] = ref[9];
    if (c.held_valid && c.count % c.outer_divisor != 0) {
        u[0] = c.held[0];
        att[6] = c.held[1];
        att[7] = c.held[2];
    } else {
        qc_position_law(&c.pos, in, h * c.outer_divisor, u);
        att[6] = u[1];
        att[7] = u[2];
    }
    if (!isfinite(u[0]) || !isfinite(att[6]) || !isfinite(att[7])) {
        snprintf(msg, n, "the outer loop's %s is not finite for this state and reference (phi = %g, theta = %g rad)",
                 !isfinite(u[0]) ? "thrust U1" : "attitude reference", s[7], s[8]);
        return;
    }
    for (int i = 0; i < 6; i++) att[i] = s[7 + i];
    att[8] = ref[9];
    att[9] = att[10] = 0.0;
    att[11] = ref[10];
    if (c.inner == QC_INNER_ANFIS) {
        double v[3];
        qc_anfis a = c.anfis;
        for (int k = 0; k < 3; k++) a.limits[k] = INFINITY;
        if (qc_anfis_law(&a, att, v) != QC_CASCADE_OK) {
            snprintf(msg, n, "an ANFIS output (U2, U3 or U4) is not finite for this state (theta = %g rad; |theta| "
                     "= 90 deg is the Euler-rate singularity): the system is degenerate here", s[8]);
            return;
        }
    } else {
        double v[3];
        qc_backstepping_law(&c.bs, att, v);
        for (int k = 0; k < 3; k++)
            if (!isfinite(v[k])) {
                snprintf(msg, n, "the backstepping law's U%d is not finite for this state (theta = %g rad; |theta| = "
                         "90 deg is the Euler-rate singularity)", k + 2, s[8]);
                return;
            }
    }
    snprintf(msg, n, "the cascade could not step with h = %g s (a non-finite control)", h);
}

int model_step(void *data, double h, char *msg, size_t msg_size)
{
    ModelData *d = (ModelData *)data;
    double out[11];
    if (h == 0.0) return MODEL_OK;
    if (qc_cascade_step(&d->c, d->u.s, d->u.ref, h, out) != QC_CASCADE_OK) {
        diagnose(d, h, msg, msg_size);
        return MODEL_ERROR;
    }
    memcpy(d->y.v, out, sizeof out);
    return MODEL_OK;
}

/* The outputs are the last step's commands: an input set between steps does not change them. */
void model_outputs(void *data) { (void)data; }
