"""Figures of merit of a run, as pure functions of its telemetry (NED, SI).

Every function states its definition. :func:`compute_metrics` gathers them into the JSON-able
dict written to ``metrics.json``; its floats are rounded to :data:`SIGNIFICANT_DIGITS`
significant digits so the file reads well and is the same wherever the same flight is replayed.
Machine-dependent figures (wall time, real-time factor) never go here: see
:func:`quadcosim.results.layout.write_timing`.

Samples are the telemetry rows (one per exchange step, or decimated uniformly), so a "mean over
the run" is the mean over rows; integrals use the trapezoidal rule on the rows' times. Cells
that are ``nan`` (e.g. a plant row that had no controller answer) are left out.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from itertools import combinations
from pathlib import Path

import numpy as np

from quadcosim.core.schema.scenario import Disturbance, Scenario, StationaryObstacle
from quadcosim.results.layout import METRICS_FILE

from quadcosim.results.load import Run, VehicleRun

SIGNIFICANT_DIGITS = 6
AXES = ("x", "y", "z")


@dataclass(frozen=True)
class MetricSettings:
    """Thresholds of the metric definitions.

    Attributes
    ----------
    convergence_band : float
        Formation error norm [m] under which a follower counts as in formation.
    convergence_hold : float
        Time [s] the error must stay within the band for convergence to be declared.
    rejection_margin : float
        Band [m] above the pre-disturbance error within which a disturbance counts as rejected.
    rejection_hold : float
        Time [s] the error must stay within that band (or until the run ends).
    pre_disturbance_window : float
        Window [s] before a disturbance over which the pre-disturbance error is taken (its maximum).
    series_interval : float
        Spacing [s] of the formation error time series kept in ``metrics.json``.
    """

    convergence_band: float = 0.5
    convergence_hold: float = 2.0
    rejection_margin: float = 0.1
    rejection_hold: float = 1.0
    pre_disturbance_window: float = 2.0
    series_interval: float = 1.0


# --------------------------------------------------------------------------------------------
# small numeric helpers


def rms(values: np.ndarray) -> float:
    """Root mean square over the finite samples of ``values`` (nan if there are none)."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    return float(np.sqrt(np.mean(v * v))) if v.size else math.nan


