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
is up in the air. Output is deterministic: fixed size and dpi, fixed colours, and no PNG
metadata that changes between runs (``Software`` is dropped).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.patches import Circle  # noqa: E402
from matplotlib.patches import Rectangle as RectPatch

from quadcosim.core.schema.scenario import Scenario, StationaryObstacle  # noqa: E402
from quadcosim.results import metrics as M  # noqa: E402
from quadcosim.results.load import Run, VehicleRun  # noqa: E402

DPI = 100
SIZE = (8.0, 4.5)
PNG_METADATA: Mapping[str, str | None] = {"Software": None}
TEAM_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan")
PAIR_COLOURS = ("black", "tab:gray", "tab:olive", "tab:cyan", "navy", "maroon")
OBSTACLE_COLOURS = ("tab:red", "dimgray", "darkred", "black")
RUN_STYLES = ("-", "--", ":", "-.")
_RC = {"axes.grid": True, "grid.alpha": 0.3, "font.size": 9, "legend.fontsize": 8}

CONTROL_CHANNELS = {
    "roll": ("U2", "roll control U2 [N]"),
    "pitch": ("U3", "pitch control U3 [N]"),
    "yaw": ("U4", "yaw control U4 [N·m]"),
}


@dataclass(frozen=True)
class FigureInfo:
    """A drawn figure: file name (relative to the figures folder), caption, paper figures it covers."""

    filename: str
    caption: str
    paper: str = ""


def save(fig: Figure, path: str | Path) -> Path:
    """Write ``fig`` as PNG at :data:`DPI` with no varying metadata."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI, format="png", metadata=dict(PNG_METADATA))
    return path


def _new(size: tuple[float, float] = SIZE) -> Figure:
    return Figure(figsize=size, dpi=DPI, layout="constrained")


def _finish(fig: Figure, ax, path: str | Path, xlabel: str, ylabel: str, title: str, *,
            invert_y: bool = False, ncols: int = 1) -> bool:
    """Label, title and legend ``ax`` (y axis inverted for NED z), save ``fig``; True (drawn)."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if invert_y:
        ax.invert_yaxis()
    ax.set_title(title)
    ax.legend(loc="best", ncols=ncols)
    save(fig, path)
    return True


def _colour(run: Run, v: VehicleRun) -> str:
    if v.role == "obstacle":
        return OBSTACLE_COLOURS[run.obstacles().index(v) % len(OBSTACLE_COLOURS)]
    return TEAM_COLOURS[run.team().index(v) % len(TEAM_COLOURS)]


def _label(v: VehicleRun) -> str:
    return f"{v.name} ({v.role})"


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
# per run


def plot_axis(run: Run, axis: str, path: str | Path) -> bool:
    """Position along ``axis`` (x, y or z) [m] against time, each vehicle with its reference dashed."""
    vs = [v for v in run.vehicles if axis in v.data]
    if not vs:
        return False
    fig = _new()
    ax = fig.add_subplot()
    for v in vs:
        c = _colour(run, v)
        ax.plot(v.t, v.data[axis], color=c, lw=1.2, label=_label(v))
        if f"{axis}_ref" in v.data:
            ax.plot(v.t, v.data[f"{axis}_ref"], color=c, lw=0.9, ls="--", label=f"{v.name} reference")
    shade_modes(ax, run)
    return _finish(fig, ax, path, "t [s]", f"{axis} [m] (NED)", f"{run.name}: trajectory along {axis.upper()}",
                   invert_y=axis == "z", ncols=2)


def plot_velocity(run: Run, axis: str, path: str | Path) -> bool:
    """Velocity along ``axis`` [m/s] against time for every vehicle, with the ±limit lines."""
    col = f"v{axis}"
    vs = [v for v in run.vehicles if col in v.data]
    if not vs:
        return False
    limit = velocity_limit(run.scenario)
    fig = _new()
    ax = fig.add_subplot()
    for v in vs:
        ax.plot(v.t, v.data[col], color=_colour(run, v), lw=1.2, label=_label(v))
    for s in (-1, 1):
        ax.axhline(s * limit, color="k", lw=0.8, ls=":", label=f"±{limit:g} m/s limit" if s > 0 else None)
    return _finish(fig, ax, path, "t [s]", f"v{axis} [m/s] (NED)", f"{run.name}: velocity along {axis.upper()}",
                   invert_y=axis == "z", ncols=2)


