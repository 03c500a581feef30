"""ANFIS training pipeline: fly the backstepping teacher, log (e, ė, U) per channel, train, save.

1. **Operating points** come from a TOML file (``scenarios/training/default.toml``): manoeuvres
   of kinds ``hold`` (start off-level / spinning and hold the start position), ``step``
   (position and/or yaw step) and ``leg`` (follow waypoints at a speed, as the formation legs
   do), plus ``[random]`` excitation points drawn from the file's seed.
2. Each point is **flown** by the backstepping–backstepping cascade through the real
   co-simulation (:func:`quadcosim.flight.runner.run_scenario`: the plant FMU in a gateway process, the
   team controller process as its autopilot, MAVLink HIL over TCP, lockstep). ``hold`` and
   ``step`` points become the vehicles of shared runs (``batch`` per run, 50 m apart; their
   references never depend on each other: each is a rigid slot about a leader that holds its
   start); each ``leg`` is a run of its own, flown as the leader's path, with the followers it
   lists joining the triangle formation. A point's start state is the scenario's
   ``[team.initial]`` (start attitude, rates, velocity, and the position offset of a step).
   Per control step the telemetry of each vehicle gives, per channel, the error
   ``e = angle − desired`` (yaw wrapped to [−π, π)) from the plant's attitude and the reference
   the controller logged, the rate ``ė`` = Euler rate from the plant's body rates (the desired
   rates are zero for every scenario reference: the planner holds ψ_d constant and the outer
   loop does not differentiate φ_d, θ_d), and the requested control the controller logged:
   U2 [N] (roll), U3 [N] (pitch), U4 [N·m] (yaw). The teacher flew on what the HIL link told it
   (positions quantised to about 1 cm, velocities to 1 cm/s), so U is what the controller
   really commanded for the states it saw; the plant's own attitude differs from what it was
   told only by the float32 rounding of the HIL messages.
3. Each channel's data are **split** half and half into training and checking data (``split``:
   ``"points"`` = even-numbered operating points train, odd-numbered check, so the checking
   error measures how well the map carries over to manoeuvres not trained on; ``"alternate"``
   / ``"halves"`` split samples, see :func:`quadcosim.controller.laws.anfis.split_half`), and a
   16-rule ANFIS is **trained** by hybrid learning (default 2 epochs, the paper's).
4. The minimum-checking-error system of each channel is **written** as
   ``anfis_{roll,pitch,yaw}.json`` and ``.fis`` with its RMSE history and data ranges.

A pure (e, ė) → U map cannot represent what else the teacher reads (the gyroscopic and
cross-coupling terms, a1·θ̇ψ̇ etc.); those are small for these vehicles, and the operating points
span the errors the formation scenarios produce (tilts up to the outer loop's 30° limit, yaw
steps, rates of a few rad/s), so the learned map is close to the teacher's where it is used.

**Ranges against the paper's section 4** (:data:`PAPER_RANGES`, written beside ours in the
report): the paper's ranges are one-sided, as from one manoeuvre per channel, while the
operating points here tilt, spin and step both ways, so e and ė span both signs and reach
the outer loop's tilt limit and a few rad/s. Our outputs are U2, U3 [N] (roll and pitch moment
divided by the arm l) and U4 [N·m], bounded by what the mixer can deliver (about ±2.5 N and
±0.46 N·m for the OS4); the paper's (up to ~200, units not stated) cannot be moments of such a
vehicle (:data:`RANGE_NOTE`).
"""

from __future__ import annotations

import hashlib
import logging
import math
import shutil
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from quadcosim.controller.laws import anfis
from quadcosim.controller.laws.anfis_controller import CHANNELS, DEFAULT_DATA_DIR, wrap_pi
from quadcosim.controller.laws.fis_io import FisFile, save_fis, save_json

log = logging.getLogger(__name__)

KINDS = ("hold", "step", "leg")
SPLITS = ("points", *anfis.SPLIT_MODES)
INITIAL_KEYS = ("phi0", "theta0", "psi0", "vx0", "vy0", "vz0", "p0", "q0", "r0")
#: distance between the vehicles of one shared run [m] (steps are a few metres)
GRID_SPACING = 50.0
#: formation altitude of the training runs [m above home]
ALTITUDE = 10.0