def integral(t: np.ndarray, f: np.ndarray) -> float:
    """∫ f dt by the trapezoidal rule [unit of f · s]; intervals touching a nan sample are left out."""
    t = np.asarray(t, dtype=float)
    f = np.asarray(f, dtype=float)
    if t.size < 2:
        return 0.0
    seg = 0.5 * (f[1:] + f[:-1]) * np.diff(t)
    return float(np.sum(seg[np.isfinite(seg)]))


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angles wrapped to [−π, π) [rad]."""
    return (np.asarray(a, dtype=float) + np.pi) % (2.0 * np.pi) - np.pi


def resample(t_src: np.ndarray, values: np.ndarray, t_dst: np.ndarray) -> np.ndarray:
    """``values`` (N,) or (N, k) sampled at ``t_src``, at times ``t_dst``.

    Exact copy where the two clocks agree to the microsecond (lockstep vehicles share one clock);
    otherwise linear interpolation, and nan outside ``t_src``'s span.
    """
    t_src = np.asarray(t_src, dtype=float)
    t_dst = np.asarray(t_dst, dtype=float)
    values = np.asarray(values, dtype=float)
    if t_src.shape == t_dst.shape and np.array_equal(np.round(t_src * 1e6), np.round(t_dst * 1e6)):
        return values.copy()
    if len(t_src) == 0:
        return np.full((len(t_dst),) + values.shape[1:], np.nan)
    cols = values.reshape(len(t_src), -1)
    out = np.column_stack([np.interp(t_dst, t_src, c, left=np.nan, right=np.nan) for c in cols.T])
    return out.reshape((len(t_dst),) + values.shape[1:])


def min_norm_piecewise_linear(t: np.ndarray, d: np.ndarray) -> tuple[float, float]:
    """Minimum of |d(t)| and when it occurs, for a vector d sampled at ``t`` and linear in between.

    Parameters
    ----------
    t : (N,) sample times [s]
    d : (N, k) vector samples (e.g. relative position [m])

    Returns
    -------
    (minimum, time) ; (nan, nan) if no finite sample. On each interval the closest point of the
    straight segment d_k → d_{k+1} is found in closed form, so two vehicles that cross between
    samples are not reported farther apart than they came.
    """
    t = np.asarray(t, dtype=float)
    d = np.asarray(d, dtype=float).reshape(len(t), -1)
    ok = np.all(np.isfinite(d), axis=1)
    if not ok.any():
        return math.nan, math.nan
    norms = np.where(ok, np.linalg.norm(np.where(ok[:, None], d, 0.0), axis=1), np.inf)
    k = int(np.argmin(norms))
    best, best_t = float(norms[k]), float(t[k])
    if len(t) >= 2:
        d0, d1 = d[:-1], d[1:]
        delta = d1 - d0
        seg_ok = ok[:-1] & ok[1:]
        dd = np.einsum("ij,ij->i", delta, delta)
        with np.errstate(invalid="ignore", divide="ignore"):
            s = np.where(dd > 0, -np.einsum("ij,ij->i", np.where(seg_ok[:, None], d0, 0.0), delta) / dd, 0.0)
        s = np.clip(np.nan_to_num(s), 0.0, 1.0)
        closest = d0 + s[:, None] * delta
        cn = np.where(seg_ok, np.linalg.norm(np.where(seg_ok[:, None], closest, 0.0), axis=1), np.inf)
        j = int(np.argmin(cn))
        if cn[j] < best:
            best = float(cn[j])
            best_t = float(t[j] + s[j] * (t[j + 1] - t[j]))
    return best, best_t


# --------------------------------------------------------------------------------------------
# tracking and attitude


def tracking_rmse(vehicle: VehicleRun) -> dict[str, float]:
    """Position tracking RMSE per axis and of the 3-D error [m].

    Definition: for axis a, sqrt(mean_k (a_k − a_ref,k)²) over the rows; ``xyz`` is
    sqrt(mean_k |p_k − p_ref,k|²). The reference is the one the controller tracked (``x_ref`` …).
    Empty dict without reference columns.
    """
    ref = vehicle.reference()
    if ref is None:
        return {}
    err = vehicle.position() - ref
    out = {a: rms(err[:, i]) for i, a in enumerate(AXES)}
    ok = np.all(np.isfinite(err), axis=1)
    out["xyz"] = float(np.sqrt(np.mean(np.sum(err[ok] ** 2, axis=1)))) if ok.any() else math.nan
    return out


def tracking_error_norm(vehicle: VehicleRun) -> np.ndarray | None:
    """|p − p_ref| per row [m], or None without reference columns."""
    ref = vehicle.reference()
    if ref is None:
        return None
    return np.linalg.norm(vehicle.position() - ref, axis=1)


def attitude_stats(vehicle: VehicleRun) -> dict[str, dict[str, float]]:
    """Peak |angle| and RMS angle [rad] of roll φ, pitch θ and yaw ψ.

    ψ is wrapped to [−π, π) first; with a ``psi_ref`` column the yaw figures are of the wrapped
    heading error ψ − ψ_ref instead (key ``psi_error``), since a commanded heading is not an excursion.
    """
    out: dict[str, dict[str, float]] = {}
    for name in ("phi", "theta"):
        if name in vehicle.data:
            a = vehicle.data[name]
            out[name] = {"peak_rad": _peak(a), "rms_rad": rms(a)}
    if "psi" in vehicle.data:
        if "psi_ref" in vehicle.data:
            a = wrap_angle(vehicle.data["psi"] - vehicle.data["psi_ref"])
            out["psi_error"] = {"peak_rad": _peak(a), "rms_rad": rms(a)}
        else:
            a = wrap_angle(vehicle.data["psi"])
            out["psi"] = {"peak_rad": _peak(a), "rms_rad": rms(a)}
    return out


def estimation_error(vehicle: VehicleRun) -> dict[str, object]:
    """How far the state a vehicle flew on was from the plant's truth, when it flew on an
    estimate (``*_est`` columns; empty dict otherwise).

    Position and velocity: RMS and peak of the error norm |p̂ − p| [m], |v̂ − v| [m/s]; attitude:
    RMS and peak of each angle's error [rad] (ψ wrapped to [−π, π)).
    """
    d = vehicle.data
    if not vehicle.has("x_est", "y_est", "z_est", "vx_est", "vy_est", "vz_est", "phi_est", "theta_est", "psi_est"):
        return {}
    out: dict[str, object] = {}
    for key, cols in (("position_m", ("x", "y", "z")), ("velocity_m_s", ("vx", "vy", "vz"))):
        e = np.linalg.norm(np.column_stack([d[c + "_est"] - d[c] for c in cols]), axis=1)
        out[key] = {"rms": rms(e), "peak": _peak(e)}
    att = {}
    for c in ("phi", "theta", "psi"):
        e = wrap_angle(d[c + "_est"] - d[c])
        att[c] = {"rms": rms(e), "peak": _peak(e)}
    out["attitude_rad"] = att
    return out


def _peak(a: np.ndarray) -> float:
    a = np.abs(np.asarray(a, dtype=float))
    a = a[np.isfinite(a)]
    return float(a.max()) if a.size else math.nan


def control_effort(vehicle: VehicleRun) -> dict[str, float]:
    """Control effort of one vehicle.

    Definitions: ``U1``, ``U2``, ``U3`` = ∫U_k² dt [N²·s]; ``U4`` = ∫U4² dt [N²·m²·s];
    ``rotor`` = ∫ Σ_j Ω_cmd,j² dt over the commanded rotor speeds [rad²/s]. Channels missing from
    the telemetry are left out.
    """
    t = vehicle.t
    out = {c: integral(t, vehicle.data[c] ** 2) for c in ("U1", "U2", "U3", "U4") if c in vehicle.data}
    rotor = [c for c in (f"omega_cmd_{j}" for j in range(1, 5)) if c in vehicle.data]
    if rotor:
        out["rotor"] = integral(t, sum(vehicle.data[c] ** 2 for c in rotor))
    return out


# --------------------------------------------------------------------------------------------
# formation


def formation_error(leader: VehicleRun, follower: VehicleRun) -> tuple[np.ndarray, np.ndarray]:
    """Formation error of a follower over time.

    Definition: e(t) = (p_f − p_L) − (r_f − r_L), the follower's actual offset from the leader
    minus its commanded offset, where r are the position references each tracked. Taking the
    commanded offset from the references means the error stays meaningful while the formation
    changes shape (triangle → line → triangle) or an avoidance offset is added.

    Returns
    -------
    t : (N,) the follower's sample times [s]
    e : (N, 3) error, NED [m] (nan where either vehicle has no sample or reference)
    """
    t = follower.t
    rf, rl = follower.reference(), leader.reference()
    if rf is None or rl is None:
        raise ValueError(
            f"formation error needs x_ref, y_ref, z_ref in both {leader.name} and {follower.name} telemetry"
        )
    pl = resample(leader.t, leader.position(), t)
    rl = resample(leader.t, rl, t)
    return t, (follower.position() - pl) - (rf - rl)


def convergence_time(t: np.ndarray, err_norm: np.ndarray, band: float, hold: float) -> float | None:
    """First time [s] from which ``err_norm`` stays ≤ ``band`` for at least ``hold`` seconds.

    A window cut short by the end of the run counts if it reaches the end and is at least
    ``hold`` long. None if that never happens. nan samples count as outside the band.
    """
    t = np.asarray(t, dtype=float)
    inside = np.asarray(err_norm, dtype=float) <= band
    start = None
    for k in range(len(t)):
        if inside[k]:
            if start is None:
                start = k
            if t[k] - t[start] >= hold - 1e-9:
                return float(t[start])
        else:
            start = None
    return None


def nominal_offsets(scenario: Scenario | None, follower_names: Sequence[str]) -> dict[str, np.ndarray]:
    """Follower name → its slot offset (3,) [m] from the scenario's ``formation.offsets``.

    Offsets are given in the order of the followers in the scenario's team (``follower_names``
    is that order). Empty without a scenario, when it gives no offsets (a ``line`` formation) or
    when their count does not match.
    """
    raw = scenario.formation.offsets if scenario is not None else ()
    if not raw or len(raw) != len(follower_names):
        return {}
    out = {}
    for name, o in zip(follower_names, raw):
        v = np.zeros(3)
        v[: len(o)] = np.asarray(o, dtype=float)[:3]
        out[name] = v
    return out


def formation_frame(scenario: Scenario | None) -> str:
    """The frame of the scenario's formation offsets (``world`` without a scenario)."""
    return scenario.formation.frame if scenario is not None else "world"


