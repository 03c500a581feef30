"""The compiled cascade (native/cascade.c) against the Python laws: the same bits, step after
step, on fuzzed and closed-loop inputs; the same state; the same errors; gains changed in
flight taken at once. The bound is exact equality (the C code performs the reference's
floating-point operations in the reference's order)."""

from __future__ import annotations

import dataclasses
import math
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from quadcosim.controller.autopilot.cascades import nominal_params
from quadcosim.controller.laws import native
from quadcosim.controller.laws.cascade import Cascade
from quadcosim.controller.laws.inner_loops import make_inner_loop
from quadcosim.controller.laws.mixer import mix, mix_plus_values
from quadcosim.controller.laws.position import PositionController
from quadcosim.controller.laws.types import PositionReference, VehicleState

pytestmark = pytest.mark.skipif(not native.NATIVE, reason="the compiled cascade is not built (pip install -e .)")

INNER = ("anfis", "backstepping")


def _pair(inner: str, divisor: int = 1):
    """(reference, compiled) cascades of the OS4 with the same loops' settings."""
    p = nominal_params("os4")
    ref = Cascade(p, PositionController(p), make_inner_loop(inner, p), divisor)
    nat = native.compiled(Cascade(p, PositionController(p), make_inner_loop(inner, p), divisor))
    assert type(ref) is Cascade and isinstance(nat, native.CompiledCascade)
    return ref, nat


def _bits(values) -> bytes:
    return struct.pack(f"<{len(values)}d", *values)


def _state_of(c: Cascade):
    if isinstance(c, native.CompiledCascade):
        c.sync()
    att = c.attitude
    return (tuple(c.position.integral), c.position._sat, getattr(att, "omega_r", None), getattr(att, "clamped", None),
            c._count, c._held)  # fmt: skip


def _random_inputs(rng: np.random.Generator, k: int):
    scale = (0.01, 0.3, 1.0, 3.0, 30.0)[k % 5]  # near hover, manoeuvres, far outside the training range
    s = [k * 0.004, *rng.normal(0, 5 * scale, 3), *rng.normal(0, 2 * scale, 3), *rng.normal(0, 0.3 * min(scale, 4), 3),
         *rng.normal(0, scale, 3)]  # fmt: skip
    r = [*rng.normal(0, 5 * scale, 3), *rng.normal(0, 2 * scale, 3), *rng.normal(0, scale, 3), float(rng.normal(0, 3)),
         float(rng.normal(0, 0.3))]  # fmt: skip
    return s, r


@pytest.mark.parametrize("inner", INNER)
@pytest.mark.parametrize("divisor", [1, 3])
def test_the_compiled_cascade_gives_the_references_bits_step_after_step(inner, divisor):
    ref, nat = _pair(inner, divisor)
    rng = np.random.default_rng(17)
    for k in range(4000):
        s, r = _random_inputs(rng, k)
        assert _bits(nat.step_floats(s, r, 0.004)) == _bits(ref.step_floats(s, r, 0.004)), f"step {k}"
    assert _state_of(nat) == _state_of(ref)
    if inner == "anfis":
        assert ref.attitude.clamped > 0  # the clamping path was flown


@pytest.mark.parametrize("inner", INNER)
def test_closed_loop_flight_is_the_references(inner):
    """A crude point-mass-plus-attitude integration closed around each cascade: the states are
    the ones the cascade itself produces (integrals wind up, limits bite), the same for both."""
    runs = []
    for c in _pair(inner):
        p = c.params
        x, v, e, w = np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3)
        out = []
        for k in range(3000):
            t = k * 0.004
            ref = [10.0 * math.sin(0.2 * t), 5.0 * math.cos(0.3 * t), -3.0 - 0.1 * t, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                   0.5 * math.sin(0.1 * t), 0.0]  # fmt: skip
            o = c.step_floats([t, *x, *v, *e, *w], ref, 0.004)
            out.append(_bits(o))
            u1, phi_d, theta_d = o[3], o[0], o[1]
            e += 0.004 * (np.array([phi_d, theta_d, ref[9]]) - e) * 8.0
            w = 8.0 * (np.array([phi_d, theta_d, ref[9]]) - e)
            acc = np.array([-math.sin(e[1]) * u1 / p.m, math.sin(e[0]) * u1 / p.m, p.g - math.cos(e[0]) * math.cos(e[1]) * u1 / p.m])
            v += 0.004 * acc
            x += 0.004 * v
        runs.append((out, _state_of(c)))
    assert runs[0] == runs[1]


