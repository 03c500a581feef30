"""ANFIS training pipeline: fly the backstepping teacher, log (e, ė, U) per channel, train, save.

1. **Operating points** come from a TOML file (``scenarios/training/default.toml``): manoeuvres
   of kinds ``hold`` (start off-level / spinning and hold the start position), ``step``
   (position and/or yaw step) and ``leg`` (follow waypoints at a speed, as the formation legs
   do), plus ``[random]`` excitation points drawn from the file's seed.
2. Each point is **flown** closed-loop by the backstepping–backstepping cascade on the real plant
   FMU (:func:`quadcosim.closed_loop.fly`). Every control step logs, per channel, the error
   ``e = angle − desired`` (yaw wrapped to [−π, π)), its rate ``ė = (Euler rate) − (desired
   rate)`` and the teacher's requested control: U2 [N] (roll), U3 [N] (pitch), U4 [N·m] (yaw).
3. Each channel's data are **split** half and half into training and checking data (``split``:
   ``"points"`` = even-numbered operating points train, odd-numbered check, so the checking
   error measures how well the map carries over to manoeuvres not trained on; ``"alternate"``
   / ``"halves"`` split samples, see :func:`quadcosim.controller.anfis.split_half`), and a
   16-rule ANFIS is **trained** by hybrid learning (default 2 epochs, the paper's).
4. The minimum-checking-error system of each channel is **written** as
   ``anfis_{roll,pitch,yaw}.json`` and ``.fis`` with its RMSE history and data ranges.

A pure (e, ė) → U map cannot represent what else the teacher reads (the gyroscopic and
cross-coupling terms, a1·θ̇ψ̇ etc.); those are small for these vehicles, and the operating points
span the errors the formation scenarios produce (tilts up to the outer loop's 30° limit, yaw
steps, rates of a few rad/s), so the learned map is close to the teacher's where it is used.
"""

from __future__ import annotations

import hashlib
import logging
import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from . import anfis
from .anfis_controller import CHANNELS, DEFAULT_DATA_DIR, wrap_pi
from .fis_io import FisFile, save_fis, save_json
from .params import NominalParams
from .types import PositionReference

log = logging.getLogger(__name__)

KINDS = ("hold", "step", "leg")
SPLITS = ("points", *anfis.SPLIT_MODES)
INITIAL_KEYS = ("x0", "y0", "z0", "phi0", "theta0", "psi0", "vx0", "vy0", "vz0", "p0", "q0", "r0")
DEFAULT_START = (0.0, 0.0, -10.0)  # NED [m], 10 m above home

#: The paper's section-4 data ranges (e, ė, output) per channel; its units are not stated.
PAPER_RANGES = {
    "roll": {"e": (-0.3123, 0.0156), "edot": (-0.889, 0.05057), "output": (-6.844, 0.9527)},
    "pitch": {"e": (-0.003404, 0.4045), "edot": (-0.6946, 0.15), "output": (-24.11, 3.344)},
    "yaw": {"e": (-0.3, 0.04915), "edot": (-3.306, 1.044), "output": (-67.58, 199.6)},
}
INPUT_NAMES = {
    "roll": ("e_roll", "edot_roll"),
    "pitch": ("e_pitch", "edot_pitch"),
    "yaw": ("e_yaw", "edot_yaw"),
}
OUTPUTS = {"roll": ("U2", "N"), "pitch": ("U3", "N"), "yaw": ("U4", "N*m")}


# ------------------------------------------------------------------------------ operating points


