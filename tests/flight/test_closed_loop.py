"""Closed-loop step responses on the real FMU, for every inner loop, and the harness itself.

Stated bounds (OS4 defaults, dt = 4 ms, default gains, velocity limit 2 m/s):

* altitude step 1 m up: overshoot ≤ 0.15 m, within ±5 cm of the target from 6 s on;
* descent of 5 m (velocity-limited): |v_z| ≤ 2.05 m/s, overshoot ≤ 0.25 m, within ±6 cm
  from 7 s on and ±3 cm at 9 s (the integral's slow pole at −k2/k1 = −0.3 /s sets the tail);
* x and y steps of 5 m (velocity-limited): |v| ≤ 2.05 m/s on the axis, overshoot ≤ 0.25 m,
  within ±10 cm from 6 s on, cross-axis and altitude deviation ≤ 10 cm, tilt ≤ 30°;
* attitude step (hover thrust, fixed attitude reference (0.15, −0.1, 0.3) rad): roll and
  pitch within 10 % of their step from 0.5 s on, yaw from 1.2 s on; overshoot ≤ 20 % of the step.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from quadcosim.flight.closed_loop import COMMAND_NAMES, REF_NAMES, STATE_NAMES, fly, vehicle_parameters
from quadcosim.controller.laws.cascade import Cascade, inner_loops, make_cascade
from quadcosim.controller.laws.params import NominalParams
from quadcosim.controller.laws.position import PositionController
from quadcosim.controller.laws.types import AttitudeReference, PositionReference

P = NominalParams()
LOOPS = inner_loops()
HOVER = np.array([0.0, 0.0, -10.0])


@pytest.fixture(params=sorted(LOOPS))
def cascade(request) -> Cascade:
    return Cascade(P, PositionController(P), LOOPS[request.param](P))


def _step(target):
    target = np.asarray(target, float)
    return lambda t: PositionReference(target)


def test_altitude_step_up(cascade):
    log = fly(cascade, _step([0.0, 0.0, -11.0]), 8.0)
    z, t = log["state"][:, 2], log["t"]
    assert -11.0 - z.min() <= 0.15  # overshoot above the target
    assert np.all(np.abs(z[t >= 6.0] + 11.0) <= 0.05)
    assert np.all(log["state"][:, 6:8] == pytest.approx(0.0, abs=0.02))


def test_descent_respects_the_velocity_limit(cascade):
    log = fly(cascade, _step([0.0, 0.0, -5.0]), 9.0)
    z, vz, t = log["state"][:, 2], log["state"][:, 5], log["t"]
    assert np.max(np.abs(vz)) <= 2.05
    assert np.max(np.abs(vz)) >= 1.0  # it did fly at speed
    assert z.max() + 5.0 <= 0.25
    assert np.all(np.abs(z[t >= 7.0] + 5.0) <= 0.06)
    assert abs(z[-1] + 5.0) <= 0.03


@pytest.mark.parametrize("axis", [0, 1])
def test_horizontal_step_respects_velocity_and_tilt_limits(cascade, axis):
    target = HOVER.copy()
    target[axis] = 5.0
    log = fly(cascade, _step(target), 8.0)
    s, t = log["state"], log["t"]
    pos, vel = s[:, axis], s[:, 3 + axis]
    other = 1 - axis
    assert np.max(np.abs(vel)) <= 2.05
    assert pos.max() - 5.0 <= 0.25
    assert np.all(np.abs(pos[t >= 6.0] - 5.0) <= 0.10)
    assert np.max(np.abs(s[:, other])) <= 0.10
    assert np.max(np.abs(s[:, 2] + 10.0)) <= 0.10
    tilt = np.arccos(np.cos(s[:, 6]) * np.cos(s[:, 7]))
    assert np.max(tilt) <= math.radians(30.0) + 0.02


class HoldAttitude:
    """Outer-loop stand-in: hover thrust for the measured tilt and a fixed attitude reference."""

    def __init__(self, params: NominalParams, euler) -> None:
        self.params, self.euler = params, np.array(euler, float)

    def reset(self) -> None:
        pass

    def __call__(self, state, ref, dt):
        phi, theta, _ = state.euler
        return self.params.m * self.params.g / (math.cos(phi) * math.cos(theta)), AttitudeReference(self.euler)


@pytest.mark.parametrize("name", sorted(LOOPS))
def test_attitude_step(name):
    target = np.array([0.15, -0.1, 0.3])
    c = Cascade(P, HoldAttitude(P, target), LOOPS[name](P))
    log = fly(c, _step(HOVER), 1.5)
    ang, t = log["state"][:, 6:9], log["t"]
    for k, t_settle in ((0, 0.5), (1, 0.5), (2, 1.2)):
        late = ang[t >= t_settle, k]
        assert np.all(np.abs(late - target[k]) <= 0.1 * abs(target[k])), (k, late)
        assert np.max(ang[:, k] * np.sign(target[k])) <= 1.2 * abs(target[k])


# -- the harness --------------------------------------------------------------------------------


def test_fly_records_every_step_with_named_columns():
    log = fly(make_cascade(), _step(HOVER), 0.2)
    n = 50
    assert log["t"].shape == (n,) and log["t"][1] == pytest.approx(0.004)
    assert log["state"].shape == (n, len(STATE_NAMES))
    assert log["refs"].shape == (n, len(REF_NAMES))
    assert log["commands"].shape == (n, len(COMMAND_NAMES))
    assert log["clipped"].shape == (n, 4) and log["clipped"].dtype == bool
    # Starting in hover at the target: hover thrust, equal rotor speeds, no motion.
    assert log["commands"][0, 0] == pytest.approx(P.m * P.g, rel=1e-9)
    assert np.allclose(log["commands"][:, 4:], P.hover_omega, rtol=1e-3)
    assert np.allclose(log["state"][:, 2], -10.0, atol=1e-3)
    assert np.allclose(log["refs"][:, :3], HOVER)
    last = fly(make_cascade(), _step(HOVER), 0.2, record=False)
    assert last["state"].shape == (1, 12)


def test_fly_with_a_perturbed_plant_still_hovers_thanks_to_the_integral():
    # Plant 15 % heavier than the controller believes: the altitude integral takes it up.
    log = fly(make_cascade(), _step(HOVER), 12.0, vehicle={"m": 0.53 * 1.15})
    z = log["state"][:, 2]
    assert z.max() + 10.0 > 0.05  # it sagged at first
    assert abs(z[-1] + 10.0) < 0.1
    assert log["commands"][-1, 0] == pytest.approx(1.15 * P.m * P.g, rel=0.03)


def test_outer_loop_at_a_divisor_of_the_inner_rate():
    c = make_cascade(outer_divisor=5)
    log = fly(c, _step([1.0, 0.0, -10.0]), 6.0)
    u1 = log["commands"][:, 0]
    assert np.all(u1[1:5] == u1[0]) and u1[5] != u1[4]  # held between outer-loop calls
    assert abs(log["state"][-1, 0] - 1.0) < 0.1


def test_fly_bad_input():
    with pytest.raises(ValueError, match="duration"):
        fly(make_cascade(), _step(HOVER), -1.0)
    with pytest.raises(ValueError, match="initial: unknown key 'zz0'"):
        fly(make_cascade(), _step(HOVER), 0.1, initial={"zz0": 1.0})
    with pytest.raises(ValueError, match="unknown vehicle"):
        vehicle_parameters("no-such-vehicle")
    with pytest.raises(ValueError, match="PositionReference.position"):
        fly(make_cascade(), lambda t: PositionReference(np.array([math.nan, 0.0, 0.0])), 0.1)
