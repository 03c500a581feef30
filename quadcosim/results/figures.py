"""PNG figures of a run, and of several runs side by side (matplotlib, Agg, no pyplot state).

Per run (the paper's figures in brackets; 6–14 free flight, 15–24 obstacles, 25–34 disturbances):

=====================  ================================================================
``traj_x/y/z.png``     position per axis with its reference, every vehicle  [6, 9, 12, 26, 29, 32]
``vel_x/y/z.png``      velocity per axis with the ±limit (2 m/s)            [7, 10, 13, 27, 30, 33]
``control_roll/pitch/yaw.png``  U2, U3, U4 per vehicle                      [8, 11, 14, 28, 31, 34]
``path_xy.png``        XY paths with obstacles and safety circles           [15, 19, 21, 22]
``path_xz.png``        XZ paths                                             [23]
``path_xyz.png``       3-D paths                                            [17, 20, 24]
``separation.png``     distances between team members and to obstacles     [18]
``formation_error.png``  |formation error| per follower
``disturbance.png``    disturbance windows and the tracking error they cause [25]
=====================  ================================================================

Comparison (several runs, e.g. ANFIS vs backstepping): the leader's x, y, z, vx, vy, vz, U3
(pitch), U2 (roll), U4 (yaw) [35–43] and the team's XY / XZ / XYZ paths [19, 20, 22, 23].

Plots use NED as the telemetry does; z axes are drawn inverted (z down), so up on the page
is up in the air.

Axis ranges. No axis shows an offset text (a "−1e1" above the ticks that turns millimetres
into what reads as metres): tick labels are the values themselves. So that small motions do
not fill the plot and look large, every axis of a linear quantity spans at least a minimum,
centred on the data, and autoscales when the data need more:

- position axes [m] (``traj_*``, ``path_*``, the comparison's leader x/y/z and paths): the
  formation's scale, :func:`position_span` — the largest horizontal component of a
  follower's offset from the leader (``formation.offsets``, else the triangle's ``spacing``,
  ``line_spacing`` for a line formation); 1 m without a scenario. A level flight at 10 m
  with millimetre wobble is drawn as the flat line it is on a 5 m (paper) z axis.
- velocity axes [m/s]: at least twice the per-axis velocity limit (:func:`velocity_span`),
  so the ±limit lines (drawn on every velocity figure) are always in view.
- control axes: :data:`CONTROL_MIN_SPAN`, 0.2 N for U2 and U3 (about 4 % of the paper's
  quadrotor's hover thrust, 5.2 N) and 0.02 N·m for U4.

Distances and errors (separation, formation error, disturbance) start at 0 and need no rule.

Speed. A flight logged at 250 Hz has far more samples than the plot has pixel columns, and
drawing them is wasted time. Series longer than 4 × :data:`DRAW_BUCKETS` samples are reduced
before drawing (:func:`keep_indices`): the samples are cut into :data:`DRAW_BUCKETS` runs of consecutive samples (more than the plot
area's ~700 pixel columns), and each run keeps only its samples of least and greatest value
(of each plotted coordinate for paths) and its first nan (so gaps stay gaps), plus the first and
last sample. Every pixel column then still spans the data's full range: spikes and the
extremes stay visible, and the figure looks as drawn from every sample. The figures can be
drawn in parallel processes (``draw_run_figures(..., workers=n)``); on a 2-core machine the
serial default is faster, as a worker's start (importing matplotlib) costs more than the
figures it would draw.

Output is deterministic: fixed size and dpi, fixed colours, and no PNG metadata that changes
between runs (``Software`` is dropped); parallel drawing writes the same bytes as serial.
"""

from __future__ import annotations

import functools
import math
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Circle
from matplotlib.patches import Rectangle as RectPatch
from matplotlib.ticker import ScalarFormatter

from quadcosim.core.schema.scenario import Scenario, StationaryObstacle
from quadcosim.results import metrics as M
from quadcosim.results.load import Run, VehicleRun

DPI = 100
SIZE = (8.0, 4.5)
PNG_METADATA: Mapping[str, str | None] = {"Software": None}
TEAM_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan")
PAIR_COLOURS = ("black", "tab:gray", "tab:olive", "tab:cyan", "navy", "maroon")
OBSTACLE_COLOURS = ("tab:red", "dimgray", "darkred", "black")
RUN_STYLES = ("-", "--", ":", "-.")
#: matplotlib settings every figure is drawn with
STYLE = {"axes.grid": True, "grid.alpha": 0.3, "font.size": 9, "legend.fontsize": 8,
       "axes.formatter.useoffset": False}

#: runs of consecutive samples a long series is cut into before drawing (see the module docstring)
DRAW_BUCKETS = 800

