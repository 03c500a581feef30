"""The float-only fast paths the controller process flies with equal the checked object paths exactly."""

from __future__ import annotations

import numpy as np
import pytest

from quadcosim.controller.laws.anfis_controller import AnfisAttitudeController
from quadcosim.controller.laws.attitude import BacksteppingAttitude
from quadcosim.controller.laws.cascade import Cascade
from quadcosim.controller.laws.mixer import mix, mix_plus_values
from quadcosim.controller.laws.params import NominalParams
from quadcosim.controller.laws.position import PositionController
from quadcosim.controller.autopilot.cascades import build_cascade
from quadcosim.controller.laws.types import FloatAttitudeController, PositionReference, VehicleState

INNER = {"anfis": AnfisAttitudeController, "backstepping": BacksteppingAttitude}


@pytest.mark.parametrize("inner", ["anfis", "backstepping"])
@pytest.mark.parametrize("divisor", [1, 3])
def test_cascade_step_values_equals_step_bit_for_bit(inner: str, divisor: int) -> None:
    rng = np.random.default_rng(3)
    a = build_cascade("os4", inner)
    b = build_cascade("os4", inner)
    a.outer_divisor = b.outer_divisor = divisor
    for k in range(1500):
        tilt = 0.3 if k % 7 else 1.2  # now and then far outside the training range
        s = VehicleState(k * 0.004, rng.normal(0, 5, 3), rng.normal(0, 2, 3), rng.normal(0, tilt, 3), rng.normal(0, 1, 3))
        acc = 0.05 if k % 50 else 1.0
        r = PositionReference(rng.normal(0, 5, 3), rng.normal(0, 2, 3), rng.normal(0, acc, 3), float(rng.normal(0, 1)), float(rng.normal(0, 0.1)))
        o = a.step(s, r, 0.004)
        v = b.step_values(s, r, 0.004)
        expected = (*o.attitude_ref.euler.tolist(), o.commands.U1, o.commands.U2, o.commands.U3, o.commands.U4, *o.omega.tolist())
        assert repr(v) == repr(expected), f"step {k}"
        assert a.position.integral == b.position.integral


def _random_steps(seed: int, n: int):
    """(state, reference) pairs as in the test above: now and then far outside the training range."""
    rng = np.random.default_rng(seed)
    for k in range(n):
        tilt = 0.3 if k % 7 else 1.2
        s = VehicleState(k * 0.004, rng.normal(0, 5, 3), rng.normal(0, 2, 3), rng.normal(0, tilt, 3), rng.normal(0, 1, 3))
        acc = 0.05 if k % 50 else 1.0
        yield s, PositionReference(rng.normal(0, 5, 3), rng.normal(0, 2, 3), rng.normal(0, acc, 3), float(rng.normal(0, 1)), float(rng.normal(0, 0.1)))


def _checked(base: type) -> type:
    """A subclass of ``base`` whose ``__call__`` is its base's, by delegation: a loop that offers
    no float law, so the cascade must take the checked path."""

    class Checked(base):
        def __call__(self, *args, **kwargs):
            return super().__call__(*args, **kwargs)

    return Checked


@pytest.mark.parametrize("inner", ["anfis", "backstepping"])
def test_shipped_loops_and_plain_subclasses_offer_their_float_law(inner: str) -> None:
    p = NominalParams()
    plain = type("Plain", (INNER[inner],), {})  # a subclass that changes nothing
    for loop in (INNER[inner](p), plain(p)):
        assert isinstance(loop, FloatAttitudeController)
        assert loop.float_law() == loop.law
    outer = PositionController(p)
    assert outer.float_law() == outer.law
    assert _checked(INNER[inner])(p).float_law() is None
    assert _checked(PositionController)(p).float_law() is None


