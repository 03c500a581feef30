"""The control cascade in compiled code, with :mod:`.cascade` as its reference.

:func:`compiled` turns a :class:`~.cascade.Cascade` of the shipped laws (the default position
loop, the backstepping or ANFIS inner loop, the plus mixer) into a :class:`CompiledCascade`:
the same object and interface, whose :meth:`~CompiledCascade.step_floats` runs the cascade of
``native/cascade.c`` — plain C, no Python in it — through the thin CPython wrapper
``quadcosim.controller.laws._cascade``. It performs the reference's floating-point operations in
the reference's order, so its numbers are the reference's bit for bit (the tests check it on
recorded and fuzzed inputs).

The laws' state (error integrals, saturation flags, the outer loop's hold, the gyroscopic
estimate, the ANFIS clamp count) lives in the compiled cascade while it flies;
:meth:`~CompiledCascade.sync` copies it into the Python objects (and every path that runs the
reference does so first, and copies it back after). A gain changed through
``position.gains`` (a ground station's parameter) is taken at the next step.

``QUADCOSIM_NATIVE=0`` (see :mod:`quadcosim.core.link.fast`) or a law the compiled cascade does
not know (a subclass overriding its law) keeps the reference.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from quadcosim.controller.laws.anfis_controller import AnfisAttitudeController
from quadcosim.controller.laws.attitude import BacksteppingAttitude
from quadcosim.controller.laws.cascade import Cascade, CascadeOutput
from quadcosim.controller.laws.mixer import MixerOutput
from quadcosim.controller.laws.position import PositionController
from quadcosim.controller.laws.types import AttitudeReference, Commands, PositionReference, VehicleState
from quadcosim.core.link import fast



_cascade = fast.load_native("quadcosim.controller.laws._cascade", "cascade")
#: True when :func:`compiled` gives compiled cascades
NATIVE = _cascade is not None

_INNER_BACKSTEPPING, _INNER_ANFIS = 0, 1
_MAX_MF = 8


def _supported(c: Cascade, base: bool = False) -> bool:
    """Whether the compiled cascade computes what ``c`` computes (``base``: ``c`` is compiled already)."""
    pos, att = c.position, c.attitude
    if (type(c) is not (CompiledCascade if base else Cascade) or type(pos) is not PositionController
            or pos.float_law() is None):  # fmt: skip
        return False
    if type(att) is BacksteppingAttitude:
        return att.float_law() is not None
    if type(att) is AnfisAttitudeController:
        return att.float_law() is not None and all(len(ch.mf1) <= _MAX_MF for ch in (att._roll, att._pitch, att._yaw))
    return False


def _constants(c: Cascade) -> dict:
    """What the compiled cascade needs of the laws' constants (their Python objects' own numbers)."""
    pos, att, p = c.position, c.attitude, c.params
    spec = dict(
        axes=[v for axis in pos._consts for v in axis],
        limits=(p.m, p.g, pos._sin_tilt, pos._cos_tilt, pos.thrust_min, pos.thrust_max, pos.gains.integral_limit),
        mixer=(p.b, p.d, p.omega_max), outer_divisor=c.outer_divisor,
    )  # fmt: skip
    if isinstance(att, BacksteppingAttitude):
        m, g = att.model, att.gains
        spec.update(inner=_INNER_BACKSTEPPING, model=(m.a1, m.a2, m.a3, m.a4, m.a5, m.b1, m.b2, m.b3),
                    alpha=(g.alpha1, g.alpha2, g.alpha3, g.alpha4, g.alpha5, g.alpha6),
                    gyro=int(att.gyro_compensation))  # fmt: skip
    else:
        spec.update(inner=_INNER_ANFIS, anfis_limits=att.limits,
                    channels=tuple((ch.mf1, ch.mf2, ch.rows) for ch in (att._roll, att._pitch, att._yaw)))  # fmt: skip
    return spec


class CompiledCascade(Cascade):
    """A :class:`~.cascade.Cascade` flown by the compiled cascade (module docstring); build one
    with :func:`compiled`."""

    def _start_compiled(self) -> None:
        self._core = _cascade.Cascade(_constants(self))
        self._seen = self._constant_objects()
        self._push()

    def _constant_objects(self) -> tuple:
        """What the compiled constants were made of: the loops, the outer loop's unpacked gains
        (a new tuple whenever ``position.gains`` is set), the divisor, the inner loop's gains or
        systems (a change of one remakes the constants, see :meth:`_constants_changed`)."""
        att = self.attitude
        inner = att.gains if isinstance(att, BacksteppingAttitude) else att._roll
        flag = att.gyro_compensation if isinstance(att, BacksteppingAttitude) else att.limits
        return (self.position, self.position._consts, att, inner, flag, self.outer_divisor, self.params)

    # -- the state, between the Python objects and the compiled cascade ------------------------

    def _push(self) -> None:
        """The Python objects' state into the compiled cascade."""
        att = self.attitude
        self._core.set_state(list(self.position.integral), self.position._sat, float(getattr(att, "omega_r", 0.0)),
                             int(getattr(att, "clamped", 0)), self._count, self._held)  # fmt: skip

    def sync(self) -> None:
        """Copy the compiled cascade's state into the Python objects (``position.integral``,
        ``position.saturated``, ``attitude.omega_r``, ``attitude.clamped`` …)."""
        integral, sat, omega_r, clamped, count, held = self._core.get_state()
        pos, att = self.position, self.attitude
        pos.integral = list(integral)
        pos._sat = tuple(sat)
        if self._feeds_omega_r:
            att.omega_r = omega_r
        if hasattr(att, "clamped"):
            att.clamped = clamped
        self._count = count
        if held != self._held:
            self._held = held
            self._att_ref = None

    def _constants_changed(self) -> bool:
        pos, att, (p0, c0, a0, i0, f0, d0, m0) = self.position, self.attitude, self._seen
        if pos is not p0 or pos._consts is not c0 or att is not a0 or self.outer_divisor != d0 or self.params is not m0:
            return True
        if isinstance(att, BacksteppingAttitude):
            return att.gains is not i0 or att.gyro_compensation != f0
        return att._roll is not i0 or att.limits != f0

    def _refresh_constants(self) -> None:
        if not _supported(self, base=True):
            raise TypeError("a compiled cascade's loops were replaced by ones it does not know; build a new cascade")
        self._core.set_constants(_constants(self))
        self._seen = self._constant_objects()

    # -- flying ---------------------------------------------------------------------------------

    def reset(self) -> None:
        super().reset()
        if "_core" in self.__dict__:
            self._push()

    def step_floats(self, s: Sequence[float], ref: Sequence[float], dt: float) -> tuple[float, ...]:
        """:meth:`.Cascade.step_floats`, compiled (the reference runs, on the same state, for
        anything the compiled cascade does not take: a non-finite input or output, a bad step)."""
        if self._constants_changed():
            self._refresh_constants()
        out = self._core.step(s, ref, dt)
        if out is None:
            self.sync()
            try:
                return Cascade.step_floats(self, s, ref, dt)
            finally:
                self._push()
        return out

    def step_values(self, state: VehicleState, ref: PositionReference, dt: float) -> tuple[float, ...]:
        return self.step_floats(self._floats_of(state), self._ref_floats_of(ref), dt)

    def step(self, state: VehicleState, ref: PositionReference, dt: float) -> CascadeOutput:
        """:meth:`.Cascade.step`, compiled: the same numbers in the same output objects."""
        s = self._floats_of(state)
        r = self._ref_floats_of(ref)
        if isinstance(r, PositionReference):  # malformed: the reference names what is wrong
            self.sync()
            try:
                return Cascade.step(self, state, ref, dt)
            finally:
                self._push()
        return self.output(self.step_floats(s, r, dt))

    def output(self, v: Sequence[float]) -> CascadeOutput:
        """The :class:`~.cascade.CascadeOutput` of the last step, whose :meth:`step_floats` gave ``v``."""
        achieved, thrust, roll, pitch, yaw = self._core.mixer()
        omega = np.array(v[7:11])
        mixer = MixerOutput(omega, Commands(*achieved), thrust, roll, pitch, yaw)
        held = self._core.get_state()[5]
        att = AttitudeReference(np.array(v[0:3]), np.array(held[4:7]))
        return CascadeOutput(Commands(v[3], v[4], v[5], v[6]), att, omega, mixer)


def compiled(cascade: Cascade) -> Cascade:
    """``cascade`` flown by the compiled cascade when it can be (:data:`NATIVE`, shipped laws),
    else ``cascade`` itself (the reference)."""
    if not NATIVE or not _supported(cascade):
        return cascade
    cascade.__class__ = CompiledCascade
    cascade._start_compiled()
    return cascade
