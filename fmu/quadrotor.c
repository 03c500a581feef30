/* Quadrotor plant physics: the paper's eq. (7) with its errors corrected, NED world / FRD body.
 *
 * Equations (vectors in body FRD unless marked NED; R = R(q) body->NED, ZYX Euler outputs):
 *
 *   dp/dt = v                                                                (NED)
 *   m dv/dt = R * sum_j F_j + F_drag + f_ext + m g e_z                        (NED)
 *   dq/dt = 1/2 q (x) (0, w)
 *   I dw/dt = sum_j (r_j x F_j + M_j) + tau_ext - w x (I w) - w x h_r - dh_r/dt
 *   dOmega_j/dt = (sat(omega_cmd_j) - Omega_j) / tau_motor
 *
 * Rotor j sits at r_j = (x_j, y_j, -hub_height) and spins with sign s_j (+1 clockwise seen
 * from above, i.e. about +z FRD). Its force is F_j = (H_x, H_y, -b Omega_j^2) and its moment
 * M_j = (s_j R_m, -s_j d Omega_j^2) (rolling moment in the rotor plane, drag torque on z).
 * The rotors' angular momentum is h_r = sum_j s_j Jr Omega_j e_z = -Jr Omega_r e_z with
 * Omega_r = Omega_2 + Omega_4 - Omega_1 - Omega_3 (plus layout), so
 *   -w x h_r  = Jr Omega_r (q, -p, 0)      gyroscopic torque: the pitch term has the opposite
 *                                           sign of the roll term (eq. (7) prints both alike),
 *   -dh_r/dt  = Jr dOmega_r/dt e_z          on yaw (eq. (7) prints Jr*Omega_r there).
 * dOmega_r/dt comes from the motor-lag state itself, (sat(cmd) - Omega)/tau_motor, never from
 * differencing samples. With ideal rotors (tau_motor = 0) the rotor speed jumps to the command
 * at the start of a step and the yaw rate takes the matching angular-momentum impulse,
 * Izz * delta_r = Jr * delta_Omega_r, which is the integral of the same term.
 *
 * For the plus layout with hub_height = 0 and no aerodynamic extras this reduces to DESIGN.md's
 * mixer (U1..U4) and to eq. (7) corrected: z-line c(phi)c(theta) (eq. (7) prints c(phi)c(psi)),
 * x and y lines with the NED sign -(...)U1 (eq. (7) prints the z-up sign).
 *
 * Hub force and rolling moment: blade-element expressions of Bouabdallah & Siegwart (2007),
 *   C_H  = sigma a [ mu Cd / (4 a) + lambda mu (theta_0 - theta_tw / 2) / 4 ]
 *   C_Rm = sigma a mu [ theta_0 / 6 - theta_tw / 8 - lambda / 8 ]
 * with H = C_H rho A (Omega R)^2 and R_m = C_Rm rho A (Omega R)^2 R, advance ratio
 * mu = V_h / (Omega R), V_h the air-relative speed of the hub in the rotor plane (including
 * w x r_j). Both are linear in mu, so H = -k_hub Omega v_h and R_m = s_j k_roll Omega v_h as
 * vectors in the rotor plane: no division by Omega or V_h, smooth at hover. The hub force
 * opposes the hub's airspeed; the rolling moment lifts the advancing blade's side, which for a
 * clockwise rotor (+z FRD) moving forward is the left side, a positive roll. The inflow ratio is
 * the hover value of momentum theory, lambda = sqrt(C_T / 2), C_T = b / (rho pi R^4), so thrust
 * stays b Omega^2 as DESIGN.md's mixer and the controllers' nominal model assume.
 *
 * Translational drag: -1/2 C_i A_i rho v_i |v_i| per NED axis of the air-relative velocity
 * v - wind, as eq. (7) writes it for x and y (A_c) and the OS4 simulator for z (A_z).
 *
 * Ground: the plane z = 0. A vehicle touching it from above stops there (velocity and body
 * rates zeroed: a perfectly inelastic contact, so no numeric bounce) and stays, attitude held,
 * until the force without contact points upward; at rest its accelerometer reads R^T (0,0,-g).
 */
