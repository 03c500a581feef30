"""Inner loop: Bouabdallah's backstepping attitude law gives its designed error dynamics."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from quadcosim.controller.laws.attitude import (
    AttitudeGains,
    BacksteppingAttitude,
    attitude_errors,
)
from quadcosim.controller.laws.kinematics import body_rates, euler_rates
from quadcosim.controller.laws.backstepping import ReducedModel
from quadcosim.controller.laws.params import NominalParams
from quadcosim.controller.laws.types import AttitudeReference, VehicleState

P = NominalParams()
DT = 0.004
angles = st.floats(-0.6, 0.6)
rates = st.floats(-2.0, 2.0)


def make_state(euler, deuler) -> VehicleState:
    """A state whose Euler rates are ``deuler`` (body rates from the inverse kinematics)."""
    pqr = body_rates(euler[0], euler[1], *deuler)
    return VehicleState(0.0, np.zeros(3), np.zeros(3), np.array(euler, float), np.array(pqr))


def test_reduced_model_coefficients_follow_the_corrected_eq51():
    m = ReducedModel.from_params(P)
    assert m.b1 == pytest.approx(P.l / P.Ixx) and m.b2 == pytest.approx(P.l / P.Iyy)
    assert m.b3 == pytest.approx(1.0 / P.Izz)
    assert m.a1 == pytest.approx((P.Iyy - P.Izz) / P.Ixx) and m.a5 == 0.0
    assert m.a2 == pytest.approx(P.Jr / P.Ixx) and m.a4 == pytest.approx(P.Jr / P.Iyy)


@settings(max_examples=200, deadline=None)
@given(
    st.tuples(angles, angles, st.floats(-3.0, 3.0)),
    st.tuples(rates, rates, rates),
    st.tuples(angles, angles, st.floats(-3.0, 3.0)),
    st.tuples(rates, rates, rates),
    st.floats(-200.0, 200.0),
)
def test_law_on_the_reduced_model_gives_the_designed_error_dynamics(euler, deuler, ref_e, ref_r, omega_r):
    """ż_odd = −α·z_odd − z_even and ż_even = z_odd − α'·z_even, channel by channel, exactly."""
    gains = AttitudeGains(alpha1=9.0, alpha2=11.0, alpha3=8.0, alpha4=13.0, alpha5=4.0, alpha6=6.0)
    ctrl = BacksteppingAttitude(P, gains)
    ctrl.omega_r = omega_r
    s = make_state(euler, deuler)
    r = AttitudeReference(np.array(ref_e), np.array(ref_r))
    u = ctrl(s, r, DT)
    acc = ctrl.model.accelerations(deuler, u, omega_r)  # the plant the law was designed for
    z = attitude_errors(s, r, gains)
    alphas = [(gains.alpha1, gains.alpha2), (gains.alpha3, gains.alpha4), (gains.alpha5, gains.alpha6)]
    for ch, (a_odd, a_even) in enumerate(alphas):
        z_odd, z_even = z[2 * ch], z[2 * ch + 1]
        dz_odd = ref_r[ch] - deuler[ch]  # reference rates are constant: reference accelerations 0
        dz_even = acc[ch] - a_odd * dz_odd
        assert dz_odd == pytest.approx(-a_odd * z_odd - z_even, abs=1e-9)
        assert dz_even == pytest.approx(z_odd - a_even * z_even, rel=1e-9, abs=1e-8)


