"""Running reductions of telemetry blocks for the streamed metrics (:mod:`quadcosim.results.metrics_stream`).

Each class is fed consecutive blocks of one signal and holds only a few numbers (or, for the
closest approach, the last row) between blocks; together they give what the whole-flight
definitions of :mod:`quadcosim.results.metrics` give:

- :class:`Moments`: count, Σv² and peak |v| of the finite samples → RMS and peak. The sum is
  accumulated per block (numpy's pairwise sum) and across blocks with Neumaier's compensation,
  so it differs from the whole-array ``numpy.mean`` only in the last bits (relative error
  below 1e-15 for any flight length; the metrics are rounded to 6 digits);
- :class:`Trapezoid`: ∫f dt, intervals touching a nan left out (the interval across two blocks
  too), summed the same way;
- :class:`RunScan`: the first stretch of consecutive "inside" samples that lasts ``hold``
  seconds, as the definitions' loops find it (same float comparisons), vectorised per block;
- :class:`ClosestApproach`: the minimum of |d| of a vector linear between samples and its
  time, with the closed form per interval of :func:`quadcosim.results.metrics.min_norm_piecewise_linear`;
  the same floats, ties kept at the first sample;
- :class:`GridSampler`: a signal interpolated at given times, bracketed as the whole-flight
  :func:`numpy.interp` brackets them (bit for bit).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["Moments", "Trapezoid", "RunScan", "ClosestApproach", "GridSampler", "MinAt"]


class _Sum:
    """Neumaier-compensated sum of floats."""

    def __init__(self) -> None:
        self.s = 0.0
        self.c = 0.0

    def add(self, x: float) -> None:
        t = self.s + x
        if abs(self.s) >= abs(x):
            self.c += (self.s - t) + x
        else:
            self.c += (x - t) + self.s
        self.s = t

    @property
    def value(self) -> float:
        return self.s + self.c


class Moments:
    """RMS and peak |v| of the finite samples fed (nan when none)."""

    def __init__(self) -> None:
        self.n = 0
        self._sq = _Sum()
        self._peak = -math.inf

    def add(self, v: np.ndarray) -> None:
        """Feed samples ``v`` (any shape; non-finite ones are left out)."""
        v = np.asarray(v, dtype=float).ravel()
        v = v[np.isfinite(v)]
        if v.size:
            self.n += v.size
            self._sq.add(float(np.sum(v * v)))
            self._peak = max(self._peak, float(np.abs(v).max()))

    def add_squares(self, sq: np.ndarray) -> None:
        """Feed squared magnitudes directly (the finite ones; for the RMS only)."""
        sq = np.asarray(sq, dtype=float)
        sq = sq[np.isfinite(sq)]
        if sq.size:
            self.n += sq.size
            self._sq.add(float(np.sum(sq)))

    @property
    def rms(self) -> float:
        return math.sqrt(self._sq.value / self.n) if self.n else math.nan

    @property
    def peak(self) -> float:
        return self._peak if self.n else math.nan


class Trapezoid:
    """∫ f dt by the trapezoidal rule over consecutive blocks [unit of f · s]."""

    def __init__(self) -> None:
        self._sum = _Sum()
        self._last: tuple[float, float] | None = None
        self.rows = 0

    def add(self, t: np.ndarray, f: np.ndarray) -> None:
        t = np.asarray(t, dtype=float)
        f = np.asarray(f, dtype=float)
        if not t.size:
            return
        self.rows += t.size
        if self._last is not None:
            t = np.concatenate(([self._last[0]], t))
            f = np.concatenate(([self._last[1]], f))
        self._last = (float(t[-1]), float(f[-1]))
        if t.size >= 2:
            seg = 0.5 * (f[1:] + f[:-1]) * np.diff(t)
            self._sum.add(float(np.sum(seg[np.isfinite(seg)])))

    @property
    def value(self) -> float:
        return self._sum.value if self.rows >= 2 else 0.0


class RunScan:
    """The first time [s] from which samples stay "inside" for ``hold`` seconds.

    Same test as the definitions' loops: sample k of a stretch that started at sample s ends
    the scan when ``t[k] − t[s] >= hold − 1e-9``; ``found`` is then t[s].
    """

    def __init__(self, hold: float) -> None:
        self.hold = hold
        self.start: float | None = None  # start of the stretch in progress
        self.found: float | None = None
        self.found_at: int | None = None  # index in the block where it was found

    def add(self, t: np.ndarray, inside: np.ndarray) -> float | None:
        """Feed a block; the stretch's start time once found (then the scan stops)."""
        if self.found is not None or not len(t):
            return self.found
        t = np.asarray(t, dtype=float)
        inside = np.asarray(inside, dtype=bool)
        k = np.arange(len(t))
        fresh = inside & ~np.r_[self.start is not None, inside[:-1]]
        first = np.where(fresh, k, -1)
        np.maximum.accumulate(first, out=first)
        start_t = np.where(first >= 0, t[np.maximum(first, 0)], self.start if self.start is not None else np.nan)
        with np.errstate(invalid="ignore"):
            hit = inside & (t - start_t >= self.hold - 1e-9)
        if hit.any():
            j = int(np.argmax(hit))
            self.found, self.found_at = float(start_t[j]), j
            return self.found
        self.start = float(start_t[-1]) if inside[-1] else None
        return None


