"""External disturbances and wind, as inputs of the plant FMU.

Disturbance events
    Each event applies a force [N] (NED, at the centre of mass) and a torque [N·m] (body FRD)
    from ``time`` for ``duration`` seconds; ``impulse`` events are short pulses, ``step``
    events are held (by default to the end of the run). The plant's inputs are held constant
    over each communication step, so an event contributes over step [t, t + dt) its value
    times the fraction of the step it overlaps: the impulse ∫F dt of every event is applied
    exactly, whatever the step size and however the event aligns with the steps.

Wind
    Mean wind ``velocity`` (NED [m/s]) plus, per axis, a stationary first-order Gauss–Markov
    gust process (the discrete exact form of an Ornstein–Uhlenbeck process)::

        g[k+1] = a·g[k] + σ·√(1 − a²)·n[k],   a = exp(−dt/τ),   n[k] ~ N(0, 1)

    with standard deviation σ = ``gust_std`` and correlation time τ = ``gust_tau``; g[0] is
    drawn from the stationary distribution N(0, σ²). A seeded generator makes it reproducible.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from .config import DisturbanceEvent, WindConfig

Vec3 = tuple[float, float, float]
_ZERO: Vec3 = (0.0, 0.0, 0.0)


class DisturbanceSchedule:
    """Force and torque of a list of :class:`DisturbanceEvent` over each step."""

    def __init__(self, events: Sequence[DisturbanceEvent]) -> None:
        self.events = tuple(sorted(events, key=lambda e: e.time))
        self._end = max((e.time + e.duration for e in self.events), default=-math.inf)
        self._start = min((e.time for e in self.events), default=math.inf)

    def over_step(self, t: float, dt: float) -> tuple[Vec3, Vec3]:
        """Mean force [N] NED and torque [N·m] body over the step [t, t + dt)."""
        if t + dt <= self._start or t >= self._end or not self.events:
            return _ZERO, _ZERO
        fx = fy = fz = tx = ty = tz = 0.0
        for e in self.events:
            lo = max(t, e.time)
            hi = min(t + dt, e.time + e.duration)
            if hi <= lo:
                continue
            w = 1.0 if (lo == t and hi == t + dt) else (hi - lo) / dt  # exact when the step is covered
            fx += w * e.force[0]
            fy += w * e.force[1]
            fz += w * e.force[2]
            tx += w * e.torque[0]
            ty += w * e.torque[1]
            tz += w * e.torque[2]
        return (fx, fy, fz), (tx, ty, tz)

    @property
    def active_any(self) -> bool:
        return bool(self.events)


class WindModel:
    """Mean wind plus Gauss–Markov gusts, advanced one step at a time (see module docstring).

    Parameters
    ----------
    config : WindConfig
    dt : float
        Step [s].
    rng : numpy.random.Generator
        Gust source (drawn from only when ``gust_std > 0``).
    """

    def __init__(self, config: WindConfig, dt: float, rng: np.random.Generator) -> None:
        self.config = config
        self.mean = tuple(float(v) for v in config.velocity)
        self.sigma = float(config.gust_std)
        self.rng = rng
        self.a = math.exp(-dt / config.gust_tau)
        self.b = self.sigma * math.sqrt(1.0 - self.a * self.a)
        self.gust = [float(v) for v in (self.sigma * rng.standard_normal(3))] if self.sigma > 0 else [0.0, 0.0, 0.0]

    @property
    def value(self) -> Vec3:
        """Wind velocity now, NED [m/s]."""
        g = self.gust
        m = self.mean
        return (m[0] + g[0], m[1] + g[1], m[2] + g[2])

    @property
    def constant(self) -> bool:
        """True when the wind never changes (no gusts)."""
        return self.sigma == 0.0

    def advance(self) -> None:
        """Move the gusts on by one step."""
        if self.sigma > 0.0:
            n = self.rng.standard_normal(3)
            g = self.gust
            for k in range(3):
                g[k] = self.a * g[k] + self.b * float(n[k])
