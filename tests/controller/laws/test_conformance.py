"""Every AttitudeController implementation through the same checks (backstepping, ANFIS when
its trained systems are installed), and the cascade around any of them."""

from __future__ import annotations

import math

import numpy as np
import pytest

from quadcosim.controller.laws.kinematics import body_rates
from quadcosim.controller.laws.cascade import Cascade, inner_loops, make_cascade
from quadcosim.controller.laws.params import NominalParams
from quadcosim.controller.laws.position import PositionController
from quadcosim.controller.laws.types import AttitudeController, AttitudeReference, PositionReference, VehicleState

P = NominalParams()
DT = 0.004
LOOPS = inner_loops()
#: Largest moment controls the rotors can give [N, N, N·m]: a scale for "small".
AUTHORITY = (P.b * P.omega_max**2, P.b * P.omega_max**2, 2 * P.d * P.omega_max**2)


@pytest.fixture(params=sorted(LOOPS))
def inner(request) -> AttitudeController:
    return LOOPS[request.param](P)


def make_state(euler=(0.0, 0.0, 0.0), deuler=(0.0, 0.0, 0.0)) -> VehicleState:
    pqr = body_rates(euler[0], euler[1], *deuler)
    return VehicleState(0.0, np.array([0.0, 0.0, -10.0]), np.zeros(3), np.array(euler, float), np.array(pqr))


def test_backstepping_is_always_available():
    assert "backstepping" in LOOPS


def test_implements_the_protocol(inner):
    assert callable(getattr(inner, "reset", None))
    out = inner(make_state(), AttitudeReference(np.zeros(3)), DT)
    assert len(out) == 3 and all(isinstance(u, float) and math.isfinite(u) for u in out)


def test_zero_error_gives_near_zero_moments(inner):
    out = inner(make_state((0.0, 0.0, 0.7)), AttitudeReference(np.array([0.0, 0.0, 0.7])), DT)
    for u, a in zip(out, AUTHORITY):
        assert abs(u) <= 0.01 * a


@pytest.mark.parametrize("channel", [0, 1, 2])
def test_each_channel_pushes_towards_its_reference(inner, channel):
    for sign in (1.0, -1.0):
        target = np.zeros(3)
        target[channel] = sign * 0.1
        out = inner(make_state(), AttitudeReference(target), DT)
        assert out[channel] * sign > 0.0
        # and damps a rate in the same channel
        rate = np.zeros(3)
        rate[channel] = sign * 1.0
        out = inner(make_state(deuler=tuple(rate)), AttitudeReference(np.zeros(3)), DT)
        assert out[channel] * sign < 0.0


def test_deterministic_and_reset(inner):
    s, r = make_state((0.05, -0.02, 0.1), (0.1, 0.2, -0.1)), AttitudeReference(np.array([0.1, 0.0, 0.0]))
    first = inner(s, r, DT)
    inner(make_state((0.3, 0.3, 0.3)), AttitudeReference(np.zeros(3)), DT)
    inner.reset()
    assert inner(s, r, DT) == pytest.approx(first, rel=1e-12, abs=1e-15)


@pytest.mark.parametrize("field", ["euler", "rates"])
def test_nan_state_raises_naming_the_field(inner, field):
    vec = {"euler": np.zeros(3), "rates": np.zeros(3)}
    vec[field] = np.array([0.0, 0.0, math.nan])
    s = VehicleState(0.0, np.zeros(3), np.zeros(3), vec["euler"], vec["rates"])
    with pytest.raises(ValueError, match=f"VehicleState.{field}"):
        inner(s, AttitudeReference(np.zeros(3)), DT)


def test_bad_reference_and_dt_raise(inner):
    with pytest.raises(ValueError, match="AttitudeReference"):
        inner(make_state(), AttitudeReference(np.array([math.nan, 0.0, 0.0])), DT)
    with pytest.raises(ValueError, match="dt"):
        inner(make_state(), AttitudeReference(np.zeros(3)), 0.0)
    with pytest.raises(ValueError):
        inner(make_state(), AttitudeReference(np.zeros(2)), DT)


# -- the cascade around any inner loop ----------------------------------------------------------


def test_cascade_hover_and_output(inner):
    c = Cascade(P, PositionController(P), inner)
    out = c.step(make_state(), PositionReference(np.array([0.0, 0.0, -10.0])), DT)
    assert out.commands.U1 == pytest.approx(P.m * P.g)
    assert out.omega.shape == (4,)
    assert np.allclose(out.omega, P.hover_omega, rtol=0.01)
    assert np.allclose(out.attitude_ref.euler, 0.0)
    assert not out.mixer.any_clipped


@pytest.mark.parametrize("field", ["position", "velocity", "euler", "rates"])
def test_cascade_nan_state_raises_naming_the_field(inner, field):
    vecs = {f: np.zeros(3) for f in ("position", "velocity", "euler", "rates")}
    vecs[field] = np.array([math.nan, 0.0, 0.0])
    s = VehicleState(0.0, vecs["position"], vecs["velocity"], vecs["euler"], vecs["rates"])
    c = Cascade(P, PositionController(P), inner)
    with pytest.raises(ValueError, match=f"VehicleState.{field}"):
        c.step(s, PositionReference(np.zeros(3)), DT)


def test_cascade_feeds_the_gyroscopic_estimate():
    c = make_cascade()
    out = c.step(make_state(), PositionReference(np.array([0.0, 0.0, -10.0]), yaw=0.5), DT)
    w = out.omega
    assert c.attitude.omega_r == pytest.approx(w[1] + w[3] - w[0] - w[2])
    assert c.attitude.omega_r > 0.0  # yawing clockwise speeds up the counter-clockwise pair


@pytest.mark.parametrize("bad", [0, -1, 1.5, True])
def test_cascade_rejects_bad_outer_divisor(bad):
    with pytest.raises(ValueError, match="outer_divisor"):
        make_cascade(outer_divisor=bad)