@dataclass(frozen=True)
class OperatingPoint:
    """One manoeuvre flown by the teacher.

    Attributes
    ----------
    name : str
    kind : {"hold", "step", "leg"}
    duration : float
        Flight time [s].
    initial : dict
        Initial state by FMU name (``x0 … r0``), SI (m, m/s, rad, rad/s); position defaults to
        :data:`DEFAULT_START`.
    offset : (3,) float
        ``step``: position step relative to the start, NED [m].
    yaw : float
        Desired heading [rad] (all kinds).
    waypoints : tuple of (3,) float
        ``leg``: waypoints relative to the start, NED [m], flown in order from the start.
    speed : float
        ``leg``: speed along the path [m/s].
    """

    name: str
    kind: str
    duration: float
    initial: Mapping[str, float] = field(default_factory=dict)
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw: float = 0.0
    waypoints: tuple[tuple[float, float, float], ...] = ()
    speed: float = 1.5

    @property
    def start(self) -> np.ndarray:
        return np.array([self.initial.get(k, d) for k, d in zip(("x0", "y0", "z0"), DEFAULT_START)], dtype=float)

    def reference(self):
        """t [s] → PositionReference for this manoeuvre."""
        start = self.start
        yaw = float(self.yaw)
        if self.kind == "hold":
            ref = PositionReference(start, yaw=yaw)
            return lambda t: ref
        if self.kind == "step":
            ref = PositionReference(start + np.asarray(self.offset, dtype=float), yaw=yaw)
            return lambda t: ref
        pts = np.vstack([start] + [start + np.asarray(w, dtype=float) for w in self.waypoints])
        seg = np.diff(pts, axis=0)
        lengths = np.linalg.norm(seg, axis=1)
        cum = np.concatenate([[0.0], np.cumsum(lengths)])
        speed = float(self.speed)

        def leg(t: float) -> PositionReference:
            s = speed * t
            if s >= cum[-1]:
                return PositionReference(pts[-1].copy(), yaw=yaw)
            i = int(np.searchsorted(cum, s, side="right") - 1)
            u = seg[i] / lengths[i]
            return PositionReference(pts[i] + u * (s - cum[i]), velocity=u * speed, yaw=yaw)

        return leg


@dataclass(frozen=True)
class TrainingSettings:
    """Settings of a training run (the ``[settings]`` table; units beside each)."""

    dt: float = 0.004  # s, control step
    epochs: int = 2
    n_mf: int = 4
    step_size: float = 0.01
    decrease_rate: float = 0.9
    increase_rate: float = 1.1
    split: str = "points"
    seed: int = 1
    vehicle: str = "os4"
    decimate: int = 1  # keep every n-th control step


