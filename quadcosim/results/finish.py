"""What a run writes after its flight: merged telemetry, metrics, figures and the report."""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path

from quadcosim.results.load import load_run
from quadcosim.results.telemetry import VehicleSource, merge_run

log = logging.getLogger(__name__)


def finish_run(folder: str | Path, vehicles: Sequence[VehicleSource] | None = None, status: str = "done") -> Path:
    """Everything a run writes after the flight, except ``timing.json``: merged telemetry, units,
    ``metrics.json``, figures and ``report.md``. Returns the report's path.

    The runner calls this once the gateways and controller have stopped (also after Ctrl-C, on
    whatever was recorded).
    """
    from quadcosim.results import metrics, report  # local: figures pull in matplotlib

    folder = Path(folder)
    merge_run(folder, vehicles)
    run = load_run(folder)
    metrics.write_metrics(run, status=status)
    return report.write_report(run, status=status)
