"""The ANFIS inner loop: three trained two-input Sugeno systems, one per attitude channel.

Each channel maps its attitude error and error rate to its virtual control::

    roll : (e_φ = φ − φ_d  [rad], ė_φ = φ̇ − φ̇_d [rad/s])  →  U2 [N]   (τx = l·U2)
    pitch: (e_θ = θ − θ_d  [rad], ė_θ = θ̇ − θ̇_d [rad/s])  →  U3 [N]   (τy = l·U3)
    yaw  : (e_ψ = wrap(ψ − ψ_d) [rad], ė_ψ = ψ̇ − ψ̇_d [rad/s]) → U4 [N·m] (τz = U4)

Angle rates are Euler-angle rates from the body rates (exact ZYX kinematics), as the teacher
(backstepping) law uses them. The outputs are in the units of :class:`Commands` exactly, so the
teacher's commands are learned directly. (The paper quotes output ranges up to ≈200 for this
map, which no moment of these vehicles reaches; its units are not stated and not followed.)

The evaluation is hand-written scalar code: for 4 MFs per input, numpy's per-call overhead
would dominate (see ``bench/anfis.py`` for the figure).
"""

from __future__ import annotations

import functools
import logging
import math
from collections.abc import Sequence
from pathlib import Path

from quadcosim.controller.laws.anfis import AnfisModel
from quadcosim.controller.laws.fis_io import FisFile, load_json
from quadcosim.controller.laws.kinematics import euler_rates
from quadcosim.controller.laws.params import NominalParams
from quadcosim.controller.laws.types import AttitudeLaw, AttitudeReference, VehicleState, law_unless_overridden

log = logging.getLogger(__name__)

CHANNELS = ("roll", "pitch", "yaw")
#: Where the shipped default systems live (written by ``quadcosim train-anfis``).
DEFAULT_DATA_DIR = Path(__file__).resolve().parent.parent / "data"


def default_paths(data_dir: str | Path | None = None) -> tuple[Path, Path, Path]:
    """JSON files of the roll, pitch and yaw systems in ``data_dir`` (default: the shipped ones)."""
    d = Path(data_dir) if data_dir is not None else DEFAULT_DATA_DIR
    return tuple(d / f"anfis_{ch}.json" for ch in CHANNELS)  # type: ignore[return-value]


def load_default_systems(data_dir: str | Path | None = None) -> tuple[FisFile, FisFile, FisFile]:
    """Load the three trained systems; FileNotFoundError says how to produce them.

    Files already read are not read again while their size and modification time stay the same
    (a team loads them once, not once per vehicle).
    """
    stamps = []
    for path in default_paths(data_dir):
        try:
            st = path.stat()
        except FileNotFoundError:
            raise FileNotFoundError(f"{path} not found: run `quadcosim train-anfis --out {path.parent}` to train it") from None
        stamps.append((str(path), st.st_mtime_ns, st.st_size))
    return _load_systems(tuple(stamps))


@functools.lru_cache(maxsize=8)
def _load_systems(stamps: tuple[tuple[str, int, int], ...]) -> tuple[FisFile, FisFile, FisFile]:
    return tuple(load_json(Path(path)) for path, _mtime, _size in stamps)  # type: ignore[return-value]


_PI = math.pi
_TWO_PI = 2.0 * math.pi