def slot_error(leader: VehicleRun, follower: VehicleRun, offset: Sequence[float], frame: str = "world") -> tuple[np.ndarray, np.ndarray]:
    """Error of a follower from its nominal slot: e(t) = (p_f − p_L) − R(ψ_L)·o [m], NED.

    ``o`` is the scenario's offset; in the ``leader_heading`` frame it is turned by the leader's
    heading (``psi_ref`` if logged, else ``psi``) about the down axis, otherwise R = I (world frame).
    Returns the follower's sample times [s] and the (N, 3) error.
    """
    t = follower.t
    o = np.asarray(offset, dtype=float)
    if frame == "leader_heading":
        col = "psi_ref" if "psi_ref" in leader.data else "psi"
        psi = resample(leader.t, leader.data[col], t)
        c, s = np.cos(psi), np.sin(psi)
        world = np.column_stack([c * o[0] - s * o[1], s * o[0] + c * o[1], np.full_like(psi, o[2])])
    else:
        world = np.broadcast_to(o, (len(t), 3))
    return t, follower.position() - resample(leader.t, leader.position(), t) - world


def formation_metrics(run: Run, settings: MetricSettings) -> dict[str, object]:
    """Formation metrics per follower and for the team [m, s].

    Definitions:

    - **formation error** e(t): :func:`formation_error` (actual minus commanded offset from the
      leader, commanded = from the logged references, so shape changes are followed);
      ``rmse_m`` and ``max_error_m`` are of |e| over the run.
    - **convergence** of a follower: the first time from which it stays within the settings'
      ``convergence_band`` of its *nominal* slot (the scenario's ``formation.offsets``,
      :func:`slot_error`) for ``convergence_hold`` seconds (:func:`convergence_time`); when the
      scenario gives no offsets, the same test on |e|. Measuring against the nominal slot makes
      the followers' join from their start positions count, even though their references
      already blend them in.
    - the **team** converges at the latest follower's convergence time; ``rmse_after_convergence_m``
      is sqrt(mean |e|²) over every follower's rows from then on (None if some follower never converges).
    - ``error_over_time_m``: |e| per follower every ``series_interval`` seconds (linear
      interpolation between rows; the full-rate signal is in the figure and derivable from telemetry).
    """
    leader = run.leader()
    followers = [v for v in run.team() if v.role == "follower" and v.reference() is not None]
    if leader is None or not followers or leader.reference() is None:
        return {}
    frame = formation_frame(run.scenario)
    order = [v.name for v in run.team() if v.role == "follower"]
    slots = nominal_offsets(run.scenario, order)
    per: dict[str, object] = {}
    errors = []
    t_conv_all: list[float | None] = []
    for f in followers:
        t, e = formation_error(leader, f)
        n = np.linalg.norm(e, axis=1)
        if f.name in slots:
            _, es = slot_error(leader, f, slots[f.name], frame)
            conv_signal = np.linalg.norm(es, axis=1)
        else:
            conv_signal = n
        tc = convergence_time(t, conv_signal, settings.convergence_band, settings.convergence_hold)
        t_conv_all.append(tc)
        errors.append((t, n))
        per[f.name] = {
            "rmse_m": rms(n),
            "max_error_m": _peak(n),
            "rmse_per_axis_m": {a: rms(e[:, i]) for i, a in enumerate(AXES)},
            "t_converged_s": tc,
            "converged_to": "nominal slot" if f.name in slots else "commanded offset",
            "rmse_after_convergence_m": rms(n[t >= tc]) if tc is not None else None,
        }
    team_tc = None if (not t_conv_all or any(tc is None for tc in t_conv_all)) else max(t_conv_all)
    after = None
    if team_tc is not None:
        after = rms(np.concatenate([n[t >= team_tc] for t, n in errors]))
    t_end = max(float(t[-1]) for t, _ in errors)
    every = settings.series_interval
    grid = np.arange(int(math.floor(t_end / every + 1e-9)) + 1) * every
    series: dict[str, object] = {"t_s": grid.tolist()}
    for f, (t, n) in zip(followers, errors):
        series[f.name] = resample(t, n, grid).tolist()
    return {"followers": per, "t_converged_s": team_tc, "rmse_after_convergence_m": after, "error_over_time_m": series}


