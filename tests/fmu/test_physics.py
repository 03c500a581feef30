"""Physics of the plant, checked against closed-form expectations through the real FMU."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fmu_support import B, G, HOVER, M, NO_AERO

L, IXX, IYY, IZZ, D, JR = 0.232, 6.228e-3, 6.228e-3, 1.121e-2, 7.5e-7, 6.01e-5
POS = ("x", "y", "z")
EULER = ("phi", "theta", "psi")
RATES = ("p", "q", "r")
QUAT = ("qw", "qx", "qy", "qz")


def rot(q: np.ndarray) -> np.ndarray:
    """Body->NED rotation matrix of a scalar-first quaternion."""
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def test_hover_holds_position_for_10_s(make_instance):
    q = make_instance({"z0": -10.0, "omega0": HOVER})
    q.commands([HOVER] * 4)
    rows = q.run(10.0, 0.004, POS + EULER)
    assert np.max(np.abs(rows[:, 1:4] - [0.0, 0.0, -10.0])) < 1e-6
    assert np.max(np.abs(rows[:, 4:7])) < 1e-9
    assert q.get("acc_z")[0] == pytest.approx(-G, abs=1e-9)
    assert not q.on_ground()


def test_free_fall_matches_g(make_instance):
    q = make_instance({"z0": -100.0, **NO_AERO})
    rows = q.run(2.0, 0.01, ("z", "vz", "acc_x", "acc_y", "acc_z"))
    t = rows[:, 0]
    np.testing.assert_allclose(rows[:, 1], -100.0 + 0.5 * G * t**2, atol=1e-9)
    np.testing.assert_allclose(rows[:, 2], G * t, atol=1e-9)
    # an accelerometer in free fall reads nothing
    np.testing.assert_allclose(rows[:, 3:6], 0.0, atol=1e-12)


def _one_step_rates(make_instance, omegas, extra=None):
    """Body rates after one 1 ms step from rest with ideal rotors already at `omegas`."""
    q = make_instance({"z0": -10.0, "tau_motor": 0.0, "omega0": HOVER, **NO_AERO, **(extra or {})})
    q.commands(omegas)
    h = 1e-3
    q.step(h)
    return q.get(*RATES), h


def test_u2_rolls_right_with_expected_acceleration(make_instance):
    dw = 10.0
    # rotor 4 (left) faster than rotor 2 (right), Omega_r unchanged
    rates, h = _one_step_rates(make_instance, [HOVER, HOVER - dw, HOVER, HOVER + dw])
    u2 = B * ((HOVER + dw) ** 2 - (HOVER - dw) ** 2)
    assert rates[0] > 0.0
    assert rates[0] / h == pytest.approx(L * u2 / IXX, rel=1e-9)
    assert abs(rates[1]) < 1e-9  # only second-order coupling


def test_u3_pitches_nose_up_with_expected_acceleration(make_instance):
    dw = 10.0
    rates, h = _one_step_rates(make_instance, [HOVER + dw, HOVER, HOVER - dw, HOVER])
    u3 = B * ((HOVER + dw) ** 2 - (HOVER - dw) ** 2)
    assert rates[1] > 0.0
    assert rates[1] / h == pytest.approx(L * u3 / IYY, rel=1e-9)
    assert abs(rates[0]) < 1e-9  # only second-order coupling


def test_u4_yaws_right_with_expected_acceleration_and_rotor_impulse(make_instance):
    dw = 20.0
    w13, w24 = HOVER - dw, HOVER + dw
    rates, h = _one_step_rates(make_instance, [w13, w24, w13, w24])
    u4 = D * (2 * w24**2 - 2 * w13**2)
    # ideal rotors jump to the command: the yaw rate takes the angular-momentum impulse
    # Izz * dr = Jr * dOmega_r (Omega_r from 0 to 4 dw), then accelerates with U4 / Izz
    impulse = JR * (4 * dw) / IZZ
    assert rates[2] > 0.0
    assert rates[2] == pytest.approx(impulse + u4 / IZZ * h, rel=1e-9)


def test_yaw_reaction_of_accelerating_rotors_conserves_angular_momentum(make_instance):
    """With d = 0 the only yaw torque is the rotors' reaction: Izz*r - Jr*Omega_r stays 0."""
    q = make_instance({"z0": -50.0, "tau_motor": 0.05, "omega0": HOVER, "d": 0.0, **NO_AERO})
    q.commands([HOVER - 30, HOVER + 30, HOVER - 30, HOVER + 30])
    rows = q.run(0.5, 0.004, ("r", "omega_1", "omega_2", "omega_3", "omega_4"))
    omega_r = rows[:, 3] + rows[:, 5] - rows[:, 2] - rows[:, 4]
    np.testing.assert_allclose(IZZ * rows[:, 1] - JR * omega_r, 0.0, atol=1e-12)
    assert rows[-1, 1] > 0.1  # it did spin up