@pytest.mark.parametrize("inner", INNER)
def test_the_object_path_gives_the_references_output_objects(inner):
    ref, nat = _pair(inner)
    rng = np.random.default_rng(5)
    for k in range(500):
        s, r = _random_inputs(rng, k)
        a = ref.step(VehicleState.from_values(s), PositionReference.from_values(r), 0.004)
        b = nat.step(VehicleState.from_values(s), PositionReference.from_values(r), 0.004)
        assert (a.commands, a.mixer.achieved) == (b.commands, b.mixer.achieved)
        assert _bits([*a.attitude_ref.euler, *a.attitude_ref.euler_rates, *a.omega]) == \
            _bits([*b.attitude_ref.euler, *b.attitude_ref.euler_rates, *b.omega])  # fmt: skip
        assert (a.mixer.thrust_clipped, a.mixer.roll_clipped, a.mixer.pitch_clipped, a.mixer.yaw_clipped) == \
            (b.mixer.thrust_clipped, b.mixer.roll_clipped, b.mixer.pitch_clipped, b.mixer.yaw_clipped)  # fmt: skip


@pytest.mark.parametrize("inner", INNER)
def test_gains_divisor_and_reset_changed_in_flight_are_taken_at_once(inner):
    ref, nat = _pair(inner)
    rng = np.random.default_rng(9)
    for k in range(900):
        if k == 200:  # as a ground station's POS_XY_C1 parameter does it
            for c in (ref, nat):
                g = c.position.gains
                c.position.gains = dataclasses.replace(g, xy=dataclasses.replace(g.xy, c1=3.5), v_max=(1.0, 1.0, 1.5))
        if k == 400:
            ref.outer_divisor = nat.outer_divisor = 2
        if k == 600:
            ref.reset()
            nat.reset()
        if k == 700 and inner == "backstepping":
            ref.attitude.gyro_compensation = nat.attitude.gyro_compensation = False
        s, r = _random_inputs(rng, k)
        assert _bits(nat.step_floats(s, r, 0.004)) == _bits(ref.step_floats(s, r, 0.004)), f"step {k}"
    assert _state_of(nat) == _state_of(ref)


@pytest.mark.filterwarnings("ignore:overflow encountered")  # the huge state, in the reference's numpy scalars
@pytest.mark.parametrize("inner", INNER)
def test_what_the_compiled_cascade_refuses_the_reference_refuses_with_its_message(inner):
    ref, nat = _pair(inner)
    rng = np.random.default_rng(2)
    s, r = _random_inputs(rng, 1)
    for c in (ref, nat):
        c.step_floats(s, r, 0.004)
    bad_inputs = [
        (s[:4] + [math.nan] + s[5:], r, 0.004),
        (s, r[:2] + [math.inf] + r[3:], 0.004),
        (s, r, 0.0),
        (s, r, math.nan),
        ([s[0], 1e308, 1e308, *s[3:]], r, 0.004),  # finite, but their sum is not: the reference takes its checks
        (s[:12], r, 0.004),
        (s, [*r[:10], "x"], 0.004),
    ]
    for args in bad_inputs:
        outcomes = []
        for c in (ref, nat):
            try:
                outcomes.append(("ok", _bits(c.step_floats(*args))))
            except (ValueError, TypeError) as exc:
                outcomes.append(("error", type(exc).__name__, str(exc)))
        assert outcomes[0] == outcomes[1]
        assert _state_of(nat) == _state_of(ref)
    s2, r2 = _random_inputs(rng, 2)
    assert _bits(nat.step_floats(s2, r2, 0.004)) == _bits(ref.step_floats(s2, r2, 0.004))


FINITE = st.floats(-1e4, 1e4, allow_nan=False)