# --------------------------------------------------------------------------------------------
# separation and obstacles


def pair_distance(a: VehicleRun, b: VehicleRun) -> tuple[np.ndarray, np.ndarray]:
    """Distance |p_a − p_b| [m] over a's sample times [s] (b resampled onto them)."""
    t = a.t
    d = a.position() - resample(b.t, b.position(), t)
    return t, np.linalg.norm(d, axis=1)


def min_pair_distance(a: VehicleRun, b: VehicleRun) -> tuple[float, float]:
    """Minimum centre-to-centre distance [m] of two vehicles and its time [s].

    Positions are taken as linear between samples (see :func:`min_norm_piecewise_linear`).
    """
    t = a.t
    d = a.position() - resample(b.t, b.position(), t)
    return min_norm_piecewise_linear(t, d)


def separation_metrics(vehicles: Sequence[VehicleRun]) -> dict[str, object]:
    """Minimum distance over every pair of ``vehicles`` [m], with the pair and time [s]."""
    pairs: dict[str, dict[str, float]] = {}
    best: tuple[float, str, float] | None = None
    for a, b in combinations(vehicles, 2):
        dmin, tmin = min_pair_distance(a, b)
        key = f"{a.name}-{b.name}"
        pairs[key] = {"min_distance_m": dmin, "t_s": tmin}
        if math.isfinite(dmin) and (best is None or dmin < best[0]):
            best = (dmin, key, tmin)
    if best is None:
        return {"pairs": pairs}
    return {"min_distance_m": best[0], "pair": best[1], "t_s": best[2], "pairs": pairs}


