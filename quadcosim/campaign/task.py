"""One Dask task: one whole lockstep run, flown in a process of its own, with a time limit.

:func:`fly_run` runs on a worker (or directly, for serial runs). It

1. reserves a port slot on this host (:func:`quadcosim.campaign.portslots.reserve`), held until
   every process of the run has ended;
2. has a run process fly it (:mod:`quadcosim.campaign.flyer`: forked by this worker's flyer
   server, or a fresh ``python -m quadcosim.campaign.flyer``) with
   :func:`~quadcosim.flight.runner.run_scenario` into ``<campaign>/runs/<run>/``; its gateways
   and controller are the run process's children, so the worker itself only ever starts
   ``subprocess`` children (which a daemonic worker may do);
3. waits for it, at most the campaign's ``time_limit``: past it, or when the campaign asks
   its runs to stop (the Dask ``Event`` named in the job, set on Ctrl-C), it sends SIGTERM —
   the runner stops its processes and writes what was flown — and after :data:`TERM_GRACE`
   seconds kills the run process and every process under it;
4. reads the metrics the campaign collects (:mod:`quadcosim.campaign.collect`) and removes the
   run's folder unless the campaign keeps it.

It returns a plain record (JSON-able): the run id, attempt, status (``done``, ``failed``,
``timeout`` or ``interrupted``), error text, wall time, worker, host, start and end stamps,
the metrics, and the kept folder.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import math
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import tomllib
from pathlib import Path
from typing import Any

from quadcosim.campaign import portslots
from quadcosim.campaign.collect import collect
from quadcosim.campaign.schema import Metric
from quadcosim.flight.processes import describe_exit

#: wall seconds the flyer gets to stop its run and write what was flown after SIGTERM
TERM_GRACE = 30.0
#: wall seconds between checks of the campaign's stop event
STOP_POLL = 1.0
#: lines of the flyer's log quoted in an error
LOG_TAIL = 20


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="milliseconds")


def _worker_name() -> str:
    """The Dask worker's address, or ``local`` outside a worker."""
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except (ImportError, ValueError):
        return "local"


def _stop_event(name: str | None):
    """The campaign's stop event (None outside a worker or without a name)."""
    if not name:
        return None
    try:
        from distributed import Event, get_worker

        get_worker()
        return Event(name)
    except (ImportError, ValueError):
        return None


def _is_set(event) -> bool:
    if event is None:
        return False
    try:
        return bool(event.is_set())
    except Exception:
        return False


def _descendants(proc) -> list:
    import psutil

    try:
        return proc.children(recursive=True)
    except psutil.Error:
        return []


def _alive(proc) -> bool:
    import psutil

    try:
        return proc.is_running() and proc.status() != psutil.STATUS_ZOMBIE
    except psutil.Error:
        return False


def _kill_tree(proc, known: list) -> None:
    """SIGKILL the run process and every process under it (also those already orphaned)."""
    import psutil

    procs = {p.pid: p for p in [*known, *_descendants(proc), proc]}
    for p in procs.values():
        with contextlib.suppress(psutil.Error):
            p.kill()
    psutil.wait_procs(list(procs.values()), timeout=5.0)


def _stop(proc, grace: float) -> None:
    """SIGTERM the run process (it stops the run and writes its files); after ``grace`` s, kill its tree."""
    import psutil

    known = _descendants(proc)
    with contextlib.suppress(psutil.Error):
        proc.send_signal(signal.SIGTERM)
    deadline = time.monotonic() + grace
    while _alive(proc) and time.monotonic() < deadline:
        time.sleep(0.1)
    _kill_tree(proc, known)


class _Server:
    """This worker process's flyer server (:mod:`quadcosim.campaign.flyer`), started on first use;
    None when it cannot be had (then every run gets a fresh interpreter)."""

    lock = threading.Lock()
    popen: subprocess.Popen | None = None
    broken = False

    @classmethod
    def launch(cls, spec: Path) -> int | None:
        """The pid of a run process flying ``spec``, forked by the server; None without a server."""
        with cls.lock:
            for _ in range(2):
                if cls.broken:
                    return None
                try:
                    if cls.popen is None or cls.popen.poll() is not None:
                        cls._start()
                    cls.popen.stdin.write(f"{spec}\n")
                    cls.popen.stdin.flush()
                    pid = int(cls.popen.stdout.readline())
                    if pid > 0:
                        return pid
                except (OSError, ValueError):
                    pass
                cls._close()
            cls.broken = True
            return None

    @classmethod
    def _start(cls) -> None:
        from quadcosim.core import lifeline

        cls.popen = subprocess.Popen(
            [sys.executable, "-m", "quadcosim.campaign.flyer", "--serve"], stdin=subprocess.PIPE,
            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, start_new_session=True,
            env={**lifeline.child_environment(), "PYTHONUNBUFFERED": "1"},
        )  # fmt: skip
        if cls.popen.stdout.readline().strip() != "ready":
            raise OSError("the flyer server did not start")

    @classmethod
    def _close(cls) -> None:
        if cls.popen is not None:
            with contextlib.suppress(OSError):
                cls.popen.kill()
            with contextlib.suppress(OSError, subprocess.SubprocessError):
                cls.popen.wait(timeout=5)
        cls.popen = None