#include "quadrotor.h"

#include <math.h>
#include <stdio.h>

#define QUAD_PI 3.14159265358979323846

static double sat(double v, double hi)
{
    if (v < 0.0) return 0.0;
    if (v > hi) return hi;
    return v;
}

/* R(q) body->NED as rows. */
static void rotation(const double *q, double R[3][3])
{
    const double w = q[0], x = q[1], y = q[2], z = q[3];
    R[0][0] = 1.0 - 2.0 * (y * y + z * z);
    R[0][1] = 2.0 * (x * y - w * z);
    R[0][2] = 2.0 * (x * z + w * y);
    R[1][0] = 2.0 * (x * y + w * z);
    R[1][1] = 1.0 - 2.0 * (x * x + z * z);
    R[1][2] = 2.0 * (y * z - w * x);
    R[2][0] = 2.0 * (x * z - w * y);
    R[2][1] = 2.0 * (y * z + w * x);
    R[2][2] = 1.0 - 2.0 * (x * x + y * y);
}

/* Time derivative dy of state y (airborne) with saturated commands cmd; writes the specific
 * force in body axes to f_body when non-NULL. */
static void derivative(const QuadParams *p, const QuadConst *c, const QuadInputs *u,
                       const double *cmd, const double *y, double *dy, double *f_body)
{
    double R[3][3];
    const double *q = y + QS_Q, *w = y + QS_W, *om = y + QS_OM;
    double vr[3], vb[3], fb[3] = {0.0, 0.0, 0.0}, mb[3] = {0.0, 0.0, 0.0}, fn[3];
    double om_r = 0.0, dom_r = 0.0;
    int i, j;

    rotation(q, R);
    for (i = 0; i < 3; i++) vr[i] = y[QS_V + i] - u->wind[i];
    for (i = 0; i < 3; i++) vb[i] = R[0][i] * vr[0] + R[1][i] * vr[1] + R[2][i] * vr[2];

    for (j = 0; j < 4; j++) {
        const double *r = c->pos[j];
        const double o = om[j], s = c->spin[j];
        /* hub airspeed in the rotor plane: body airspeed plus w x r */
        const double hx = vb[0] + w[1] * r[2] - w[2] * r[1];
        const double hy = vb[1] + w[2] * r[0] - w[0] * r[2];
        const double fx = -c->k_hub * o * hx, fy = -c->k_hub * o * hy, fz = -p->b * o * o;
        const double dom = p->tau_motor > 0.0 ? (cmd[j] - o) / p->tau_motor : 0.0;
        fb[0] += fx;
        fb[1] += fy;
        fb[2] += fz;
        mb[0] += r[1] * fz - r[2] * fy + s * c->k_roll * o * hx;
        mb[1] += r[2] * fx - r[0] * fz + s * c->k_roll * o * hy;
        mb[2] += r[0] * fy - r[1] * fx - s * p->d * o * o;
        om_r -= s * o;
        dom_r -= s * dom;
        dy[QS_OM + j] = dom;
    }

    for (i = 0; i < 3; i++) fn[i] = R[i][0] * fb[0] + R[i][1] * fb[1] + R[i][2] * fb[2];
    fn[0] += -0.5 * p->rho * p->Cx * p->Ac * vr[0] * fabs(vr[0]) + u->f_ext[0];
    fn[1] += -0.5 * p->rho * p->Cy * p->Ac * vr[1] * fabs(vr[1]) + u->f_ext[1];
    fn[2] += -0.5 * p->rho * p->Cz * p->Az * vr[2] * fabs(vr[2]) + u->f_ext[2];

    for (i = 0; i < 3; i++) {
        dy[QS_X + i] = y[QS_V + i];
        dy[QS_V + i] = fn[i] / p->m;
    }
    dy[QS_V + 2] += p->g;

    if (f_body) {
        for (i = 0; i < 3; i++)
            f_body[i] = (R[0][i] * fn[0] + R[1][i] * fn[1] + R[2][i] * fn[2]) / p->m;
    }

    dy[QS_Q + 0] = -0.5 * (q[1] * w[0] + q[2] * w[1] + q[3] * w[2]);
    dy[QS_Q + 1] = 0.5 * (q[0] * w[0] + q[2] * w[2] - q[3] * w[1]);
    dy[QS_Q + 2] = 0.5 * (q[0] * w[1] + q[3] * w[0] - q[1] * w[2]);
    dy[QS_Q + 3] = 0.5 * (q[0] * w[2] + q[1] * w[1] - q[2] * w[0]);

    mb[0] += u->tau_ext[0] + (p->Iyy - p->Izz) * w[1] * w[2] + p->Jr * om_r * w[1];
    mb[1] += u->tau_ext[1] + (p->Izz - p->Ixx) * w[2] * w[0] - p->Jr * om_r * w[0];
    mb[2] += u->tau_ext[2] + (p->Ixx - p->Iyy) * w[0] * w[1] + p->Jr * dom_r;
    dy[QS_W + 0] = mb[0] / p->Ixx;
    dy[QS_W + 1] = mb[1] / p->Iyy;
    dy[QS_W + 2] = mb[2] / p->Izz;
}