def rectangle_distance(rect: StationaryObstacle, position: np.ndarray) -> np.ndarray:
    """Distance [m] from points (N, 3) NED to a rectangle obstacle (0 inside it).

    Horizontal distance to the rectangle; if the obstacle has a height and the point is above it
    (altitude −z > height), combined with the vertical gap.
    """
    p = np.asarray(position, dtype=float).reshape(-1, 3)
    dx = np.maximum.reduce([rect.x_min - p[:, 0], np.zeros(len(p)), p[:, 0] - rect.x_max])
    dy = np.maximum.reduce([rect.y_min - p[:, 1], np.zeros(len(p)), p[:, 1] - rect.y_max])
    dv = np.zeros(len(p)) if rect.height is None else np.maximum(-p[:, 2] - rect.height, 0.0)
    return np.sqrt(dx * dx + dy * dy + dv * dv)


def stationary_obstacles(scenario: Scenario | None) -> tuple[StationaryObstacle, ...]:
    """The scenario's stationary obstacles (none without a scenario)."""
    return scenario.obstacles if scenario is not None else ()


def obstacle_metrics(run: Run) -> dict[str, object]:
    """Minimum vehicle–obstacle distance [m] per obstacle and overall, with vehicle and time [s].

    Stationary obstacles: distance from each team vehicle's centre to the rectangle
    (:func:`rectangle_distance`), over its rows. Moving obstacles: centre-to-centre distance to
    the obstacle vehicle's own telemetry (:func:`min_pair_distance`).
    """
    per: dict[str, dict[str, object]] = {}
    team = run.team()
    for rect in stationary_obstacles(run.scenario):
        best = None
        for v in team:
            d = rectangle_distance(rect, v.position())
            d = np.where(np.isfinite(d), d, np.inf)
            k = int(np.argmin(d))
            if best is None or d[k] < best[0]:
                best = (float(d[k]), v.name, float(v.t[k]))
        if best is not None:
            per[rect.name] = {"kind": "stationary", "min_distance_m": best[0], "vehicle": best[1], "t_s": best[2]}
    for ob in run.obstacles():
        best = None
        for v in team:
            dmin, tmin = min_pair_distance(v, ob)
            if math.isfinite(dmin) and (best is None or dmin < best[0]):
                best = (dmin, v.name, tmin)
        if best is not None:
            per[ob.name] = {"kind": "moving", "min_distance_m": best[0], "vehicle": best[1], "t_s": best[2]}
    if not per:
        return {}
    name = min(per, key=lambda k: (per[k]["min_distance_m"], k))
    return {"min_distance_m": per[name]["min_distance_m"], "obstacle": name, "obstacles": per}


