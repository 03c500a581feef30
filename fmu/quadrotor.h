/* Quadrotor rigid-body plant: the physics of the paper's eq. (7), corrected, in NED / FRD.
 *
 * Knows nothing of FMI. Units SI; world frame NED (z down), body frame FRD; attitude is the
 * body->NED unit quaternion (scalar first). See quadrotor.c for the equations and sources.
 */
#ifndef QUADROTOR_H
#define QUADROTOR_H

#include <stddef.h>

/* indices of the state vector */
enum {
    QS_X = 0,   /* position NED [m], 3 */
    QS_V = 3,   /* velocity NED [m/s], 3 */
    QS_Q = 6,   /* quaternion body->NED (w, x, y, z), 4 */
    QS_W = 10,  /* body rates p, q, r [rad/s], 3 */
    QS_OM = 13, /* rotor speeds [rad/s], 4 */
    QS_N = 17
};

enum { QUAD_LAYOUT_PLUS = 0, QUAD_LAYOUT_X = 1 };

typedef struct {
    double m, Ixx, Iyy, Izz, l, b, d, Jr, g, tau_motor, omega_max;
    double rho, Cx, Cy, Cz, Ac, Az;
    double rotor_radius, rotor_solidity, blade_pitch, blade_twist, blade_lift_slope, blade_cd,
        hub_height;
    double x0, y0, z0, phi0, theta0, psi0, vx0, vy0, vz0, p0, q0, r0, omega0;
    double dt_internal;
    int layout;
} QuadParams;

typedef struct {
    double omega_cmd[4]; /* rotor speed commands [rad/s] */
    double f_ext[3];     /* external force, NED [N] */
    double tau_ext[3];   /* external torque, body FRD [N.m] */
    double wind[3];      /* wind velocity, NED [m/s] */
} QuadInputs;

/* Constants derived from the parameters once, at initialization. */
typedef struct {
    double pos[4][3]; /* rotor hub positions in body FRD [m] */
    double spin[4];   /* +1: spins clockwise seen from above (about +z FRD), -1: counter-clockwise */
    double k_hub;     /* hub force per (rotor speed * hub airspeed) [N.s2/m] */
    double k_roll;    /* rolling moment per (rotor speed * hub airspeed) [N.s2] */
    double inflow;    /* hover inflow ratio lambda [-] */
} QuadConst;

typedef struct {
    double y[QS_N];
    int on_ground;
} QuadState;

typedef struct {
    double pos[3], vel[3], euler[3], rate[3], quat[4], acc[3], omega[4];
    int on_ground;
} QuadOutputs;

/* Checks every parameter; returns 0 when physical, else 1 with a message naming the
 * parameter and the fix written to msg. */
int quad_check_params(const QuadParams *p, char *msg, size_t msg_size);

/* Derived constants from checked parameters. */
void quad_prepare(const QuadParams *p, QuadConst *c);

/* The initial state from the initial-state parameters. */
void quad_initial_state(const QuadParams *p, QuadState *s);

/* Advances the state by h >= 0 seconds with the inputs held: RK4 sub-steps of dt_internal and
 * one shorter step for the remainder. Returns 0, or 1 if the state became non-finite. */
int quad_advance(const QuadParams *p, const QuadConst *c, const QuadInputs *u, QuadState *s,
                 double h);

/* Outputs of the state under the inputs (the specific force depends on the inputs). */
void quad_outputs(const QuadParams *p, const QuadConst *c, const QuadInputs *u,
                  const QuadState *s, QuadOutputs *out);

/* One RK4 step of length h without ground contact handling (exposed for the timing harness). */
void quad_rk4_step(const QuadParams *p, const QuadConst *c, const QuadInputs *u, QuadState *s,
                   double h);

#endif