/* Derivative on the ground: only the rotors move. */
static void derivative_ground(const QuadParams *p, const double *cmd, const double *y, double *dy)
{
    int i;
    for (i = 0; i < QS_OM; i++) dy[i] = 0.0;
    for (i = 0; i < 4; i++)
        dy[QS_OM + i] = p->tau_motor > 0.0 ? (cmd[i] - y[QS_OM + i]) / p->tau_motor : 0.0;
}

static void saturated_commands(const QuadParams *p, const QuadInputs *u, double *cmd)
{
    int j;
    for (j = 0; j < 4; j++) cmd[j] = sat(u->omega_cmd[j], p->omega_max);
}

static void rk4(const QuadParams *p, const QuadConst *c, const QuadInputs *u, const double *cmd,
                QuadState *s, double h)
{
    double k1[QS_N], k2[QS_N], k3[QS_N], k4[QS_N], t[QS_N], n;
    double *y = s->y;
    int i;
#define QUAD_DERIV(Y, DY)                                   \
    do {                                                    \
        if (s->on_ground) derivative_ground(p, cmd, Y, DY); \
        else derivative(p, c, u, cmd, Y, DY, NULL);         \
    } while (0)
    QUAD_DERIV(y, k1);
    for (i = 0; i < QS_N; i++) t[i] = y[i] + 0.5 * h * k1[i];
    QUAD_DERIV(t, k2);
    for (i = 0; i < QS_N; i++) t[i] = y[i] + 0.5 * h * k2[i];
    QUAD_DERIV(t, k3);
    for (i = 0; i < QS_N; i++) t[i] = y[i] + h * k3[i];
    QUAD_DERIV(t, k4);
#undef QUAD_DERIV
    for (i = 0; i < QS_N; i++) y[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    n = sqrt(y[QS_Q] * y[QS_Q] + y[QS_Q + 1] * y[QS_Q + 1] + y[QS_Q + 2] * y[QS_Q + 2] +
             y[QS_Q + 3] * y[QS_Q + 3]);
    for (i = 0; i < 4; i++) y[QS_Q + i] /= n;
}

void quad_rk4_step(const QuadParams *p, const QuadConst *c, const QuadInputs *u, QuadState *s,
                   double h)
{
    double cmd[4];
    saturated_commands(p, u, cmd);
    rk4(p, c, u, cmd, s, h);
}

/* One sub-step with ground contact: lift-off test, RK4, touchdown. */
static void sub_step(const QuadParams *p, const QuadConst *c, const QuadInputs *u,
                     const double *cmd, QuadState *s, double h)
{
    double *y = s->y;
    int i;
    if (s->on_ground) {
        double dy[QS_N];
        derivative(p, c, u, cmd, y, dy, NULL);
        if (dy[QS_V + 2] < 0.0) s->on_ground = 0; /* net force without contact points up */
    }
    rk4(p, c, u, cmd, s, h);
    if (!s->on_ground && y[QS_X + 2] > 0.0) {
        y[QS_X + 2] = 0.0;
        for (i = 0; i < 3; i++) y[QS_V + i] = y[QS_W + i] = 0.0;
        s->on_ground = 1;
    }
}

int quad_advance(const QuadParams *p, const QuadConst *c, const QuadInputs *u, QuadState *s,
                 double h)
{
    const double dt = p->dt_internal;
    double cmd[4], rem;
    long n, k;
    int i;

    if (!(h > 0.0)) return 0;
    saturated_commands(p, u, cmd);
    if (p->tau_motor <= 0.0) {
        double d_om_r = 0.0;
        for (i = 0; i < 4; i++) {
            d_om_r -= c->spin[i] * (cmd[i] - s->y[QS_OM + i]);
            s->y[QS_OM + i] = cmd[i];
        }
        if (!s->on_ground) s->y[QS_W + 2] += p->Jr * d_om_r / p->Izz;
    }
    n = (long)(h / dt);
    rem = h - (double)n * dt;
    if (n > 0 && rem <= 1e-9 * dt) {
        /* the remainder is rounding noise: fold it into the last sub-step */
        for (k = 0; k < n - 1; k++) sub_step(p, c, u, cmd, s, dt);
        sub_step(p, c, u, cmd, s, dt + rem);
    } else {
        for (k = 0; k < n; k++) sub_step(p, c, u, cmd, s, dt);
        sub_step(p, c, u, cmd, s, rem);
    }
    for (i = 0; i < QS_N; i++)
        if (!isfinite(s->y[i])) return 1;
    return 0;
}

void quad_outputs(const QuadParams *p, const QuadConst *c, const QuadInputs *u,
                  const QuadState *s, QuadOutputs *o)
{
    const double *y = s->y, *q = y + QS_Q;
    double R[3][3], sp;
    int i;

    for (i = 0; i < 3; i++) {
        o->pos[i] = y[QS_X + i];
        o->vel[i] = y[QS_V + i];
        o->rate[i] = y[QS_W + i];
    }
    for (i = 0; i < 4; i++) {
        o->quat[i] = q[i];
        o->omega[i] = y[QS_OM + i];
    }
    o->euler[0] = atan2(2.0 * (q[0] * q[1] + q[2] * q[3]), 1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2]));
    sp = 2.0 * (q[0] * q[2] - q[1] * q[3]);
    o->euler[1] = asin(sp > 1.0 ? 1.0 : (sp < -1.0 ? -1.0 : sp));
    o->euler[2] = atan2(2.0 * (q[0] * q[3] + q[1] * q[2]), 1.0 - 2.0 * (q[2] * q[2] + q[3] * q[3]));
    o->on_ground = s->on_ground;
    if (s->on_ground) {
        rotation(q, R);
        for (i = 0; i < 3; i++) o->acc[i] = -p->g * R[2][i];
    } else {
        double cmd[4], dy[QS_N];
        saturated_commands(p, u, cmd);
        derivative(p, c, u, cmd, y, dy, o->acc);
    }
}