#: The paper's section-4 data ranges (e, ė, output) per channel; its units are not stated.
PAPER_RANGES = {
    "roll": {"e": (-0.3123, 0.0156), "edot": (-0.889, 0.05057), "output": (-6.844, 0.9527)},
    "pitch": {"e": (-0.003404, 0.4045), "edot": (-0.6946, 0.15), "output": (-24.11, 3.344)},
    "yaw": {"e": (-0.3, 0.04915), "edot": (-3.306, 1.044), "output": (-67.58, 199.6)},
}
RANGE_NOTE = (
    "The paper's section-4 ranges are one-sided (one manoeuvre per channel); these operating points "
    "tilt, spin and step both ways, so e and edot span both signs. Outputs here are U2, U3 [N] "
    "(moment / arm length) and U4 [N*m], bounded by the mixer; the paper's outputs (up to ~200, "
    "units not stated) exceed any moment these vehicles can produce."
)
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
        Start state by FMU name (``phi0 theta0 psi0`` [rad], ``vx0 vy0 vz0`` [m/s] NED,
        ``p0 q0 r0`` [rad/s] body); the pipeline places the start position.
    offset : (3,) float
        ``step``: position step relative to the start, NED [m].
    yaw : float
        Desired heading [rad] (all kinds); the start heading is ``initial["psi0"]`` (default 0).
    waypoints : tuple of (2,) float
        ``leg``: the leader's waypoints relative to its start, north and east [m], flown at the
        training altitude.
    speed : float
        ``leg``: cruise speed along the path [m/s] (≤ 2, the velocity limit).
    followers : tuple of (2,) float
        ``leg``: start positions of followers relative to the leader, north and east [m]; they
        join the triangle formation (5 m legs) while the leader flies.
    """

    name: str
    kind: str
    duration: float
    initial: Mapping[str, float] = field(default_factory=dict)
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw: float = 0.0
    waypoints: tuple[tuple[float, float], ...] = ()
    speed: float = 1.5
    followers: tuple[tuple[float, float], ...] = ()

    def start_state(self) -> dict:
        """The scenario's ``[team.initial]`` table of this point (SI; see :mod:`quadcosim.core.schema.scenario`)."""
        g = self.initial.get
        return {
            "offset": [0.0 - float(v) for v in self.offset],  # the plant starts off the reference by −step
            "euler": [g("phi0", 0.0), g("theta0", 0.0), g("psi0", 0.0)],
            "velocity": [g("vx0", 0.0), g("vy0", 0.0), g("vz0", 0.0)],
            "rates": [g("p0", 0.0), g("q0", 0.0), g("r0", 0.0)],
        }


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
    batch: int = 9  # hold/step points flown as the vehicles of one run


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


def _vec2(value: object, where: str) -> tuple[float, float]:
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise ValueError(f"{where} must be a list of 2 numbers [north, east] in m, got {value!r}")
    out = tuple(float(v) for v in value)
    if not all(math.isfinite(v) for v in out):
        raise ValueError(f"{where} must be finite, got {value!r}")
    return out  # type: ignore[return-value]


#: the scenarios' per-axis velocity limit [m/s] (the paper's 2 m/s)
VELOCITY_LIMIT = 2.0


def _leg_speed(table: Mapping, where: str) -> float:
    speed = _float(table, "speed", where, 1.5, positive=True)
    if speed > VELOCITY_LIMIT:
        raise ValueError(f"{where}.speed {speed!r} m/s exceeds the velocity limit; allowed: (0, {VELOCITY_LIMIT:g}] m/s")
    return speed