CONTROL_CHANNELS = {
    "roll": ("U2", "roll control U2 [N]"),
    "pitch": ("U3", "pitch control U3 [N]"),
    "yaw": ("U4", "yaw control U4 [N·m]"),
}
#: least span of a control axis [N for U2/U3, N·m for U4], centred on the data
CONTROL_MIN_SPAN = {"U2": 0.2, "U3": 0.2, "U4": 0.02}
#: least span [m] of a position axis when the run has no scenario
DEFAULT_POSITION_SPAN = 1.0


@dataclass(frozen=True)
class FigureInfo:
    """A drawn figure: file name (relative to the figures folder), caption, paper figures it covers."""

    filename: str
    caption: str
    paper: str = ""


# --------------------------------------------------------------------------------------------
# scenario figures the plots use


def velocity_limit(scenario: Scenario | None) -> float:
    """Per-axis velocity limit [m/s] of the scenario's path; the paper's 2 m/s without a scenario."""
    return scenario.path.velocity_limit if scenario is not None else 2.0


def protected_distance(scenario: Scenario | None) -> float | None:
    """Protected distance [m] from moving obstacles (``avoidance.protected_distance``), or None."""
    return scenario.avoidance.protected_distance if scenario is not None else None


def member_distance(scenario: Scenario | None) -> float | None:
    """Least distance [m] team members keep from each other (``avoidance.member_distance``), or None."""
    return scenario.avoidance.member_distance if scenario is not None else None


def safety_distance(scenario: Scenario | None) -> float:
    """Safety distance δ_d [m] added to an obstacle's circumscribed radius (``avoidance.safety_distance``; 0 without a scenario)."""
    return scenario.avoidance.safety_distance if scenario is not None else 0.0


def position_span(scenario: Scenario | None) -> float:
    """Least span [m] of a position axis: the formation's scale (see the module docstring)."""
    if scenario is None:
        return DEFAULT_POSITION_SPAN
    f = scenario.formation
    if f.shape == "line":
        return float(f.line_spacing)
    largest = max((abs(float(c)) for o in f.offsets for c in o[:2]), default=0.0)
    return largest if largest > 0.0 else float(f.spacing)


def velocity_span(scenario: Scenario | None) -> float:
    """Least span [m/s] of a velocity axis: twice the per-axis velocity limit."""
    return 2.0 * velocity_limit(scenario)


# --------------------------------------------------------------------------------------------
# drawing helpers