def test_angular_momentum_conserved_without_torque(make_instance):
    """No external torque: R (I w + h_r) is constant in NED, gyroscopic coupling included."""
    ixx, iyy, izz = 5e-3, 7e-3, 1.1e-2
    q = make_instance({
        "z0": -10.0, "g": 0.0, "d": 0.0, "Ixx": ixx, "Iyy": iyy, "Izz": izz, "tau_motor": 0.05,
        "omega0": 300.0, "p0": 1.0, "q0": -0.5, "r0": 2.0, **NO_AERO,
    })
    # opposite pairs equal: no thrust moment; rotors spin apart: the rotor momentum changes
    q.commands([200.0, 400.0, 200.0, 400.0])
    names = QUAT + RATES + ("omega_1", "omega_2", "omega_3", "omega_4")

    def momentum(v: np.ndarray) -> np.ndarray:
        qq, w, om = v[0:4], v[4:7], v[7:11]
        omega_r = om[1] + om[3] - om[0] - om[2]
        body = np.array([ixx * w[0], iyy * w[1], izz * w[2] - JR * omega_r])
        return rot(qq) @ body

    h0 = momentum(q.get(*names))
    rows = q.run(5.0, 0.004, names)
    hs = np.array([momentum(r[1:]) for r in rows])
    assert np.max(np.linalg.norm(hs - h0, axis=1)) < 1e-9 * np.linalg.norm(h0) + 1e-12
    assert np.ptp(rows[:, 5:8], axis=0).max() > 0.5  # the rates did change (it tumbles)


def _trajectory(make_instance, dt_internal, duration=1.0, h=0.02):
    q = make_instance({"z0": -20.0, "omega0": HOVER, "tau_motor": 0.02, "dt_internal": dt_internal,
                       "p0": 0.3, "q0": -0.2, "r0": 0.5, "vx0": 1.0, "Cx": 0.0, "Cy": 0.0, "Cz": 0.0})
    out = []
    for k in range(int(round(duration / h))):
        t = k * h
        q.commands([HOVER * (1 + 0.04 * math.sin(3 * t + j)) for j in range(4)])
        q.step(h)
    out = q.get("x", "y", "z", "vx", "vy", "vz", "qw", "qx", "qy", "qz", "p", "q", "r")
    return out


def test_rk4_error_shrinks_16x_when_dt_halves(make_instance):
    ref = _trajectory(make_instance, 0.004 / 32)
    e1 = np.linalg.norm(_trajectory(make_instance, 0.004) - ref)
    e2 = np.linalg.norm(_trajectory(make_instance, 0.002) - ref)
    print(f"RK4 error {e1:.3e} -> {e2:.3e}, ratio {e1 / e2:.2f}")
    assert e1 > 1e-9  # well above round-off, so the ratio means something
    assert 13.0 < e1 / e2 < 19.0


def test_remainder_of_a_step_is_integrated(make_instance):
    """A 2.5 ms step with 1 ms sub-steps ends where 2.5 ms of free fall ends."""
    q = make_instance({"z0": -10.0, **NO_AERO})
    q.step(0.0025)
    assert q.get("vz")[0] == pytest.approx(G * 0.0025, rel=1e-12)
    q.step(0.0004)  # shorter than one sub-step
    assert q.get("vz")[0] == pytest.approx(G * 0.0029, rel=1e-12)