def parse_point(table: Mapping, where: str) -> OperatingPoint:
    """An :class:`OperatingPoint` from one ``[[point]]`` table; ValueError names the bad field."""
    known = {"name", "kind", "duration", "initial", "offset", "yaw", "waypoints", "speed", "followers"}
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
        hint = " (start positions are placed by the pipeline; a step's 'offset' moves the target)" if bad & {"x0", "y0", "z0"} else ""
        raise ValueError(f"{where}.initial: unknown keys {sorted(bad)}; use {INITIAL_KEYS}{hint}")
    init = {k: _float(initial, k, f"{where}.initial") for k in initial}
    only = {"offset": "step", "waypoints": "leg", "speed": "leg", "followers": "leg"}
    for key, owner in only.items():
        if key in table and kind != owner:
            raise ValueError(f"{where}.{key} applies only to kind '{owner}', not '{kind}'")
    yaw = _float(table, "yaw", where, 0.0)
    if abs(yaw) > math.pi:
        raise ValueError(f"{where}.yaw must be in [-pi, pi] rad, got {yaw!r}")
    waypoints: tuple = ()
    followers: tuple = ()
    if kind == "leg":
        wps = table.get("waypoints")
        if not isinstance(wps, list) or not wps:
            raise ValueError(f"{where}.waypoints: a 'leg' needs a list of [north, east] offsets in m")
        waypoints = tuple(_vec2(w, f"{where}.waypoints[{i}]") for i, w in enumerate(wps))
        if any(np.linalg.norm(np.subtract(b, a)) == 0 for a, b in zip(((0.0, 0.0),) + waypoints, waypoints)):
            raise ValueError(f"{where}.waypoints: two consecutive waypoints coincide")
        fol = table.get("followers", [])
        if not isinstance(fol, list):
            raise ValueError(f"{where}.followers must be a list of [north, east] start offsets in m")
        followers = tuple(_vec2(f, f"{where}.followers[{i}]") for i, f in enumerate(fol))
    return OperatingPoint(
        name=str(table.get("name", where)),
        kind=kind,
        duration=_float(table, "duration", where, positive=True),
        initial=init,
        offset=_vec3(table.get("offset", [0.0, 0.0, 0.0]), f"{where}.offset"),
        yaw=yaw,
        waypoints=waypoints,
        speed=_leg_speed(table, where),
        followers=followers,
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
        batch=int(_float(s, "batch", "settings", base.batch, positive=True)),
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


def _samples(euler: np.ndarray, rates: np.ndarray, att_ref: np.ndarray, att_ref_rates: np.ndarray,
             u: np.ndarray) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per channel (e, ė) and U; all arrays (N, 3): φ θ ψ [rad], p q r [rad/s], references, U2..U4."""
    phi, theta = euler[:, 0], euler[:, 1]
    p, q, r = rates[:, 0], rates[:, 1], rates[:, 2]
    sphi, cphi = np.sin(phi), np.cos(phi)
    tq = q * sphi + r * cphi
    euler_rates = (p + tq * np.tan(theta), q * cphi - r * sphi, tq / np.cos(theta))
    out = {}
    for i, ch in enumerate(CHANNELS):
        e = euler[:, i] - att_ref[:, i]
        if ch == "yaw":
            e = np.array([wrap_pi(v) for v in e])
        edot = euler_rates[i] - att_ref_rates[:, i]
        out[ch] = (np.column_stack([e, edot]), u[:, i].copy())
    return out


def channel_samples(log_: Mapping[str, np.ndarray]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per channel, inputs (N, 2) = (e [rad], ė [rad/s]) and targets (N,) = U from a direct-fmpy log.

    ``log_`` is what :func:`quadcosim.flight.closed_loop.fly` returns (the test harness; training flies
    through the co-simulation, see :func:`telemetry_samples`).
    """
    st, refs, cmd = log_["state"], log_["refs"], log_["commands"]
    return _samples(st[:, 6:9], st[:, 9:12], refs[:, 3:6], refs[:, 6:9], cmd[:, 1:4])


def telemetry_samples(tel: Mapping[str, np.ndarray], duration: float | None = None) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per channel (e [rad], ė [rad/s]) and U from one vehicle's telemetry of a results folder.

    ``tel`` maps the columns of ``telemetry/<sysid>_<name>.csv`` (see DESIGN.md) to arrays. The
    attitude and body rates are the plant's, the references and U those the controller logged
    for the same step; the desired Euler rates of scenario references are zero (see the module
    docstring). Rows after ``duration`` [s] are left out.
    """
    missing = [c for c in ("t", "phi", "theta", "psi", "p", "q", "r", "phi_ref", "theta_ref", "psi_ref", "U2", "U3", "U4")
               if c not in tel]
    if missing:
        raise ValueError(f"telemetry lacks the columns {missing}; is it a quadcosim results folder's telemetry?")
    keep = np.ones(len(tel["t"]), dtype=bool) if duration is None else tel["t"] <= duration + 1e-9
    # rows the controller did not answer (no reference logged) carry NaN references: drop them
    col = lambda *names: np.column_stack([tel[n][keep] for n in names])  # noqa: E731
    ref = col("phi_ref", "theta_ref", "psi_ref")
    ok = np.all(np.isfinite(ref), axis=1)
    euler, rates, u = col("phi", "theta", "psi")[ok], col("p", "q", "r")[ok], col("U2", "U3", "U4")[ok]
    return _samples(euler, rates, ref[ok], np.zeros_like(ref[ok]), u)


@dataclass(frozen=True)
class TrainingRun:
    """One co-simulation run of the pipeline.

    Attributes
    ----------
    scenario : dict
        The scenario as TOML-ready data (see :mod:`quadcosim.core.schema.scenario`).
    vehicles : tuple of (sysid, name, point index, duration [s])
        Which telemetry belongs to which operating point, and how much of it.
    """

    scenario: dict
    vehicles: tuple[tuple[int, str, int, float], ...]


def _team_entry(name: str, role: str, position: Sequence[float], pt: OperatingPoint | None, vehicle: str) -> dict:
    entry = {"name": name, "role": role, "position": [float(v) for v in position], "vehicle": vehicle}
    if pt is not None:
        entry["yaw"] = float(pt.yaw)
        entry["initial"] = pt.start_state()
    return entry


def _base_scenario(name: str, duration: float, settings: TrainingSettings) -> dict:
    return {
        "name": name,
        "description": "ANFIS training operating points flown by the backstepping-backstepping teacher",
        "duration": float(duration),
        "dt": float(settings.dt),
        "controller": "backstepping",
        "seed": int(settings.seed),
        "results": {"decimation": int(settings.decimate)},
        "formation": {"altitude": ALTITUDE},
    }


def training_runs(points: Sequence[OperatingPoint], settings: TrainingSettings) -> list[TrainingRun]:
    """The co-simulation runs that fly ``points`` (see the module docstring), in a fixed order."""
    z = -ALTITUDE
    runs: list[TrainingRun] = []
    still = [i for i, p in enumerate(points) if p.kind != "leg"]
    for k in range(0, len(still), settings.batch):
        group = still[k:k + settings.batch]
        duration = max(points[i].duration for i in group)
        sc = _base_scenario(f"train_points{k // settings.batch}", duration, settings)
        # the leader holds its start for the whole run; every other vehicle is a rigid slot
        # GRID_SPACING metres further east, so no reference depends on another vehicle's flight
        sc["path"] = {"kind": "straight", "length": 1.0, "start_time": float(duration)}
        team, offsets, vehicles = [], [], []
        for j, i in enumerate(group):
            name = f"p{i:03d}"
            team.append(_team_entry(name, "leader" if j == 0 else "follower", (0.0, GRID_SPACING * j, z), points[i],
                                    settings.vehicle))
            if j:
                offsets.append([0.0, GRID_SPACING * j, 0.0])
            vehicles.append((j + 1, name, i, points[i].duration))
        sc["team"] = team
        sc["formation"].update({"shape": "custom", "offsets": offsets} if offsets else {})
        runs.append(TrainingRun(sc, tuple(vehicles)))
    for i, pt in enumerate(points):
        if pt.kind != "leg":
            continue
        sc = _base_scenario(f"train_leg{i:03d}", pt.duration, settings)
        sc["path"] = {"kind": "waypoints", "waypoints": [list(w) for w in pt.waypoints], "speed": float(pt.speed),
                      "velocity_limit": VELOCITY_LIMIT}
        name = f"p{i:03d}"
        team = [_team_entry(name, "leader", (0.0, 0.0, z), pt, settings.vehicle)]
        vehicles = [(1, name, i, pt.duration)]
        for j, f in enumerate(pt.followers):
            fname = f"p{i:03d}f{j + 1}"
            team.append(_team_entry(fname, "follower", (f[0], f[1], z), None, settings.vehicle))
            team[-1]["yaw"] = float(pt.yaw)
            vehicles.append((j + 2, fname, i, pt.duration))
        sc["team"] = team
        runs.append(TrainingRun(sc, tuple(vehicles)))
    return runs


def fly_points(
    points: Sequence[OperatingPoint],
    settings: TrainingSettings,
    runs_dir: str | Path | None = None,
) -> list[dict[str, tuple[np.ndarray, np.ndarray]]]:
    """Fly every point through the co-simulation; per point, per channel samples (e, ė) → U.

    Parameters
    ----------
    points, settings
        From :func:`load_points`.
    runs_dir : path, optional
        Keep the runs' results folders here (default: a temporary folder, removed afterwards).

    Returns
    -------
    list
        One mapping per point, in the order of ``points``: channel → (inputs (N, 2), U (N,));
        a leg's samples are those of every vehicle of its run, leader first.

    Raises
    ------
    RuntimeError
        A run failed or a vehicle's flight diverged (names the point).
    """
    import tempfile

    from quadcosim.results import layout
    from quadcosim.results import telemetry
    from quadcosim.flight.runner import run_scenario
    from quadcosim.core.schema.scenario import parse_scenario

    per_point: list[list[dict]] = [[] for _ in points]
    with tempfile.TemporaryDirectory(prefix="quadcosim-train-") as tmp:
        where = Path(runs_dir) if runs_dir is not None else Path(tmp)
        where.mkdir(parents=True, exist_ok=True)
        for run in training_runs(points, settings):
            sc = parse_scenario(run.scenario, run.scenario["name"])
            name = sc.name
            if (where / name).exists():
                shutil.rmtree(where / name)
            res = run_scenario(sc, where, progress=False, folder_name=name, write_results=False)
            if res.status != "done":
                raise RuntimeError(f"training run {name} ended {res.status}; see {res.folder}")
            telemetry.merge_run(res.folder, [(sysid, vname) for sysid, vname, _, _ in run.vehicles])
            shutil.rmtree(res.folder / layout.WORK_DIR, ignore_errors=True)  # configs and logs of a good run
            for sysid, vname, i, duration in run.vehicles:
                tel, _ = telemetry.read_telemetry(layout.telemetry_path(res.folder, sysid, vname))
                state = np.column_stack([tel[c] for c in ("x", "y", "z", "phi", "theta", "psi")])
                if not np.all(np.isfinite(state)) or np.any(tel.get("on_ground", np.zeros(1)) > 0):
                    raise RuntimeError(f"operating point {points[i].name!r} ({vname} of {name}): the teacher's flight diverged")
                per_point[i].append(telemetry_samples(tel, duration))
            log.info("flew %s: %d vehicle(s), %.1f s", name, len(run.vehicles), sc.duration)
    data = []  # the runs wrote every settings.decimate-th step only (layout.decimation)
    for i, parts in enumerate(per_point):
        data.append({ch: (np.vstack([p[ch][0] for p in parts]), np.concatenate([p[ch][1] for p in parts]))
                     for ch in CHANNELS})
        log.info("point %s (%s, %.1f s): %d samples", points[i].name, points[i].kind, points[i].duration,
                 len(data[-1]["roll"][1]))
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
    runs_dir: str | Path | None = None,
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
    runs_dir : path, optional
        Keep the co-simulation runs' results folders here (default: removed after the flights).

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
        "plant": f"Quadrotor.fmu, vehicle {settings.vehicle!r}",
        "flown_by": "quadcosim.flight.runner.run_scenario: gateway process (FMU) <-> controller process over MAVLink HIL, lockstep",
        "samples": "e, edot from the plant's attitude and body rates and the controller's logged references; U as logged",
        "n_runs": len(training_runs(points, settings)),
        "dt": settings.dt,
        "quadcosim_version": pkg_version,
        "numpy_version": np.__version__,
    }
    data = fly_points(points, settings, runs_dir)
    systems = train_channels(data, settings, provenance)
    out = Path(out_dir) if out_dir is not None else DEFAULT_DATA_DIR
    out.mkdir(parents=True, exist_ok=True)
    files = []
    for ch, f in systems.items():
        files.append(str(save_json(f, out / f"anfis_{ch}.json")))
        files.append(str(save_fis(f, out / f"anfis_{ch}.fis")))
    rep = {"settings": dict(settings.__dict__), "provenance": provenance, "channels": report(systems),
           "ranges_vs_paper": RANGE_NOTE}
    (out / "training_report.json").write_text(json.dumps(rep, indent=1) + "\n", encoding="utf-8")
    rep["files"] = files + [str(out / "training_report.json")]
    return rep
