"""Lyapunov checks: the backstepping V = ½Σz² along closed-loop attitude trajectories, and the
paper's eq. 57 V = ¼Σx⁴ for the feedback-linearised rate subsystem of eqs. 54–56."""

from __future__ import annotations

import numpy as np
import pytest

from quadcosim.flight.closed_loop import fly
from quadcosim.controller.laws.attitude import AttitudeGains, BacksteppingAttitude, attitude_errors, attitude_lyapunov
from quadcosim.controller.laws.backstepping import ReducedModel, quartic_lyapunov, rate_feedback
from quadcosim.controller.laws.cascade import Cascade
from quadcosim.controller.laws.kinematics import body_rates
from quadcosim.controller.laws.params import NominalParams
from quadcosim.controller.laws.types import AttitudeReference, PositionReference, VehicleState

P = NominalParams()
DT = 0.004


def _state(y: np.ndarray) -> VehicleState:
    phi, theta, psi, dphi, dtheta, dpsi = y
    return VehicleState(0.0, np.zeros(3), np.zeros(3), np.array([phi, theta, psi]), np.array(body_rates(phi, theta, dphi, dtheta, dpsi)))


def _rk4(f, y, h):
    k1 = f(y)
    k2 = f(y + 0.5 * h * k1)
    k3 = f(y + 0.5 * h * k2)
    k4 = f(y + h * k3)
    return y + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


@pytest.mark.parametrize(
    "y0,target",
    [
        ((0.4, -0.3, 0.5, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
        ((0.0, 0.0, 0.0, 2.0, -1.5, 1.0), (0.2, 0.1, -0.3)),
        ((-0.5, 0.5, 3.0, -1.0, 1.0, -0.5), (0.1, -0.2, -3.0)),  # yaw error across ±π
    ],
)
def test_backstepping_lyapunov_decreases_on_the_reduced_model(y0, target):
    """Continuous closed loop (law evaluated at every RK4 stage): V̇ = −Σα·z² < 0 along it."""
    gains = AttitudeGains()
    ctrl = BacksteppingAttitude(P, gains)
    ctrl.omega_r = 50.0
    model = ctrl.model
    ref = AttitudeReference(np.array(target))
    alphas = np.array([gains.alpha1, gains.alpha2, gains.alpha3, gains.alpha4, gains.alpha5, gains.alpha6])

    def f(y):
        u = ctrl(_state(y), ref, DT)
        return np.array([y[3], y[4], y[5], *model.accelerations(tuple(y[3:]), u, 50.0)])

    y = np.array(y0, float)
    h = 1e-3
    v = [attitude_lyapunov(attitude_errors(_state(y), ref, gains))]
    for _ in range(2000):
        z = np.array(attitude_errors(_state(y), ref, gains))
        y_next = _rk4(f, y, h)
        v_next = attitude_lyapunov(attitude_errors(_state(y_next), ref, gains))
        # Finite-difference V̇ equals the designed −Σα_i·z_i² (to the step's truncation error).
        v_dot_design = -float(np.sum(alphas * z * z))
        assert (v_next - v[-1]) / h == pytest.approx(v_dot_design, rel=0.05, abs=1e-9)
        v.append(v_next)
        y = y_next
    v = np.array(v)
    assert np.all(np.diff(v) < 0) or v[-1] < 1e-20
    assert v[-1] < 1e-6 * v[0]


@pytest.mark.parametrize("betas", [(-2.0, -3.0, -1.5), (-10.0, -10.0, -10.0)])
@pytest.mark.parametrize("x0", [(1.5, -2.0, 0.8), (-0.3, 0.2, -3.0)])
def test_eq57_lyapunov_decreases_for_the_linearised_rate_subsystem(betas, x0):
    """Eqs. 52–56 with the feedback of eq. 55 (η* = 0, β < 0): ẋ = β·x, and V = ¼Σx⁴ has
    V̇ = Σx³ẋ = Σβ·x⁴ < 0 (eq. 58 as corrected: the derivative of ¼x⁴ is x³ẋ)."""
    model = ReducedModel.from_params(P)  # Ixx = Iyy: a1 = −a3, a5 = 0, the case of eq. 58

    def f(x):
        u = rate_feedback(tuple(x), betas, model)
        return np.array(model.accelerations(tuple(x), u, 0.0))  # eq. 53: no gyroscopic term

    x = np.array(x0, float)
    h = 1e-3
    v_prev = quartic_lyapunov(tuple(x))
    for k in range(1, 1501):
        v_dot = float(np.sum(x**3 * f(x)))
        assert v_dot == pytest.approx(float(np.sum(np.array(betas) * x**4)), rel=1e-9, abs=1e-15)
        assert v_dot < 0.0
        x = _rk4(f, x, h)
        v = quartic_lyapunov(tuple(x))
        assert v < v_prev
        v_prev = v
    assert np.allclose(x, np.array(x0) * np.exp(np.array(betas) * 1.5), rtol=1e-6, atol=1e-12)  # ẋ = βx exactly


def test_eq57_with_gyroscopic_terms_cancelled_still_decreases():
    model = ReducedModel.from_params(P)
    betas = (-4.0, -4.0, -4.0)
    omega_r = 150.0
    x = np.array([2.0, -2.0, 1.0])
    v_prev = quartic_lyapunov(tuple(x))
    for _ in range(500):
        u = rate_feedback(tuple(x), betas, model, omega_r)
        x = _rk4(lambda s: np.array(model.accelerations(tuple(s), rate_feedback(tuple(s), betas, model, omega_r), omega_r)), x, 1e-3)
        v = quartic_lyapunov(tuple(x))
        assert v < v_prev
        v_prev = v
    assert u is not None


class _HoldAttitude:
    """Outer loop stand-in: hover thrust and a fixed attitude reference (attitude step tests)."""

    def __init__(self, params: NominalParams, euler):
        self.params, self.euler = params, np.array(euler, float)

    def reset(self) -> None:
        pass

    def __call__(self, state, ref, dt):
        phi, theta, _ = state.euler
        return self.params.m * self.params.g / (np.cos(phi) * np.cos(theta)), AttitudeReference(self.euler)


def test_backstepping_lyapunov_decreases_on_the_fmu():
    """On the real plant (motor lag, full rigid body, rotor aerodynamics) recovering level
    attitude from a tilted, rotating start: V = ½Σz², sampled every 20 ms, decreases at every
    sample until it is 1e-4 of its start. (Holding a tilt instead lets the plant's
    speed-dependent hub-force moments grow, which a static law cannot reject: V would then
    settle at a small non-zero value.)"""
    gains = AttitudeGains()
    cascade = Cascade(P, _HoldAttitude(P, (0.0, 0.0, 0.0)), BacksteppingAttitude(P, gains))
    initial = {"phi0": 0.35, "theta0": -0.25, "psi0": 0.4, "p0": 1.0, "q0": -0.5, "r0": 0.3}
    log = fly(cascade, lambda t: PositionReference(np.zeros(3)), 1.5, dt=DT, initial=initial)
    ref = AttitudeReference(np.zeros(3))
    v = np.array([
        attitude_lyapunov(attitude_errors(VehicleState(0.0, row[0:3], row[3:6], row[6:9], row[9:12]), ref, gains))
        for row in log["state"]
    ])
    sampled = v[::5]
    above = sampled[sampled > 1e-4 * v[0]]
    assert len(above) > 10
    assert np.all(np.diff(above) < 0.0), np.round(above, 8)
    assert v[-1] < 1e-4 * v[0]
