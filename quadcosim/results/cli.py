"""``quadcosim report RUN [RUN ...] [--out DIR]``: re-draw or compare finished runs without re-flying.

With one run folder, recomputes ``metrics.json``, re-draws the figures and the flight
animation and rewrites ``report.md`` and ``report.html`` (in the run folder, or in ``--out``;
``--no-figures`` rewrites the metrics and reports only). With several, writes a comparison report
(side-by-side metrics and comparison figures) to ``--out``, by default
``<parent of the first run>/compare_<run1>__<run2>…``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from quadcosim.results import metrics, report
from quadcosim.results.layout import ResultsError
from quadcosim.results.load import load_run
from quadcosim.results.metrics_stream import run_metrics
from quadcosim.results.telemetry import merge_leftovers


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the ``report`` subcommand's arguments."""
    parser.add_argument("runs", nargs="+", type=Path, metavar="RUN", help="results folder(s) of finished runs")
    parser.add_argument("--out", type=Path, default=None,
                        help="output folder (default: the run folder for one run; compare_<names> beside the first run for several)")
    parser.add_argument("--label", action="append", default=None, metavar="NAME",
                        help="label of each run in a comparison, in order (default: its controller, else its folder name)")
    parser.add_argument("--no-figures", dest="figures", action="store_false",
                        help="one run: rewrite metrics.json and the reports without drawing the figures and the animation")
    parser.add_argument("--workers", type=int, default=None, metavar="N",
                        help="one run: draw the figures in N processes (default: in this one, the faster on 2 cores)")


def default_comparison_dir(runs: Sequence[Path]) -> Path:
    """``<parent of the first run>/compare_<name1>__<name2>…``."""
    return runs[0].parent / ("compare_" + "__".join(r.name for r in runs))


def make_reports(runs: Sequence[Path], out: Path | None = None, labels: Sequence[str] | None = None, *,
                 figures: bool = True, workers: int | None = None) -> Path:  # fmt: skip
    """Re-draw one run's report (``figures``, ``workers``: see
    :func:`quadcosim.results.report.write_report`) or compare several; return the report written.

    Raises
    ------
    ResultsError
        A folder is not a run folder (the message names it).
    ValueError
        ``labels`` given with a count different from the runs'.
    """
    if labels is not None and len(labels) != len(runs):
        raise ValueError(f"--label given {len(labels)} time(s) for {len(runs)} run(s); give one per run or none")
    for r in runs:
        merge_leftovers(r)  # a killed run's spools become its telemetry first
    loaded = [load_run(r) for r in runs]
    if len(loaded) == 1:
        status = metrics.read_status(runs[0])  # a partial run stays marked partial
        metrics.write_metrics(loaded[0], out_dir=out, status=status, data=run_metrics(loaded[0]))
        return report.write_report(loaded[0], out, status=status, figures=figures, workers=workers)
    return report.write_comparison(loaded, out or default_comparison_dir(list(runs)), labels)


def main(args: argparse.Namespace) -> int:
    """Entry point of ``quadcosim report``; 0 on success, 2 on unusable input."""
    missing = [str(r) for r in args.runs if not r.is_dir()]
    if missing:
        print(f"error: not a folder: {', '.join(missing)} (give results folders written by 'quadcosim run')",
              file=sys.stderr)
        return 2
    try:
        path = make_reports(args.runs, args.out, args.label, figures=args.figures, workers=args.workers)
    except (ResultsError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(path)
    return 0