void quad_initial_state(const QuadParams *p, QuadState *s)
{
    const double cf = cos(0.5 * p->phi0), sf = sin(0.5 * p->phi0);
    const double ct = cos(0.5 * p->theta0), st = sin(0.5 * p->theta0);
    const double cp = cos(0.5 * p->psi0), spp = sin(0.5 * p->psi0);
    double *y = s->y;
    int i;
    y[QS_X + 0] = p->x0;
    y[QS_X + 1] = p->y0;
    y[QS_X + 2] = p->z0;
    y[QS_V + 0] = p->vx0;
    y[QS_V + 1] = p->vy0;
    y[QS_V + 2] = p->vz0;
    /* q = qz(psi) (x) qy(theta) (x) qx(phi): ZYX */
    y[QS_Q + 0] = cf * ct * cp + sf * st * spp;
    y[QS_Q + 1] = sf * ct * cp - cf * st * spp;
    y[QS_Q + 2] = cf * st * cp + sf * ct * spp;
    y[QS_Q + 3] = cf * ct * spp - sf * st * cp;
    y[QS_W + 0] = p->p0;
    y[QS_W + 1] = p->q0;
    y[QS_W + 2] = p->r0;
    for (i = 0; i < 4; i++) y[QS_OM + i] = p->omega0;
    s->on_ground = p->z0 >= 0.0;
}