# --------------------------------------------------------------------------------------------
# disturbances


def scenario_disturbances(scenario: Scenario | None) -> list[Disturbance]:
    """The scenario's disturbances sorted by start time, then vehicle (none without a scenario)."""
    if scenario is None:
        return []
    return sorted(scenario.disturbances, key=lambda d: (d.time, d.vehicle))


def rejection_time(
    t: np.ndarray,
    err: np.ndarray,
    t_disturbance: float,
    *,
    margin: float = 0.1,
    hold: float = 1.0,
    pre_window: float = 2.0,
) -> dict[str, object]:
    """Time to reject one disturbance [s].

    Definition: the pre-disturbance error e_pre is the maximum of ``err`` over
    [t_d − pre_window, t_d) (the first sample if there is none); the band is e ≤ e_pre + margin.
    If the error never leaves the band after t_d, the rejection time is 0. Otherwise it is
    t_back − t_d, where t_back is the first time after the error left the band from which it
    stays inside it for ``hold`` seconds (or until the run ends, if that comes first). None if
    the error never comes back.

    Parameters
    ----------
    t : (N,) sample times [s]
    err : (N,) error norm [m] (e.g. :func:`tracking_error_norm`)
    t_disturbance : start of the disturbance t_d [s]
    margin, hold, pre_window : see above [m, s, s]

    Returns
    -------
    dict with ``rejection_time_s``, ``pre_error_m``, ``band_m`` and ``peak_error_m`` (the maximum
    over [t_d, t_d + rejection time + hold], or to the end of the run if never rejected).
    """
    t = np.asarray(t, dtype=float)
    e = np.asarray(err, dtype=float)
    pre = (t >= t_disturbance - pre_window) & (t < t_disturbance) & np.isfinite(e)
    if pre.any():
        e_pre = float(e[pre].max())
    else:
        first = np.flatnonzero(np.isfinite(e))
        e_pre = float(e[first[0]]) if first.size else math.nan
    band = e_pre + margin
    after = np.flatnonzero(t >= t_disturbance)
    result: dict[str, object] = {"pre_error_m": e_pre, "band_m": band}
    t_back = _back_in_band(t, e, after, band, hold)
    if t_back is None:
        result["rejection_time_s"] = None
    else:
        result["rejection_time_s"] = max(t_back - t_disturbance, 0.0)
    # the response's peak: over [t_d, t_back + hold], or to the end when never back
    t_stop = (max(t_back, t_disturbance) if t_back is not None else math.inf) + hold
    window = after[t[after] <= t_stop]
    result["peak_error_m"] = _peak(e[window]) if window.size else None
    return result


