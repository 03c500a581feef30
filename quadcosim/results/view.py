"""A bounded view of a run for the figures and the animation: per vehicle, the telemetry rows
that decide what a plot shows, read block by block.

A figure is at most ~700 pixel columns wide, so a flight logged at 250 Hz has far more samples
than any figure can show. :func:`figure_view` keeps, per vehicle, about :data:`VIEW_BUCKETS`
runs of consecutive rows and from each the rows where a plotted column is least or greatest,
its first nan (a gap stays a gap), the first and last rows of every block, and every row where
the planner ``mode`` changes (so mode stretches are exact); that is
:func:`quadcosim.results.figures.keep_indices` applied block by block. The view holds at most
a few times ``VIEW_BUCKETS`` × (plotted columns) rows per vehicle, whatever the flight's length,
and a plot drawn from it spans the same range in every pixel column as one drawn from every
row. Derived curves (distances, formation errors) are computed on the kept rows; between them
they are linear, which a pixel column cannot tell apart.
"""

from __future__ import annotations

import math

import numpy as np

from quadcosim.results.blocks import iter_blocks
from quadcosim.results.telemetry import row_count
from quadcosim.results.load import Columns, Run, VehicleRun

__all__ = ["VIEW_BUCKETS", "FIGURE_COLUMNS", "figure_view"]

#: runs of consecutive rows a vehicle's telemetry is cut into (per run: its extremes)
VIEW_BUCKETS = 2000
#: the numeric columns the figures and the animation read
FIGURE_COLUMNS = ("t", "x", "y", "z", "vx", "vy", "vz", "U2", "U3", "U4", "x_ref", "y_ref", "z_ref", "psi", "psi_ref")


def _vehicle_view(v: VehicleRun, buckets: int, block_rows: int | None) -> VehicleRun:
    from quadcosim.results.figures import keep_indices

    path = v.data.path
    numeric = [c for c in FIGURE_COLUMNS if c in v.data]
    text = ["mode"] if "mode" in v.text else []
    n = row_count(path)
    size = max(1, math.ceil(n / buckets))
    parts: dict[str, list[np.ndarray]] = {c: [] for c in numeric + text}
    last_mode = None
    # what is kept depends on where blocks start: whole row groups, as the view has always been cut
    for b in iter_blocks(path, numeric + text, block_rows, groups=True):
        rows = len(b["t"])
        if not rows:
            continue
        if size <= 4:
            idx = np.arange(rows)
        else:
            idx = keep_indices([b[c] for c in numeric if c != "t"] or [b["t"]], buckets=max(1, math.ceil(rows / size)))
            if text:
                m = b["mode"]
                head = np.array([last_mode if last_mode is not None else m[0]], dtype=object)
                prev = np.concatenate((head, m[:-1]))
                idx = np.union1d(idx, np.flatnonzero(m != prev))
        if text:
            last_mode = b["mode"][-1]
        for c in parts:
            parts[c].append(b[c][idx])
    data = {c: np.concatenate(parts[c]) if parts[c] else np.empty(0) for c in numeric}
    texts = {c: tuple(np.concatenate(parts[c]).tolist()) if parts[c] else () for c in text}
    return VehicleRun(sysid=v.sysid, name=v.name, role=v.role, data=data, text=texts)


def figure_view(run: Run, buckets: int = VIEW_BUCKETS, block_rows: int | None = None) -> Run:
    """``run`` with every Parquet-backed vehicle reduced to its :data:`FIGURE_COLUMNS` at the
    rows a figure needs (see the module docstring); vehicles read otherwise (CSV) are kept."""
    vehicles = tuple(_vehicle_view(v, buckets, block_rows) if isinstance(v.data, Columns) else v for v in run.vehicles)
    return Run(folder=run.folder, scenario=run.scenario, vehicles=vehicles)
