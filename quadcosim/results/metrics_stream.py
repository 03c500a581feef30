"""The metrics of :mod:`quadcosim.results.metrics`, computed block by block over the Parquet row
groups, so that their memory does not grow with the flight.

:func:`stream_metrics` returns what :func:`quadcosim.results.metrics.compute_metrics` returns
for the same run (the definitions are there); each figure is a running reduction of
:mod:`quadcosim.results.scans` fed one block at a time, another vehicle's columns brought onto
the block's times by :class:`quadcosim.results.blocks.Window`. Peaks, minima, their times,
convergence, rejection and the formation error series are the same floats as the whole-flight
computation; sums (RMS, integrals) differ from it only by summation order, below 1e-15
relative, far under the 6 significant digits ``metrics.json`` keeps.

One pass: every vehicle's file is read once, row group by row group, all vehicles together
(:func:`_rounds`: the vehicle whose rows end earliest is read next, and the rows before the
earliest last row of the vehicles still being read are handed to every figure's reduction, so
another vehicle's rows around them are at hand for its interpolation). The sums after the
formation's convergence keep only the rows that can still count (those after the start of a
stretch in the band that may yet last), not the flight.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict
from itertools import combinations
from pathlib import Path

import numpy as np

from quadcosim.results import metrics as M
from quadcosim.results.blocks import Clock, clock_of, iter_blocks
from quadcosim.results.load import Columns, Run, VehicleRun
from quadcosim.results.scans import ClosestApproach, GridSampler, MinAt, Moments, RunScan, Trapezoid

__all__ = ["streamable", "stream_metrics", "run_metrics"]

_POS = ("x", "y", "z")
_REF = ("x_ref", "y_ref", "z_ref")


def _path(v: VehicleRun) -> Path | None:
    return v.data.path if isinstance(v.data, Columns) else None


def streamable(run: Run) -> bool:
    """Whether every vehicle's telemetry is a Parquet file that can be read block by block."""
    return all(_path(v) is not None for v in run.vehicles)


class _Feed:
    """One vehicle's rows, read once, block by block: the rows a round hands out, and the row
    before them and every row read after them, for the other vehicles' interpolation."""

    def __init__(self, path: Path, columns: Sequence[str], block_rows: int | None) -> None:
        self._blocks = iter_blocks(path, ["t", *[c for c in columns if c != "t"]], block_rows)
        self.buf: dict[str, np.ndarray] | None = None
        self.keys = np.empty(0, dtype=np.int64)
        self.start = 0  # first row of buf not yet handed out
        self.stop = 0  # end of the rows of the current round
        self.done = False
        self.last_key = -math.inf  # key of the last row read

    def more(self) -> None:
        nxt = next(self._blocks, None)
        if nxt is None:
            self.done = True
            return
        if not len(nxt["t"]):
            return
        keys = np.round(nxt["t"] * 1e6).astype(np.int64)
        if self.buf is None:
            self.buf, self.keys = nxt, keys
        else:
            self.buf = {c: np.concatenate((v, nxt[c])) for c, v in self.buf.items()}
            self.keys = np.concatenate((self.keys, keys))
        self.last_key = int(keys[-1])

    def ready(self, key: float) -> dict[str, np.ndarray] | None:
        """The rows not handed out yet whose time key is below ``key``."""
        if self.buf is None:
            return None
        if key == math.inf:
            self.stop = len(self.keys)
        else:
            self.stop = max(int(np.searchsorted(self.keys, key, side="left")) if key > -math.inf else 0, self.start)
        return {c: v[self.start : self.stop] for c, v in self.buf.items()}

    def trim(self) -> None:
        """Drop what was handed out but the last row (the one before the next round's rows)."""
        if self.buf is None:
            return
        keep = max(self.stop - 1, 0)
        self.buf = {c: v[keep:] for c, v in self.buf.items()}
        self.keys = self.keys[keep:]
        self.start = self.stop - keep