def _back_in_band(t: np.ndarray, e: np.ndarray, after: np.ndarray, band: float, hold: float) -> float | None:
    """Time [s] the error is back within ``band`` to stay (see :func:`rejection_time`); −inf if
    it never left the band; None if it never comes back (or there is no sample after t_d)."""
    if not after.size:
        return None
    outside = after[~(e[after] <= band)]
    if not outside.size:
        return -math.inf
    start = None
    for j in range(int(outside[0]), len(t)):
        if e[j] <= band:
            if start is None:
                start = j
            if t[j] - t[start] >= hold - 1e-9 or j == len(t) - 1:
                return float(t[start])
        else:
            start = None
    return None


def disturbance_metrics(run: Run, settings: MetricSettings) -> list[dict[str, object]]:
    """Rejection of every scenario disturbance, on the vehicle's position tracking error
    (:func:`tracking_error_norm`, :func:`rejection_time`)."""
    out = []
    for dist in scenario_disturbances(run.scenario):
        targets = [v for v in run.vehicles if v.name == dist.vehicle]
        for v in targets:
            err = tracking_error_norm(v)
            if err is None:
                continue
            r = rejection_time(
                v.t, err, dist.time,
                margin=settings.rejection_margin, hold=settings.rejection_hold,
                pre_window=settings.pre_disturbance_window,
            )
            out.append({"vehicle": v.name, "t_s": dist.time, "duration_s": dist.duration, **r})
    return out


# --------------------------------------------------------------------------------------------
# modes


def mode_intervals(vehicle: VehicleRun) -> list[dict[str, object]]:
    """Contiguous stretches of the ``mode`` column (e.g. formation, line, bypass, resume, takeoff).

    Each is ``{"mode", "t_start_s", "t_end_s"}``; a stretch ends at the first row of the next one
    (the last at the last row). Rows without a mode (no controller answer at that time) do not
    end a stretch: the vehicle is still in the mode it was. Empty without a ``mode`` column.
    """
    modes = vehicle.text.get("mode")
    if not modes:
        return []
    t = vehicle.t
    out: list[dict[str, object]] = []
    current, start = None, 0
    for k, mode in enumerate(modes):
        if not mode or mode == current:
            continue
        if current is not None:
            out.append({"mode": current, "t_start_s": float(t[start]), "t_end_s": float(t[k])})
        current, start = mode, k
    if current is not None:
        out.append({"mode": current, "t_start_s": float(t[start]), "t_end_s": float(t[-1])})
    return out


# --------------------------------------------------------------------------------------------
# all together