@settings(max_examples=500, deadline=None)
@given(st.floats(-5, 60), FINITE, FINITE, st.floats(-1, 1), st.sampled_from([600.0, 300.0, 900.0]))
def test_the_mixer_gives_the_references_speeds_including_its_scaled_case(u1, u2, u3, u4, omega_max):
    p = dataclasses.replace(nominal_params("os4"), omega_max=omega_max)
    want = mix_plus_values(u1, u2, u3, u4, p)[:4]
    got = native._cascade.mix_plus(u1, u2, u3, u4, p.b, p.d, p.omega_max)
    assert _bits(got) == _bits(want) == _bits(mix(u1, u2, u3, u4, p).omega.tolist())


def test_a_loop_the_compiled_cascade_does_not_know_keeps_the_reference():
    p = nominal_params("os4")

    class Custom(PositionController):
        def __call__(self, state, ref, dt):  # noqa: ANN001, ANN204
            return super().__call__(state, ref, dt)

    c = native.compiled(Cascade(p, Custom(p), make_inner_loop("anfis", p)))
    assert type(c) is Cascade


def _landing_and_rearm_flight(c: Cascade) -> list:
    """Each step's output bits, output objects' numbers and state of cascade ``c`` through what a
    ground station does to a team: hover at 3 m, land, rest disarmed on the ground (rotors stopped,
    the laws still run and their integrals wind up), a gain set, a reset, re-arm and take off.
    A crude plant (point mass, first-order attitude) with ground contact at z = 0 [m]."""
    p = c.params
    x, v, e, w = np.array([0.0, 0.0, -3.0]), np.zeros(3), np.zeros(3), np.zeros(3)
    rows = []
    for k in range(4000):
        t = k * 0.004
        armed = not 1200 <= k < 2200
        z_ref = -3.0 if k < 600 or k >= 2200 else 0.5
        if k == 1600:  # a ground station's gain parameter, while disarmed
            g = c.position.gains
            c.position.gains = dataclasses.replace(g, z=dataclasses.replace(g.z, c1=2.5))
        if k == 2200:  # re-armed: the vehicle starts its laws afresh
            c.reset()
        ref = [0.0, 0.0, z_ref, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        o = c.step_floats([t, *x, *v, *e, *w], ref, 0.004)
        out = c.output(o) if isinstance(c, native.CompiledCascade) else None
        state = _state_of(c) if k % 100 == 99 else None  # sampled: the hot path flies without copies
        rows.append((_bits(o), state, None if out is None else (out.commands, out.mixer.achieved)))
        u1 = o[3] if armed else 0.0
        e += 0.004 * (np.array([o[0], o[1], 0.0]) - e) * 8.0
        w = 8.0 * (np.array([o[0], o[1], 0.0]) - e)
        acc = np.array([-math.sin(e[1]) * u1 / p.m, math.sin(e[0]) * u1 / p.m, p.g - math.cos(e[0]) * math.cos(e[1]) * u1 / p.m])
        v += 0.004 * acc
        x += 0.004 * v
        if x[2] >= 0.0:  # on the ground: it stops there
            x[2], v[:] = 0.0, 0.0
    return rows


@pytest.mark.parametrize("inner", INNER)
def test_landing_disarm_reset_and_rearm_are_the_references(inner):
    ref, nat = _pair(inner)
    want, got = _landing_and_rearm_flight(ref), _landing_and_rearm_flight(nat)
    assert len(want) == len(got)
    for k, (a, b) in enumerate(zip(want, got)):
        assert a[:2] == b[:2], f"step {k}"
    assert struct.unpack("<11d", got[-1][0])[3] > 0.0  # U1 [N]: flying again after the re-arm
    s = VehicleState.from_values([16.0, 0.0, 0.0, -3.0, *[0.0] * 9])
    r = PositionReference.from_values([0.0, 0.0, -3.0, *[0.0] * 8])
    a, b = ref.step(s, r, 0.004), nat.step(s, r, 0.004)
    assert (a.commands, a.mixer.achieved) == (b.commands, b.mixer.achieved)
