"""Draw a run's figures and flight animation, in this process or in a separate one.

``python -m quadcosim.results.draw RUN_FOLDER OUT_DIR`` loads the run, reduces it to the
bounded :func:`quadcosim.results.view.figure_view`, draws every figure of
:data:`quadcosim.results.figures.RUN_FIGURES` and the animation into ``OUT_DIR/figures/``, and
prints one JSON line: the figures drawn (file, caption, paper figures), the animation's path
relative to ``OUT_DIR`` (or null) and its own peak resident memory [MB].

:func:`start` runs that as a child process (``python -m``, a fresh interpreter: nothing is
forked from a process with threads, and no ``__main__`` is imported again), so the figures are
drawn on another core while the run's logs and metrics are written; :meth:`Drawing.result`
waits for it. At the end of a run the child draws the animation (the longest job) and then the
PNG figures from the last one back, while the runner writes the logs and metrics and then draws
them from the first one on: each figure is drawn by whichever comes to it first
(:func:`quadcosim.results.figures.figure_claims`), so the two cores share the figures whatever
the other jobs cost. The child can be started while the run flies
(:func:`quadcosim.results.finish.prestart_drawing`), so its imports cost nothing after the flight.
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
from dataclasses import asdict
from pathlib import Path

from quadcosim.results.helper_process import child_result, stop_child
from quadcosim.results.layout import ANIMATION_FILE, FIGURES_DIR, WORK_DIR

__all__ = ["draw", "start", "Drawing", "main"]


def draw(run, out_dir: str | Path, animation: bool = True, workers: int | None = None, figures: bool = True,
         shared: bool = False):  # fmt: skip
    """Draw the figures (unless ``figures`` is False) and with ``animation`` the GIF of ``run``
    into ``<out_dir>/figures/`` from its bounded figure view; returns (figures drawn, the GIF's
    path relative to ``out_dir`` or None).

    ``shared``: another process draws the figures too (see the module docstring); this one draws
    the animation first, then the figures it claims, from the last one back when it drew the
    animation, and returns those."""
    from quadcosim.results import figures as F
    from quadcosim.results.view import figure_view

    out_dir = Path(out_dir)
    view = figure_view(run)
    gif = None
    if animation:
        from quadcosim.results.animation import write_animation

        if write_animation(view, out_dir / FIGURES_DIR / ANIMATION_FILE) is not None:
            gif = f"{FIGURES_DIR}/{ANIMATION_FILE}"
    drawn = []
    if figures:
        claim = F.figure_claims(claims_dir(run.folder)) if shared else None
        drawn = F.draw_run_figures(view, out_dir / FIGURES_DIR, workers=workers, claim=claim, reverse=shared and animation)
    return drawn, gif


def claims_dir(folder: str | Path) -> Path:
    """Where the processes drawing a run's figures together claim them (in the run's work folder)."""
    return Path(folder) / WORK_DIR / "figure-claims"


class Drawing:
    """A drawing child process (see :func:`start`)."""

    def __init__(self, proc: subprocess.Popen) -> None:
        self._proc = proc

    def result(self, timeout: float | None = None):
        """Wait for the child; (figures drawn, GIF path or None, its peak RSS [MB]).

        Raises
        ------
        ResultsError
            The child failed (its error output in the message).
        """
        from quadcosim.results.figures import FigureInfo

        self.go()
        data = child_result(self._proc, timeout, "drawing the figures")
        return [FigureInfo(**f) for f in data["figures"]], data["animation"], data["peak_rss_mb"]

    def go(self) -> None:
        """Let a child started with ``wait`` draw (the telemetry is in place)."""
        if self._proc.stdin is not None:
            self._proc.stdin.write("go\n")
            self._proc.stdin.close()
            self._proc.stdin = None

    def cancel(self) -> None:
        """Stop the child if it still runs."""
        stop_child(self._proc)


def start(folder: str | Path, out_dir: str | Path | None = None, *, shared: bool = False,
          wait: bool = False) -> Drawing:  # fmt: skip
    """Start drawing the figures of the run in ``folder`` in a child process (see the module docstring).

    ``shared``: the child draws the GIF, then the PNG figures the caller has not claimed (the
    caller draws with ``draw(..., animation=False, shared=True)`` meanwhile).
    ``wait``: the child imports what it draws with, then waits for :meth:`Drawing.go` (started
    while the run flies, it is ready when the telemetry is); it ends if its parent does.
    """
    folder = Path(folder)
    args = [sys.executable, "-m", "quadcosim.results.draw", str(folder), str(Path(out_dir or folder))]
    args += ["--shared"] * shared + ["--wait"] * wait
    env = dict(os.environ, MPLBACKEND="Agg")
    proc = subprocess.Popen(args, stdin=subprocess.PIPE if wait else subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)  # fmt: skip
    return Drawing(proc)


def main(argv: list[str] | None = None) -> int:
    """``python -m quadcosim.results.draw RUN_FOLDER OUT_DIR [--shared] [--wait]``; see the
    module docstring (``--wait``: start drawing at a line on stdin, exit at its end)."""
    args = list(argv if argv is not None else sys.argv[1:])
    folder, out_dir = args[:2]
    shared = "--shared" in args
    from quadcosim.results import animation, figures  # noqa: F401 - imported before the wait
    from quadcosim.results.load import load_run

    if "--wait" in args and sys.stdin.readline() != "go\n":
        return 0  # the parent went away or gave up: nothing to draw
    drawn, gif = draw(load_run(folder), out_dir, shared=shared)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    print(json.dumps({"figures": [asdict(f) for f in drawn], "animation": gif, "peak_rss_mb": round(rss, 1)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
