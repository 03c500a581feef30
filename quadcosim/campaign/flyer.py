"""Flying one run of a campaign in a process of its own.

The campaign's task (:mod:`quadcosim.campaign.task`) never flies a run in the Dask worker's
process: a run that hangs must be stoppable, and if need be killable with everything it started,
without touching the worker. A run is flown by :func:`fly_spec` from a JSON *spec*: ``scenario``
(TOML text), ``out`` and ``folder_name`` (the run's results folder), ``port_offset`` (reserved by
the task), ``result`` (where the outcome goes) and ``log`` (the run process's output). It calls
:func:`quadcosim.flight.runner.run_scenario` without progress bar or figures; SIGTERM stops the
flight as Ctrl-C does (the runner stops its gateway and controller and writes what was flown).
The outcome, ``{"status": "done" | "interrupted" | "failed", "error": text}``, is written to
``result``.

Two ways to get that process:

``python -m quadcosim.campaign.flyer SPEC``
    a fresh interpreter per run (start-up and imports, about 0.8 s);
``python -m quadcosim.campaign.flyer --serve``
    a *flyer server*, one per worker process, started once with the runner's modules imported:
    it reads spec paths on its standard input and, for each, forks a run process and writes its
    pid. Forking a single-threaded process that has only imported modules is safe, and the run
    starts at once. The task uses the server and falls back to a fresh interpreter if the server
    cannot be had.

Either way the run process ends with its parent (:mod:`quadcosim.core.lifeline`): the server with
the worker, a run with the server (or the task), and the run's gateways and controller with it.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import traceback
from pathlib import Path

#: modules a run needs, imported by the server before it forks (the results writers included)
PRELOAD = ("quadcosim.flight.runner", "quadcosim.results.finish", "quadcosim.results.telemetry",
           "quadcosim.results.metrics", "quadcosim.results.report", "quadcosim.results.gcs_tlog",
           "quadcosim.results.ulog", "pandas", "pyarrow.parquet")


def fly(spec: dict) -> dict:
    """Fly the run ``spec`` describes; return its outcome."""
    from quadcosim.core.schema.scenario import ScenarioError, loads_scenario
    from quadcosim.flight.runner import RunError, run_scenario

    try:
        scenario = loads_scenario(spec["scenario"], spec.get("folder_name", "run"))
        result = run_scenario(scenario, spec["out"], port_offset=int(spec["port_offset"]), progress=False,
                              folder_name=spec["folder_name"], figures=False)  # fmt: skip
    except RunError as exc:
        return {"status": "failed", "error": str(exc)}
    except ScenarioError as exc:
        return {"status": "failed", "error": str(exc)}
    except KeyboardInterrupt:
        return {"status": "interrupted", "error": "stopped before the flight began"}
    except Exception:
        return {"status": "failed", "error": traceback.format_exc()}
    return {"status": result.status, "error": ""}


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def fly_spec(spec_path: str | Path) -> None:
    """Fly the run of the spec file and write its outcome (see the module docstring)."""
    spec = json.loads(Path(spec_path).read_text(encoding="utf-8"))
    outcome = fly(spec)
    path = Path(spec["result"])
    tmp = path.with_suffix(".part")
    tmp.write_text(json.dumps(outcome), encoding="utf-8")
    tmp.replace(path)


def _become_run_process(spec_path: str, server_pid: int) -> None:
    """In a forked child of the server: a session of its own, output to the spec's log, ended by
    SIGTERM when the server dies; then fly (never returns)."""
    from quadcosim.core import lifeline

    code = 1
    try:
        os.setsid()
        signal.signal(signal.SIGCHLD, signal.SIG_DFL)  # the runner waits for its own children
        signal.signal(signal.SIGTERM, _interrupt)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        spec = json.loads(Path(spec_path).read_text(encoding="utf-8"))
        fd = os.open(spec["log"], os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        os.dup2(fd, 1)
        os.dup2(fd, 2)
        os.close(fd)
        null = os.open(os.devnull, os.O_RDONLY)
        os.dup2(null, 0)
        os.close(null)
        sys.stdin = open(os.devnull, encoding="utf-8")
        sys.stdout = os.fdopen(1, "w", buffering=1, encoding="utf-8", closefd=False)
        sys.stderr = os.fdopen(2, "w", buffering=1, encoding="utf-8", closefd=False)
        os.environ[lifeline.PARENT_ENV] = str(server_pid)
        lifeline.follow_parent()
        fly_spec(spec_path)
        code = 0
    except BaseException:
        traceback.print_exc()
    finally:
        try:
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(code)


def serve() -> int:
    """``--serve``: import the runner's modules, then fork a run process per spec path read on
    standard input, answering each with the child's pid (``0`` if the fork failed)."""
    import importlib

    from quadcosim.core import lifeline

    lifeline.follow_parent()
    signal.signal(signal.SIGCHLD, signal.SIG_IGN)  # finished runs are reaped by the kernel
    for name in PRELOAD:
        importlib.import_module(name)
    print("ready", flush=True)
    me = os.getpid()
    for line in sys.stdin:
        spec_path = line.strip()
        if not spec_path:
            continue
        sys.stdout.flush()
        try:
            pid = os.fork()
        except OSError:
            pid = -1
        if pid == 0:
            _become_run_process(spec_path, me)
        print(max(pid, 0), flush=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if args == ["--serve"]:
        return serve()
    from quadcosim.core import lifeline

    # SIGTERM (the task's stop) before the runner takes the signal over still ends the run cleanly
    signal.signal(signal.SIGTERM, _interrupt)
    lifeline.follow_parent()
    fly_spec(args[0])
    return 0


if __name__ == "__main__":
    sys.exit(main())
