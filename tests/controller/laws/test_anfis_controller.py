"""The ANFIS inner loop: error conventions, units, limits, bad input, the shipped default."""

from __future__ import annotations

import math

import numpy as np
import pytest

from quadcosim.controller.laws import anfis as A
from quadcosim.controller.laws.anfis_controller import AnfisAttitudeController, default_paths, wrap_pi
from quadcosim.controller.laws.params import NominalParams
from quadcosim.controller.laws.types import AttitudeReference, VehicleState

# A PD law per channel (U = −kp·e − kd·ė): a first-order Sugeno system represents it exactly.
GAINS = {"roll": (3.9, 0.64), "pitch": (3.5, 0.6), "yaw": (0.16, 0.06)}


def _pd_model(kp: float, kd: float) -> A.AnfisModel:
    rng = np.random.default_rng(0)
    x = rng.uniform(-1, 1, (200, 2)) * [0.6, 4.0]
    return A.train(x, -kp * x[:, 0] - kd * x[:, 1], epochs=1).best_train


@pytest.fixture(scope="module")
def pd_controller() -> AnfisAttitudeController:
    return AnfisAttitudeController(NominalParams(), [_pd_model(*GAINS[c]) for c in ("roll", "pitch", "yaw")])


def _state(euler=(0.0, 0.0, 0.0), rates=(0.0, 0.0, 0.0)) -> VehicleState:
    return VehicleState(0.0, np.zeros(3), np.zeros(3), np.array(euler, float), np.array(rates, float))


def test_outputs_are_the_learned_law_with_error_angle_minus_desired(pd_controller):
    # Level attitude, body rates = Euler rates: e = angle − desired, ė = rate − desired rate.
    st = _state((0.1, -0.05, 0.2), (0.3, -0.2, 0.1))
    ref = AttitudeReference(np.array([0.15, 0.05, 0.0]), np.array([0.0, 0.0, 0.05]))
    u2, u3, u4 = pd_controller(st, ref, 0.004)
    rates = st.euler_rates()
    e = st.euler - ref.euler
    ed = rates - ref.euler_rates
    assert u2 == pytest.approx(-3.9 * e[0] - 0.64 * ed[0], abs=1e-9)
    assert u3 == pytest.approx(-3.5 * e[1] - 0.6 * ed[1], abs=1e-9)
    assert u4 == pytest.approx(-0.16 * e[2] - 0.06 * ed[2], abs=1e-9)


def test_yaw_error_is_wrapped(pd_controller):
    st = _state((0.0, 0.0, math.pi - 0.01))
    ref = AttitudeReference(np.array([0.0, 0.0, -math.pi + 0.01]))
    _, _, u4 = pd_controller(st, ref, 0.004)
    assert u4 == pytest.approx(-0.16 * (-0.02), abs=1e-9)  # e = −0.02 rad, not 2π − 0.02
    assert wrap_pi(3 * math.pi / 2) == pytest.approx(-math.pi / 2)


def test_outputs_clamped_to_what_rotors_can_give_and_counted():
    big = _pd_model(1000.0, 0.0)
    ctl = AnfisAttitudeController(NominalParams(), [big, big, big])
    p = NominalParams()
    u2, u3, u4 = ctl(_state((0.5, -0.5, 0.5)), AttitudeReference(np.zeros(3)), 0.004)
    assert (u2, u3, u4) == (-p.b * p.omega_max**2, p.b * p.omega_max**2, -2 * p.d * p.omega_max**2)
    assert ctl.clamped == 3
    ctl.reset()
    assert ctl.clamped == 0


def test_bad_input_raises(pd_controller):
    ref = AttitudeReference(np.zeros(3))
    with pytest.raises(ValueError, match="VehicleState.rates"):
        pd_controller(_state(rates=(0.0, math.nan, 0.0)), ref, 0.004)
    with pytest.raises(ValueError, match="AttitudeReference"):
        pd_controller(_state(), AttitudeReference(np.array([0.0, math.inf, 0.0])), 0.004)
    with pytest.raises(ValueError, match="dt"):
        pd_controller(_state(), ref, 0.0)
    with pytest.raises(ValueError, match="three"):
        AnfisAttitudeController(NominalParams(), [_pd_model(1.0, 1.0)])


def test_missing_default_names_the_command(tmp_path):
    with pytest.raises(FileNotFoundError, match="quadcosim train-anfis"):
        AnfisAttitudeController(data_dir=tmp_path)


def test_shipped_default_restores_level_attitude():
    for path in default_paths():
        assert path.exists() and path.with_suffix(".fis").exists()
    ctl = AnfisAttitudeController()
    ref = AttitudeReference(np.zeros(3))
    # Rolled right / pitched up / yawed right of the reference: the moments push back.
    u2, _, _ = ctl(_state((0.2, 0.0, 0.0)), ref, 0.004)
    _, u3, _ = ctl(_state((0.0, 0.2, 0.0)), ref, 0.004)
    _, _, u4 = ctl(_state((0.0, 0.0, 0.2)), ref, 0.004)
    assert u2 < 0.0 and u3 < 0.0 and u4 < 0.0
    # Rolling right at 1 rad/s while level: damping opposes the rate.
    u2, u3, u4 = ctl(_state(rates=(1.0, 0.0, 0.0)), ref, 0.004)
    assert u2 < 0.0
    # Level and at rest on the reference: (nearly) no moment.
    u2, u3, u4 = ctl(_state(), ref, 0.004)
    assert abs(u2) < 0.02 and abs(u3) < 0.02 and abs(u4) < 2e-3
