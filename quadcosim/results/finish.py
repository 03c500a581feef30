"""What a run writes after its flight: merged telemetry, the logs other tools open, metrics,
figures and the report."""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path

from quadcosim.results import layout
from quadcosim.results.load import Run, load_run
from quadcosim.results.telemetry import merge_leftovers, merge_run

log = logging.getLogger(__name__)


def write_logs(run: Run) -> list[Path]:
    """Per vehicle, the ground-station tlog (``mavlink/<sysid>_<name>.gcs.tlog``) and the PX4 ULog
    (``ulog/<sysid>_<name>.ulg``); returns the files written."""
    from quadcosim.results.gcs_tlog import write_gcs_tlog
    from quadcosim.results.ulog import write_ulog

    written = []
    for v in run.vehicles:
        written.append(write_gcs_tlog(layout.gcs_tlog_path(run.folder, v.sysid, v.name), v, run.scenario))
        written.append(write_ulog(layout.ulog_path(run.folder, v.sysid, v.name), v, run.scenario))
    return written


def finish_run(folder: str | Path, vehicles: Sequence[tuple[int, str]] | None = None, status: str = "done",
               figures: bool = True) -> Path:  # fmt: skip
    """Everything a run writes after the flight, except ``timing.json``: merged telemetry, units,
    the ground-station tlogs and ULogs, ``metrics.json``, figures (unless ``figures`` is False)
    and the reports. Returns ``report.md``'s path.

    The runner calls this once the gateways and controller have stopped (also after Ctrl-C, on
    whatever was recorded); ``vehicles`` are the (sysid, name) of every vehicle flown (default:
    every vehicle whose spools are in the work folder).
    """
    from quadcosim.results import metrics, report  # local: figures pull in matplotlib

    folder = Path(folder)
    if vehicles is None:
        merge_leftovers(folder)
    else:
        merge_run(folder, vehicles)
    run = load_run(folder)
    write_logs(run)
    metrics.write_metrics(run, status=status)
    return report.write_report(run, status=status, figures=figures)
