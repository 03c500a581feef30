"""Mixer: exact inverse of DESIGN.md's mixer, and the saturation priority thrust > roll/pitch > yaw."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from quadcosim.controller.laws.mixer import forward, mix, residual_speed
from quadcosim.controller.laws.params import NominalParams

P = NominalParams()
W = P.omega_max**2


def test_hover_gives_equal_rotor_speeds_at_hover_omega():
    out = mix(P.m * P.g, 0.0, 0.0, 0.0, P)
    assert np.allclose(out.omega, P.hover_omega, rtol=1e-12)
    assert not out.any_clipped


def test_forward_mixer_matches_design_formulas():
    omega = np.array([300.0, 310.0, 320.0, 330.0])
    c = forward(omega, P)
    w = omega**2
    assert c.U1 == pytest.approx(P.b * w.sum())
    assert c.U2 == pytest.approx(P.b * (w[3] - w[1]))  # rotor 4 (left) up rolls right: +U2
    assert c.U3 == pytest.approx(P.b * (w[0] - w[2]))  # rotor 1 (front) up pitches nose up: +U3
    assert c.U4 == pytest.approx(P.d * (w[1] + w[3] - w[0] - w[2]))
    assert residual_speed(omega) == pytest.approx(310 + 330 - 300 - 320)


@settings(max_examples=200, deadline=None)
@given(
    st.floats(200.0, 580.0), st.floats(200.0, 580.0), st.floats(200.0, 580.0), st.floats(200.0, 580.0)
)
def test_round_trip_inside_limits(o1, o2, o3, o4):
    omega = np.array([o1, o2, o3, o4])
    c = forward(omega, P)
    out = mix(c.U1, c.U2, c.U3, c.U4, P)
    assert not out.any_clipped
    assert np.allclose(out.omega, omega, rtol=1e-9, atol=1e-7)
    assert np.allclose(out.achieved.as_array(), c.as_array(), rtol=1e-9, atol=1e-12)


def test_yaw_is_given_up_before_roll_and_pitch():
    # Hover thrust, moderate roll and pitch, far too much yaw.
    u1, u2, u3 = P.m * P.g, 0.3, -0.2
    out = mix(u1, u2, u3, 1.0, P)
    assert out.yaw_clipped and not (out.thrust_clipped or out.roll_clipped or out.pitch_clipped)
    a = out.achieved
    assert (a.U1, a.U2, a.U3) == pytest.approx((u1, u2, u3), rel=1e-9)
    assert 0.0 < a.U4 < 1.0
    # The yaw that was kept is the most that fits: one rotor sits at a limit.
    assert np.isclose(out.omega, 0.0, atol=1e-6).any() or np.isclose(out.omega, P.omega_max, rtol=1e-9).any()
    assert np.allclose(forward(out.omega, P).as_array(), a.as_array(), rtol=1e-9, atol=1e-12)


def test_roll_and_pitch_beyond_any_yaw_are_scaled_together_keeping_thrust():
    # With yaw free, rotor pairs (2, 4) and (1, 3) share the thrust: |U2| + |U3| ≤ U1 is the
    # most they can give. Beyond it both are scaled by one factor k (the tilt axis is kept).
    u1 = P.m * P.g
    out = mix(u1, 10.0, 0.1, 0.0, P)
    assert out.roll_clipped and out.pitch_clipped and not out.thrust_clipped
    k = u1 / 10.1
    a = out.achieved
    assert a.U1 == pytest.approx(u1)
    assert a.U2 == pytest.approx(10.0 * k)
    assert a.U3 == pytest.approx(0.1 * k)
    assert out.omega[1] == pytest.approx(0.0, abs=1e-6)  # rotor 2 stopped
    assert out.omega[2] == pytest.approx(0.0, abs=1e-6)  # rotor 3 stopped


def test_thrust_clamped_to_rotor_limits_and_speeds_in_range():
    out = mix(100.0, 0.0, 0.0, 0.0, P)
    assert out.thrust_clipped
    assert np.allclose(out.omega, P.omega_max)
    out = mix(-3.0, 0.1, 0.1, 0.01, P)
    assert out.thrust_clipped and np.allclose(out.omega, 0.0)


@settings(max_examples=300, deadline=None)
@given(st.floats(-5, 60), st.floats(-20, 20), st.floats(-20, 20), st.floats(-1, 1))
def test_any_request_gives_speeds_in_range_and_consistent_achieved(u1, u2, u3, u4):
    out = mix(u1, u2, u3, u4, P)
    assert np.all(out.omega >= 0.0) and np.all(out.omega <= P.omega_max * (1 + 1e-12))
    assert np.allclose(forward(out.omega, P).as_array(), out.achieved.as_array(), rtol=1e-7, atol=1e-9)
    # The thrust kept is the request clamped to what four rotors give.
    assert out.achieved.U1 == pytest.approx(min(max(u1, 0.0), 4 * P.b * W), rel=1e-9, abs=1e-12)


@pytest.mark.parametrize("bad", [(math.nan, 0, 0, 0), (5, math.inf, 0, 0), (5, 0, 0, -math.inf)])
def test_non_finite_request_raises_naming_the_control(bad):
    with pytest.raises(ValueError, match=r"U[1-4]"):
        mix(*bad, P)


def test_forward_rejects_wrong_shape():
    with pytest.raises(ValueError, match=r"shape \(4,\)"):
        forward(np.ones(3), P)


def test_roll_beyond_the_zero_yaw_margin_is_kept_by_giving_up_yaw():
    # |R| = 0.75·S does not fit with Y = 0 (rotor 2 would need w2 < 0), but it does with
    # Y ≥ 2|R| − S = S/2: roll has priority, so the mixer applies that yaw instead of 0.
    u1 = P.m * P.g
    u2 = 0.75 * u1
    out = mix(u1, u2, 0.0, 0.0, P)
    assert out.yaw_clipped and not (out.thrust_clipped or out.roll_clipped or out.pitch_clipped)
    assert out.achieved.U2 == pytest.approx(u2)
    assert out.achieved.U4 == pytest.approx(P.d * 0.5 * u1 / P.b)
    assert out.omega[1] == pytest.approx(0.0, abs=1e-6)