@pytest.mark.parametrize("inner", ["anfis", "backstepping"])
@pytest.mark.parametrize("divisor", [1, 3])
def test_fast_path_equals_the_checked_path_of_subclasses_bit_for_bit(inner: str, divisor: int) -> None:
    """Subclasses that override ``__call__`` (here: by delegating to it) are flown through it,
    and the checked path gives exactly the fast path's numbers (omega_r fed back, both loops)."""
    p = NominalParams()
    fast = Cascade(p, PositionController(p), INNER[inner](p), divisor)
    checked = Cascade(p, _checked(PositionController)(p), _checked(INNER[inner])(p), divisor)
    for k, (s, r) in enumerate(_random_steps(5, 1000)):
        assert repr(checked.step_values(s, r, 0.004)) == repr(fast.step_values(s, r, 0.004)), f"step {k}"
        assert checked.position.integral == fast.position.integral
        assert getattr(checked.attitude, "omega_r", None) == getattr(fast.attitude, "omega_r", None)


@pytest.mark.parametrize("inner", ["anfis", "backstepping"])
def test_a_subclass_that_changes_the_inner_law_is_flown_with_its_change(inner: str) -> None:
    """An inner loop that halves the roll control: the cascade commands half the roll of the
    unchanged loop, at every step (each from a fresh cascade: the same held outer loop)."""

    class HalfRoll(INNER[inner]):
        def __call__(self, state, ref, dt):
            u2, u3, u4 = super().__call__(state, ref, dt)
            return 0.5 * u2, u3, u4

    p = NominalParams()
    for k, (s, r) in enumerate(_random_steps(6, 200)):
        base = Cascade(p, PositionController(p), INNER[inner](p)).step(s, r, 0.004).commands
        half = Cascade(p, PositionController(p), HalfRoll(p)).step(s, r, 0.004).commands
        assert (half.U1, half.U2, half.U3, half.U4) == (base.U1, 0.5 * base.U2, base.U3, base.U4), f"step {k}"


def test_mix_plus_values_equals_mix_including_saturation() -> None:
    rng = np.random.default_rng(4)
    p = NominalParams()
    scaled = 0
    for _ in range(20000):
        u = rng.normal(0, 1, 4) * (10.0 ** rng.integers(-3, 2)) + np.array([p.m * p.g * rng.uniform(-0.5, 5), 0, 0, 0])
        u = [float(x) for x in u]
        m = mix(*u, p)
        scaled += m.roll_clipped
        expected = (*m.omega.tolist(), m.thrust_clipped, m.roll_clipped, m.pitch_clipped, m.yaw_clipped)
        assert repr(mix_plus_values(*u, p)) == repr(expected)
    assert scaled > 1000  # the saturated branch was exercised


def test_step_floats_and_update_values_equal_the_object_paths() -> None:
    """The team's hot path (planner floats into Cascade.step_floats) gives the numbers of
    TeamPlanner.update into Cascade.step, through a stationary-obstacle bypass."""
    from pathlib import Path

    from quadcosim.controller.team.planner import TeamPlanner
    from quadcosim.core.schema.scenario import load_scenario

    sc = load_scenario(Path(__file__).resolve().parents[2] / "scenarios" / "paper_scenario2_static.toml")
    pa, pb = TeamPlanner(sc), TeamPlanner(sc)
    ca = [build_cascade("os4", "anfis") for _ in sc.team]
    cb = [build_cascade("os4", "anfis") for _ in sc.team]
    modes = set()
    for k in range(0, 60000, 3):  # 0 … 240 s, every third step: the whole bypass
        t = k * 0.004
        refs = pa.update(t, [None] * len(sc.team))
        rows = pb.update_values(t, [None] * len(sc.team))
        assert pa.mode == pb.mode
        modes.add(pa.mode)
        for i, (r, row) in enumerate(zip(refs, rows)):
            assert r.values() == row, (t, i)
            # each vehicle flies its reference exactly (state = reference position, at rest)
            s = VehicleState(t, r.position, r.velocity * 0.9, np.zeros(3), np.zeros(3))
            o = ca[i].step(s, r, 0.004)
            v = cb[i].step_floats(s.values(), row, 0.004)
            assert v[3:7] == (o.commands.U1, o.commands.U2, o.commands.U3, o.commands.U4)
            assert v[7:] == tuple(o.omega.tolist())
    assert {"formation", "line", "bypass", "resume"} <= modes