class _Round:
    """One round of :func:`_rounds`: each vehicle's rows of the round, and another vehicle's
    columns at a vehicle's rows (:func:`quadcosim.results.metrics.resample`, bit for bit)."""

    def __init__(self, ctx: _Ctx, blocks: dict[int, dict[str, np.ndarray] | None]) -> None:
        self.ctx, self.blocks = ctx, blocks

    def block(self, v: VehicleRun) -> dict[str, np.ndarray] | None:
        b = self.blocks.get(v.sysid)
        return b if b is not None and len(b["t"]) else None

    def at(self, target: VehicleRun, other: VehicleRun, columns: Sequence[str]) -> np.ndarray:
        """(rows, len(columns)) values of ``other`` at ``target``'s rows of the round."""
        t = self.blocks[target.sysid]["t"]
        src = self.ctx.feeds[other.sysid]
        if self.ctx.clocks[target.sysid].same_as(self.ctx.clocks[other.sysid]):
            # one clock: the same rows in the same round
            b = self.blocks[other.sysid]
            return np.column_stack([b[c] for c in columns]).astype(float, copy=True)
        if src.buf is None or not len(src.keys):
            return np.full((len(t), len(columns)), np.nan)
        ts = src.buf["t"]
        return np.column_stack([np.interp(t, ts, src.buf[c], left=np.nan, right=np.nan) for c in columns])


class _Ctx:
    def __init__(self, run: Run, settings: M.MetricSettings, block_rows: int | None) -> None:
        self.run, self.settings, self.block_rows = run, settings, block_rows
        self.clocks: dict[int, Clock] = {v.sysid: clock_of(_path(v), block_rows) for v in run.vehicles}
        self.feeds: dict[int, _Feed] = {}

    def open(self, v: VehicleRun, columns: Sequence[str]) -> None:
        names = [c for c in dict.fromkeys(["t", *columns]) if c in v.data or c in v.text]
        self.feeds[v.sysid] = _Feed(_path(v), names, self.block_rows)


def _rounds(ctx: _Ctx):
    """Every vehicle's rows once, in rounds (see the module docstring): read the vehicle whose
    rows read so far end earliest, then hand out every vehicle's rows before the earliest last
    row of those still being read (all that is left once every file is read)."""
    feeds = list(ctx.feeds.items())
    while True:
        reading = [f for _, f in feeds if not f.done]
        if reading:
            min(reading, key=lambda f: f.last_key).more()
            reading = [f for _, f in feeds if not f.done]
        key = min(f.last_key for f in reading) if reading else math.inf
        blocks = {sysid: f.ready(key) for sysid, f in feeds}
        if any(b is not None and len(b["t"]) for b in blocks.values()):
            yield _Round(ctx, blocks)
        for _, f in feeds:
            f.trim()
        if not reading:
            return


def _stack(b: dict, names: Sequence[str]) -> np.ndarray:
    return np.column_stack([b[n] for n in names])


# --------------------------------------------------------------------------------------------
# the reductions: generators fed one round after another (``None`` at the end), each returning
# its figures (see :func:`_drive`)


def _drive(ctx: _Ctx, reductions: dict[str, object]) -> dict[str, object]:
    """Feed every round of :func:`_rounds` to each reduction; their results by name."""
    for g in reductions.values():
        next(g)
    for rnd in _rounds(ctx):
        for g in reductions.values():
            g.send(rnd)
    out = {}
    for name, g in reductions.items():
        try:
            g.send(None)
        except StopIteration as stop:
            out[name] = stop.value
        else:  # pragma: no cover - every reduction ends at None
            raise RuntimeError(f"reduction {name} did not end")
    return out


def _vehicle_columns(v: VehicleRun) -> list[str]:
    d = v.data
    cols = ["t", *_POS, *_REF, "phi", "theta", "psi", "psi_ref", "U1", "U2", "U3", "U4",
            *(f"omega_cmd_{j}" for j in range(1, 5)), "vx", "vy", "vz",
            *(c + "_est" for c in ("x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi"))]  # fmt: skip
    return [c for c in cols if c in d]


# --------------------------------------------------------------------------------------------
# per vehicle