def _start_run(work: Path, warm: bool):
    """The run process of the spec in ``work`` (a psutil.Process) and, for a fresh interpreter, its Popen."""
    import psutil

    from quadcosim.core import lifeline

    spec = work / "spec.json"
    pid = _Server.launch(spec) if warm else None
    if pid is not None:
        with contextlib.suppress(psutil.Error):
            return psutil.Process(pid), None
    with open(work / "flyer.log", "w", encoding="utf-8") as log:
        popen = subprocess.Popen(
            [sys.executable, "-m", "quadcosim.campaign.flyer", str(spec)], cwd=work, stdout=log,
            stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True,
            env={**lifeline.child_environment(), "PYTHONUNBUFFERED": "1"},
        )  # fmt: skip
    return psutil.Process(popen.pid), popen


def _tail(path: Path) -> str:
    try:
        return "\n".join(path.read_text(encoding="utf-8", errors="replace").splitlines()[-LOG_TAIL:])
    except OSError:
        return ""


def _json_number(x: float) -> float | None:
    return x if isinstance(x, float) and math.isfinite(x) else None


def fly_run(job: dict[str, Any]) -> dict[str, Any]:
    """Fly one run of a campaign and return its record (see the module docstring).

    ``job`` keys: ``run_id``, ``name`` (folder name), ``attempt``, ``scenario`` (TOML text),
    ``n_vehicles``, ``runs_dir``, ``time_limit`` [s], ``keep`` (``failed``/``all``/``none``),
    ``metrics`` (the campaign's metric tables), ``stop_event`` (a Dask Event name or None),
    ``warm`` (default True: fork the run from this process's flyer server; False: a fresh
    interpreter per run).
    """
    started, t0 = _now(), time.monotonic()
    runs_dir = Path(job["runs_dir"])
    runs_dir.mkdir(parents=True, exist_ok=True)
    folder = runs_dir / job["name"]
    shutil.rmtree(folder, ignore_errors=True)  # a previous attempt's (or an interrupted campaign's)
    record: dict[str, Any] = {"run_id": job["run_id"], "attempt": job["attempt"], "worker": _worker_name(),
                              "host": socket.gethostname(), "started": started}
    status, error = "failed", ""
    event = _stop_event(job.get("stop_event"))
    if _is_set(event):  # queued on this worker when the campaign was stopped: not flown
        return {**record, "status": "interrupted", "error": "the campaign was stopped", "wall_time_s": 0.0,
                "finished": _now(), "metrics": {}, "folder": ""}
    work = Path(tempfile.mkdtemp(prefix=f"quadcosim-{job['name']}-"))
    try:
        with portslots.reserve(int(job["n_vehicles"])) as offset:
            record["port_offset"], record["port_slot_held"] = offset, [_now(), ""]
            spec = {"scenario": job["scenario"], "out": str(runs_dir), "folder_name": job["name"],
                    "port_offset": offset, "result": str(work / "result.json"), "log": str(work / "flyer.log")}
            (work / "spec.json").write_text(json.dumps(spec), encoding="utf-8")
            try:
                status, error = _fly(work, float(job["time_limit"]), event, bool(job.get("warm", True)))
            finally:
                record["port_slot_held"][1] = _now()  # every process of the run has ended
    except TimeoutError as exc:  # no port slot came free
        status, error = "failed", str(exc)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    record["wall_time_s"] = time.monotonic() - t0
    record["finished"] = _now()
    record["status"], record["error"] = status, error
    scenario = tomllib.loads(job["scenario"])
    metrics = [Metric.model_validate(m) for m in job["metrics"]]
    values = collect(folder, metrics, scenario) if status == "done" else {m.name: math.nan for m in metrics}
    record["metrics"] = {k: _json_number(v) for k, v in values.items()}
    keep = job["keep"] == "all" or (job["keep"] == "failed" and status in ("failed", "timeout"))
    if keep and folder.is_dir():
        record["folder"] = str(folder)
    else:
        shutil.rmtree(folder, ignore_errors=True)
        record["folder"] = ""
    return record


def _fly(work: Path, time_limit: float, event, warm: bool = True) -> tuple[str, str]:
    """Fly the spec in ``work`` in a run process; return (status, error)."""
    proc, popen = _start_run(work, warm)
    deadline = time.monotonic() + time_limit
    next_poll = time.monotonic() + STOP_POLL
    stopped = None
    try:
        while (popen.poll() is None) if popen is not None else _alive(proc):
            now = time.monotonic()
            if now >= deadline:
                stopped = "timeout"
            elif now >= next_poll:
                next_poll = now + STOP_POLL
                if _is_set(event):
                    stopped = "interrupted"
            if stopped:
                _stop(proc, TERM_GRACE)
                break
            time.sleep(0.05)
    finally:
        if _alive(proc):  # this thread was interrupted: leave nothing behind
            _kill_tree(proc, [])
        if popen is not None:
            popen.wait()
    outcome = {}
    with contextlib.suppress(OSError, ValueError):
        outcome = json.loads((work / "result.json").read_text(encoding="utf-8"))
    if stopped == "timeout":
        return "timeout", f"stopped after the time limit of {time_limit:g} s (wall)"
    if stopped == "interrupted":
        return "interrupted", "the campaign was stopped"
    if not outcome:
        how = "" if popen is None else f" ({describe_exit(popen.returncode)})"
        return "failed", f"the run's process ended without an outcome{how}:\n{_tail(work / 'flyer.log')}"
    status = outcome.get("status", "failed")
    if status == "interrupted":  # stopped from outside the campaign (a signal to the run process)
        return "failed", "the run was interrupted: " + (outcome.get("error") or "a signal stopped it")
    return status, outcome.get("error", "")