def round_floats(obj: object, digits: int = SIGNIFICANT_DIGITS) -> object:
    """``obj`` with every float rounded to ``digits`` significant digits; nan/inf become None."""
    if isinstance(obj, bool) or obj is None or isinstance(obj, (int, str)):
        return obj
    if isinstance(obj, (float, np.floating)):
        x = float(obj)
        if not math.isfinite(x):
            return None
        return float(f"{x:.{digits}g}")
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, Mapping):
        return {str(k): round_floats(v, digits) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [round_floats(v, digits) for v in obj]
    raise TypeError(f"metrics value of type {type(obj).__name__} is not JSON-able: {obj!r}")


#: units of the metrics whose names do not say them (``metrics.json``'s ``units``)
METRIC_UNITS: dict[str, object] = {
    "control_effort": {"U1": "N^2*s", "U2": "N^2*s", "U3": "N^2*s", "U4": "N^2*m^2*s", "rotor": "rad^2/s"},
    "attitude": "rad",
}


def compute_metrics(run: Run, settings: MetricSettings | None = None) -> dict[str, object]:
    """Every metric of a run as a JSON-able dict (floats rounded, see :func:`round_floats`).

    Keys: ``scenario``, ``duration_s``, ``settings``, ``vehicles`` (per vehicle: ``tracking_rmse_m``,
    ``attitude``, ``control_effort``, and ``estimation_error`` for a vehicle that flew on its
    estimate), ``formation``, ``separation`` (team members),
    ``obstacles``, ``disturbances``, ``modes`` (the leader's, :func:`mode_intervals`).
    """
    settings = settings or MetricSettings()
    team = run.team()
    vehicles: dict[str, object] = {}
    for v in run.vehicles:
        vehicles[v.name] = {
            "sysid": v.sysid,
            "role": v.role,
            "samples": int(len(v.t)),
            "tracking_rmse_m": tracking_rmse(v),
            "attitude": attitude_stats(v),
            "control_effort": control_effort(v),
        }
        est = estimation_error(v)
        if est:
            vehicles[v.name]["estimation_error"] = est  # type: ignore[index]
    t_all = [v.t for v in run.vehicles if len(v.t)]
    duration = max(float(t[-1]) for t in t_all) - min(float(t[0]) for t in t_all) if t_all else 0.0
    metrics = {
        "scenario": run.name,
        "duration_s": duration,
        "settings": asdict(settings),
        "units": METRIC_UNITS,
        "vehicles": vehicles,
        "formation": formation_metrics(run, settings),
        "separation": separation_metrics(team),
        "obstacles": obstacle_metrics(run),
        "disturbances": disturbance_metrics(run, settings),
        "modes": mode_intervals(run.leader()) if run.leader() is not None else [],
    }
    return round_floats(metrics)  # type: ignore[return-value]


#: the run's status in ``metrics.json``: ``done``, or a partial run's ``interrupted`` / ``failed``
RUN_STATUSES = ("done", "interrupted", "failed")


def write_metrics(run: Run, settings: MetricSettings | None = None, out_dir: str | Path | None = None,
                  status: str = "done", data: Mapping[str, object] | None = None) -> Path:  # fmt: skip
    """Write the metrics of ``run`` as ``metrics.json`` (sorted keys) to ``out_dir`` (default the
    run folder): ``data`` when computed already (block by block:
    :func:`quadcosim.results.metrics_stream.run_metrics`), else :func:`compute_metrics`; with the run's ``status`` (one of :data:`RUN_STATUSES`; anything but
    ``done`` marks a partial run: the metrics cover what was flown)."""
    if status not in RUN_STATUSES:
        raise ValueError(f"status {status!r}: allowed: {', '.join(RUN_STATUSES)}")
    path = Path(out_dir or run.folder) / METRICS_FILE
    path.parent.mkdir(parents=True, exist_ok=True)
    data = {**(data if data is not None else compute_metrics(run, settings)), "status": status}
    path.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    return path


def read_status(folder: str | Path) -> str:
    """The status a run's ``metrics.json`` records (``done`` when it has none)."""
    try:
        status = json.loads((Path(folder) / METRICS_FILE).read_text(encoding="utf-8")).get("status", "done")
    except (OSError, ValueError, AttributeError):
        return "done"
    return status if status in RUN_STATUSES else "done"


__all__ = [
    "MetricSettings", "rms", "integral", "resample",
    "min_norm_piecewise_linear", "tracking_rmse", "tracking_error_norm", "attitude_stats",
    "control_effort", "formation_error", "formation_frame", "nominal_offsets", "slot_error", "convergence_time", "formation_metrics",
    "pair_distance", "min_pair_distance", "separation_metrics", "rectangle_distance",
    "stationary_obstacles", "obstacle_metrics", "scenario_disturbances", "rejection_time",
    "disturbance_metrics", "mode_intervals", "round_floats", "METRIC_UNITS", "compute_metrics", "write_metrics",
    "RUN_STATUSES", "read_status",
]
