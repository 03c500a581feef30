"""An animated GIF of a run's flight in the XY plane (``figures/flight.gif``).

What it shows, in NED metres seen from above (x north to the right, y east up the page, equal
scales): every vehicle's position (a dot) and its trail since the start; the moving obstacles
(vehicles with role ``obstacle``, drawn from their own telemetry) with the protected distance
around each (dashed circle, ``avoidance.protected_distance``); the stationary obstacles
(rectangles) with their circumscribed circle and that circle grown by the safety distance δ_d
(as in ``path_xy.png``); around each team member a dotted circle of half the member distance,
so two such circles overlap exactly when two members come closer than ``avoidance.member_distance``.
The corner gives the simulated time, the leader's planner mode and the speed-up.

Frames are evenly spaced in simulated time, at most ``max_frames`` of them, played at ``fps``
frames per second (a 60 s flight in 150 frames at 20 fps plays 8× faster than it flew); the
last frame is held 2 s before the loop starts again. Frame times and trails are interpolated
from the telemetry; a vehicle whose log ends (a partial run) disappears from then on.

Speed and bytes. The static part (axes, obstacles, legend) is drawn once; each frame restores
it and draws only the moving artists (blitting); the corner's clock is written by Pillow in
matplotlib's own font (laying out a matplotlib text for every frame took a third of the
animation's time); then Pillow maps the frame onto one palette, built from the first and last
frames, and writes the GIF. matplotlib's ``PillowWriter`` re-draws the whole figure for every
frame instead. Nothing in the file depends on the machine or the time of day: the same run
gives the same bytes.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from quadcosim.results import figures as F
from quadcosim.results import metrics as M
from quadcosim.results.load import Run, VehicleRun

FPS = 20
MAX_FRAMES = 150
#: how long the last frame is held [s]
HOLD_LAST = 2.0
#: trail samples per frame interval (trails are smoother than the frame steps)
TRAIL_SUBSTEPS = 4
DPI = 80
SIZE = (8.0, 5.0)
#: frame size [px] (width, height)
SIZE_PX = (int(SIZE[0] * DPI), int(SIZE[1] * DPI))
#: the plot area in figure fractions (left, bottom, width, height); the legend is to its right
AXES_RECT = (0.09, 0.1, 0.65, 0.82)
PALETTE_COLOURS = 96
#: the clock's font size [pt], its box's padding and line spacing [px]
CLOCK_FONT_PT = 8
CLOCK_PAD_PX = 3
CLOCK_SPACING_PX = 2


def frame_times(run: Run, fps: float = FPS, max_frames: int = MAX_FRAMES) -> np.ndarray:
    """Simulated times [s] of the frames: evenly spaced over the run, one per 1/``fps`` s of
    flight when that gives at most ``max_frames``, else ``max_frames`` of them."""
    t0 = min(float(v.t[0]) for v in run.vehicles)
    t1 = max(float(v.t[-1]) for v in run.vehicles)
    n = int(min(max_frames, max(2, math.floor((t1 - t0) * fps) + 1)))
    return np.linspace(t0, t1, n)


def _xy_at(v: VehicleRun, t: np.ndarray) -> np.ndarray:
    """(len(t), 2) position of ``v`` [m] at times ``t``, nan outside its log."""
    return np.column_stack([np.interp(t, v.t, v.data[c], left=np.nan, right=np.nan) for c in ("x", "y")])


def _limits(run: Run, vehicles: list[VehicleRun], pad: float, box: tuple[float, float]) -> tuple[tuple[float, float], tuple[float, float]]:
    """x and y limits [m] holding every path and obstacle circle with ``pad`` around, the
    shorter range widened so that one metre is as long on both axes of a ``box`` (w, h) [px]."""
    xs = [np.nanmin(v.data["x"]) for v in vehicles] + [np.nanmax(v.data["x"]) for v in vehicles]
    ys = [np.nanmin(v.data["y"]) for v in vehicles] + [np.nanmax(v.data["y"]) for v in vehicles]
    for rect in M.stationary_obstacles(run.scenario):
        (cx, cy), _, safe = F.obstacle_circles(rect, run.scenario)
        xs += [cx - safe, cx + safe]
        ys += [cy - safe, cy + safe]
    lo_x, hi_x, lo_y, hi_y = min(xs) - pad, max(xs) + pad, min(ys) - pad, max(ys) + pad
    rx, ry = hi_x - lo_x, hi_y - lo_y
    if rx / ry < box[0] / box[1]:
        grow = (ry * box[0] / box[1] - rx) / 2
        lo_x, hi_x = lo_x - grow, hi_x + grow
    else:
        grow = (rx * box[1] / box[0] - ry) / 2
        lo_y, hi_y = lo_y - grow, hi_y + grow
    return (float(lo_x), float(hi_x)), (float(lo_y), float(hi_y))


def view_limits(run: Run) -> tuple[tuple[float, float], tuple[float, float]]:
    """The frames' x and y ranges [m]: every path and obstacle circle, with room for the circles
    drawn around the vehicles (at least 2 m), one metre as long on both axes of :data:`AXES_RECT`."""
    vehicles = [v for v in run.vehicles if v.has("x", "y") and len(v.t) > 0]
    protected = F.protected_distance(run.scenario) if any(v.role == "obstacle" for v in vehicles) else None
    pad = max(2.0, protected or 0.0, (F.member_distance(run.scenario) or 0.0) / 2)
    return _limits(run, vehicles, pad, (AXES_RECT[2] * SIZE_PX[0], AXES_RECT[3] * SIZE_PX[1]))


def write_animation(run: Run, path: str | Path, *, fps: float = FPS, max_frames: int = MAX_FRAMES) -> Path | None:
    """Write the GIF of the run's flight in the XY plane to ``path`` (see the module docstring);
    None (and no file) when no vehicle has x, y telemetry. Frames are :data:`SIZE_PX` pixels."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib import font_manager
    from matplotlib.patches import Circle
    from PIL import Image, ImageDraw, ImageFont

    if fps <= 0 or max_frames < 2:
        raise ValueError(f"fps must be > 0 and max_frames >= 2, got fps={fps!r}, max_frames={max_frames!r}")
    vehicles = [v for v in run.vehicles if v.has("x", "y") and len(v.t) > 0]
    if not vehicles:
        return None
    path = Path(path)
    times = frame_times(run, fps, max_frames)
    trail_t = np.linspace(times[0], times[-1], (len(times) - 1) * TRAIL_SUBSTEPS + 1)
    protected = F.protected_distance(run.scenario)
    member = F.member_distance(run.scenario)
    has_obstacles = any(v.role == "obstacle" for v in vehicles)

    import matplotlib

    with matplotlib.rc_context({**F.STYLE, "axes.grid": True}):
        fig = Figure(figsize=SIZE, dpi=DPI)
        canvas = FigureCanvasAgg(fig)
        ax = fig.add_axes(AXES_RECT)
        F.draw_obstacles_xy(ax, run.scenario)
        xlim, ylim = view_limits(run)
        ax.set_xlim(*xlim)
        ax.set_ylim(*ylim)
        ax.set_xlabel("x [m] (north)")
        ax.set_ylabel("y [m] (east)")
        ax.set_title(f"{run.name}: flight in the XY plane")
        moving: list[tuple[np.ndarray, np.ndarray, Line2D, Line2D, Circle | None]] = []
        handles = []
        for v in vehicles:
            c = F.vehicle_colour(run, v)
            obstacle = v.role == "obstacle"
            trail, = ax.plot([], [], color=c, lw=1.3, animated=True)
            dot, = ax.plot([], [], "s" if obstacle else "o", color=c, ms=5, animated=True)
            radius = protected if obstacle else (member / 2 if member else None)
            ring = None
            if radius:
                ring = Circle((0.0, 0.0), radius, fill=False, color=c, lw=0.8, ls="--" if obstacle else ":",
                              animated=True)
                ax.add_patch(ring)
            moving.append((_xy_at(v, times), _xy_at(v, trail_t), trail, dot, ring))
            handles.append(Line2D([], [], color=c, marker="s" if obstacle else "o", ms=5, lw=1.0, label=F.vehicle_label(v)))
        if protected and has_obstacles:
            handles.append(Line2D([], [], color="gray", ls="--", lw=0.8, label=f"protected distance {protected:g} m"))
        if member:
            handles.append(Line2D([], [], color="gray", ls=":", lw=0.8, label=f"member distance {member:g} m / 2"))
        patch_handles, patch_labels = ax.get_legend_handles_labels()
        fig.legend(handles=handles + patch_handles, labels=[h.get_label() for h in handles] + patch_labels,
                   loc="upper left", bbox_to_anchor=(0.75, 0.92), fontsize=7, frameon=False)
        speedup = (times[-1] - times[0]) / max(len(times) - 1, 1) * fps
        ax.text(0.99, 0.01, f"×{speedup:.3g} speed", transform=ax.transAxes, va="bottom", ha="right", fontsize=7,
                color="0.35")
        font = ImageFont.truetype(font_manager.findfont(font_manager.FontProperties()), round(CLOCK_FONT_PT * DPI / 72))
        F.no_offsets(fig)
        canvas.draw()
        background = canvas.copy_from_bbox(fig.bbox)
        # the clock's corner [px from the top left]: 1 % of the plot area in from its top left
        x0, y1 = ax.transAxes.transform((0.01, 0.99))
        corner = (int(round(x0)) + CLOCK_PAD_PX, SIZE_PX[1] - int(round(y1)) + CLOCK_PAD_PX)

        leader = run.leader()
        stretches = M.mode_intervals(leader) if leader is not None else []
        starts = np.array([float(iv["t_start_s"]) for iv in stretches])
        frames = []
        for k, t in enumerate(times):
            canvas.restore_region(background)
            j = k * TRAIL_SUBSTEPS + 1
            for at, trail_xy, trail, dot, ring in moving:
                trail.set_data(trail_xy[:j, 0], trail_xy[:j, 1])
                ax.draw_artist(trail)
                x, y = at[k]
                if math.isfinite(x) and math.isfinite(y):
                    dot.set_data([x], [y])
                    ax.draw_artist(dot)
                    if ring is not None:
                        ring.center = (x, y)
                        ax.draw_artist(ring)
            label = f"t = {t:.1f} s"
            i = int(np.searchsorted(starts, t, side="right")) - 1
            if i >= 0:
                label += f"\nleader: {stretches[i]['mode']}"
            frame = Image.fromarray(np.asarray(canvas.buffer_rgba())[..., :3].copy())
            pen = ImageDraw.Draw(frame)
            left, top, right, bottom = pen.multiline_textbbox(corner, label, font=font, spacing=CLOCK_SPACING_PX)
            pen.rounded_rectangle((left - CLOCK_PAD_PX, top - CLOCK_PAD_PX, right + CLOCK_PAD_PX, bottom + CLOCK_PAD_PX),
                                  radius=CLOCK_PAD_PX, fill=(255, 255, 255), outline=(179, 179, 179))
            pen.multiline_text(corner, label, font=font, fill=(0, 0, 0), spacing=CLOCK_SPACING_PX)
            frames.append(frame)

    both = Image.new("RGB", (SIZE_PX[0], 2 * SIZE_PX[1]))
    both.paste(frames[0], (0, 0))
    both.paste(frames[-1], (0, SIZE_PX[1]))
    palette = both.quantize(colors=PALETTE_COLOURS, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
    indexed = [f.quantize(palette=palette, dither=Image.Dither.NONE) for f in frames]
    step_ms = round(1000.0 / fps)
    durations = [step_ms] * (len(indexed) - 1) + [int(HOLD_LAST * 1000)]
    path.parent.mkdir(parents=True, exist_ok=True)
    indexed[0].save(path, format="GIF", save_all=True, append_images=indexed[1:], duration=durations, loop=0,
                    optimize=False)
    return path
