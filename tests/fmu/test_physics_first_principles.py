"""Signs of the plant derived from first principles, independently of the plant's own Ω_r bookkeeping.

Conventions used to derive every expectation here: body FRD (z down). A rotor spinning clockwise
seen from above turns, by the right-hand rule, about +z body (thumb pointing away from a viewer who
looks down). Its angular momentum is +Jr·Ω·e_z. The torque the body feels from its rotors' angular
momentum h is −ω×h − ḣ (Euler's equations in the body frame with h added to I·ω).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from fmu_support import B, G, HOVER, M, NO_AERO

JR, D, L = 6.01e-5, 7.5e-7, 0.232
I_SPHERE = 1.0e-2  # Ixx = Iyy = Izz: removes the ω×Iω coupling so only the rotor terms remain
SPHERE = {"Ixx": I_SPHERE, "Iyy": I_SPHERE, "Izz": I_SPHERE}
RATES = ("p", "q", "r")
# OS4 blade constants (FMU defaults)
R_ROT, SIGMA, A_LIFT, RHO, CD, TH0, TW = 0.15, 2 * 0.0394 / (math.pi * 0.15), 5.7, 1.293, 0.052, 0.2618, 0.045
AREA = math.pi * R_ROT**2
LAM = math.sqrt(B / (RHO * AREA * R_ROT**2) / 2)


def rot(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def _cw_pair_spinning(make_instance, extra):
    """Only the clockwise rotors 1 and 3 at 400 rad/s (ideal rotors, no gravity, no aero)."""
    q = make_instance({"z0": -10.0, "g": 0.0, "tau_motor": 0.0, "omega0": 0.0, **SPHERE, **NO_AERO, **extra})
    q.commands([400.0, 0.0, 400.0, 0.0])
    return q


@pytest.mark.parametrize("axis", ["pitch", "roll"])
def test_gyroscopic_torque_is_minus_omega_cross_h(make_instance, axis):
    """h = 2·Jr·400·e_z (both CW). A pitch rate q gives −(q e_y × h e_z) = −q·h·e_x (negative roll
    acceleration); a roll rate p gives −(p e_x × h e_z) = +p·h·e_y (positive pitch acceleration)."""
    w0 = 0.5
    q = _cw_pair_spinning(make_instance, {"q0": w0} if axis == "pitch" else {"p0": w0})
    h = 1e-5
    q.step(h)
    p, qq, _r = q.get(*RATES)
    h_r = 2 * JR * 400.0
    if axis == "pitch":
        assert (p / h) == pytest.approx(-w0 * h_r / I_SPHERE, rel=1e-3)
        assert p < 0.0
    else:
        assert ((qq - 0.0) / h) == pytest.approx(+w0 * h_r / I_SPHERE, rel=1e-3)
        assert qq > 0.0


def test_spinning_up_a_clockwise_rotor_yaws_the_body_counter_clockwise(make_instance):
    """Rotor 1 (CW, +z) speeds up: its momentum grows along +z, so the body's must grow along −z:
    Izz·r = −Jr·ΔΩ1 (d = 0, so no drag torque), whatever the plant calls Ω_r."""
    q = make_instance({"z0": -50.0, "g": 0.0, "tau_motor": 0.03, "omega0": 300.0, "d": 0.0, **NO_AERO})
    q.commands([400.0, 300.0, 300.0, 300.0])
    rows = q.run(0.2, 0.004, ("r", "omega_1"))
    np.testing.assert_allclose(1.121e-2 * rows[:, 1], -JR * (rows[:, 2] - 300.0), atol=1e-12)
    assert rows[-1, 1] < -1e-2


def test_drag_torque_of_a_clockwise_rotor_also_yaws_counter_clockwise(make_instance):
    """The motor's reaction is the same torque in both cases: steady drag of rotor 1 gives r' = −d·Ω²/Izz."""
    q = make_instance({"z0": -50.0, "g": 0.0, "tau_motor": 0.0, "omega0": 400.0, "Jr": 0.0, **NO_AERO})
    q.commands([400.0, 0.0, 0.0, 0.0])
    q.step(1e-3)  # the other rotors stop at once (Jr = 0: no impulse)
    assert q.get("r")[0] == pytest.approx(-D * 400.0**2 / 1.121e-2 * 1e-3, rel=1e-9)


def test_rolling_moment_lifts_the_advancing_blade(make_instance):
    """CW rotors (1, 3) flying north: the blade on the left (−y) moves forward (Ω e_z × −e_y = +e_x),
    lifts more, and rolls the body right (+p). Bouabdallah & Siegwart 2007: R_m = C_Rm ρ A (ΩR)² R,
    C_Rm = σ a μ (θ0/6 − θtw/8 − λ/8)."""
    v = 2.0
    q = make_instance({"z0": -10.0, "g": 0.0, "tau_motor": 0.0, "omega0": 0.0, "vx0": v, "Cx": 0.0,
                       "Cy": 0.0, "Cz": 0.0, "hub_height": 0.0, **SPHERE})
    q.commands([400.0, 0.0, 400.0, 0.0])
    h = 1e-5
    q.step(h)
    k_roll = SIGMA * A_LIFT * RHO * AREA * R_ROT**2 * (TH0 / 6 - TW / 8 - LAM / 8)
    expected = 2 * k_roll * 400.0 * v / I_SPHERE
    assert q.get("p")[0] / h == pytest.approx(expected, rel=1e-3)
    assert q.get("p")[0] > 0.0


def test_hub_force_in_wind_pushes_downwind(make_instance):
    """At rest in a north wind the hub's airspeed points south: the hub force (opposing airspeed) pushes north."""
    wind = 3.0
    q = make_instance({"z0": -10.0, "omega0": HOVER, "tau_motor": 0.0, "Cx": 0.0, "Cy": 0.0, "Cz": 0.0,
                       "hub_height": 0.0})
    q.commands([HOVER] * 4)
    q.set({"wind_x": wind})
    h = 1e-4
    q.step(h)
    k_hub = SIGMA * A_LIFT * RHO * AREA * R_ROT * (CD / (4 * A_LIFT) + LAM * (TH0 - TW / 2) / 4)
    assert q.get("vx")[0] / h == pytest.approx(4 * k_hub * HOVER * wind / M, rel=1e-3)
    assert abs(q.get("vy")[0]) < 1e-12