def wrap_pi(angle: float) -> float:
    """Angle wrapped to [−π, π) [rad]."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


@functools.lru_cache(maxsize=64)
def _compile(mf1: tuple, mf2: tuple, rows: tuple):
    """A straight-line function (x1, x2) -> ŷ of one system, its parameters written in as constants.

    It performs exactly the operations of :meth:`_Channel.__call__` in the same order (the
    constants are the shortest round-trip ``repr`` of each float, so they are the same bits), so
    its results are identical; it only drops the loops, tuple unpacking and list building,
    which cost more than the arithmetic at 4 MFs per input. Compiled once per system (a team
    of one vehicle type shares its three functions).
    """
    lines = ["def channel(x1, x2):"]
    for k, (mfs, x) in enumerate(((mf1, "x1"), (mf2, "x2"))):
        names = []
        for j, (c, ia, b) in enumerate(mfs):
            lines.append(f"    t = ({x} - ({c!r})) * ({ia!r})")
            lines.append(f"    m{k}_{j} = 1.0 / (1.0 + (t * t) ** ({b!r}))")
            names.append(f"m{k}_{j}")
        lines.append(f"    s{k} = 0.0 + " + " + ".join(names))
    terms = []
    for i, row in enumerate(rows):
        acc = " + ".join(f"m1_{j} * (({p!r}) * x1 + ({q!r}) * x2 + ({r!r}))" for j, (p, q, r) in enumerate(row))
        lines.append(f"    a{i} = 0.0 + {acc}")
        terms.append(f"m0_{i} * a{i}")
    lines.append("    num = 0.0 + " + " + ".join(terms))
    lines.append("    den = s0 * s1")
    lines.append("    return num / den if den > 0.0 else nan")
    scope = {"nan": math.nan}
    exec(compile("\n".join(lines), "<anfis channel>", "exec"), scope)  # noqa: S102 (our own numbers)
    return scope["channel"]


class _Channel:
    """Scalar evaluator of one two-input grid ANFIS (parameters unpacked into plain floats)."""

    __slots__ = ("mf1", "mf2", "rows", "fast")

    def __init__(self, model: AnfisModel) -> None:
        p = model.premise
        n = model.n_mf
        self.mf1 = tuple((float(p[0, j, 2]), 1.0 / float(p[0, j, 0]), float(p[0, j, 1])) for j in range(n))
        self.mf2 = tuple((float(p[1, j, 2]), 1.0 / float(p[1, j, 0]), float(p[1, j, 1])) for j in range(n))
        c = model.consequent
        self.rows = tuple(tuple(tuple(float(v) for v in c[i * n + j]) for j in range(n)) for i in range(n))
        self.fast = _compile(self.mf1, self.mf2, self.rows)

    def __call__(self, x1: float, x2: float) -> float:
        # Grid partition: Σ_k w_k = (Σ μ1)(Σ μ2), so the normalisation is one division.
        m1 = []
        s1 = 0.0
        for c, ia, b in self.mf1:
            t = (x1 - c) * ia
            u = 1.0 / (1.0 + (t * t) ** b)
            m1.append(u)
            s1 += u
        m2 = []
        s2 = 0.0
        for c, ia, b in self.mf2:
            t = (x2 - c) * ia
            u = 1.0 / (1.0 + (t * t) ** b)
            m2.append(u)
            s2 += u
        num = 0.0
        for mi, row in zip(m1, self.rows):
            acc = 0.0
            for mj, (p, q, r) in zip(m2, row):
                acc += mj * (p * x1 + q * x2 + r)
            num += mi * acc
        den = s1 * s2
        if den > 0.0:
            return num / den
        return math.nan


class AnfisAttitudeController:
    """ANFIS attitude controller (implements ``AttitudeController``).

    Parameters
    ----------
    params : NominalParams, optional
        Nominal vehicle; sets the output limits |U2|, |U3| ≤ b·Ω_max² [N] and
        |U4| ≤ 2·d·Ω_max² [N·m] (what the rotors can give at most). Default: NominalParams().
    systems : sequence of three FisFile or AnfisModel, optional
        Roll, pitch and yaw systems. Default: the shipped ones from ``data_dir``.
    data_dir : path, optional
        Folder with ``anfis_{roll,pitch,yaw}.json`` (default: the package's ``controller/data``).

    Attributes
    ----------
    clamped : int
        How many outputs were clamped to the limits so far (reset by :meth:`reset`).
    """

    def __init__(
        self,
        params: NominalParams | None = None,
        systems: Sequence[FisFile | AnfisModel] | None = None,
        *,
        data_dir: str | Path | None = None,
    ) -> None:
        self.params = params if params is not None else NominalParams()
        if systems is None:
            systems = load_default_systems(data_dir)
        if len(systems) != 3:
            raise ValueError(f"systems must be three (roll, pitch, yaw), got {len(systems)}")
        models = [s.model if isinstance(s, FisFile) else s for s in systems]
        for ch, m in zip(CHANNELS, models):
            if not isinstance(m, AnfisModel):
                raise ValueError(f"systems[{ch}] must be a FisFile or AnfisModel, got {type(m).__name__}")
        self.systems = tuple(systems)
        self._roll, self._pitch, self._yaw = (_Channel(m) for m in models)
        self._roll_fast, self._pitch_fast, self._yaw_fast = self._roll.fast, self._pitch.fast, self._yaw.fast
        pm = self.params
        self.limits = (pm.b * pm.omega_max**2, pm.b * pm.omega_max**2, 2.0 * pm.d * pm.omega_max**2)
        self.clamped = 0

    def reset(self) -> None:
        """The law is static; only the clamp counter is cleared."""
        self.clamped = 0

    def evaluate(self, e_roll: float, de_roll: float, e_pitch: float, de_pitch: float, e_yaw: float, de_yaw: float):
        """Raw outputs (U2 [N], U3 [N], U4 [N·m]) of the three systems for given errors (no checks, no clamp)."""
        return self._roll_fast(e_roll, de_roll), self._pitch_fast(e_pitch, de_pitch), self._yaw_fast(e_yaw, de_yaw)

    def __call__(self, state: VehicleState, ref: AttitudeReference, dt: float) -> tuple[float, float, float]:
        """Return (U2 [N], U3 [N], U4 [N·m]) for this control step; ``dt`` [s] is checked, unused."""
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt must be a finite time step > 0 [s], got {dt!r}")
        phi, theta, psi = state.euler.tolist()
        p, q, r = state.rates.tolist()
        phi_d, theta_d, psi_d = ref.euler.tolist()
        dphi_d, dtheta_d, dpsi_d = ref.euler_rates.tolist()
        if not math.isfinite(phi + theta + psi + p + q + r):
            state.check_finite()
        if not math.isfinite(phi_d + theta_d + psi_d + dphi_d + dtheta_d + dpsi_d):
            raise ValueError(f"AttitudeReference is not finite: euler={ref.euler!r}, euler_rates={ref.euler_rates!r}")
        return self.law(phi, theta, psi, p, q, r, phi_d, theta_d, psi_d, dphi_d, dtheta_d, dpsi_d)

    def float_law(self) -> AttitudeLaw | None:
        """:meth:`law` for the cascade's fast path (see :func:`~.types.law_unless_overridden`)."""
        return law_unless_overridden(self, AnfisAttitudeController)

    def law(
        self,
        phi: float, theta: float, psi: float,
        p: float, q: float, r: float,
        phi_d: float, theta_d: float, psi_d: float,
        dphi_d: float, dtheta_d: float, dpsi_d: float,
    ) -> tuple[float, float, float]:  # fmt: skip
        """The law on plain floats (rad, rad/s): (U2 [N], U3 [N], U4 [N·m]), clamped to the limits.

        The inputs must be finite (not checked). Raises ValueError if a system's output is not
        finite (a degenerate system).
        """
        dphi, dtheta, dpsi = euler_rates(phi, theta, p, q, r)
        u2 = self._roll_fast(phi - phi_d, dphi - dphi_d)
        u3 = self._pitch_fast(theta - theta_d, dtheta - dtheta_d)
        u4 = self._yaw_fast((psi - psi_d + _PI) % _TWO_PI - _PI, dpsi - dpsi_d)
        l2, l3, l4 = self.limits
        if not (-l2 <= u2 <= l2 and -l3 <= u3 <= l3 and -l4 <= u4 <= l4):
            u2, u3, u4 = self._limit(u2, u3, u4)
        return u2, u3, u4

    def _limit(self, u2: float, u3: float, u4: float) -> tuple[float, float, float]:
        """Refuse non-finite outputs (naming the channel) and clamp the others to the limits."""
        result = []
        for ch, u, lim in zip(CHANNELS, (u2, u3, u4), self.limits):
            if not math.isfinite(u):
                raise ValueError(f"ANFIS {ch} output is not finite ({u!r}) for this state; the system is degenerate")
            if u > lim or u < -lim:
                self.clamped += 1
                log.debug("ANFIS %s output %.4g clamped to ±%.4g", ch, u, lim)
                u = lim if u > 0.0 else -lim
            result.append(u)
        return result[0], result[1], result[2]