def keep_indices(values: Sequence[np.ndarray], buckets: int = DRAW_BUCKETS) -> np.ndarray:
    """Indices of the samples to draw of equally long series ``values`` (sorted, unique).

    Series of up to 4 × ``buckets`` samples are kept whole. Longer ones are cut into
    ``buckets`` runs of consecutive samples; each run keeps the samples where any of the
    series is least and greatest, and its first sample where any is nan (a gap stays a gap);
    the first and last samples are always kept.
    """
    arrays = [np.asarray(a, dtype=float) for a in values]
    n = len(arrays[0]) if arrays else 0
    if n <= 4 * buckets:
        return np.arange(n)
    size = -(-n // buckets)
    rows = -(-n // size)
    pad = rows * size - n
    base = np.arange(rows) * size
    keep = [np.array([0, n - 1])]
    for a in arrays:
        nan = np.isnan(a)
        lo = np.pad(np.where(nan, np.inf, a), (0, pad), constant_values=np.inf).reshape(rows, size)
        hi = np.pad(np.where(nan, -np.inf, a), (0, pad), constant_values=-np.inf).reshape(rows, size)
        keep += [base + lo.argmin(axis=1), base + hi.argmax(axis=1)]
        if nan.any():
            gaps = np.pad(nan, (0, pad)).reshape(rows, size)
            keep.append((base + gaps.argmax(axis=1))[gaps.any(axis=1)])
    idx = np.unique(np.concatenate(keep))
    return idx[idx < n]


def thin(x: np.ndarray, *values: np.ndarray) -> tuple[np.ndarray, ...]:
    """``x`` and ``values`` at :func:`keep_indices` of ``values`` (of ``x`` too when none given):
    a time series as ``thin(t, y)``, a path as ``thin(x, y, z)`` keeps the extremes of each."""
    x = np.asarray(x, dtype=float)
    arrays = [np.asarray(v, dtype=float) for v in values]
    idx = keep_indices(arrays or [x])
    if len(idx) == len(x):
        return (x, *arrays)
    return (x[idx], *(a[idx] for a in arrays))


def thin_path(*coords: np.ndarray) -> tuple[np.ndarray, ...]:
    """Coordinates of a path, each at the samples keeping every coordinate's extremes."""
    arrays = [np.asarray(c, dtype=float) for c in coords]
    idx = keep_indices(arrays)
    if len(idx) == len(arrays[0]):
        return tuple(arrays)
    return tuple(a[idx] for a in arrays)


def widen(ax, which: str, span: float) -> None:
    """Make axis ``which`` (``x``, ``y`` or ``z``) of ``ax`` span at least ``span``, centred on
    its current range (call after plotting and before inverting the axis)."""
    lo, hi = sorted(getattr(ax, f"get_{which}lim")())
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi - lo >= span:
        return
    c = 0.5 * (lo + hi)
    getattr(ax, f"set_{which}lim")(c - 0.5 * span, c + 0.5 * span)


def no_offsets(fig: Figure) -> None:
    """Turn off the offset text ("−1e1" above the ticks) of every linear axis of ``fig``."""
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis, getattr(ax, "zaxis", None)):
            fmt = axis.get_major_formatter() if axis is not None else None
            if isinstance(fmt, ScalarFormatter):
                fmt.set_useOffset(False)


def save(fig: Figure, path: str | Path) -> Path:
    """Write ``fig`` as PNG at :data:`DPI` with no varying metadata and no axis offset texts."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    no_offsets(fig)
    with matplotlib.rc_context(STYLE):
        fig.savefig(path, dpi=DPI, format="png", metadata=dict(PNG_METADATA))
    return path


def styled(build: Callable[..., Figure | None]) -> Callable[..., Figure | None]:
    """Run a figure builder under the figures' style (grid, font sizes, no axis offsets)."""
    @functools.wraps(build)
    def wrapper(*args, **kwargs):
        with matplotlib.rc_context(STYLE):
            fig = build(*args, **kwargs)
        if fig is not None:
            no_offsets(fig)
        return fig
    return wrapper


#: plot-area margins [in] (left, right, bottom, top) and the gap between stacked axes [in]; fixed
#: margins, not a layout engine, which would cost a third of the drawing time
MARGINS = (0.85, 0.15, 0.5, 0.35)
STACK_GAP = 0.3


def _new(size: tuple[float, float] = SIZE) -> Figure:
    fig = Figure(figsize=size, dpi=DPI)
    w, h = size
    left, right, bottom, top = MARGINS
    fig.subplots_adjust(left=left / w, right=1 - right / w, bottom=bottom / h, top=1 - top / h,
                        hspace=STACK_GAP / ((h - bottom - top) / 2))
    return fig


def _finish(ax, xlabel: str, ylabel: str, title: str, *, span: float | None = None, invert_y: bool = False,
            ncols: int = 1) -> None:  # fmt: skip
    """Label, title and legend ``ax``; the y axis spans at least ``span`` and is inverted for NED z."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if span is not None:
        widen(ax, "y", span)
    if invert_y:
        ax.invert_yaxis()
    ax.set_title(title)
    ax.legend(loc="best", ncols=ncols)


def vehicle_colour(run: Run, v: VehicleRun) -> str:
    """The colour of ``v`` in every figure: by its place in the team, or among the obstacles."""
    group = run.obstacles() if v.role == "obstacle" else run.team()
    palette = OBSTACLE_COLOURS if v.role == "obstacle" else TEAM_COLOURS
    k = next((i for i, w in enumerate(group) if w.sysid == v.sysid), 0)
    return palette[k % len(palette)]


def vehicle_label(v: VehicleRun) -> str:
    """``name (role)``."""
    return f"{v.name} ({v.role})"


MODE_COLOURS = {"line": "tab:orange", "bypass": "tab:red", "resume": "tab:green", "takeoff": "tab:gray"}


def shade_modes(ax, run: Run) -> None:
    """Shade the stretches where the leader is not in plain formation flight (line, bypass, …)."""
    leader = run.leader()
    if leader is None:
        return
    seen: set[str] = set()
    for iv in M.mode_intervals(leader):
        mode = str(iv["mode"])
        if mode == "formation":
            continue
        ax.axvspan(iv["t_start_s"], iv["t_end_s"], color=MODE_COLOURS.get(mode, "tab:purple"), alpha=0.12, lw=0,
                   label=f"mode {mode}" if mode not in seen else None)
        seen.add(mode)


# --------------------------------------------------------------------------------------------
# per run: each builder returns the figure, or None when the telemetry does not allow it


@styled
def axis_figure(run: Run, axis: str) -> Figure | None:
    """Position along ``axis`` (x, y or z) [m] against time, each vehicle with its reference dashed."""
    vs = [v for v in run.vehicles if axis in v.data]
    if not vs:
        return None
    fig = _new()
    ax = fig.add_subplot()
    for v in vs:
        c = vehicle_colour(run, v)
        ax.plot(*thin(v.t, v.data[axis]), color=c, lw=1.2, label=vehicle_label(v))
        if f"{axis}_ref" in v.data:
            ax.plot(*thin(v.t, v.data[f"{axis}_ref"]), color=c, lw=0.9, ls="--", label=f"{v.name} reference")
    shade_modes(ax, run)
    _finish(ax, "t [s]", f"{axis} [m] (NED)", f"{run.name}: trajectory along {axis.upper()}",
            span=position_span(run.scenario), invert_y=axis == "z", ncols=2)
    return fig


@styled
def velocity_figure(run: Run, axis: str) -> Figure | None:
    """Velocity along ``axis`` [m/s] against time for every vehicle, with the ±limit lines."""
    col = f"v{axis}"
    vs = [v for v in run.vehicles if col in v.data]
    if not vs:
        return None
    limit = velocity_limit(run.scenario)
    fig = _new()
    ax = fig.add_subplot()
    for v in vs:
        ax.plot(*thin(v.t, v.data[col]), color=vehicle_colour(run, v), lw=1.2, label=vehicle_label(v))
    for s in (-1, 1):
        ax.axhline(s * limit, color="k", lw=0.8, ls=":", label=f"±{limit:g} m/s limit" if s > 0 else None)
    _finish(ax, "t [s]", f"v{axis} [m/s] (NED)", f"{run.name}: velocity along {axis.upper()}",
            span=velocity_span(run.scenario), invert_y=axis == "z", ncols=2)
    return fig


@styled
def control_figure(run: Run, channel: str) -> Figure | None:
    """Attitude control ``channel`` (roll U2, pitch U3, yaw U4) against time per vehicle."""
    col, ylabel = CONTROL_CHANNELS[channel]
    vs = [v for v in run.vehicles if col in v.data]
    if not vs:
        return None
    fig = _new()
    ax = fig.add_subplot()
    for v in vs:
        ax.plot(*thin(v.t, v.data[col]), color=vehicle_colour(run, v), lw=1.0, label=vehicle_label(v))
    _finish(ax, "t [s]", ylabel, f"{run.name}: {channel} control", span=CONTROL_MIN_SPAN[col], ncols=2)
    return fig


def obstacle_circles(rect: StationaryObstacle, scenario: Scenario | None) -> tuple[tuple[float, float], float, float]:
    """Centre (x, y) [m], circumscribed radius [m] and that radius plus the safety distance δ_d [m]
    of a rectangular obstacle (the paper's eqs. 42–44)."""
    w, h = rect.x_max - rect.x_min, rect.y_max - rect.y_min
    radius = math.hypot(w, h) / 2
    return ((rect.x_min + rect.x_max) / 2, (rect.y_min + rect.y_max) / 2), radius, radius + safety_distance(scenario)


def draw_obstacles_xy(ax, scenario: Scenario | None) -> None:
    """Stationary obstacles in the XY plane: rectangle, circumscribed circle, circle + safety distance."""
    delta = safety_distance(scenario)
    for k, rect in enumerate(M.stationary_obstacles(scenario)):
        ax.add_patch(RectPatch((rect.x_min, rect.y_min), rect.x_max - rect.x_min, rect.y_max - rect.y_min,
                               color="tab:red", alpha=0.35, label="stationary obstacle" if k == 0 else None))
        centre, radius, safe = obstacle_circles(rect, scenario)
        ax.add_patch(Circle(centre, radius, fill=False, color="tab:red", lw=0.8, ls="--",
                            label="circumscribed circle" if k == 0 else None))
        if delta > 0:
            ax.add_patch(Circle(centre, safe, fill=False, color="tab:red", lw=0.8, ls=":",
                                label="circle + safety distance" if k == 0 else None))


@styled
def path_xy_figure(run: Run) -> Figure | None:
    """XY paths [m] of every vehicle (start ○, end ×) with stationary obstacles drawn."""
    vs = [v for v in run.vehicles if v.has("x", "y")]
    if not vs:
        return None
    fig = _new((8.0, 6.0))
    ax = fig.add_subplot()
    draw_obstacles_xy(ax, run.scenario)
    for v in vs:
        c = vehicle_colour(run, v)
        x, y = v.data["x"], v.data["y"]
        ax.plot(*thin_path(x, y), color=c, lw=1.2, label=vehicle_label(v))
        ax.plot(x[0], y[0], "o", color=c, ms=5, mfc="none")
        ax.plot(x[-1], y[-1], "x", color=c, ms=6)
    ax.set_xlabel("x [m] (north)")
    ax.set_ylabel("y [m] (east)")
    span = position_span(run.scenario)
    widen(ax, "x", span)
    widen(ax, "y", span)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(f"{run.name}: paths in the XY plane (○ start, × end)")
    ax.legend(loc="best")
    return fig


@styled
def path_xz_figure(run: Run) -> Figure | None:
    """XZ paths [m] of every vehicle (z down, axis inverted)."""
    vs = [v for v in run.vehicles if v.has("x", "z")]
    if not vs:
        return None
    fig = _new()
    ax = fig.add_subplot()
    for v in vs:
        ax.plot(*thin_path(v.data["x"], v.data["z"]), color=vehicle_colour(run, v), lw=1.2, label=vehicle_label(v))
    span = position_span(run.scenario)
    widen(ax, "x", span)
    _finish(ax, "x [m] (north)", "z [m] (NED, down)", f"{run.name}: paths in the XZ plane", span=span,
            invert_y=True)
    return fig


@styled
def path_xyz_figure(run: Run) -> Figure | None:
    """3-D paths [m]: x north, y east, altitude −z up."""
    vs = [v for v in run.vehicles if v.has("x", "y", "z")]
    if not vs:
        return None
    fig = _new((8.0, 6.0))
    ax = fig.add_subplot(projection="3d")
    for v in vs:
        x, y, z = thin_path(v.data["x"], v.data["y"], v.data["z"])
        ax.plot(x, y, -z, color=vehicle_colour(run, v), lw=1.2, label=vehicle_label(v))
    for rect in M.stationary_obstacles(run.scenario):
        top = rect.height if rect.height is not None else max(float(np.nanmax(-v.data["z"])) for v in vs)
        xs = [rect.x_min, rect.x_max, rect.x_max, rect.x_min, rect.x_min]
        ys = [rect.y_min, rect.y_min, rect.y_max, rect.y_max, rect.y_min]
        for h in (0.0, top):
            ax.plot(xs, ys, [h] * 5, color="tab:red", lw=0.8)
        for x, y in zip(xs[:4], ys[:4]):
            ax.plot([x, x], [y, y], [0.0, top], color="tab:red", lw=0.8)
    span = position_span(run.scenario)
    for which in "xyz":
        widen(ax, which, span)
    ax.set_xlabel("x [m] (north)")
    ax.set_ylabel("y [m] (east)")
    ax.set_zlabel("altitude −z [m]")
    ax.set_title(f"{run.name}: paths in XYZ")
    ax.legend(loc="best")
    return fig


@styled
def separation_figure(run: Run) -> Figure | None:
    """Distances [m] over time: every pair of team members (top), and each team member to each
    moving obstacle (centre to centre) and stationary obstacle (to the rectangle) (bottom), with
    the member and protected distances of the scenario's avoidance settings."""
    team = [v for v in run.team() if v.has("x", "y", "z")]
    rects = M.stationary_obstacles(run.scenario)
    others = [(ob.name, ob) for ob in run.obstacles()] + [(r.name, r) for r in rects]
    if len(team) < 2 and not (team and others):
        return None
    fig = _new((8.0, 6.0) if others else SIZE)
    axes = fig.subplots(2, 1, sharex=True) if others else [fig.add_subplot()]
    ax = axes[0]
    k = 0
    for i, a in enumerate(team):
        for b in team[i + 1:]:
            t, d = M.pair_distance(a, b)
            ax.plot(*thin(t, d), lw=1.2, color=PAIR_COLOURS[k % len(PAIR_COLOURS)], label=f"{a.name} – {b.name}")
            k += 1
    shade_modes(ax, run)
    md = member_distance(run.scenario)
    if md is not None:
        ax.axhline(md, color="gray", lw=0.8, ls="--", label=f"member distance {md:g} m")
    ax.set_ylabel("distance [m]")
    ax.set_ylim(bottom=0.0)
    ax.set_title(f"{run.name}: separation between team members" + (" and to obstacles" if others else ""))
    ax.legend(loc="best", ncols=2)
    if others:
        ax = axes[1]
        for j, (name, ob) in enumerate(others):
            for a in team:
                if isinstance(ob, StationaryObstacle):
                    t, d = a.t, M.rectangle_distance(ob, a.position())
                else:
                    t, d = M.pair_distance(a, ob)
                ax.plot(*thin(t, d), lw=1.0, ls=RUN_STYLES[j % len(RUN_STYLES)], color=vehicle_colour(run, a),
                        label=f"{a.name} – {name}")
        shade_modes(ax, run)
        pd = protected_distance(run.scenario)
        if pd is not None:
            ax.axhline(pd, color="k", lw=0.8, ls="--", label=f"protected distance {pd:g} m")
        ax.set_ylabel("distance [m]")
        ax.set_ylim(bottom=0.0)
        ax.legend(loc="best", ncols=2)
    axes[-1].set_xlabel("t [s]")
    return fig


@styled
def formation_error_figure(run: Run, settings: M.MetricSettings | None = None) -> Figure | None:
    """Per follower: |formation error| [m] (solid, :func:`quadcosim.results.metrics.formation_error`) and,
    when the scenario gives slot offsets, the distance from the nominal slot (dashed,
    :func:`quadcosim.results.metrics.slot_error`), with the convergence band."""
    settings = settings or M.MetricSettings()
    leader = run.leader()
    followers = [v for v in run.team() if v.role == "follower" and v.reference() is not None]
    if leader is None or leader.reference() is None or not followers:
        return None
    frame = M.formation_frame(run.scenario)
    slots = M.nominal_offsets(run.scenario, [v.name for v in run.team() if v.role == "follower"])
    fig = _new()
    ax = fig.add_subplot()
    for f in followers:
        t, e = M.formation_error(leader, f)
        ax.plot(*thin(t, np.linalg.norm(e, axis=1)), color=vehicle_colour(run, f), lw=1.2, label=f"{f.name}: formation error")
        if f.name in slots:
            t, es = M.slot_error(leader, f, slots[f.name], frame)
            ax.plot(*thin(t, np.linalg.norm(es, axis=1)), color=vehicle_colour(run, f), lw=0.9, ls="--",
                    label=f"{f.name}: from nominal slot")
    shade_modes(ax, run)
    ax.axhline(settings.convergence_band, color="k", lw=0.8, ls=":", label=f"convergence band {settings.convergence_band:g} m")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("error [m]")
    ax.set_yscale("symlog", linthresh=0.1)
    ax.set_ylim(bottom=0.0)
    ax.set_title(f"{run.name}: formation error (actual minus commanded offset from the leader)")
    ax.legend(loc="best")
    return fig


@styled
def disturbance_figure(run: Run) -> Figure | None:
    """Disturbance windows (shaded, per vehicle) and each vehicle's |tracking error| [m]."""
    dists = M.scenario_disturbances(run.scenario)
    team = [v for v in run.team() if v.reference() is not None]
    if not dists or not team:
        return None
    fig = _new((8.0, 5.5))
    ax_d, ax_e = fig.subplots(2, 1, sharex=True, height_ratios=(1, 3))
    colour = {v.name: vehicle_colour(run, v) for v in run.vehicles}
    for d in dists:
        mag = float(np.linalg.norm(np.asarray(d.force, dtype=float)))
        c = colour.get(d.vehicle, "k")
        ax_d.plot([d.time, d.time, d.time + d.duration, d.time + d.duration], [0.0, mag, mag, 0.0], color=c, lw=1.2,
                  label=d.vehicle)
        ax_e.axvline(d.time, color=c, lw=0.6, ls=":")
    ax_d.set_ylabel("|F| [N]")
    ax_d.legend(loc="best", ncols=3)
    ax_d.set_title(f"{run.name}: disturbances applied and their effect")
    for v in team:
        ax_e.plot(*thin(v.t, M.tracking_error_norm(v)), color=vehicle_colour(run, v), lw=1.1, label=v.name)
    ax_e.set_xlabel("t [s]")
    ax_e.set_ylabel("|p − p_ref| [m]")
    ax_e.legend(loc="best")
    return fig


@dataclass(frozen=True)
class RunFigure:
    """One figure of a run: its file, caption, the paper figures it covers, and how it is built
    (``build(run, *args)``, a module-level function so a worker process can call it)."""

    filename: str
    caption: str
    paper: str
    build: Callable[..., Figure | None]
    args: tuple = ()

    @property
    def info(self) -> FigureInfo:
        """What the reports list of it."""
        return FigureInfo(self.filename, self.caption, self.paper)


#: every figure of a run, in the reports' order
RUN_FIGURES: tuple[RunFigure, ...] = (
    *(RunFigure(f"traj_{a}.png", f"Trajectories along {a.upper()} with references", p, axis_figure, (a,))
      for a, p in zip("xyz", ("6, 26", "9, 29", "12, 32"))),
    *(RunFigure(f"vel_{a}.png", f"Velocities along {a.upper()} and the per-axis limit", p, velocity_figure, (a,))
      for a, p in zip("xyz", ("7, 27", "10, 30", "13, 33"))),
    *(RunFigure(f"control_{c}.png", f"{c.capitalize()} control {CONTROL_CHANNELS[c][0]}", p, control_figure, (c,))
      for c, p in zip(("pitch", "roll", "yaw"), ("8, 28", "11, 31", "14, 34"))),
    RunFigure("path_xy.png", "Paths in the XY plane with obstacles", "15, 19, 21, 22", path_xy_figure),
    RunFigure("path_xz.png", "Paths in the XZ plane", "23", path_xz_figure),
    RunFigure("path_xyz.png", "Paths in XYZ", "17, 20, 24", path_xyz_figure),
    RunFigure("separation.png", "Separation distances", "18", separation_figure),
    RunFigure("formation_error.png", "Formation error per follower", "", formation_error_figure),
    RunFigure("disturbance.png", "Disturbances and tracking error", "25", disturbance_figure),
)


def run_figure(run: Run, filename: str) -> Figure | None:
    """The figure of :data:`RUN_FIGURES` called ``filename``, built (None if the run's telemetry
    does not allow it)."""
    spec = next((f for f in RUN_FIGURES if f.filename == filename), None)
    if spec is None:
        raise KeyError(f"no run figure {filename!r}; figures: {[f.filename for f in RUN_FIGURES]}")
    return spec.build(run, *spec.args)


def _draw(run: Run, specs: Sequence[RunFigure], out_dir: Path, claim: Callable[[str], bool] | None = None) -> list[bool]:
    """Build and save each of ``specs`` (with ``claim``: only those it grants); whether each was
    drawn here (also a worker process's job)."""
    drawn = []
    for spec in specs:
        fig = spec.build(run, *spec.args) if claim is None or claim(spec.filename) else None
        if fig is not None:
            save(fig, out_dir / spec.filename)
        drawn.append(fig is not None)
    return drawn


def figure_claims(folder: str | Path) -> Callable[[str], bool]:
    """A claim on each figure file of ``folder``'s run, shared by the processes that draw its
    figures together: the first to claim a file draws it (an empty marker created exclusively in
    the folder given, each process going through the figures in its own order), so the work
    balances itself whichever finishes its other jobs first. The files drawn are the same bytes
    whoever draws them."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)

    def claim(filename: str) -> bool:
        try:
            os.close(os.open(folder / filename, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644))
        except FileExistsError:
            return False
        return True

    return claim


def draw_run_figures(run: Run, out_dir: str | Path, workers: int | None = None, claim: Callable[[str], bool] | None = None,
                     reverse: bool = False) -> list[FigureInfo]:  # fmt: skip
    """Draw every figure of one run that its telemetry allows into ``out_dir``; return what was drawn.

    ``workers``: processes to draw in (``None`` or 1: in this process, the faster on a 2-core
    machine, see the module docstring); the figures are dealt out to them in turn, each worker
    a fresh interpreter (the ``spawn`` start method: no state forked from a process with threads)
    that is sent the run once. The files are the same bytes either way. ``claim``
    (:func:`figure_claims`): draw only the figures it grants, in :data:`RUN_FIGURES`' order or
    with ``reverse`` from its end, and return those (another process draws the rest).
    """
    out_dir = Path(out_dir)
    specs = list(RUN_FIGURES)
    if claim is not None:
        order = specs[::-1] if reverse else specs
        ok = dict(zip((s.filename for s in order), _draw(run, order, out_dir, claim)))
        return [s.info for s in specs if ok[s.filename]]
    if workers is None or workers <= 1:
        ok = _draw(run, specs, out_dir)
    else:
        import concurrent.futures
        import multiprocessing

        n = min(workers, len(specs))
        shares = [specs[k::n] for k in range(n)]
        ctx = multiprocessing.get_context("spawn")
        with concurrent.futures.ProcessPoolExecutor(max_workers=n, mp_context=ctx) as pool:
            results = list(pool.map(_draw, [run] * n, shares, [out_dir] * n))
        done = {s.filename: r for share, res in zip(shares, results) for s, r in zip(share, res)}
        ok = [done[s.filename] for s in specs]
    return [s.info for s, drawn in zip(specs, ok) if drawn]


# --------------------------------------------------------------------------------------------
# several runs


def _column_span(column: str, scenario: Scenario | None) -> float | None:
    """Least span of a comparison axis showing telemetry ``column``."""
    if column in ("x", "y", "z"):
        return position_span(scenario)
    if column in ("vx", "vy", "vz"):
        return velocity_span(scenario)
    return CONTROL_MIN_SPAN.get(column)


@styled
def compare_leader_figure(runs: Sequence[Run], labels: Sequence[str], column: str, ylabel: str) -> Figure | None:
    """One telemetry ``column`` of each run's leader against time, one line per run."""
    series = [(r.leader(), lab) for r, lab in zip(runs, labels)]
    series = [(v, lab) for v, lab in series if v is not None and column in v.data]
    if not series:
        return None
    fig = _new()
    ax = fig.add_subplot()
    for k, (v, lab) in enumerate(series):
        ax.plot(*thin(v.t, v.data[column]), lw=1.2, ls=RUN_STYLES[k % len(RUN_STYLES)],
                color=TEAM_COLOURS[k % len(TEAM_COLOURS)], label=lab)
    ref = f"{column}_ref"
    v0 = series[0][0]
    if ref in v0.data:
        ax.plot(*thin(v0.t, v0.data[ref]), lw=0.9, color="k", ls=":", label=f"reference ({series[0][1]})")
    if column.startswith("v") and column[1:] in "xyz":
        lim = velocity_limit(runs[0].scenario)
        for s in (-1, 1):
            ax.axhline(s * lim, color="gray", lw=0.8, ls=":")
    _finish(ax, "t [s]", ylabel, f"leader: {ylabel} — " + " vs ".join(labels),
            span=_column_span(column, runs[0].scenario), invert_y=column in ("z", "vz"))
    return fig


@styled
def compare_paths_figure(runs: Sequence[Run], labels: Sequence[str], plane: str) -> Figure | None:
    """Team paths of several runs in plane ``xy``, ``xz`` or ``xyz``; line style tells the runs apart."""
    fig = _new((8.0, 6.0) if plane != "xz" else SIZE)
    ax = fig.add_subplot(projection="3d") if plane == "xyz" else fig.add_subplot()
    if plane == "xy":
        draw_obstacles_xy(ax, runs[0].scenario)
    drawn = False
    for k, (run, lab) in enumerate(zip(runs, labels)):
        for v in run.vehicles:
            if not v.has("x", "y", "z"):
                continue
            kw = {"color": vehicle_colour(run, v), "lw": 1.1, "ls": RUN_STYLES[k % len(RUN_STYLES)], "label": f"{v.name}, {lab}"}
            if plane == "xy":
                ax.plot(*thin_path(v.data["x"], v.data["y"]), **kw)
            elif plane == "xz":
                ax.plot(*thin_path(v.data["x"], v.data["z"]), **kw)
            else:
                x, y, z = thin_path(v.data["x"], v.data["y"], v.data["z"])
                ax.plot(x, y, -z, **kw)
            drawn = True
    if not drawn:
        return None
    span = position_span(runs[0].scenario)
    for which in ("xyz" if plane == "xyz" else "xy"):
        widen(ax, which, span)
    ax.set_xlabel("x [m] (north)")
    if plane == "xy":
        ax.set_ylabel("y [m] (east)")
        ax.set_aspect("equal", adjustable="datalim")
    elif plane == "xz":
        ax.set_ylabel("z [m] (NED, down)")
        ax.invert_yaxis()
    else:
        ax.set_ylabel("y [m] (east)")
        ax.set_zlabel("altitude −z [m]")
    ax.set_title(f"team paths in {plane.upper()}: " + " vs ".join(labels))
    ax.legend(loc="best", ncols=len(runs), fontsize=7)
    return fig


def draw_comparison_figures(runs: Sequence[Run], labels: Sequence[str], out_dir: str | Path) -> list[FigureInfo]:
    """Draw the comparison figures of several runs into ``out_dir``; return what was drawn."""
    if len(runs) != len(labels):
        raise ValueError(f"got {len(runs)} runs but {len(labels)} labels; give one label per run")
    out_dir = Path(out_dir)
    jobs = [
        ("leader_x", "x", "x [m]", "35"), ("leader_vx", "vx", "vx [m/s]", "36"), ("leader_pitch", "U3", "pitch control U3 [N]", "37"),
        ("leader_y", "y", "y [m]", "38"), ("leader_vy", "vy", "vy [m/s]", "39"), ("leader_roll", "U2", "roll control U2 [N]", "40"),
        ("leader_z", "z", "z [m] (NED, down)", "41"), ("leader_vz", "vz", "vz [m/s]", "42"), ("leader_yaw", "U4", "yaw control U4 [N·m]", "43"),
    ]
    drawn: list[FigureInfo] = []
    for stem, col, ylabel, paper in jobs:
        fig = compare_leader_figure(runs, labels, col, ylabel)
        if fig is not None:
            save(fig, out_dir / f"compare_{stem}.png")
            drawn.append(FigureInfo(f"compare_{stem}.png", f"Leader {ylabel}: " + " vs ".join(labels), paper))
    for plane, paper in (("xy", "19, 22"), ("xz", "23"), ("xyz", "20")):
        fig = compare_paths_figure(runs, labels, plane)
        if fig is not None:
            save(fig, out_dir / f"compare_path_{plane}.png")
            drawn.append(FigureInfo(f"compare_path_{plane}.png", f"Team paths in {plane.upper()}: " + " vs ".join(labels), paper))
    return drawn