def _vehicle(ctx: _Ctx, v: VehicleRun, rects):
    """The vehicle's entry of ``vehicles`` and its minimum distance to each stationary obstacle."""
    d = v.data
    has_ref = v.has(*_REF)
    angles = [a for a in ("phi", "theta") if a in d]
    yaw = ("psi", "psi_ref") if "psi" in d and "psi_ref" in d else ("psi",) if "psi" in d else ()
    est = v.has("x_est", "y_est", "z_est", "vx_est", "vy_est", "vz_est", "phi_est", "theta_est", "psi_est")
    effort = [c for c in ("U1", "U2", "U3", "U4") if c in d]
    rotor = [c for c in (f"omega_cmd_{j}" for j in range(1, 5)) if c in d]
    track = {a: Moments() for a in M.AXES}
    track3 = Moments()
    att = {a: Moments() for a in angles}
    yaw_m = Moments()
    integ = {c: Trapezoid() for c in effort}
    rotor_i = Trapezoid()
    est_m = {k: Moments() for k in ("position_m", "velocity_m_s", "phi", "theta", "psi")}
    near = {r.name: MinAt() for r in rects}
    while (rnd := (yield)) is not None:
        b = rnd.block(v)
        if b is None:
            continue
        t = b["t"]
        pos = _stack(b, _POS)
        if has_ref:
            err = pos - _stack(b, _REF)
            for i, a in enumerate(M.AXES):
                track[a].add(err[:, i])
            ok = np.all(np.isfinite(err), axis=1)
            track3.add_squares(np.sum(err[ok] ** 2, axis=1))
        for a in angles:
            att[a].add(b[a])
        if len(yaw) == 2:
            yaw_m.add(M.wrap_angle(b["psi"] - b["psi_ref"]))
        elif yaw:
            yaw_m.add(M.wrap_angle(b["psi"]))
        for c in effort:
            integ[c].add(t, b[c] ** 2)
        if rotor:
            rotor_i.add(t, sum(b[c] ** 2 for c in rotor))
        if est:
            for key, cs in (("position_m", _POS), ("velocity_m_s", ("vx", "vy", "vz"))):
                est_m[key].add(np.linalg.norm(np.column_stack([b[c + "_est"] - b[c] for c in cs]), axis=1))
            for c in ("phi", "theta", "psi"):
                est_m[c].add(M.wrap_angle(b[c + "_est"] - b[c]))
        for r in rects:
            near[r.name].add(t, M.rectangle_distance(r, pos))
    out = {
        "sysid": v.sysid, "role": v.role, "samples": ctx.clocks[v.sysid].rows,
        "tracking_rmse_m": ({**{a: track[a].rms for a in M.AXES}, "xyz": track3.rms} if has_ref else {}),
        "attitude": {a: {"peak_rad": att[a].peak, "rms_rad": att[a].rms} for a in angles},
        "control_effort": {c: integ[c].value for c in effort},
    }  # fmt: skip
    if yaw:
        out["attitude"]["psi_error" if len(yaw) == 2 else "psi"] = {"peak_rad": yaw_m.peak, "rms_rad": yaw_m.rms}
    if rotor:
        out["control_effort"]["rotor"] = rotor_i.value
    if est:
        out["estimation_error"] = {
            "position_m": {"rms": est_m["position_m"].rms, "peak": est_m["position_m"].peak},
            "velocity_m_s": {"rms": est_m["velocity_m_s"].rms, "peak": est_m["velocity_m_s"].peak},
            "attitude_rad": {c: {"rms": est_m[c].rms, "peak": est_m[c].peak} for c in ("phi", "theta", "psi")},
        }
    return out, near


# --------------------------------------------------------------------------------------------
# formation


def _formation_block(rnd: _Round, leader: VehicleRun, f: VehicleRun, b: dict, slot, frame: str, heading: str):
    """A follower's rows of a round: t, the formation error e (N, 3), |e| and the convergence signal (N,)."""
    t = b["t"]
    lcols = [*_POS, *_REF] + ([heading] if slot is not None and frame == "leader_heading" else [])
    lv = rnd.at(f, leader, lcols)
    pf, rf = _stack(b, _POS), _stack(b, _REF)
    pl, rl = lv[:, 0:3], lv[:, 3:6]
    e = (pf - pl) - (rf - rl)
    n = np.linalg.norm(e, axis=1)
    if slot is None:
        conv = n
    else:
        o = np.asarray(slot, dtype=float)
        if frame == "leader_heading":
            psi = lv[:, 6]
            c, s = np.cos(psi), np.sin(psi)
            world = np.column_stack([c * o[0] - s * o[1], s * o[0] + c * o[1], np.full_like(psi, o[2])])
        else:
            world = np.broadcast_to(o, (len(t), 3))
        conv = np.linalg.norm(pf - pl - world, axis=1)
    return t, e, n, conv


