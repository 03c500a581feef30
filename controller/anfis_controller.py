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

import logging
import math
from collections.abc import Sequence
from pathlib import Path

from .anfis import AnfisModel
from .fis_io import FisFile, load_json
from .params import NominalParams
from .types import AttitudeReference, VehicleState

log = logging.getLogger(__name__)

CHANNELS = ("roll", "pitch", "yaw")
#: Where the shipped default systems live (written by ``quadcosim train-anfis``).
DEFAULT_DATA_DIR = Path(__file__).resolve().parent / "data"


def default_paths(data_dir: str | Path | None = None) -> tuple[Path, Path, Path]:
    """JSON files of the roll, pitch and yaw systems in ``data_dir`` (default: the shipped ones)."""
    d = Path(data_dir) if data_dir is not None else DEFAULT_DATA_DIR
    return tuple(d / f"anfis_{ch}.json" for ch in CHANNELS)  # type: ignore[return-value]


def load_default_systems(data_dir: str | Path | None = None) -> tuple[FisFile, FisFile, FisFile]:
    """Load the three trained systems; FileNotFoundError says how to produce them."""
    out = []
    for path in default_paths(data_dir):
        if not path.exists():
            raise FileNotFoundError(f"{path} not found: run `quadcosim train-anfis --out {path.parent}` to train it")
        out.append(load_json(path))
    return tuple(out)  # type: ignore[return-value]


def wrap_pi(angle: float) -> float:
    """Angle wrapped to [−π, π) [rad]."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


class _Channel:
    """Scalar evaluator of one two-input grid ANFIS (parameters unpacked into plain floats)."""

    __slots__ = ("mf1", "mf2", "rows")

    def __init__(self, model: AnfisModel) -> None:
        p = model.premise
        n = model.n_mf
        self.mf1 = tuple((float(p[0, j, 2]), 1.0 / float(p[0, j, 0]), float(p[0, j, 1])) for j in range(n))
        self.mf2 = tuple((float(p[1, j, 2]), 1.0 / float(p[1, j, 0]), float(p[1, j, 1])) for j in range(n))
        c = model.consequent
        self.rows = tuple(tuple(tuple(float(v) for v in c[i * n + j]) for j in range(n)) for i in range(n))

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
        pm = self.params
        self.limits = (pm.b * pm.omega_max**2, pm.b * pm.omega_max**2, 2.0 * pm.d * pm.omega_max**2)
        self.clamped = 0

    def reset(self) -> None:
        """The law is static; only the clamp counter is cleared."""
        self.clamped = 0

    def evaluate(self, e_roll: float, de_roll: float, e_pitch: float, de_pitch: float, e_yaw: float, de_yaw: float):
        """Raw outputs (U2 [N], U3 [N], U4 [N·m]) of the three systems for given errors (no checks, no clamp)."""
        return self._roll(e_roll, de_roll), self._pitch(e_pitch, de_pitch), self._yaw(e_yaw, de_yaw)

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
        sphi, cphi = math.sin(phi), math.cos(phi)
        ctheta = math.cos(theta)
        tq = q * sphi + r * cphi
        dphi = p + tq * math.tan(theta)
        dtheta = q * cphi - r * sphi
        dpsi = tq / ctheta
        out = self.evaluate(
            phi - phi_d, dphi - dphi_d, theta - theta_d, dtheta - dtheta_d, wrap_pi(psi - psi_d), dpsi - dpsi_d
        )
        result = []
        for ch, u, lim in zip(CHANNELS, out, self.limits):
            if not math.isfinite(u):
                raise ValueError(f"ANFIS {ch} output is not finite ({u!r}) for this state; the system is degenerate")
            if u > lim or u < -lim:
                self.clamped += 1
                log.debug("ANFIS %s output %.4g clamped to ±%.4g", ch, u, lim)
                u = lim if u > 0.0 else -lim
            result.append(u)
        return result[0], result[1], result[2]