def plot_control(run: Run, channel: str, path: str | Path) -> bool:
    """Attitude control ``channel`` (roll U2, pitch U3, yaw U4) against time per vehicle."""
    col, ylabel = CONTROL_CHANNELS[channel]
    vs = [v for v in run.vehicles if col in v.data]
    if not vs:
        return False
    fig = _new()
    ax = fig.add_subplot()
    for v in vs:
        ax.plot(v.t, v.data[col], color=_colour(run, v), lw=1.0, label=_label(v))
    return _finish(fig, ax, path, "t [s]", ylabel, f"{run.name}: {channel} control", ncols=2)


def _draw_obstacles_xy(ax, scenario: Scenario | None) -> None:
    delta = safety_distance(scenario)
    for k, rect in enumerate(M.stationary_obstacles(scenario)):
        w, h = rect.x_max - rect.x_min, rect.y_max - rect.y_min
        ax.add_patch(RectPatch((rect.x_min, rect.y_min), w, h, color="tab:red", alpha=0.35,
                               label="stationary obstacle" if k == 0 else None))
        centre = ((rect.x_min + rect.x_max) / 2, (rect.y_min + rect.y_max) / 2)
        radius = math.hypot(w, h) / 2  # circumscribed circle (eqs. 42–44)
        ax.add_patch(Circle(centre, radius, fill=False, color="tab:red", lw=0.8, ls="--",
                            label="circumscribed circle" if k == 0 else None))
        if delta > 0:
            ax.add_patch(Circle(centre, radius + delta, fill=False, color="tab:red", lw=0.8, ls=":",
                                label="circle + safety distance" if k == 0 else None))