class _Follower:
    """A follower's running formation figures, and the rows its sums after convergence may
    still need: ``own`` since the start of the stretch in the band that may yet last (its own
    convergence), ``team`` from the earliest time the team's convergence can still be."""

    def __init__(self, settings: M.MetricSettings, grid: np.ndarray, on_grid: bool) -> None:
        self.norm, self.axes = Moments(), [Moments() for _ in M.AXES]
        self.scan = RunScan(settings.convergence_hold)
        self.sampler = GridSampler(grid)
        self.on_grid = on_grid
        self.copied: list[np.ndarray] = []
        self.mine = Moments()
        self.tc: float | None = None
        self.own: list[tuple[np.ndarray, np.ndarray]] = []
        self.team: list[tuple[np.ndarray, np.ndarray]] = []
        self.last_t = -math.inf

    def bound(self) -> float:
        """The earliest the follower's convergence time can still be."""
        if self.tc is not None:
            return self.tc
        return self.scan.start if self.scan.start is not None else self.last_t


def _formation(ctx: _Ctx):
    run, settings = ctx.run, ctx.settings
    leader = run.leader()
    followers = [v for v in run.team() if v.role == "follower" and v.has(*_REF)]
    if leader is None or not followers or not leader.has(*_REF):
        while (yield) is not None:
            pass
        return {}
    frame = M.formation_frame(run.scenario)
    heading = "psi_ref" if "psi_ref" in leader.data else "psi"
    slots = M.nominal_offsets(run.scenario, [v.name for v in run.team() if v.role == "follower"])
    t_end = max(ctx.clocks[f.sysid].t1 for f in followers)
    every = settings.series_interval
    grid = np.arange(int(math.floor(t_end / every + 1e-9)) + 1) * every
    grid_digest = _digest(grid)
    st = {f.sysid: _Follower(settings, grid, ctx.clocks[f.sysid].rows == len(grid) and ctx.clocks[f.sysid].digest == grid_digest)
          for f in followers}  # fmt: skip
    team_tc: float | None = None
    team_after = Moments()
    while (rnd := (yield)) is not None:
        for f in followers:
            b = rnd.block(f)
            if b is None:
                continue
            s = st[f.sysid]
            t, e, n, conv = _formation_block(rnd, leader, f, b, slots.get(f.name), frame, heading)
            s.norm.add(n)
            for i in range(3):
                s.axes[i].add(e[:, i])
            s.scan.add(t, np.asarray(conv, dtype=float) <= settings.convergence_band)
            if s.on_grid:
                s.copied.append(n.copy())
            else:
                s.sampler.add(t, n)
            s.last_t = float(t[-1])
            if s.tc is not None:
                s.mine.add(n[t >= s.tc])
            elif s.scan.found is not None:
                s.tc = s.scan.found
                for ht, hn in [*s.own, (t, n)]:
                    s.mine.add(hn[ht >= s.tc])
                s.own = []
            elif s.scan.start is not None:
                s.own = [(ht[ht >= s.scan.start], hn[ht >= s.scan.start]) for ht, hn in [*s.own, (t, n)]]
            else:
                s.own = []
            if team_tc is not None:
                team_after.add(n[t >= team_tc])
            else:
                s.team.append((t, n))
        if team_tc is None:
            if all(s.tc is not None for s in st.values()):
                team_tc = max(s.tc for s in st.values())
                for s in st.values():
                    for ht, hn in s.team:
                        team_after.add(hn[ht >= team_tc])
                    s.team = []
            else:
                low = max(s.bound() for s in st.values())
                for s in st.values():
                    s.team = [(ht[ht >= low], hn[ht >= low]) for ht, hn in s.team]
    per: dict[str, object] = {}
    series: dict[str, object] = {"t_s": grid.tolist()}
    for f in followers:
        s = st[f.sysid]
        series[f.name] = (np.concatenate(s.copied) if s.on_grid else s.sampler.finish()).tolist()
        per[f.name] = {
            "rmse_m": s.norm.rms, "max_error_m": s.norm.peak,
            "rmse_per_axis_m": {a: m.rms for a, m in zip(M.AXES, s.axes)},
            "t_converged_s": s.tc,
            "converged_to": "nominal slot" if f.name in slots else "commanded offset",
            "rmse_after_convergence_m": s.mine.rms if s.tc is not None else None,
        }  # fmt: skip
    after = team_after.rms if team_tc is not None else None
    return {"followers": per, "t_converged_s": team_tc, "rmse_after_convergence_m": after, "error_over_time_m": series}


def _digest(t: np.ndarray) -> bytes:
    import hashlib

    return hashlib.blake2b(np.round(np.asarray(t, dtype=float) * 1e6).astype(np.int64).tobytes(), digest_size=16).digest()


# --------------------------------------------------------------------------------------------
# pairs: separation and moving obstacles