def test_variable_step_sizes_agree(make_instance):
    a = make_instance({"z0": -10.0, "omega0": HOVER, "tau_motor": 0.0})
    b = make_instance({"z0": -10.0, "omega0": HOVER, "tau_motor": 0.0})
    for inst in (a, b):
        inst.commands([HOVER + 5, HOVER - 5, HOVER + 3, HOVER - 3])
    a.step(0.008)
    b.step(0.004)
    b.step(0.004)
    np.testing.assert_allclose(a.get(*POS, *EULER), b.get(*POS, *EULER), atol=1e-12)


def test_on_ground_at_rest_reads_minus_g(make_instance):
    q = make_instance()  # defaults: on the ground at the origin, rotors stopped
    assert q.on_ground()
    q.commands([0.9 * HOVER] * 4)  # too little thrust to lift off
    rows = q.run(2.0, 0.004, ("z", "vz", "acc_x", "acc_y", "acc_z"))
    assert np.all(rows[:, 1] == 0.0) and np.all(rows[:, 2] == 0.0)
    assert np.all(rows[:, 3:5] == 0.0)
    assert np.all(rows[:, 5] == -G)
    assert q.on_ground()


def test_tilted_on_ground_reads_gravity_in_body_axes(make_instance):
    phi = 0.1
    q = make_instance({"phi0": phi})
    q.step(0.1)
    acc = q.get("acc_x", "acc_y", "acc_z")
    np.testing.assert_allclose(acc, [0.0, -G * math.sin(phi), -G * math.cos(phi)], atol=1e-12)


def test_lifts_off_with_enough_thrust(make_instance):
    q = make_instance()
    q.commands([1.1 * HOVER] * 4)
    q.run(1.0, 0.004, ("z",))
    assert q.get("z")[0] < -0.1
    assert not q.on_ground()


def test_touchdown_without_bounce_or_penetration(make_instance):
    q = make_instance({"z0": -1.0, **NO_AERO})
    rows = q.run(2.0, 0.004, ("z", "vz"))
    assert np.all(rows[:, 1] <= 0.0)
    landed = rows[:, 1] == 0.0
    first = int(np.argmax(landed))
    assert landed[first:].all()  # stays down
    assert np.all(rows[first:, 2] == 0.0)
    assert first * 0.004 == pytest.approx(math.sqrt(2 * 1.0 / G), abs=0.005)
    assert q.on_ground()


def test_motor_lag_is_first_order(make_instance):
    tau = 0.0125
    q = make_instance({"z0": -10.0, "omega0": 200.0, "tau_motor": tau, "dt_internal": 1e-4})
    q.commands([300.0] * 4)
    q.step(tau)
    assert q.get("omega_1")[0] == pytest.approx(300.0 - 100.0 * math.exp(-1.0), rel=1e-9)


def test_rotor_commands_are_clamped_and_reported(make_instance):
    q = make_instance({"z0": -10.0, "tau_motor": 0.0})
    status = q.slave.fmi2SetReal(q.slave.component, (ctypes_vr := _vr_array(q, "omega_cmd_1")), 1,
                                 _real_array([700.0]))
    assert status == 1  # fmi2Warning
    assert any("omega_cmd_1" in m and "clamped" in m for _s, _c, m in q.messages)
    q.commands([700.0, -5.0, 300.0, 300.0])
    q.step(0.004)
    np.testing.assert_allclose(q.get("omega_1", "omega_2"), [600.0, 0.0])
    del ctypes_vr


def _vr_array(q, name):
    import ctypes

    return (ctypes.c_uint * 1)(q.vr[name])


def _real_array(values):
    import ctypes

    return (ctypes.c_double * len(values))(*values)


def test_wind_drags_the_vehicle_downwind(make_instance):
    q = make_instance({"z0": -10.0, "omega0": HOVER})
    q.commands([HOVER] * 4)
    q.set({"wind_y": 5.0})
    q.run(1.0, 0.004, ("y",))
    assert q.get("vy")[0] > 0.0 and q.get("y")[0] > 0.0


