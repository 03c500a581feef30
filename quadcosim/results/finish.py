"""What a run writes after its flight: merged telemetry, the logs other tools open, metrics,
figures and the report."""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path

from quadcosim.results import draw as draw_module
from quadcosim.results import layout
from quadcosim.results.load import Run, load_run
from quadcosim.results.telemetry import merge_leftovers, merge_run

log = logging.getLogger(__name__)

#: longest wait [s] for the drawing process
DRAW_TIMEOUT = 600.0


def write_logs(run: Run) -> list[Path]:
    """Per vehicle, the ground-station tlog (``mavlink/<sysid>_<name>.gcs.tlog``) and the PX4 ULog
    (``ulog/<sysid>_<name>.ulg``); returns the files written."""
    from quadcosim.results.gcs_tlog import write_gcs_tlog
    from quadcosim.results.ulog import write_ulog

    written = []
    for v in run.vehicles:
        v = v.fresh()  # one vehicle's columns at a time, freed before the next
        written.append(write_gcs_tlog(layout.gcs_tlog_path(run.folder, v.sysid, v.name), v, run.scenario))
        written.append(write_ulog(layout.ulog_path(run.folder, v.sysid, v.name), v, run.scenario))
        del v
    return written


def finish_run(folder: str | Path, vehicles: Sequence[tuple[int, str]] | None = None, status: str = "done",
               figures: bool = True) -> Path:  # fmt: skip
    """Everything a run writes after the flight, except ``timing.json``: merged telemetry, units,
    the ground-station tlogs and ULogs, ``metrics.json``, figures (unless ``figures`` is False)
    and the reports. Returns ``report.md``'s path.

    The runner calls this once the gateways and controller have stopped (also after Ctrl-C, on
    whatever was recorded); ``vehicles`` are the (sysid, name) of every vehicle flown (default:
    every vehicle whose spools are in the work folder).

    The animation is drawn by a child process (:func:`quadcosim.results.draw.start`, or the one
    :func:`prestart_drawing` started) while this one writes the logs and the metrics and draws
    the PNG figures; everything here reads the telemetry block by block or
    one vehicle at a time, so memory does not grow with the number of vehicles.
    """
    from quadcosim.results import draw, metrics, report
    from quadcosim.results.metrics_stream import run_metrics

    folder = Path(folder)
    if vehicles is None:
        merge_leftovers(folder)
    else:
        merge_run(folder, vehicles)
    drawing = _PRESTARTED.pop(folder.resolve(), None)
    if drawing is not None and not figures:
        drawing.cancel()
        drawing = None
    try:
        if figures:
            drawing = drawing or draw.start(folder, only_animation=True)
            drawing.go()
        run = load_run(folder)
        write_logs(run)
        m = run_metrics(run)
        metrics.write_metrics(run, status=status, data=m)
        drawn = None
        if drawing is not None:
            figs, _ = draw.draw(run, folder, animation=False)
            _, gif, rss = drawing.result(timeout=DRAW_TIMEOUT)
            log.info("animation drawn in a child process (peak RSS %.1f MB)", rss)
            _CHILD_RSS[folder.resolve()] = {"draw": float(rss)}
            drawn = (figs, gif)
    except BaseException:
        if drawing is not None:
            drawing.cancel()
        raise
    return report.write_report(run, status=status, figures=figures, metrics=m, drawn=drawn)


#: peak resident memory [MB] of the helper processes of a run's results, by run folder
_CHILD_RSS: dict[Path, dict[str, float]] = {}


def helper_peak_rss(folder: str | Path) -> dict[str, float]:
    """Peak resident memory [MB] of the processes :func:`finish_run` had help from for the run in
    ``folder`` (``draw``: the drawing process), for ``timing.json``; empty without any."""
    return _CHILD_RSS.pop(Path(folder).resolve(), {})


#: drawing processes started while a run flies, by run folder (see :func:`prestart_drawing`)
_PRESTARTED: dict[Path, draw_module.Drawing] = {}


def prestart_drawing(folder: str | Path) -> None:
    """Start the process that will draw the animation of the run in ``folder`` now, while it
    flies (its imports then cost nothing after the flight); :func:`finish_run` uses it."""
    folder = Path(folder).resolve()
    if folder not in _PRESTARTED:
        _PRESTARTED[folder] = draw_module.start(folder, only_animation=True, wait=True)