def test_zero_error_gives_zero_moments_and_signs_are_right():
    ctrl = BacksteppingAttitude(P)
    s = make_state((0.0, 0.0, 0.3), (0.0, 0.0, 0.0))
    assert ctrl(s, AttitudeReference(np.array([0.0, 0.0, 0.3])), DT) == pytest.approx((0.0, 0.0, 0.0), abs=1e-15)
    u2, u3, u4 = ctrl(s, AttitudeReference(np.array([0.1, 0.1, 0.4])), DT)
    assert u2 > 0 and u3 > 0 and u4 > 0  # roll right, nose up, yaw clockwise seen from above
    # Exact value for a pure roll error from rest: U2 = (1 + α1·α2... ) form: (z1 − α1²z1 − α2·(−α1 z1))/b1
    g = ctrl.gains
    z1 = 0.1
    expected = (z1 - g.alpha1 * (-g.alpha1 * z1 + g.alpha1 * z1) - g.alpha2 * (-g.alpha1 * z1)) / ctrl.model.b1
    assert u2 == pytest.approx(expected)
    assert u2 == pytest.approx((1.0 + g.alpha1 * g.alpha2) * z1 * P.Ixx / P.l)


def test_yaw_error_is_wrapped():
    ctrl = BacksteppingAttitude(P)
    s = make_state((0.0, 0.0, math.pi - 0.05), (0.0, 0.0, 0.0))
    _, _, u4 = ctrl(s, AttitudeReference(np.array([0.0, 0.0, -math.pi + 0.05])), DT)
    _, _, u4_direct = ctrl(make_state((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)), AttitudeReference(np.array([0.0, 0.0, 0.1])), DT)
    assert u4 == pytest.approx(u4_direct)  # +0.1 rad the short way, not −2π + 0.1


def test_gyroscopic_compensation_uses_the_estimate_with_the_right_sign():
    on, off = BacksteppingAttitude(P), BacksteppingAttitude(P, gyro_compensation=False)
    on.omega_r = off.omega_r = 100.0
    s = make_state((0.0, 0.0, 0.0), (0.5, 0.5, 0.0))
    r = AttitudeReference(np.zeros(3))
    du2 = on(s, r, DT)[0] - off(s, r, DT)[0]
    du3 = on(s, r, DT)[1] - off(s, r, DT)[1]
    assert du2 == pytest.approx(-P.Jr * 0.5 * 100.0 / P.l)  # cancels +Jr·θ̇·Ω_r of the roll line
    assert du3 == pytest.approx(+P.Jr * 0.5 * 100.0 / P.l)  # pitch line carries −Jr·φ̇·Ω_r
    on.reset()
    assert on.omega_r == 0.0


def test_euler_and_body_rate_conversions_are_inverse():
    for phi, theta in ((0.3, -0.4), (-0.7, 0.2)):
        er = euler_rates(phi, theta, *body_rates(phi, theta, 0.1, -0.2, 0.3))
        assert er == pytest.approx((0.1, -0.2, 0.3))
        s = VehicleState(0.0, np.zeros(3), np.zeros(3), np.array([phi, theta, 0.0]), np.array(body_rates(phi, theta, 0.1, -0.2, 0.3)))
        assert np.allclose(s.euler_rates(), (0.1, -0.2, 0.3))


def test_bad_input_raises_clearly():
    ctrl = BacksteppingAttitude(P)
    good = make_state((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    bad = VehicleState(0.0, np.zeros(3), np.zeros(3), np.array([0.0, math.nan, 0.0]), np.zeros(3))
    with pytest.raises(ValueError, match="VehicleState.euler"):
        ctrl(bad, AttitudeReference(np.zeros(3)), DT)
    with pytest.raises(ValueError, match="AttitudeReference"):
        ctrl(good, AttitudeReference(np.array([math.inf, 0.0, 0.0])), DT)
    with pytest.raises(ValueError, match="dt"):
        ctrl(good, AttitudeReference(np.zeros(3)), -1.0)
    with pytest.raises(ValueError, match="alpha3"):
        AttitudeGains(alpha3=0.0)
    with pytest.raises(ValueError, match=r"AttitudeReference.euler must be 3 numbers"):
        ctrl(good, AttitudeReference(np.zeros(4)), DT)
    with pytest.raises(ValueError, match=r"VehicleState.rates must be 3 numbers"):
        ctrl(VehicleState(0.0, np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(2)), AttitudeReference(np.zeros(3)), DT)