def test_hub_profile_drag_does_not_need_lift_slope(make_instance):
    """C_H = σ·μ·Cd/4 + σ·a·λ·μ·(θ0 − θtw/2)/4: with a = 0 the profile-drag part σ·μ·Cd/4 remains."""
    v = 2.0
    q = make_instance({"z0": -10.0, "omega0": HOVER, "tau_motor": 0.0, "vx0": v, "Cx": 0.0, "Cy": 0.0,
                       "Cz": 0.0, "hub_height": 0.0, "blade_lift_slope": 0.0})
    q.commands([HOVER] * 4)
    h = 1e-4
    q.step(h)
    k_hub = SIGMA * RHO * AREA * R_ROT * CD / 4
    assert (q.get("vx")[0] - v) / h == pytest.approx(-4 * k_hub * HOVER * v / M, rel=1e-3)


def test_translational_drag_acts_on_air_relative_velocity(make_instance):
    """Moving with the wind: no drag. At rest in wind: ½ρ·C·A·w² downwind."""
    base = {"z0": -10.0, "omega0": HOVER, "tau_motor": 0.0, "rotor_solidity": 0.0, "hub_height": 0.0}
    q = make_instance({**base, "vy0": 4.0})
    q.commands([HOVER] * 4)
    q.set({"wind_y": 4.0})
    q.step(1e-3)
    assert q.get("vy")[0] == pytest.approx(4.0, abs=1e-12)
    q = make_instance(base)
    q.commands([HOVER] * 4)
    q.set({"wind_y": 5.0, "wind_z": -2.0})  # wind from below too
    h = 1e-4
    q.step(h)
    vy, vz = q.get("vy", "vz")
    assert vy / h == pytest.approx(0.5 * RHO * 1.32 * 0.005 * 25.0 / M, rel=1e-3)
    az_drag = -0.5 * RHO * 1.32 * (4 * math.pi * 0.15**2 + 0.005) * 4.0 / M  # upward (−z)
    assert vz / h == pytest.approx(az_drag, rel=1e-3)


def test_accelerometer_reads_acceleration_minus_gravity_in_body_axes(make_instance):
    """Specific force f = R^T (dv/dt − g e_z), tilted, rotating, with drag and wind, from finite differences."""
    q = make_instance({"z0": -20.0, "omega0": HOVER, "tau_motor": 0.0, "phi0": 0.3, "theta0": -0.2, "psi0": 1.0,
                       "vx0": 1.5, "vy0": -0.5})
    q.commands([HOVER * 1.05, HOVER * 0.98, HOVER * 1.01, HOVER * 0.97])
    q.set({"wind_x": 2.0})
    h = 1e-5
    q.step(h)  # ideal rotors: reach the commands first
    v0, acc0, q0 = q.get("vx", "vy", "vz"), q.get("acc_x", "acc_y", "acc_z"), q.get("qw", "qx", "qy", "qz")
    q.step(h)
    v1, acc1 = q.get("vx", "vy", "vz"), q.get("acc_x", "acc_y", "acc_z")
    dv = (v1 - v0) / h
    np.testing.assert_allclose(rot(q0).T @ (dv - [0.0, 0.0, G]), 0.5 * (acc0 + acc1), rtol=1e-4, atol=1e-6)
    assert acc0[2] < -G  # climbing thrust along −z body


def test_body_rates_rotate_about_body_axes(make_instance):
    """Facing east (ψ = 90°), a body pitch rate raises the nose: R·e_x = (0, cos t, −sin t) in NED."""
    q = make_instance({"z0": -10.0, "g": 0.0, "psi0": math.pi / 2, "q0": 1.0, **SPHERE, **NO_AERO})
    t = 0.7
    q.step(t)
    nose = rot(q.get("qw", "qx", "qy", "qz")) @ [1.0, 0.0, 0.0]
    np.testing.assert_allclose(nose, [0.0, math.cos(t), -math.sin(t)], atol=1e-9)
    np.testing.assert_allclose(q.get("theta", "psi"), [t, math.pi / 2], atol=1e-9)


def test_hub_force_above_the_centre_of_mass_pitches_nose_up_in_forward_flight(make_instance):
    """Rotor plane above the CG (hub_height > 0) with the hub force pointing aft: r × F has +y."""
    q = make_instance({"z0": -10.0, "omega0": HOVER, "tau_motor": 0.0, "vx0": 3.0, "Cx": 0.0, "Cy": 0.0,
                       "Cz": 0.0})
    q.commands([HOVER] * 4)
    q.step(1e-3)
    assert q.get("q")[0] > 0.0
