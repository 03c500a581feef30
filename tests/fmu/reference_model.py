"""An independent Python statement of the plant's equations, for cross-checking the C code.

Written from the physics, not from quadrotor.c: attitude is a rotation matrix (not a
quaternion), torques are formed as vector cross products, and the rotors' angular momentum
enters through the total angular momentum  d/dt(I w + h_r) + w x (I w + h_r) = M.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

#: spin direction (+1 clockwise seen from above = about +z FRD) and unit arm direction
PLUS = [((1, 0), +1), ((0, 1), -1), ((-1, 0), +1), ((0, -1), -1)]
QUAD_X = [((1, 1), -1), ((-1, -1), -1), ((1, -1), +1), ((-1, 1), +1)]


def euler_to_matrix(phi: float, theta: float, psi: float) -> np.ndarray:
    """R = Rz(psi) Ry(theta) Rx(phi), body -> NED."""
    cf, sf, ct, st, cp, sp = (math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta),
                              math.cos(psi), math.sin(psi))
    rz = np.array([[cp, -sp, 0], [sp, cp, 0], [0, 0, 1]])
    ry = np.array([[ct, 0, st], [0, 1, 0], [-st, 0, ct]])
    rx = np.array([[1, 0, 0], [0, cf, -sf], [0, sf, cf]])
    return rz @ ry @ rx


def skew(w: np.ndarray) -> np.ndarray:
    return np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])


class Reference:
    """Right-hand side of the plant ODE with state [p(3), v(3), R(9), w(3), Omega(4)]."""

    def __init__(self, p: Mapping[str, float]):
        self.p = dict(p)
        layout = PLUS if int(p["layout"]) == 0 else QUAD_X
        arm = p["l"] if int(p["layout"]) == 0 else p["l"] / math.sqrt(2)
        self.r = [np.array([ax * arm, ay * arm, -p["hub_height"]]) for (ax, ay), _ in layout]
        self.s = [float(s) for _, s in layout]
        self.inertia = np.diag([p["Ixx"], p["Iyy"], p["Izz"]])
        big_r = p["rotor_radius"]
        area = math.pi * big_r**2
        ct = p["b"] / (p["rho"] * area * big_r**2)
        lam = math.sqrt(ct / 2)
        sar = p["rotor_solidity"] * p["blade_lift_slope"] * p["rho"] * area
        # H = C_H rho A (Omega R)^2 with C_H linear in mu = V / (Omega R)
        self.k_hub = sar * big_r * (p["blade_cd"] / (4 * p["blade_lift_slope"])
                                     + lam * (p["blade_pitch"] - p["blade_twist"] / 2) / 4)
        self.k_roll = sar * big_r**2 * (p["blade_pitch"] / 6 - p["blade_twist"] / 8 - lam / 8)

    def initial(self) -> np.ndarray:
        p = self.p
        rot = euler_to_matrix(p["phi0"], p["theta0"], p["psi0"])
        return np.concatenate([[p["x0"], p["y0"], p["z0"]], [p["vx0"], p["vy0"], p["vz0"]],
                               rot.ravel(), [p["p0"], p["q0"], p["r0"]], [p["omega0"]] * 4])

    def rhs(self, y: np.ndarray, cmd: np.ndarray, wind: np.ndarray, f_ext: np.ndarray,
            tau_ext: np.ndarray) -> np.ndarray:
        p = self.p
        v, rot, w, om = y[3:6], y[6:15].reshape(3, 3), y[15:18], y[18:22]
        cmd = np.clip(cmd, 0.0, p["omega_max"])
        om_dot = (cmd - om) / p["tau_motor"]
        v_air = v - wind
        v_body = rot.T @ v_air
        force_b = np.zeros(3)
        moment = np.array(tau_ext, dtype=float)
        h_rotor = np.zeros(3)
        h_rotor_dot = np.zeros(3)
        for j in range(4):
            r, s, o = self.r[j], self.s[j], om[j]
            hub = v_body + np.cross(w, r)
            hub[2] = 0.0
            f = -self.k_hub * o * hub + np.array([0, 0, -p["b"] * o * o])
            force_b += f
            moment += np.cross(r, f)
            moment += s * self.k_roll * o * hub
            moment += np.array([0, 0, -s * p["d"] * o * o])
            h_rotor += np.array([0, 0, s * p["Jr"] * o])
            h_rotor_dot += np.array([0, 0, s * p["Jr"] * om_dot[j]])
        area = np.array([p["Ac"], p["Ac"], p["Az"]])
        coef = np.array([p["Cx"], p["Cy"], p["Cz"]])
        drag = -0.5 * p["rho"] * coef * area * v_air * np.abs(v_air)
        acc = (rot @ force_b + drag + f_ext) / p["m"] + np.array([0, 0, p["g"]])
        w_dot = np.linalg.solve(self.inertia,
                                moment - np.cross(w, self.inertia @ w + h_rotor) - h_rotor_dot)
        rot_dot = rot @ skew(w)
        return np.concatenate([v, acc, rot_dot.ravel(), w_dot, om_dot])
