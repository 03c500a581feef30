"""What a run writes after its flight: merged telemetry, the logs other tools open, metrics,
figures and the report."""

from __future__ import annotations

import logging
import shutil
from collections.abc import Sequence
from pathlib import Path

from quadcosim.results import draw as draw_module
from quadcosim.results import layout
from quadcosim.results.memory import bounded_memory, release_memory
from quadcosim.results.load import Run, load_run
from quadcosim.results.logs_worker import LogWorker
from quadcosim.results.telemetry import merge_leftovers, merge_run

log = logging.getLogger(__name__)

#: longest wait [s] for the drawing process
DRAW_TIMEOUT = 600.0


def write_logs(run: Run, tlogs: bool = True, ulogs: bool = True) -> list[Path]:
    """Per vehicle, the ground-station tlog (``mavlink/<sysid>_<name>.gcs.tlog``) and the PX4 ULog
    (``ulog/<sysid>_<name>.ulg``), or only one kind; returns the files written."""
    from quadcosim.results.gcs_tlog import write_gcs_tlog
    from quadcosim.results.ulog import write_ulog

    written = []
    for v in run.vehicles:
        v = v.fresh()  # one vehicle's columns at a time, freed before the next
        if tlogs:
            written.append(write_gcs_tlog(layout.gcs_tlog_path(run.folder, v.sysid, v.name), v, run.scenario))
        if ulogs:
            written.append(write_ulog(layout.ulog_path(run.folder, v.sysid, v.name), v, run.scenario))
        del v
        release_memory()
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
    :func:`prestart_drawing` started) while this one writes the logs and the metrics; then both
    draw the PNG figures, each taking the next one not yet taken; the ground-station tlogs are written by another child meanwhile when one was
    started for the run (:func:`prestart`); everything here reads the telemetry block by block or
    one vehicle at a time, so memory does not grow with the number of vehicles; and in blocks
    of a bounded number of rows, so it does not grow with the flight's length either
    (:func:`bounded_memory` keeps the allocators from holding on to what was freed).
    """
    folder = Path(folder)
    with bounded_memory():
        return _finish_run(folder, vehicles, status, figures)


def _finish_run(folder: Path, vehicles: Sequence[tuple[int, str]] | None, status: str, figures: bool) -> Path:
    from quadcosim.results import draw, metrics, report
    from quadcosim.results.metrics_stream import run_metrics

    drawing = _PRESTARTED.pop(folder.resolve(), None)
    logs = _LOG_WORKERS.pop(folder.resolve(), None)
    if drawing is not None and not figures:
        drawing.cancel()
        drawing = None
    try:
        if vehicles is None:
            merge_leftovers(folder)
        else:
            merge_run(folder, vehicles)
        release_memory()
        if figures:
            shutil.rmtree(draw.claims_dir(folder), ignore_errors=True)  # claims of an earlier finish
            drawing = drawing or draw.start(folder, shared=True)
            drawing.go()
        run = load_run(folder)
        if logs is not None:
            # the tlogs in the child (the larger half), the ULogs and the metrics here meanwhile
            logs.go([v.sysid for v in run.vehicles], [])
            write_logs(run, tlogs=False)
        else:
            write_logs(run)
        m = run_metrics(run)
        metrics.write_metrics(run, status=status, data=m)
        release_memory()
        drawn = None
        if drawing is not None:
            figs, _ = draw.draw(run, folder, animation=False, shared=True)
        if logs is not None:
            _, rss = logs.result(timeout=DRAW_TIMEOUT)
            log.info("tlogs written in a child process (peak RSS %.1f MB)", rss)
            _CHILD_RSS.setdefault(folder.resolve(), {})["logs"] = float(rss)
        if drawing is not None:
            child_figs, gif, rss = drawing.result(timeout=DRAW_TIMEOUT)
            log.info("animation and %d figure(s) drawn in a child process (peak RSS %.1f MB)", len(child_figs), rss)
            _CHILD_RSS.setdefault(folder.resolve(), {})["draw"] = float(rss)
            drawn = (_in_order(figs + child_figs), gif)
            shutil.rmtree(draw.claims_dir(folder), ignore_errors=True)
    except BaseException:
        for child in (drawing, logs):
            if child is not None:
                child.cancel()
        raise
    return report.write_report(run, status=status, figures=figures, metrics=m, drawn=drawn)


def _in_order(figures: list) -> list:
    """The figures drawn by the processes that shared them, in :data:`~.figures.RUN_FIGURES`' order."""
    from quadcosim.results.figures import RUN_FIGURES

    rank = {f.filename: k for k, f in enumerate(RUN_FIGURES)}
    return sorted(figures, key=lambda f: rank[f.filename])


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
        _PRESTARTED[folder] = draw_module.start(folder, shared=True, wait=True)


#: log-writing processes started while a run flies, by run folder (see :func:`prestart`)
_LOG_WORKERS: dict[Path, LogWorker] = {}


def prestart(folder: str | Path, figures: bool = True) -> None:
    """Start, while the run in ``folder`` flies, the helper processes :func:`finish_run` will
    use: the one that writes the ground-station tlogs (:mod:`quadcosim.results.logs_worker`) and,
    with ``figures``, the one that draws the animation (:func:`prestart_drawing`). Their imports
    then cost nothing after the flight, and the end of the run has both cores. Without them
    :func:`finish_run` writes everything itself (the same files)."""
    from quadcosim.results import logs_worker

    key = Path(folder).resolve()
    if key not in _LOG_WORKERS:
        _LOG_WORKERS[key] = logs_worker.start(key)
    if figures:
        prestart_drawing(key)


def cancel_prestarted(folder: str | Path) -> None:
    """Stop the helper processes started for the run in ``folder`` that :func:`finish_run` did not use."""
    key = Path(folder).resolve()
    for child in (_PRESTARTED.pop(key, None), _LOG_WORKERS.pop(key, None)):
        if child is not None:
            child.cancel()
