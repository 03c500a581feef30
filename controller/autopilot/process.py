"""What the controller processes share: their entry (arguments, logging, signals, exit status)
and the status file the runner reads."""

from __future__ import annotations

import argparse
import json
import logging
import os
import signal
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from quadcosim.core import lifeline
from quadcosim.controller.autopilot.run_config import RunConfig, load_run_config

log = logging.getLogger(__name__)


class Status:
    """The progress/status file the runner reads (JSON, written atomically)."""

    def __init__(self, path: str | Path | None, every: float = 0.2) -> None:
        self.path = Path(path) if path else None
        self.every = every
        self._next = 0.0
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)

    def write(self, force: bool = False, **data: object) -> None:
        if self.path is None:
            return
        now = time.monotonic()
        if not force and now < self._next:
            return
        self._next = now + self.every
        tmp = self.path.with_name(self.path.name + f".tmp{os.getpid()}")
        tmp.write_text(json.dumps(data), encoding="utf-8")
        os.replace(tmp, self.path)






def _install_term_handler() -> None:
    """Turn SIGTERM (how the runner stops its children) into KeyboardInterrupt, as Ctrl-C is."""

    def on_term(signum, frame):  # noqa: ARG001
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_term)


#: Exit codes of the controller processes: done, interrupted (SIGINT/SIGTERM), bad config, run failure.
EXIT_OK, EXIT_INTERRUPTED, EXIT_CONFIG, EXIT_FAILURE = 0, 130, 2, 3


def process_main(
    argv: Sequence[str] | None,
    prog: str,
    description: str,
    label: str,
    fly: Callable[[object, RunConfig], object],
    failures: tuple[type[BaseException], ...],
    status: bool = False,
) -> int:
    """Shared entry of a controller process (``team``, ``obstacle_pilot``): ``--config RUN.toml [-v]``.

    Parses the arguments, sets up logging (``-v`` info, ``-vv`` debug), turns SIGTERM into an
    interrupt, loads the run config and its scenario, then calls ``fly(scenario, cfg)``.

    Parameters
    ----------
    argv : sequence of str or None
        Arguments (None: ``sys.argv[1:]``).
    prog, description : str
        For the argument parser.
    label : str
        Prefix of the error lines on stderr (``controller``, ``obstacle pilot``).
    fly : callable
        The process's work.
    failures : tuple of exception types
        Errors of the run itself (links, timeouts): reported in one line, exit 3.
    status : bool
        Write ``interrupted`` / ``error`` phases to the run config's status file.

    Returns
    -------
    int
        ``EXIT_OK`` (0), ``EXIT_CONFIG`` (2: the config or scenario is bad), ``EXIT_FAILURE``
        (3: one of ``failures``), ``EXIT_INTERRUPTED`` (130: SIGINT or SIGTERM).
    """
    parser = argparse.ArgumentParser(prog=prog, description=description)
    parser.add_argument("--config", required=True, help="run config TOML (see quadcosim.controller.autopilot.team_flight)")
    parser.add_argument("-v", "--verbose", action="count", default=0)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING - 10 * min(args.verbose, 2), format="%(name)s %(levelname)s: %(message)s")
    _install_term_handler()
    lifeline.follow_parent()  # end with the run that started this process
    from quadcosim.core.schema.scenario import ScenarioError, load_scenario

    try:
        cfg = load_run_config(args.config)
        scenario = load_scenario(cfg.scenario)
    except (ValueError, ScenarioError) as exc:
        print(f"{label}: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    st = Status(cfg.status_file) if status else None
    try:
        fly(scenario, cfg)
    except KeyboardInterrupt:
        if st is not None:
            st.write(force=True, phase="interrupted")
        return EXIT_INTERRUPTED
    except failures as exc:
        print(f"{label}: {exc}", file=sys.stderr)
        if st is not None:
            st.write(force=True, phase="error", error=str(exc))
        return EXIT_FAILURE
    return EXIT_OK