void quad_prepare(const QuadParams *p, QuadConst *c)
{
    const double a = p->l / sqrt(2.0), h = -p->hub_height, R = p->rotor_radius;
    const double area = QUAD_PI * R * R;
    const double ct = p->rho > 0.0 ? p->b / (p->rho * area * R * R) : 0.0;
    const double s_rho_a = p->rotor_solidity * p->rho * area;
    const double sa_rho_a = s_rho_a * p->blade_lift_slope;
    int j;
    /* plus: 1 front CW, 2 right CCW, 3 rear CW, 4 left CCW (DESIGN.md);
     * PX4 quad-X: 1 front-right CCW, 2 rear-left CCW, 3 front-left CW, 4 rear-right CW */
    static const double plus[4][3] = {{1, 0, +1}, {0, 1, -1}, {-1, 0, +1}, {0, -1, -1}};
    static const double quad_x[4][3] = {{1, 1, -1}, {-1, -1, -1}, {1, -1, +1}, {-1, 1, +1}};
    for (j = 0; j < 4; j++) {
        const double *row = p->layout == QUAD_LAYOUT_X ? quad_x[j] : plus[j];
        const double arm = p->layout == QUAD_LAYOUT_X ? a : p->l;
        c->pos[j][0] = row[0] * arm;
        c->pos[j][1] = row[1] * arm;
        c->pos[j][2] = h;
        c->spin[j] = row[2];
    }
    c->inflow = sqrt(0.5 * ct);
    /* sigma a (mu Cd / (4 a)) = sigma mu Cd / 4: the profile-drag part needs no lift slope */
    c->k_hub = s_rho_a * R * 0.25 * p->blade_cd;
    c->k_hub += sa_rho_a * R * 0.25 * c->inflow * (p->blade_pitch - 0.5 * p->blade_twist);
    c->k_roll = sa_rho_a * R * R *
                (p->blade_pitch / 6.0 - p->blade_twist / 8.0 - c->inflow / 8.0);
}

#define CHECK(cond, ...)                                   \
    do {                                                   \
        if (!(cond)) {                                     \
            snprintf(msg, msg_size, __VA_ARGS__);          \
            return 1;                                      \
        }                                                  \
    } while (0)

