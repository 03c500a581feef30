"""Write some of a run's per-vehicle logs in a separate process, on the other core.

``python -m quadcosim.results.logs_worker RUN_FOLDER [--wait]`` reads one JSON line on stdin,
``{"tlogs": [sysid, ...], "ulogs": [sysid, ...]}``, writes those vehicles' ground-station tlogs
and ULogs into the run folder (the same files, byte for byte, as
:func:`quadcosim.results.finish.write_logs` writes in the runner), and prints one JSON line: the
files written and its own peak resident memory [MB]. Started with ``--wait`` while the run flies
(:func:`quadcosim.results.finish.prestart`), it has imported the writers before the flight ends;
at the end of stdin without a line (its parent gave up or went away) it exits doing nothing.

The runner gives it every vehicle's tlog and writes the ULogs and the metrics itself meanwhile
(about the same work at every flight length), so the two cores share the end of the run.
"""

from __future__ import annotations

import json
import resource
import subprocess
import sys
from pathlib import Path

from quadcosim.results.helper_process import child_result, stop_child
from quadcosim.results.layout import ResultsError

__all__ = ["LogWorker", "main", "start"]


class LogWorker:
    """A log-writing child process (see :func:`start`)."""

    def __init__(self, proc: subprocess.Popen) -> None:
        self._proc = proc
        self.sent = False

    def go(self, tlogs: list[int], ulogs: list[int]) -> None:
        """Have the child write the tlogs and ULogs of the vehicles with these sysids."""
        if self._proc.stdin is None:
            raise ResultsError("the log writer has been given its work already")
        self._proc.stdin.write(json.dumps({"tlogs": list(tlogs), "ulogs": list(ulogs)}) + "\n")
        self._proc.stdin.close()
        self._proc.stdin = None
        self.sent = True

    def result(self, timeout: float | None = None) -> tuple[list[Path], float]:
        """Wait for the child; (files written, its peak RSS [MB]).

        Raises
        ------
        ResultsError
            The child failed (its error output in the message) or took longer than ``timeout``.
        """
        data = child_result(self._proc, timeout, "writing the logs")
        return [Path(p) for p in data["written"]], float(data["peak_rss_mb"])

    def cancel(self) -> None:
        """Stop the child if it still runs."""
        stop_child(self._proc)


def start(folder: str | Path) -> LogWorker:
    """Start the child for the run in ``folder``; it imports the writers, then waits for
    :meth:`LogWorker.go` (a fresh interpreter, ``python -m``: nothing is forked from a process
    with threads)."""
    args = [sys.executable, "-m", "quadcosim.results.logs_worker", str(Path(folder)), "--wait"]
    proc = subprocess.Popen(args, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return LogWorker(proc)


def write(folder: str | Path, tlogs: list[int], ulogs: list[int]) -> list[Path]:
    """Write the tlogs and ULogs of the vehicles of the run in ``folder`` with these sysids (each
    vehicle's columns read block by block, one vehicle at a time)."""
    from quadcosim.results import layout
    from quadcosim.results.memory import bounded_memory, release_memory
    from quadcosim.results.gcs_tlog import write_gcs_tlog
    from quadcosim.results.load import load_run
    from quadcosim.results.ulog import write_ulog

    written = []
    with bounded_memory():
        run = load_run(folder)
        for v in run.vehicles:
            if v.sysid in tlogs:
                written.append(write_gcs_tlog(layout.gcs_tlog_path(run.folder, v.sysid, v.name), v.fresh(), run.scenario))
                release_memory()
            if v.sysid in ulogs:
                written.append(write_ulog(layout.ulog_path(run.folder, v.sysid, v.name), v.fresh(), run.scenario))
                release_memory()
    return written


def main(argv: list[str] | None = None) -> int:
    """``python -m quadcosim.results.logs_worker RUN_FOLDER [--wait]``; see the module docstring."""
    args = list(argv if argv is not None else sys.argv[1:])
    folder = args[0]
    # imported before the wait: the flight pays for them, not the end of the run
    import pyarrow.parquet  # noqa: F401

    from quadcosim.results import gcs_tlog, load, memory, ulog  # noqa: F401

    line = sys.stdin.readline()
    if not line.strip():
        return 0  # the parent went away or gave up: nothing to write
    job = json.loads(line)
    written = write(folder, [int(s) for s in job.get("tlogs", [])], [int(s) for s in job.get("ulogs", [])])
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    print(json.dumps({"written": [str(p) for p in written], "peak_rss_mb": round(rss, 1)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