def plot_path_xy(run: Run, path: str | Path) -> bool:
    """XY paths [m] of every vehicle (start ○, end ×) with stationary obstacles drawn."""
    vs = [v for v in run.vehicles if v.has("x", "y")]
    if not vs:
        return False
    fig = _new((8.0, 6.0))
    ax = fig.add_subplot()
    _draw_obstacles_xy(ax, run.scenario)
    for v in vs:
        c = _colour(run, v)
        ax.plot(v.data["x"], v.data["y"], color=c, lw=1.2, label=_label(v))
        ax.plot(v.data["x"][0], v.data["y"][0], "o", color=c, ms=5, mfc="none")
        ax.plot(v.data["x"][-1], v.data["y"][-1], "x", color=c, ms=6)
    ax.set_xlabel("x [m] (north)")
    ax.set_ylabel("y [m] (east)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(f"{run.name}: paths in the XY plane (○ start, × end)")
    ax.legend(loc="best")
    save(fig, path)
    return True


def plot_path_xz(run: Run, path: str | Path) -> bool:
    """XZ paths [m] of every vehicle (z down, axis inverted)."""
    vs = [v for v in run.vehicles if v.has("x", "z")]
    if not vs:
        return False
    fig = _new()
    ax = fig.add_subplot()
    for v in vs:
        ax.plot(v.data["x"], v.data["z"], color=_colour(run, v), lw=1.2, label=_label(v))
    return _finish(fig, ax, path, "x [m] (north)", "z [m] (NED, down)", f"{run.name}: paths in the XZ plane",
                   invert_y=True)


def plot_path_xyz(run: Run, path: str | Path) -> bool:
    """3-D paths [m]: x north, y east, altitude −z up."""
    vs = [v for v in run.vehicles if v.has("x", "y", "z")]
    if not vs:
        return False
    fig = _new((8.0, 6.0))
    ax = fig.add_subplot(projection="3d")
    for v in vs:
        ax.plot(v.data["x"], v.data["y"], -v.data["z"], color=_colour(run, v), lw=1.2, label=_label(v))
    for rect in M.stationary_obstacles(run.scenario):
        top = rect.height if rect.height is not None else max(float(np.nanmax(-v.data["z"])) for v in vs)
        xs = [rect.x_min, rect.x_max, rect.x_max, rect.x_min, rect.x_min]
        ys = [rect.y_min, rect.y_min, rect.y_max, rect.y_max, rect.y_min]
        for h in (0.0, top):
            ax.plot(xs, ys, [h] * 5, color="tab:red", lw=0.8)
        for x, y in zip(xs[:4], ys[:4]):
            ax.plot([x, x], [y, y], [0.0, top], color="tab:red", lw=0.8)
    ax.set_xlabel("x [m] (north)")
    ax.set_ylabel("y [m] (east)")
    ax.set_zlabel("altitude −z [m]")
    ax.set_title(f"{run.name}: paths in XYZ")
    ax.legend(loc="best")
    save(fig, path)
    return True


def plot_separation(run: Run, path: str | Path) -> bool:
    """Distances [m] over time: every pair of team members (top), and each team member to each
    moving obstacle (centre to centre) and stationary obstacle (to the rectangle) (bottom), with
    the member and protected distances of the scenario's avoidance settings."""
    team = [v for v in run.team() if v.has("x", "y", "z")]
    rects = M.stationary_obstacles(run.scenario)
    others = [(ob.name, ob) for ob in run.obstacles()] + [(r.name, r) for r in rects]
    if len(team) < 2 and not (team and others):
        return False
    fig = _new((8.0, 6.0) if others else SIZE)
    axes = fig.subplots(2, 1, sharex=True) if others else [fig.add_subplot()]
    ax = axes[0]
    k = 0
    for i, a in enumerate(team):
        for b in team[i + 1:]:
            t, d = M.pair_distance(a, b)
            ax.plot(t, d, lw=1.2, color=PAIR_COLOURS[k % len(PAIR_COLOURS)], label=f"{a.name} – {b.name}")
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
                ax.plot(t, d, lw=1.0, ls=RUN_STYLES[j % len(RUN_STYLES)], color=_colour(run, a), label=f"{a.name} – {name}")
        shade_modes(ax, run)
        pd = protected_distance(run.scenario)
        if pd is not None:
            ax.axhline(pd, color="k", lw=0.8, ls="--", label=f"protected distance {pd:g} m")
        ax.set_ylabel("distance [m]")
        ax.set_ylim(bottom=0.0)
        ax.legend(loc="best", ncols=2)
    axes[-1].set_xlabel("t [s]")
    save(fig, path)
    return True


def plot_formation_error(run: Run, path: str | Path, settings: M.MetricSettings | None = None) -> bool:
    """Per follower: |formation error| [m] (solid, :func:`quadcosim.results.metrics.formation_error`) and,
    when the scenario gives slot offsets, the distance from the nominal slot (dashed,
    :func:`quadcosim.results.metrics.slot_error`), with the convergence band."""
    settings = settings or M.MetricSettings()
    leader = run.leader()
    followers = [v for v in run.team() if v.role == "follower" and v.reference() is not None]
    if leader is None or leader.reference() is None or not followers:
        return False
    frame = M.formation_frame(run.scenario)
    slots = M.nominal_offsets(run.scenario, [v.name for v in run.team() if v.role == "follower"])
    fig = _new()
    ax = fig.add_subplot()
    for f in followers:
        t, e = M.formation_error(leader, f)
        ax.plot(t, np.linalg.norm(e, axis=1), color=_colour(run, f), lw=1.2, label=f"{f.name}: formation error")
        if f.name in slots:
            t, es = M.slot_error(leader, f, slots[f.name], frame)
            ax.plot(t, np.linalg.norm(es, axis=1), color=_colour(run, f), lw=0.9, ls="--", label=f"{f.name}: from nominal slot")
    shade_modes(ax, run)
    ax.axhline(settings.convergence_band, color="k", lw=0.8, ls=":", label=f"convergence band {settings.convergence_band:g} m")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("error [m]")
    ax.set_yscale("symlog", linthresh=0.1)
    ax.set_ylim(bottom=0.0)
    ax.set_title(f"{run.name}: formation error (actual minus commanded offset from the leader)")
    ax.legend(loc="best")
    save(fig, path)
    return True


def plot_disturbance(run: Run, path: str | Path) -> bool:
    """Disturbance windows (shaded, per vehicle) and each vehicle's |tracking error| [m]."""
    dists = M.scenario_disturbances(run.scenario)
    team = [v for v in run.team() if v.reference() is not None]
    if not dists or not team:
        return False
    fig = _new((8.0, 5.5))
    ax_d, ax_e = fig.subplots(2, 1, sharex=True, height_ratios=(1, 3))
    colour = {v.name: _colour(run, v) for v in run.vehicles}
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
        ax_e.plot(v.t, M.tracking_error_norm(v), color=_colour(run, v), lw=1.1, label=v.name)
    ax_e.set_xlabel("t [s]")
    ax_e.set_ylabel("|p − p_ref| [m]")
    ax_e.legend(loc="best")
    save(fig, path)
    return True


def draw_run_figures(run: Run, out_dir: str | Path) -> list[FigureInfo]:
    """Draw every figure of one run that its telemetry allows into ``out_dir``; return what was drawn."""
    out_dir = Path(out_dir)
    drawn: list[FigureInfo] = []
    jobs = []
    for axis, paper in zip("xyz", ("6, 26", "9, 29", "12, 32")):
        jobs.append((f"traj_{axis}.png", f"Trajectories along {axis.upper()} with references", paper,
                     lambda p, a=axis: plot_axis(run, a, p)))
    for axis, paper in zip("xyz", ("7, 27", "10, 30", "13, 33")):
        jobs.append((f"vel_{axis}.png", f"Velocities along {axis.upper()} and the per-axis limit", paper,
                     lambda p, a=axis: plot_velocity(run, a, p)))
    for channel, paper in zip(("pitch", "roll", "yaw"), ("8, 28", "11, 31", "14, 34")):
        jobs.append((f"control_{channel}.png", f"{channel.capitalize()} control {CONTROL_CHANNELS[channel][0]}", paper,
                     lambda p, c=channel: plot_control(run, c, p)))
    jobs += [
        ("path_xy.png", "Paths in the XY plane with obstacles", "15, 19, 21, 22", lambda p: plot_path_xy(run, p)),
        ("path_xz.png", "Paths in the XZ plane", "23", lambda p: plot_path_xz(run, p)),
        ("path_xyz.png", "Paths in XYZ", "17, 20, 24", lambda p: plot_path_xyz(run, p)),
        ("separation.png", "Separation distances", "18", lambda p: plot_separation(run, p)),
        ("formation_error.png", "Formation error per follower", "", lambda p: plot_formation_error(run, p)),
        ("disturbance.png", "Disturbances and tracking error", "25", lambda p: plot_disturbance(run, p)),
    ]
    with matplotlib.rc_context(_RC):
        for filename, caption, paper, draw in jobs:
            if draw(out_dir / filename):
                drawn.append(FigureInfo(filename, caption, paper))
    return drawn


# --------------------------------------------------------------------------------------------
# several runs


def plot_compare_leader(runs: Sequence[Run], labels: Sequence[str], column: str, ylabel: str, path: str | Path) -> bool:
    """One telemetry ``column`` of each run's leader against time, one line per run."""
    series = [(r.leader(), lab) for r, lab in zip(runs, labels)]
    series = [(v, lab) for v, lab in series if v is not None and column in v.data]
    if not series:
        return False
    fig = _new()
    ax = fig.add_subplot()
    for k, (v, lab) in enumerate(series):
        ax.plot(v.t, v.data[column], lw=1.2, ls=RUN_STYLES[k % len(RUN_STYLES)],
                color=TEAM_COLOURS[k % len(TEAM_COLOURS)], label=lab)
    ref = f"{column}_ref"
    v0 = series[0][0]
    if ref in v0.data:
        ax.plot(v0.t, v0.data[ref], lw=0.9, color="k", ls=":", label=f"reference ({series[0][1]})")
    if column.startswith("v") and column[1:] in "xyz":
        lim = velocity_limit(runs[0].scenario)
        for s in (-1, 1):
            ax.axhline(s * lim, color="gray", lw=0.8, ls=":")
    return _finish(fig, ax, path, "t [s]", ylabel, f"leader: {ylabel} — " + " vs ".join(labels),
                   invert_y=column in ("z", "vz"))


def plot_compare_paths(runs: Sequence[Run], labels: Sequence[str], plane: str, path: str | Path) -> bool:
    """Team paths of several runs in plane ``xy``, ``xz`` or ``xyz``; line style tells the runs apart."""
    fig = _new((8.0, 6.0) if plane != "xz" else SIZE)
    ax = fig.add_subplot(projection="3d") if plane == "xyz" else fig.add_subplot()
    if plane == "xy":
        _draw_obstacles_xy(ax, runs[0].scenario)
    drawn = False
    for k, (run, lab) in enumerate(zip(runs, labels)):
        for v in run.vehicles:
            if not v.has("x", "y", "z"):
                continue
            kw = dict(color=_colour(run, v), lw=1.1, ls=RUN_STYLES[k % len(RUN_STYLES)], label=f"{v.name}, {lab}")
            if plane == "xy":
                ax.plot(v.data["x"], v.data["y"], **kw)
            elif plane == "xz":
                ax.plot(v.data["x"], v.data["z"], **kw)
            else:
                ax.plot(v.data["x"], v.data["y"], -v.data["z"], **kw)
            drawn = True
    if not drawn:
        return False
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
    save(fig, path)
    return True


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
    with matplotlib.rc_context(_RC):
        for stem, col, ylabel, paper in jobs:
            if plot_compare_leader(runs, labels, col, ylabel, out_dir / f"compare_{stem}.png"):
                drawn.append(FigureInfo(f"compare_{stem}.png", f"Leader {ylabel}: " + " vs ".join(labels), paper))
        for plane, paper in (("xy", "19, 22"), ("xz", "23"), ("xyz", "20")):
            if plot_compare_paths(runs, labels, plane, out_dir / f"compare_path_{plane}.png"):
                drawn.append(FigureInfo(f"compare_path_{plane}.png", f"Team paths in {plane.upper()}: " + " vs ".join(labels), paper))
    return drawn