def _float(table: Mapping, key: str, where: str, default: float | None = None, positive: bool = False) -> float:
    if key not in table:
        if default is None:
            raise ValueError(f"{where}: missing '{key}'")
        return default
    value = table[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{where}.{key} must be a finite number, got {value!r}")
    if positive and value <= 0:
        raise ValueError(f"{where}.{key} must be > 0, got {value!r}")
    return float(value)


def _vec3(value: object, where: str) -> tuple[float, float, float]:
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        raise ValueError(f"{where} must be a list of 3 numbers [north, east, down] in m, got {value!r}")
    out = tuple(float(v) for v in value)
    if not all(math.isfinite(v) for v in out):
        raise ValueError(f"{where} must be finite, got {value!r}")
    return out  # type: ignore[return-value]


def parse_point(table: Mapping, where: str) -> OperatingPoint:
    """An :class:`OperatingPoint` from one ``[[point]]`` table; ValueError names the bad field."""
    known = {"name", "kind", "duration", "initial", "offset", "yaw", "waypoints", "speed"}
    unknown = set(table) - known
    if unknown:
        raise ValueError(f"{where}: unknown keys {sorted(unknown)}; allowed: {sorted(known)}")
    kind = table.get("kind")
    if kind not in KINDS:
        raise ValueError(f"{where}.kind must be one of {KINDS}, got {kind!r}")
    initial = table.get("initial", {})
    if not isinstance(initial, Mapping):
        raise ValueError(f"{where}.initial must be a table of FMU initial-state names")
    bad = set(initial) - set(INITIAL_KEYS)
    if bad:
        raise ValueError(f"{where}.initial: unknown keys {sorted(bad)}; use {INITIAL_KEYS}")
    init = {k: _float(initial, k, f"{where}.initial") for k in initial}
    only = {"offset": "step", "waypoints": "leg", "speed": "leg"}
    for key, owner in only.items():
        if key in table and kind != owner:
            raise ValueError(f"{where}.{key} applies only to kind '{owner}', not '{kind}'")
    waypoints: tuple = ()
    if kind == "leg":
        wps = table.get("waypoints")
        if not isinstance(wps, list) or not wps:
            raise ValueError(f"{where}.waypoints: a 'leg' needs a list of [north, east, down] offsets in m")
        waypoints = tuple(_vec3(w, f"{where}.waypoints[{i}]") for i, w in enumerate(wps))
        if any(np.linalg.norm(np.subtract(b, a)) == 0 for a, b in zip(((0.0, 0.0, 0.0),) + waypoints, waypoints)):
            raise ValueError(f"{where}.waypoints: two consecutive waypoints coincide")
    return OperatingPoint(
        name=str(table.get("name", where)),
        kind=kind,
        duration=_float(table, "duration", where, positive=True),
        initial=init,
        offset=_vec3(table.get("offset", [0.0, 0.0, 0.0]), f"{where}.offset"),
        yaw=_float(table, "yaw", where, 0.0),
        waypoints=waypoints,
        speed=_float(table, "speed", where, 1.5, positive=True),
    )


def random_points(spec: Mapping, seed: int) -> list[OperatingPoint]:
    """Excitation points of the ``[random]`` table, drawn with ``seed`` (reproducible).

    Keys (all optional): ``count``; ``duration`` [s]; ``attitude`` max |φ0|, |θ0| [rad];
    ``rate`` max |p0|, |q0|, |r0| [rad/s]; ``yaw`` max |ψ step| [rad]; ``step`` max horizontal
    step [m]; ``climb`` max vertical step [m]. Each point starts at a random attitude and rates
    and steps to a random position and heading.
    """
    where = "random"
    count = int(_float(spec, "count", where, 0.0))
    if count < 0:
        raise ValueError("random.count must be ≥ 0")
    duration = _float(spec, "duration", where, 4.0, positive=True)
    att = _float(spec, "attitude", where, 0.3)
    rate = _float(spec, "rate", where, 1.0)
    yaw = _float(spec, "yaw", where, 0.8)
    step = _float(spec, "step", where, 3.0)
    climb = _float(spec, "climb", where, 1.0)
    rng = np.random.default_rng(seed)
    points = []
    for i in range(count):
        u = [float(v) for v in rng.uniform(-1.0, 1.0, 9)]
        initial = {"phi0": att * u[0], "theta0": att * u[1], "p0": rate * u[2], "q0": rate * u[3], "r0": rate * u[4]}
        points.append(
            OperatingPoint(
                name=f"random{i}",
                kind="step",
                duration=duration,
                initial=initial,
                offset=(step * u[5], step * u[6], climb * u[7]),
                yaw=yaw * u[8],
            )
        )
    return points


def load_points(
    path: str | Path, *, epochs: int | None = None, seed: int | None = None
) -> tuple[TrainingSettings, list[OperatingPoint], dict]:
    """Settings and operating points of a training file (TOML); ValueError names what is wrong.

    ``epochs`` and ``seed`` override the file's settings (the random points are drawn with the
    final seed).

    Returns
    -------
    settings, points, raw
        ``raw`` is the parsed file (for provenance).
    """
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: not valid TOML ({exc})") from exc
    unknown = set(raw) - {"settings", "point", "random", "description"}
    if unknown:
        raise ValueError(f"{path}: unknown top-level keys {sorted(unknown)}; allowed: settings, point, random, description")
    s = raw.get("settings", {})
    base = TrainingSettings()
    known = set(TrainingSettings.__dataclass_fields__)
    if set(s) - known:
        raise ValueError(f"{path} [settings]: unknown keys {sorted(set(s) - known)}; allowed: {sorted(known)}")
    settings = TrainingSettings(
        dt=_float(s, "dt", "settings", base.dt, positive=True),
        epochs=int(_float(s, "epochs", "settings", base.epochs, positive=True)),
        n_mf=int(_float(s, "n_mf", "settings", base.n_mf, positive=True)),
        step_size=_float(s, "step_size", "settings", base.step_size, positive=True),
        decrease_rate=_float(s, "decrease_rate", "settings", base.decrease_rate, positive=True),
        increase_rate=_float(s, "increase_rate", "settings", base.increase_rate, positive=True),
        split=str(s.get("split", base.split)),
        seed=int(_float(s, "seed", "settings", base.seed)),
        vehicle=str(s.get("vehicle", base.vehicle)),
        decimate=int(_float(s, "decimate", "settings", base.decimate, positive=True)),
    )
    if epochs is not None:
        if int(epochs) != epochs or epochs < 1:
            raise ValueError(f"epochs must be an integer ≥ 1, got {epochs!r}")
        settings = replace(settings, epochs=int(epochs))
    if seed is not None:
        settings = replace(settings, seed=int(seed))
    if settings.split not in SPLITS:
        raise ValueError(f"{path} [settings].split must be one of {SPLITS}, got {settings.split!r}")
    tables = raw.get("point", [])
    if not isinstance(tables, list):
        raise ValueError(f"{path}: 'point' must be an array of tables ([[point]])")
    points = [parse_point(t, f"point[{i}]") for i, t in enumerate(tables)]
    points += random_points(raw.get("random", {}), settings.seed)
    if len(points) < 2:
        raise ValueError(f"{path}: at least 2 operating points are needed (training and checking)")
    return settings, points, raw


# ------------------------------------------------------------------------------------- flying


def channel_samples(log_: Mapping[str, np.ndarray]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per channel, inputs (N, 2) = (e [rad], ė [rad/s]) and targets (N,) = U from a flight log.

    ``log_`` is what :func:`quadcosim.closed_loop.fly` returns.
    """
    st = log_["state"]
    refs = log_["refs"]
    cmd = log_["commands"]
    phi, theta, psi = st[:, 6], st[:, 7], st[:, 8]
    p, q, r = st[:, 9], st[:, 10], st[:, 11]
    sphi, cphi = np.sin(phi), np.cos(phi)
    tq = q * sphi + r * cphi
    rates = (p + tq * np.tan(theta), q * cphi - r * sphi, tq / np.cos(theta))
    angles = (phi, theta, psi)
    out = {}
    for i, ch in enumerate(CHANNELS):
        e = angles[i] - refs[:, 3 + i]
        if ch == "yaw":
            e = np.array([wrap_pi(v) for v in e])
        edot = rates[i] - refs[:, 6 + i]
        out[ch] = (np.column_stack([e, edot]), cmd[:, 1 + i].copy())
    return out


def fly_points(
    points: Sequence[OperatingPoint],
    settings: TrainingSettings,
    params: NominalParams | None = None,
    fmu_path: str | Path | None = None,
) -> list[dict[str, tuple[np.ndarray, np.ndarray]]]:
    """Fly every point with the backstepping–backstepping cascade; per point, per channel samples."""
    from quadcosim.closed_loop import fly, vehicle_parameters

    from .cascade import make_cascade

    if params is None:
        params = NominalParams.from_mapping(vehicle_parameters(settings.vehicle))
    data = []
    for pt in points:
        cascade = make_cascade(params)
        flight = fly(
            cascade,
            pt.reference(),
            pt.duration,
            dt=settings.dt,
            vehicle=settings.vehicle,
            initial=dict(pt.initial),
            fmu_path=fmu_path,
        )
        samples = channel_samples(flight)
        k = settings.decimate
        data.append({ch: (x[::k], y[::k]) for ch, (x, y) in samples.items()})
        if not np.all(np.isfinite(flight["state"])):
            raise RuntimeError(f"operating point {pt.name!r}: the teacher's flight diverged")
        log.info("flew %s (%s, %.1f s): %d samples", pt.name, pt.kind, pt.duration, len(samples["roll"][1]))
    return data


# ------------------------------------------------------------------------------------ training


def split_channel(per_point: Sequence[tuple[np.ndarray, np.ndarray]], split: str):
    """Training and checking data of one channel from per-point samples (see module doc)."""
    if split == "points":
        xt = np.vstack([x for i, (x, _) in enumerate(per_point) if i % 2 == 0])
        yt = np.concatenate([y for i, (_, y) in enumerate(per_point) if i % 2 == 0])
        xc = np.vstack([x for i, (x, _) in enumerate(per_point) if i % 2 == 1])
        yc = np.concatenate([y for i, (_, y) in enumerate(per_point) if i % 2 == 1])
        return xt, yt, xc, yc
    x = np.vstack([x for x, _ in per_point])
    y = np.concatenate([y for _, y in per_point])
    return anfis.split_half(x, y, split)


def _range(a: np.ndarray) -> list[float]:
    return [float(np.min(a)), float(np.max(a))]


def train_channels(
    data: Sequence[Mapping[str, tuple[np.ndarray, np.ndarray]]],
    settings: TrainingSettings,
    provenance: Mapping | None = None,
) -> dict[str, FisFile]:
    """Train one ANFIS per channel; returns the minimum-checking-error systems as FisFile."""
    out = {}
    for ch in CHANNELS:
        xt, yt, xc, yc = split_channel([d[ch] for d in data], settings.split)
        res = anfis.train(
            xt,
            yt,
            xc,
            yc,
            n_mf=settings.n_mf,
            epochs=settings.epochs,
            step_size=settings.step_size,
            decrease_rate=settings.decrease_rate,
            increase_rate=settings.increase_rate,
        )
        x_all = np.vstack([xt, xc])
        y_all = np.concatenate([yt, yc])
        name, unit = OUTPUTS[ch]
        out[ch] = FisFile(
            model=res.best_check,
            name=f"anfis_{ch}",
            input_names=INPUT_NAMES[ch],
            input_units=("rad", "rad/s"),
            output_name=name,
            output_unit=unit,
            input_ranges=np.array([_range(x_all[:, 0]), _range(x_all[:, 1])]),
            output_range=tuple(_range(y_all)),
            training={
                "method": "hybrid (LSE consequents + normalised-gradient premise step), MATLAB anfis semantics",
                "selected": "minimum checking error",
                "selected_epoch": res.best_check_epoch,
                "best_train_epoch": res.best_train_epoch,
                "train_rmse": res.train_rmse.tolist(),
                "check_rmse": res.check_rmse.tolist(),
                "step_sizes": res.step_sizes.tolist(),
                "n_train": int(len(yt)),
                "n_check": int(len(yc)),
                "split": settings.split,
                "epochs": settings.epochs,
                "n_mf": settings.n_mf,
                "initial_step_size": settings.step_size,
                "decrease_rate": settings.decrease_rate,
                "increase_rate": settings.increase_rate,
                "initial_check_rmse": anfis.rmse(res.initial, xc, yc),
            },
            seed=settings.seed,
            provenance=dict(provenance or {}),
        )
    return out


def report(systems: Mapping[str, FisFile]) -> dict:
    """Per channel: final train/check RMSE, data ranges and the paper's ranges beside them."""
    rep = {}
    for ch, f in systems.items():
        tr = f.training
        rep[ch] = {
            "output": f"{f.output_name} [{f.output_unit}]",
            "train_rmse": tr["train_rmse"],
            "check_rmse": tr["check_rmse"],
            "selected_epoch": tr["selected_epoch"],
            "n_train": tr["n_train"],
            "n_check": tr["n_check"],
            "e_range": f.input_ranges[0].tolist(),
            "edot_range": f.input_ranges[1].tolist(),
            "output_range": list(f.output_range),
            "paper": PAPER_RANGES[ch],
        }
    return rep


def run_training(
    points_file: str | Path,
    out_dir: str | Path | None = None,
    *,
    epochs: int | None = None,
    seed: int | None = None,
    fmu_path: str | Path | None = None,
) -> dict:
    """The whole pipeline; writes ``anfis_{roll,pitch,yaw}.json``/``.fis`` and ``training_report.json``.

    Parameters
    ----------
    points_file : path
        Operating-point file (TOML; see ``scenarios/training/default.toml``).
    out_dir : path, optional
        Where to write (default: the package's ``controller/data``, the shipped default).
    epochs, seed : int, optional
        Override the file's settings.
    fmu_path : path, optional
        Plant FMU (default: built on demand).

    Returns
    -------
    dict
        The report (see :func:`report`) plus the files written.
    """
    import json

    settings, points, _raw = load_points(points_file, epochs=epochs, seed=seed)

    points_path = Path(points_file)
    try:
        from importlib.metadata import version

        pkg_version = version("quadcosim")
    except Exception:  # pragma: no cover - not installed
        pkg_version = "unknown"
    provenance = {
        "points_file": points_path.name,
        "points_sha256": hashlib.sha256(points_path.read_bytes()).hexdigest(),
        "n_points": len(points),
        "teacher": "BacksteppingAttitude with default AttitudeGains, default PositionController",
        "plant": f"Quadrotor.fmu, vehicle {settings.vehicle!r}, closed loop by quadcosim.closed_loop.fly",
        "dt": settings.dt,
        "quadcosim_version": pkg_version,
        "numpy_version": np.__version__,
    }
    data = fly_points(points, settings, fmu_path=fmu_path)
    systems = train_channels(data, settings, provenance)
    out = Path(out_dir) if out_dir is not None else DEFAULT_DATA_DIR
    out.mkdir(parents=True, exist_ok=True)
    files = []
    for ch, f in systems.items():
        files.append(str(save_json(f, out / f"anfis_{ch}.json")))
        files.append(str(save_fis(f, out / f"anfis_{ch}.fis")))
    rep = {"settings": dict(settings.__dict__), "provenance": provenance, "channels": report(systems)}
    (out / "training_report.json").write_text(json.dumps(rep, indent=1) + "\n", encoding="utf-8")
    rep["files"] = files + [str(out / "training_report.json")]
    return rep