int quad_check_params(const QuadParams *p, char *msg, size_t msg_size)
{
    const double ground_motion = fabs(p->vx0) + fabs(p->vy0) + fabs(p->vz0) + fabs(p->p0) +
                                 fabs(p->q0) + fabs(p->r0);
    CHECK(p->m > 0.0, "m = %g kg: the mass must be > 0", p->m);
    CHECK(p->Ixx > 0.0, "Ixx = %g kg.m2: inertias must be > 0", p->Ixx);
    CHECK(p->Iyy > 0.0, "Iyy = %g kg.m2: inertias must be > 0", p->Iyy);
    CHECK(p->Izz > 0.0, "Izz = %g kg.m2: inertias must be > 0", p->Izz);
    CHECK(p->Ixx + p->Iyy >= p->Izz && p->Iyy + p->Izz >= p->Ixx && p->Izz + p->Ixx >= p->Iyy,
          "Ixx = %g, Iyy = %g, Izz = %g kg.m2 violate the triangle inequality of a rigid body's "
          "principal inertias: each must be <= the sum of the other two",
          p->Ixx, p->Iyy, p->Izz);
    CHECK(p->l > 0.0, "l = %g m: the arm length must be > 0", p->l);
    CHECK(p->b > 0.0, "b = %g N.s2: the thrust factor must be > 0", p->b);
    CHECK(p->d >= 0.0, "d = %g N.m.s2: the drag-torque factor must be >= 0", p->d);
    CHECK(p->Jr >= 0.0, "Jr = %g kg.m2: the rotor inertia must be >= 0", p->Jr);
    CHECK(p->g >= 0.0, "g = %g m/s2: gravity must be >= 0 (it points along +z NED)", p->g);
    CHECK(p->tau_motor >= 0.0, "tau_motor = %g s: must be >= 0 (0 = ideal rotors)", p->tau_motor);
    CHECK(p->omega_max > 0.0, "omega_max = %g rad/s: the rotor speed limit must be > 0",
          p->omega_max);
    CHECK(p->rho >= 0.0, "rho = %g kg/m3: the air density must be >= 0", p->rho);
    CHECK(p->Cx >= 0.0 && p->Cy >= 0.0 && p->Cz >= 0.0,
          "Cx, Cy, Cz = %g, %g, %g: drag coefficients must be >= 0", p->Cx, p->Cy, p->Cz);
    CHECK(p->Ac >= 0.0 && p->Az >= 0.0, "Ac, Az = %g, %g m2: drag areas must be >= 0", p->Ac,
          p->Az);
    CHECK(p->rotor_radius > 0.0, "rotor_radius = %g m: must be > 0", p->rotor_radius);
    CHECK(p->rotor_solidity >= 0.0 && p->rotor_solidity <= 1.0,
          "rotor_solidity = %g: must be in [0, 1]", p->rotor_solidity);
    CHECK(p->blade_lift_slope >= 0.0, "blade_lift_slope = %g 1/rad: must be >= 0",
          p->blade_lift_slope);
    CHECK(p->blade_cd >= 0.0, "blade_cd = %g: must be >= 0", p->blade_cd);
    CHECK(p->dt_internal > 0.0, "dt_internal = %g s: the RK4 sub-step must be > 0",
          p->dt_internal);
    CHECK(p->tau_motor == 0.0 || p->dt_internal <= 2.0 * p->tau_motor,
          "dt_internal = %g s is too long for tau_motor = %g s: RK4 needs dt_internal <= "
          "2 * tau_motor to integrate the motor lag stably",
          p->dt_internal, p->tau_motor);
    CHECK(p->z0 <= 0.0, "z0 = %g m is below the ground (NED, z down): set z0 <= 0", p->z0);
    CHECK(p->z0 < 0.0 || ground_motion == 0.0,
          "z0 = 0 starts on the ground, at rest: set vx0, vy0, vz0, p0, q0, r0 to 0 or start in "
          "flight with z0 < 0");
    CHECK(p->omega0 >= 0.0 && p->omega0 <= p->omega_max,
          "omega0 = %g rad/s: must be in [0, omega_max = %g]", p->omega0, p->omega_max);
    CHECK(p->layout == QUAD_LAYOUT_PLUS || p->layout == QUAD_LAYOUT_X,
          "layout = %d: must be 0 (plus) or 1 (PX4 quad-X)", p->layout);
    return 0;
}