def _closest(a: VehicleRun, b: VehicleRun):
    """Minimum centre-to-centre distance [m] of two vehicles and its time [s]
    (:func:`quadcosim.results.metrics.min_pair_distance`)."""
    scan = ClosestApproach()
    while (rnd := (yield)) is not None:
        blk = rnd.block(a)
        if blk is not None:
            scan.add(blk["t"], _stack(blk, _POS) - rnd.at(a, b, _POS))
    return scan.result


def _separation(team: Sequence[VehicleRun], closest: dict[tuple[int, int], tuple[float, float]]) -> dict[str, object]:
    pairs: dict[str, dict[str, float]] = {}
    best: tuple[float, str, float] | None = None
    for a, b in combinations(team, 2):
        dmin, tmin = closest[a.sysid, b.sysid]
        key = f"{a.name}-{b.name}"
        pairs[key] = {"min_distance_m": dmin, "t_s": tmin}
        if math.isfinite(dmin) and (best is None or dmin < best[0]):
            best = (dmin, key, tmin)
    if best is None:
        return {"pairs": pairs}
    return {"min_distance_m": best[0], "pair": best[1], "t_s": best[2], "pairs": pairs}


def _obstacles(run: Run, near: dict[str, dict[str, MinAt]], closest: dict[tuple[int, int], tuple[float, float]]) -> dict[str, object]:
    per: dict[str, dict[str, object]] = {}
    team = run.team()
    for rect in M.stationary_obstacles(run.scenario):
        best = None
        for v in team:
            m = near[v.name][rect.name]
            if m.t is not None and (best is None or m.value < best[0]):
                best = (m.value, v.name, m.t)
        if best is not None:
            per[rect.name] = {"kind": "stationary", "min_distance_m": best[0], "vehicle": best[1], "t_s": best[2]}
    for ob in run.obstacles():
        best = None
        for v in team:
            dmin, tmin = closest[v.sysid, ob.sysid]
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


def _rejection(ctx: _Ctx, v: VehicleRun, td: float):
    """:func:`quadcosim.results.metrics.rejection_time` of the tracking error norm, streamed."""
    s = ctx.settings
    margin, hold, pre_window = s.rejection_margin, s.rejection_hold, s.pre_disturbance_window
    pre = -math.inf
    has_pre = False
    first: float | None = None
    band: float | None = None
    left = False  # the error has left the band after t_d
    any_after = False
    scan = RunScan(hold)
    t_back: float | None = None
    t_stop: float | None = None
    peak_early, peak = Moments(), Moments()  # over [t_d, t_d + hold]; over the window so far
    while (rnd := (yield)) is not None:
        blk = rnd.block(v)
        if blk is None:
            continue
        t = blk["t"]
        e = np.linalg.norm(_stack(blk, _POS) - _stack(blk, _REF), axis=1)
        fin = np.isfinite(e)
        if first is None and fin.any():
            first = float(e[np.argmax(fin)])
        w = (t >= td - pre_window) & (t < td) & fin
        if w.any():
            pre, has_pre = max(pre, float(e[w].max())), True
        aft = t >= td
        if not aft.any():
            continue
        if band is None and (has_pre or first is not None):
            # every row before the first finite one is nan: outside whatever the band
            band = (pre if has_pre else first) + margin
        i0 = int(np.argmax(aft))
        ta, ea = t[i0:], e[i0:]
        any_after = True
        peak_early.add(ea[ta <= td + hold])
        inside = ea <= band if band is not None else np.zeros(len(ea), dtype=bool)
        if t_stop is not None:
            peak.add(ea[ta <= t_stop])
            continue
        j0 = 0
        if not left:
            out = ~inside
            if not out.any():
                peak.add(ea)
                continue
            left, j0 = True, int(np.argmax(out))
        found = scan.add(ta[j0:], inside[j0:])
        if found is None:
            peak.add(ea)
            continue
        j = j0 + scan.found_at
        t_back = found
        t_stop = max(t_back, td) + hold
        peak.add(ea[:j])
        peak.add(ea[j:][ta[j:] <= t_stop])
    if band is None:
        e_pre = first if first is not None else math.nan
        band = e_pre + margin
    result: dict[str, object] = {"pre_error_m": pre if has_pre else (first if first is not None else math.nan),
                                 "band_m": band}  # fmt: skip
    if t_back is None and left and scan.start is not None:
        t_back = scan.start  # back in the band when the run ends
    if not any_after:
        result["rejection_time_s"] = None
        result["peak_error_m"] = None
        return result
    if not left:
        result["rejection_time_s"] = 0.0
        result["peak_error_m"] = peak_early.peak if peak_early.n else None
        return result
    result["rejection_time_s"] = None if t_back is None else max(t_back - td, 0.0)
    result["peak_error_m"] = peak.peak
    return result