class ClosestApproach:
    """Minimum |d| [m] of a vector linear between samples, and its time [s] (see the module docstring)."""

    def __init__(self) -> None:
        self._node = (math.inf, math.nan)
        self._seg = (math.inf, math.nan)
        self._any = False
        self._last: tuple[float, np.ndarray] | None = None

    def add(self, t: np.ndarray, d: np.ndarray) -> None:
        t = np.asarray(t, dtype=float)
        if not len(t):
            return
        d = np.asarray(d, dtype=float).reshape(len(t), -1)
        ok = np.all(np.isfinite(d), axis=1)
        if ok.any():
            self._any = True
            norms = np.where(ok, np.linalg.norm(np.where(ok[:, None], d, 0.0), axis=1), np.inf)
            k = int(np.argmin(norms))
            if norms[k] < self._node[0]:
                self._node = (float(norms[k]), float(t[k]))
        if self._last is not None:
            tt = np.concatenate(([self._last[0]], t))
            dd_ = np.concatenate((self._last[1][None, :], d))
        else:
            tt, dd_ = t, d
        self._last = (float(t[-1]), d[-1].copy())
        if len(tt) < 2:
            return
        ok = np.all(np.isfinite(dd_), axis=1)
        d0, d1 = dd_[:-1], dd_[1:]
        delta = d1 - d0
        seg_ok = ok[:-1] & ok[1:]
        dd = np.einsum("ij,ij->i", delta, delta)
        with np.errstate(invalid="ignore", divide="ignore"):
            s = np.where(dd > 0, -np.einsum("ij,ij->i", np.where(seg_ok[:, None], d0, 0.0), delta) / dd, 0.0)
        s = np.clip(np.nan_to_num(s), 0.0, 1.0)
        closest = d0 + s[:, None] * delta
        cn = np.where(seg_ok, np.linalg.norm(np.where(seg_ok[:, None], closest, 0.0), axis=1), np.inf)
        j = int(np.argmin(cn))
        if cn[j] < self._seg[0]:
            self._seg = (float(cn[j]), float(tt[j] + s[j] * (tt[j + 1] - tt[j])))

    @property
    def result(self) -> tuple[float, float]:
        """(minimum, time); (nan, nan) without a finite sample."""
        if not self._any:
            return math.nan, math.nan
        return self._seg if self._seg[0] < self._node[0] else self._node


class MinAt:
    """Least value (non-finite counted as +inf) and the time of its first occurrence; the first
    sample's time when every value is non-finite."""

    def __init__(self) -> None:
        self.value = math.inf
        self.t: float | None = None

    def add(self, t: np.ndarray, v: np.ndarray) -> None:
        if not len(t):
            return
        v = np.where(np.isfinite(v), v, np.inf)
        k = int(np.argmin(v))
        if self.t is None or v[k] < self.value:
            self.value, self.t = float(v[k]), float(t[k])


class GridSampler:
    """A signal at the sorted times ``grid`` [s], linear between samples and nan outside them,
    from consecutive blocks (the whole-flight :func:`numpy.interp`, bit for bit)."""

    def __init__(self, grid: np.ndarray) -> None:
        self.grid = np.asarray(grid, dtype=float)
        self.out = np.full(len(self.grid), np.nan)
        self._next = 0  # first grid point not yet decided
        self._t = np.empty(0)
        self._v = np.empty(0)
        self._first: float | None = None

    def add(self, t: np.ndarray, v: np.ndarray) -> None:
        if not len(t):
            return
        if self._first is None:
            self._first = float(t[0])
        self._t = np.concatenate((self._t, np.asarray(t, dtype=float)))
        self._v = np.concatenate((self._v, np.asarray(v, dtype=float)))
        # points before the buffer's last sample are bracketed inside the buffer
        stop = int(np.searchsorted(self.grid, self._t[-1], side="left"))
        self._fill(stop)
        self._t, self._v = self._t[-2:], self._v[-2:]

    def _fill(self, stop: int) -> None:
        if stop > self._next and len(self._t):
            g = self.grid[self._next : stop]
            self.out[self._next : stop] = np.interp(g, self._t, self._v, left=np.nan, right=np.nan)
            if self._first is not None:
                self.out[self._next : stop][g < self._first] = np.nan
            self._next = stop

    def finish(self) -> np.ndarray:
        """The values at every grid time."""
        self._fill(len(self.grid))
        return self.out