def test_external_force_and_torque(make_instance):
    q = make_instance({"z0": -10.0, "omega0": HOVER, "tau_motor": 0.0, **NO_AERO})
    q.commands([HOVER] * 4)
    q.set({"f_ext_x": 0.53, "tau_ext_z": 1e-3})
    q.step(0.1)
    assert q.get("vx")[0] == pytest.approx(0.1, rel=1e-9)  # 1 m/s2
    assert q.get("r")[0] == pytest.approx(1e-3 / IZZ * 0.1, rel=1e-9)


def test_hub_force_opposes_horizontal_airspeed(make_instance):
    """Blade-element hub force: flying north with level attitude decelerates (drag off)."""
    q = make_instance({"z0": -10.0, "omega0": HOVER, "vx0": 2.0, "Cx": 0.0, "Cy": 0.0, "Cz": 0.0,
                       "hub_height": 0.0})
    q.commands([HOVER] * 4)
    q.step(0.004)
    ax = (q.get("vx")[0] - 2.0) / 0.004
    # k_hub from the OS4 blade constants: sigma a rho A R [Cd/(4a) + lambda (theta0 - tw/2)/4]
    r, sigma, a, rho, cd, th0, tw = 0.15, 2 * 0.0394 / (math.pi * 0.15), 5.7, 1.293, 0.052, 0.2618, 0.045
    area = math.pi * r * r
    lam = math.sqrt(B / (rho * area * r * r) / 2)
    k_hub = sigma * a * rho * area * r * (cd / (4 * a) + lam * (th0 - tw / 2) / 4)
    assert ax == pytest.approx(-4 * k_hub * HOVER * 2.0 / M, rel=2e-2)
    assert ax < 0.0


def test_quad_x_layout_rolls_and_yaws_like_px4(make_instance):
    """PX4 quad-X: 1 front-right CCW, 2 rear-left CCW, 3 front-left CW, 4 rear-right CW."""
    dw = 10.0
    # left rotors (2, 3) faster: roll right; no change of Omega_r
    rates, h = _one_step_rates(make_instance, [HOVER - dw, HOVER + dw, HOVER + dw, HOVER - dw],
                               {"layout": 1})
    expected = L / math.sqrt(2) * B * 2 * ((HOVER + dw) ** 2 - (HOVER - dw) ** 2) / IXX
    assert rates[0] / h == pytest.approx(expected, rel=1e-9)
    assert abs(rates[1]) < 1e-9  # only second-order coupling
    # front rotors (1, 3) faster: nose up
    rates, h = _one_step_rates(make_instance, [HOVER + dw, HOVER - dw, HOVER + dw, HOVER - dw],
                               {"layout": 1})
    assert rates[1] / h == pytest.approx(expected * IXX / IYY, rel=1e-9)
    # counter-clockwise rotors (1, 2) faster: yaw right (plus the rotor-momentum impulse)
    rates, h = _one_step_rates(make_instance, [HOVER + dw, HOVER + dw, HOVER - dw, HOVER - dw],
                               {"layout": 1})
    u4 = D * 2 * ((HOVER + dw) ** 2 - (HOVER - dw) ** 2)
    assert rates[2] == pytest.approx(JR * 4 * dw / IZZ + u4 / IZZ * h, rel=1e-9)


def test_start_in_flight_from_initial_state(make_instance):
    q = make_instance({"x0": 3.0, "y0": -2.0, "z0": -5.0, "phi0": 0.1, "theta0": -0.2, "psi0": 1.0,
                       "vx0": 1.0, "p0": 0.5, "omega0": HOVER})
    np.testing.assert_allclose(q.get("x", "y", "z", "phi", "theta", "psi", "vx", "p"),
                               [3.0, -2.0, -5.0, 0.1, -0.2, 1.0, 1.0, 0.5], atol=1e-12)
    np.testing.assert_allclose(q.get("omega_1", "omega_4"), [HOVER, HOVER])
    assert np.linalg.norm(q.get(*QUAT)) == pytest.approx(1.0, abs=1e-15)
    assert not q.on_ground()