# --------------------------------------------------------------------------------------------
# modes


def _modes(v: VehicleRun | None):
    """:func:`quadcosim.results.metrics.mode_intervals`, streamed."""
    out: list[dict[str, object]] = []
    current, start, t_last = None, 0.0, 0.0
    any_rows = False
    use = v is not None and "mode" in v.text
    while (rnd := (yield)) is not None:
        b = rnd.block(v) if use else None
        if b is None:
            continue
        modes, t = b["mode"], b["t"]
        any_rows = True
        t_last = float(t[-1])
        change = np.r_[True, modes[1:] != modes[:-1]]
        for k in np.flatnonzero(change).tolist():
            mode = modes[k]
            if not mode or mode == current:
                continue
            if current is not None:
                out.append({"mode": current, "t_start_s": start, "t_end_s": float(t[k])})
            current, start = mode, float(t[k])
    if not use or not any_rows:
        return []
    if current is not None:
        out.append({"mode": current, "t_start_s": start, "t_end_s": t_last})
    return out


# --------------------------------------------------------------------------------------------


def stream_metrics(run: Run, settings: M.MetricSettings | None = None, block_rows: int | None = None) -> dict[str, object]:
    """Every metric of ``run``, as :func:`quadcosim.results.metrics.compute_metrics` gives them,
    from one pass over the telemetry, block by block (``block_rows``: at most that many rows per
    block; default READ_ROWS rows of a row group). Needs every vehicle's telemetry as Parquet
    (:func:`streamable`)."""
    settings = settings or M.MetricSettings()
    ctx = _Ctx(run, settings, block_rows)
    rects = M.stationary_obstacles(run.scenario)
    team = run.team()
    team_names = {v.name for v in team}
    leader = run.leader()
    for v in run.vehicles:
        ctx.open(v, [*_vehicle_columns(v), *(["mode"] if v is leader else [])])
    reductions: dict[object, object] = {}
    for v in run.vehicles:
        reductions["vehicle", v.sysid] = _vehicle(ctx, v, rects if v.name in team_names else ())
    reductions["formation"] = _formation(ctx)
    pairs = [*combinations(team, 2), *((v, ob) for ob in run.obstacles() for v in team)]
    for a, b in pairs:
        reductions["closest", a.sysid, b.sysid] = _closest(a, b)
    dists = [(dist, v) for dist in M.scenario_disturbances(run.scenario) for v in run.vehicles
             if v.name == dist.vehicle and v.has(*_REF)]  # fmt: skip
    for i, (dist, v) in enumerate(dists):
        reductions["disturbance", i] = _rejection(ctx, v, dist.time)
    reductions["modes"] = _modes(leader)
    got = _drive(ctx, reductions)
    vehicles: dict[str, object] = {}
    near: dict[str, dict[str, MinAt]] = {}
    for v in run.vehicles:
        vehicles[v.name], near[v.name] = got["vehicle", v.sysid]
    closest = {(a.sysid, b.sysid): got["closest", a.sysid, b.sysid] for a, b in pairs}
    clocks = [c for c in ctx.clocks.values() if c.rows]
    duration = max(c.t1 for c in clocks) - min(c.t0 for c in clocks) if clocks else 0.0
    metrics = {
        "scenario": run.name,
        "duration_s": duration,
        "settings": asdict(settings),
        "units": M.METRIC_UNITS,
        "vehicles": vehicles,
        "formation": got["formation"],
        "separation": _separation(team, closest),
        "obstacles": _obstacles(run, near, closest),
        "disturbances": [{"vehicle": v.name, "t_s": dist.time, "duration_s": dist.duration, **got["disturbance", i]}
                         for i, (dist, v) in enumerate(dists)],  # fmt: skip
        "modes": got["modes"],
    }
    return M.round_floats(metrics)  # type: ignore[return-value]


def run_metrics(run: Run, settings: M.MetricSettings | None = None) -> dict[str, object]:
    """:func:`~quadcosim.results.metrics.compute_metrics` of ``run``, block by block
    (:func:`stream_metrics`) when its telemetry is Parquet."""
    return stream_metrics(run, settings) if streamable(run) else M.compute_metrics(run, settings)
