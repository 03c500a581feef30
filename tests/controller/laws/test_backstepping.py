"""Outer loop: the integral-backstepping law derived in NED, thrust, tilt inversion and limits."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from quadcosim.controller.laws.backstepping import (
    AxisGains,
    axis_acceleration,
    axis_errors,
    axis_lyapunov,
    virtual_velocity,
)
from quadcosim.controller.laws.params import NominalParams
from quadcosim.controller.laws.position import (
    PositionController,
    PositionGains,
    tilt_from_virtual,
    virtual_from_tilt,
)
from quadcosim.controller.laws.types import PositionReference, VehicleState

P = NominalParams()
DT = 0.004


def state(pos=(0.0, 0.0, -10.0), vel=(0.0, 0.0, 0.0), euler=(0.0, 0.0, 0.0), rates=(0.0, 0.0, 0.0)) -> VehicleState:
    return VehicleState(0.0, np.array(pos, float), np.array(vel, float), np.array(euler, float), np.array(rates, float))


def ref(pos=(0.0, 0.0, -10.0), **kw) -> PositionReference:
    return PositionReference(np.array(pos, float), **kw)


# -- the axis law ---------------------------------------------------------------------------


def test_eq24_coefficients_are_the_derived_ones():
    g = AxisGains(k1=1.3, k2=0.4, c1=2.1, c2=1.7)
    k_e, k_v, k_i = g.coefficients
    assert k_e == pytest.approx(1.3**2 + 2.1 * 0.4 / 1.3 + 2.1 * 1.7 + 1.7 * 0.4 / 1.3)
    assert k_v == pytest.approx(2.1 + 1.7 + 0.4 / 1.3)  # multiplies ė (eq. 24 prints e)
    assert k_i == pytest.approx(1.3 * 0.4 + 2.1 * 1.7 * 0.4 / 1.3)


@settings(max_examples=200, deadline=None)
@given(st.floats(-3, 3), st.floats(-3, 3), st.floats(-3, 3))
def test_law_gives_the_designed_lyapunov_derivative(e, e_dot, e_int):
    """With ë = ë*, V̇2 = −c1·g1² − c2·g2² exactly (chain rule on g1, g2 of eqs. 9, 15)."""
    g = AxisGains(k1=1.3, k2=0.4, c1=2.1, c2=1.7)
    e_ddot = axis_acceleration(e, e_dot, e_int, g)
    g1, g2 = axis_errors(e, e_dot, e_int, g)
    g1_dot = g.k1 * e_dot + g.k2 * e
    g2_dot = e_ddot + (g.k2 * e_dot + g.c1 * g1_dot) / g.k1
    v_dot = g1 * g1_dot + g2 * g2_dot
    assert v_dot == pytest.approx(-g.c1 * g1**2 - g.c2 * g2**2, rel=1e-9, abs=1e-12)
    assert axis_lyapunov(g1, g2) >= 0.0


def test_closed_loop_poles_match_the_linear_system():
    g = AxisGains(k1=1.0, k2=0.3, c1=2.0, c2=2.5)
    k_e, k_v, k_i = g.coefficients
    a = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-k_i, -k_e, -k_v]])  # state (∫e, e, ė)
    eig = np.sort_complex(np.linalg.eigvals(a))
    assert np.allclose(eig, np.sort_complex(np.array(g.poles())), atol=1e-9)
    assert all(p.real < 0 for p in g.poles())


def test_virtual_velocity_is_eq12():
    g = AxisGains(k1=2.0, k2=0.5, c1=3.0, c2=1.0)
    assert virtual_velocity(0.7, 0.2, 0.1, g) == pytest.approx(0.7 - 0.25 * 0.2 - 1.5 * (0.4 + 0.05))


@pytest.mark.parametrize("field,value", [("k1", 0.0), ("c1", -1.0), ("c2", math.nan), ("k2", -0.1)])
def test_bad_axis_gains_raise_naming_the_field(field, value):
    kwargs = {"k1": 1.0, "k2": 0.1, "c1": 1.0, "c2": 1.0, field: value}
    with pytest.raises(ValueError, match=f"AxisGains.{field}"):
        AxisGains(**kwargs)


# -- thrust ---------------------------------------------------------------------------------


def test_hover_thrust_is_m_g_at_zero_error():
    pc = PositionController(P)
    u1, att = pc(state(), ref(), DT)
    assert u1 == pytest.approx(P.m * P.g, rel=1e-12)
    assert np.allclose(att.euler, 0.0) and np.allclose(att.euler_rates, 0.0)


def test_hover_thrust_at_a_tilt_compensates_the_vertical_component():
    pc = PositionController(P)
    u1, _ = pc(state(euler=(0.2, -0.1, 0.5)), ref(), DT)
    assert u1 == pytest.approx(P.m * P.g / (math.cos(0.2) * math.cos(-0.1)), rel=1e-12)


def test_pure_altitude_error_gives_the_predicted_thrust():
    """Vehicle 0.5 m below its target (e = +0.5 m in NED): U1 = m(g + K_e·e) > m·g, to climb."""
    pc = PositionController(P)
    e = 0.5
    u1, att = pc(state(pos=(0.0, 0.0, -10.0 + e)), ref(), DT)
    k_e, _, _ = pc.gains.z.coefficients
    assert u1 == pytest.approx(P.m * (P.g + k_e * e), rel=1e-12)
    assert u1 > P.m * P.g
    assert np.allclose(att.euler, 0.0)
    # Above the target the vehicle reduces thrust; sinking it increases thrust (damping).
    pc.reset()
    u1_above, _ = pc(state(pos=(0.0, 0.0, -10.0 - e)), ref(), DT)
    assert u1_above == pytest.approx(P.m * (P.g - k_e * e), rel=1e-9, abs=1e-12)
    pc.reset()
    _, k_v, _ = pc.gains.z.coefficients
    u1_sink, _ = pc(state(vel=(0.0, 0.0, 0.3)), ref(), DT)
    assert u1_sink == pytest.approx(P.m * (P.g + k_v * 0.3), rel=1e-12)


def test_reference_acceleration_is_fed_forward():
    pc = PositionController(P)
    u1, _ = pc(state(), ref(acceleration=np.array([0.0, 0.0, -1.0])), DT)  # accelerate upwards at 1 m/s²
    assert u1 == pytest.approx(P.m * (P.g + 1.0), rel=1e-12)


def test_integral_builds_up_and_removes_a_constant_error():
    pc = PositionController(P)
    e = 0.1
    u_first, _ = pc(state(pos=(0.0, 0.0, -10.0 + e)), ref(), DT)
    for _ in range(249):
        u_last, _ = pc(state(pos=(0.0, 0.0, -10.0 + e)), ref(), DT)
    assert pc.integral[2] == pytest.approx(250 * e * DT)
    _, _, k_i = pc.gains.z.coefficients
    assert u_last - u_first == pytest.approx(P.m * k_i * 249 * e * DT, rel=1e-9)


# -- tilt inversion ---------------------------------------------------------------------------


@settings(max_examples=300, deadline=None)
@given(st.floats(-0.45, 0.45), st.floats(-0.45, 0.45), st.floats(-math.pi, math.pi))
def test_tilt_inversion_points_the_thrust_axis_where_asked(u_x, u_y, psi):
    phi, theta = tilt_from_virtual(u_x, u_y, psi)
    # NED thrust direction −R·e_z for R = Rz(ψ)Ry(θ)Rx(φ): its x, y parts must be (−u_x, −u_y)·(−1)
    cph, sph, cth, sth, cps, sps = math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta), math.cos(psi), math.sin(psi)
    r_e3 = np.array([cps * sth * cph + sps * sph, sps * sth * cph - cps * sph, cth * cph])
    assert -r_e3[0] == pytest.approx(u_x, abs=1e-12)
    assert -r_e3[1] == pytest.approx(u_y, abs=1e-12)
    assert virtual_from_tilt(phi, theta, psi) == pytest.approx((u_x, u_y), abs=1e-12)


def test_tilt_signs_at_zero_yaw():
    # Accelerate north (u_x > 0): pitch nose down (θ < 0). East (u_y > 0): roll right (φ > 0).
    assert tilt_from_virtual(0.2, 0.0, 0.0) == pytest.approx((0.0, -math.asin(0.2)))
    assert tilt_from_virtual(0.0, 0.2, 0.0) == pytest.approx((math.asin(0.2), 0.0))
    # Facing east, accelerating north is a roll to the left.
    phi, theta = tilt_from_virtual(0.2, 0.0, math.pi / 2)
    assert phi == pytest.approx(-math.asin(0.2)) and theta == pytest.approx(0.0, abs=1e-12)


def test_position_error_tilts_towards_the_target_with_the_exact_acceleration():
    pc = PositionController(P)
    ex = -0.3  # 0.3 m south of the target: accelerate north
    u1, att = pc(state(pos=(ex, 0.0, -10.0)), ref(yaw=0.4), DT)
    k_e, _, _ = pc.gains.xy.coefficients
    ax = -k_e * ex
    u_x, u_y = virtual_from_tilt(*att.euler)
    assert u_x * u1 == pytest.approx(P.m * ax, rel=1e-9)  # m·ẍ = u_x·U1
    assert u_y == pytest.approx(0.0, abs=1e-12)
    assert att.euler[2] == pytest.approx(0.4)


# -- limits and anti-windup -------------------------------------------------------------------


def test_velocity_limit_makes_the_axis_a_velocity_loop():
    pc = PositionController(P)
    _, att = pc(state(pos=(-20.0, 0.0, -10.0), vel=(1.5, 0.0, 0.0)), ref(), DT)
    assert pc.saturated["velocity"] == [True, False, False]
    u1 = P.m * P.g
    ax = -pc.gains.xy.c2 * (1.5 - pc.gains.v_max[0])  # a* = −c2·(v − v_max) > 0 below the limit
    u_x, _ = virtual_from_tilt(*att.euler)
    assert u_x * u1 / P.m == pytest.approx(ax, rel=1e-9)
    # At the limit it stops accelerating, above it brakes, whatever the distance.
    _, att = pc(state(pos=(-20.0, 0.0, -10.0), vel=(2.0, 0.0, 0.0)), ref(), DT)
    assert np.allclose(att.euler[:2], 0.0, atol=1e-12)
    _, att = pc(state(pos=(-20.0, 0.0, -10.0), vel=(2.5, 0.0, 0.0)), ref(), DT)
    assert att.euler[1] > 0.0  # nose up: decelerate
    assert pc.integral == [0.0, 0.0, 0.0]  # frozen while saturated


def test_tilt_limit_keeps_direction_and_bounds_the_thrust_axis():
    gains = PositionGains(v_max=(50.0, 50.0, 50.0))
    pc = PositionController(P, gains)
    _, att = pc(state(pos=(-3.0, -4.0, -10.0)), ref(), DT)
    assert pc.saturated["tilt"]
    u_x, u_y = virtual_from_tilt(*att.euler)
    assert math.hypot(u_x, u_y) == pytest.approx(math.sin(gains.tilt_max), rel=1e-9)
    assert math.atan2(u_y, u_x) == pytest.approx(math.atan2(40.0, 30.0), rel=1e-9)
    tilt = math.acos(math.cos(att.euler[0]) * math.cos(att.euler[1]))
    assert tilt == pytest.approx(gains.tilt_max, rel=1e-9)
    assert pc.integral[:2] == [0.0, 0.0]


def test_thrust_limits():
    pc = PositionController(P, PositionGains(v_max=(50.0, 50.0, 50.0)))
    u1, _ = pc(state(pos=(0.0, 0.0, 40.0)), ref(), DT)  # 50 m below the target
    assert u1 == pytest.approx(pc.thrust_max) and pc.saturated["thrust"]
    assert pc.thrust_max == pytest.approx(0.8 * 4 * P.b * P.omega_max**2)
    u1, _ = pc(state(pos=(0.0, 0.0, -60.0)), ref(), DT)  # 50 m above
    assert u1 == pytest.approx(0.2 * P.m * P.g) and pc.saturated["thrust"]
    assert pc.integral[2] == 0.0


def test_integral_is_bounded():
    pc = PositionController(P, PositionGains(integral_limit=0.01))
    for _ in range(100):
        pc(state(pos=(0.0, 0.0, -9.9)), ref(), DT)
    assert pc.integral[2] == pytest.approx(0.01)
    pc.reset()
    assert pc.integral == [0.0, 0.0, 0.0]


# -- bad input --------------------------------------------------------------------------------


@pytest.mark.parametrize("field", ["position", "velocity", "euler", "rates"])
def test_nan_state_raises_naming_the_field(field):
    kw = {"pos": (0.0, 0.0, -10.0), "vel": (0.0, 0.0, 0.0), "euler": (0.0, 0.0, 0.0), "rates": (0.0, 0.0, 0.0)}
    key = {"position": "pos", "velocity": "vel", "euler": "euler", "rates": "rates"}[field]
    kw[key] = (0.0, math.nan, 0.0)
    s = state(**kw)
    pc = PositionController(P)
    if field == "rates":  # the outer loop does not read rates; the cascade checks them
        pc(s, ref(), DT)
        return
    with pytest.raises(ValueError, match=f"VehicleState.{field}"):
        pc(s, ref(), DT)


def test_nan_reference_and_bad_dt_raise():
    pc = PositionController(P)
    with pytest.raises(ValueError, match="PositionReference.position"):
        pc(state(), ref(pos=(math.nan, 0.0, 0.0)), DT)
    with pytest.raises(ValueError, match="PositionReference.yaw"):
        pc(state(), ref(yaw=math.inf), DT)
    with pytest.raises(ValueError, match="dt"):
        pc(state(), ref(), 0.0)


def test_wrong_shapes_raise():
    with pytest.raises(ValueError, match=r"VehicleState.position must be 3 numbers"):
        PositionController(P)(state(pos=(0.0, 0.0)), ref(), DT)
    with pytest.raises(ValueError, match=r"PositionReference.acceleration must be 3 numbers"):
        PositionController(P)(state(), ref(acceleration=np.zeros((3, 1))), DT)
    with pytest.raises(ValueError, match="v_max"):
        PositionGains(v_max=(2.0, 2.0))
    with pytest.raises(ValueError, match="tilt_max"):
        PositionGains(tilt_max=2.0)


def test_unhoverable_vehicle_is_refused():
    with pytest.raises(ValueError, match="omega_max"):
        PositionController(NominalParams(omega_max=100.0))
