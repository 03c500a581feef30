"""Running a campaign on Dask distributed: the client side.

:func:`run_campaign` validates the campaign and every run it makes (nothing flies if one is
wrong), creates (or, with ``resume``, reopens) the campaign's folder, connects to a cluster —
an embedded :class:`distributed.LocalCluster` by default, or an existing scheduler's address —
submits one task per run (:func:`quadcosim.campaign.task.fly_run`) and records each run as it
finishes (:mod:`quadcosim.campaign.records`). At the end, or on Ctrl-C, it writes
``runs.parquet``, ``failed.json``, the figures and ``report.md`` of what finished.

Failures never end the campaign: a failed or timed-out run, or one whose worker died (Dask
raises :class:`distributed.KilledWorker`), is recorded with its error and flown again once
(``retries``); the second outcome is the one kept, with the first error beside it. Ctrl-C (or
SIGTERM) sets the campaign's stop event: every running run stops its processes and writes what
it flew; the campaign waits for them, cancels what was queued, closes the cluster and writes
its files. A second Ctrl-C stops waiting.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import logging
import math
import os
import signal
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from quadcosim.campaign import records as rec_io
from quadcosim.campaign.plan import PlannedRun, make_plan
from quadcosim.campaign.progress import CampaignProgress, duration_text
from quadcosim.campaign.schema import (
    Campaign,
    CampaignError,
    dump_campaign,
    load_campaign,
    replace_settings,
)
from quadcosim.campaign.task import TERM_GRACE, fly_run
from quadcosim.core.schema.scenario import dump_scenario, load_scenario
from quadcosim.results import layout

log = logging.getLogger(__name__)

#: busy processes of one lockstep run (its gateway and its controller): the local cluster gets one
#: worker per this many cores
PROCESSES_PER_RUN = 2
#: how long a campaign on an existing cluster waits for its first worker [s]
WAIT_FOR_WORKERS = 120.0


def default_workers(cpus: int | None = None) -> int:
    """Workers of the local cluster on a machine of ``cpus`` cores (default: this one's): one per
    :data:`PROCESSES_PER_RUN` cores, at least one. A lockstep run keeps its gateway and its
    controller busy; more concurrent runs than that would starve each other."""
    cpus = cpus if cpus is not None else (os.cpu_count() or 1)
    return max(1, cpus // PROCESSES_PER_RUN)


@dataclass
class CampaignResult:
    """What a campaign produced: its ``folder``, ``status`` (``done`` or ``interrupted``),
    ``counts`` of its runs by status, and its ``report`` and ``table`` paths."""

    folder: Path
    status: str = "done"
    counts: dict[str, int] = field(default_factory=dict)
    report: Path | None = None
    table: Path | None = None


def _new_folder(out: Path, name: str) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    base = layout.run_folder_name(name, _dt.datetime.now())
    folder, n = out / base, 2
    while True:
        try:
            folder.mkdir()
            return folder.resolve()
        except FileExistsError:
            folder, n = out / f"{base}-{n}", n + 1


def prepare(file: str | Path | None = None, resume: str | Path | None = None,
            runs: int | None = None) -> tuple[Campaign, list[PlannedRun], dict[int, dict[str, Any]]]:  # fmt: skip
    """Validate the campaign and every run it makes (nothing is written).

    Returns the campaign, its plan and the runs already finished (``resume``: the folder of an
    interrupted campaign, whose ``campaign.toml`` is the campaign).

    Raises
    ------
    CampaignError
        The file, a run's scenario, or a resumed folder does not fit.
    """
    if resume is not None:
        folder = Path(resume).resolve()
        path = folder / rec_io.CAMPAIGN_FILE
        if not path.is_file():
            raise CampaignError([f"--resume: {folder} has no {rec_io.CAMPAIGN_FILE}; allowed: the folder of a campaign "
                                 "started earlier"], str(folder))
        campaign = load_campaign(path)
    elif file is not None:
        campaign = load_campaign(file)
    else:
        raise CampaignError(["(command): give a campaign FILE or --resume DIR"])
    if runs is not None:
        campaign = replace_settings(campaign, runs=runs)
    plan = make_plan(campaign)
    finished: dict[int, dict[str, Any]] = {}
    if resume is not None:
        finished = rec_io.read_records(folder)
        by_id = {r.run_id: r for r in plan}
        for run_id, rec in finished.items():
            run = by_id.get(run_id)
            if run is not None and _normal(rec.get("values")) != _normal(run.values):
                raise CampaignError([f"--resume: run {run_id} was flown with {rec.get('values')} but the campaign now "
                                     f"gives {run.values}; allowed: the campaign and base scenario as first run"],
                                    str(folder))
        finished = {k: v for k, v in finished.items() if k in by_id}
    return campaign, plan, finished


def open_folder(campaign: Campaign, out: str | Path = "results", resume: str | Path | None = None) -> Path:
    """The campaign's folder: ``resume``, or a new ``<out>/<name>_<YYYYmmdd-HHMMSS>/`` with the
    base scenario; ``campaign.toml`` (re)written in it."""
    if resume is not None:
        folder = Path(resume).resolve()
    else:
        folder = _new_folder(Path(out), campaign.name)
        (folder / rec_io.BASE_SCENARIO_FILE).write_text(dump_scenario(load_scenario(campaign.campaign.scenario)),
                                                        encoding="utf-8")
    (folder / rec_io.CAMPAIGN_FILE).write_text(dump_campaign(campaign), encoding="utf-8")
    return folder


def _normal(v: Any) -> Any:
    import json

    return json.loads(json.dumps(v, default=str))


def job_of(campaign: Campaign, run: PlannedRun, folder: Path, attempt: int, stop_event: str | None) -> dict[str, Any]:
    """The task's description of ``run``."""
    return {
        "run_id": run.run_id, "name": run.name, "attempt": attempt, "scenario": run.scenario_toml(),
        "n_vehicles": len(run.scenario.vehicles), "runs_dir": str(folder / rec_io.RUNS_DIR),
        "time_limit": campaign.campaign.time_limit, "keep": campaign.campaign.keep,
        "metrics": [m.to_toml() for m in campaign.metrics], "stop_event": stop_event,
    }  # fmt: skip


def complete_record(record: dict[str, Any], run: PlannedRun, attempt: int, first_error: str) -> dict[str, Any]:
    """A task's record with the run's plan entries (draw, seed, values) and its attempts."""
    return {**record, "run_id": run.run_id, "draw": run.draw, "seed": run.seed, "values": run.values,
            "attempts": attempt, "first_error": first_error}


@contextlib.contextmanager
def local_cluster(workers: int):
    """A :class:`distributed.LocalCluster` of ``workers`` worker processes, one thread each, on
    127.0.0.1, with non-daemonic workers (a run's processes may then start processes of their
    own by any means) and no scheduler-side retry of a task whose worker died (the campaign
    retries it, at most once)."""
    import dask
    from distributed import LocalCluster

    settings = {"distributed.worker.daemon": False, "distributed.scheduler.allowed-failures": 0}
    with dask.config.set(settings), _quiet_dask():
        # the scheduler's HTTP server on a free loopback port (its default, 8787, is one per host);
        # the workers start with SIGINT ignored (inherited, and then Python leaves it so): a
        # terminal's Ctrl-C reaches the whole process group, and the campaign stops its runs itself
        with _sigint_ignored():
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                                   dashboard_address="127.0.0.1:0", silence_logs=logging.ERROR)  # fmt: skip
        try:
            yield cluster
        finally:
            with contextlib.suppress(Exception):
                cluster.close(timeout=30)


@contextlib.contextmanager
def _sigint_ignored():
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


@contextlib.contextmanager
def _quiet_dask():
    """Dask's own log lines (its scheduler logs every connection) only with ``-v`` or more:
    the campaign records and shows what happens to its runs itself."""
    logger = logging.getLogger("distributed")
    previous = logger.level
    if logging.getLogger().getEffectiveLevel() >= logging.WARNING:
        logger.setLevel(logging.ERROR)
    try:
        yield
    finally:
        logger.setLevel(previous)


class _Interrupt:
    """SIGINT and SIGTERM as KeyboardInterrupt, in the main thread, while a campaign runs."""

    def __enter__(self):
        self.previous = None
        if threading.current_thread() is threading.main_thread():
            self.previous = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
            signal.signal(signal.SIGINT, self._raise)
            signal.signal(signal.SIGTERM, self._raise)
        return self

    @staticmethod
    def _raise(signum, frame):
        raise KeyboardInterrupt

    def __exit__(self, *exc):
        if self.previous:
            for s, h in self.previous.items():
                signal.signal(s, h)
        return False


def run_campaign(file: str | Path | None = None, out: str | Path = "results", scheduler: str | None = None,
                 workers: int | None = None, resume: str | Path | None = None, runs: int | None = None,
                 progress: bool = True) -> CampaignResult:  # fmt: skip
    """Run a campaign file (or finish the one in ``resume``); see the module docstring.

    Parameters
    ----------
    file : path
        The campaign file (not needed with ``resume``).
    out : path
        Parent of the campaign's folder ``<name>_<YYYYmmdd-HHMMSS>``.
    scheduler : str, optional
        Address of an existing Dask scheduler (``tcp://HOST:PORT``); default: a local cluster.
    workers : int, optional
        Workers of the local cluster (default :func:`default_workers`).
    resume : path, optional
        The folder of an interrupted campaign: its finished runs are kept, the others flown.
    runs : int, optional
        Fly the first ``runs`` draws (overrides the file's ``runs``).
    progress : bool
        Show the progress line on stderr.

    Raises
    ------
    CampaignError
        The campaign or one of its runs is invalid (nothing flew).
    """
    if scheduler is not None and workers is not None:
        raise CampaignError(["--workers: sizes the local cluster; an existing cluster (--scheduler) has its own "
                             "workers; allowed: one of the two"])
    if workers is not None and workers < 1:
        raise CampaignError([f"--workers: {workers}; allowed: an integer >= 1"])
    campaign, plan, finished = prepare(file, resume, runs)
    todo = [r for r in plan if r.run_id not in finished]
    t0 = time.monotonic()
    started = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    records = dict(finished)
    status = "done"
    info: dict[str, Any] = {"total": len(plan), "resumed": len(finished) if resume is not None else None}
    bar = CampaignProgress(len(plan), already=len(finished), label=campaign.name) if progress else None
    folder: Path | None = None
    with _Interrupt():
        try:
            with contextlib.ExitStack() as stack:
                if todo:
                    client = _connect(stack, scheduler, workers, info)
                folder = open_folder(campaign, out, resume)
                if todo:
                    rec_io.append_session(folder, {"started": started, "status": "running", "to_fly": len(todo),
                                                   "cluster": info.get("cluster", "")})
                    if bar is not None:
                        bar.message(f"{campaign.name}: {len(todo)} run(s) to fly ({len(finished)} finished before) "
                                    f"on the {info['cluster']}; folder {folder}")
                    status = _fly_all(client, campaign, folder, todo, records, bar)
        except KeyboardInterrupt:
            status = "interrupted"
        finally:
            info["wall_s"] = time.monotonic() - t0
            if bar is not None:
                bar.finish()
    if folder is None:  # interrupted while the cluster started: nothing was written
        raise KeyboardInterrupt
    if todo:
        rec_io.append_session(folder, {"started": started, "wall_s": round(info["wall_s"], 1), "status": status,
                                       "cluster": info.get("cluster", ""), "to_fly": len(todo),
                                       "finished": len(records) - len(finished)})
    return finish(campaign, folder, records, status, info)


def _connect(stack: contextlib.ExitStack, scheduler: str | None, workers: int | None, info: dict[str, Any]):
    """A Dask client: of a new local cluster, or of the scheduler at ``scheduler``."""
    from distributed import Client

    if scheduler is None:
        n = workers or default_workers()
        cluster = stack.enter_context(local_cluster(n))
        info["cluster"] = f"local cluster: {n} worker process(es), 1 thread each"
        return stack.enter_context(Client(cluster))
    stack.enter_context(_quiet_dask())
    try:
        client = stack.enter_context(Client(scheduler, timeout="30s"))
    except (OSError, ValueError) as exc:
        raise CampaignError([f"--scheduler: cannot connect to {scheduler!r}: {exc}; allowed: the address of a running "
                             "Dask scheduler, e.g. tcp://HOST:8786"]) from None
    try:
        client.wait_for_workers(1, timeout=WAIT_FOR_WORKERS)
    except TimeoutError:
        raise CampaignError([f"--scheduler: {scheduler} has had no worker for {WAIT_FOR_WORKERS:g} s; allowed: a "
                             "scheduler with workers (dask worker ADDRESS --nthreads 1)"]) from None
    nthreads = client.nthreads()
    info["cluster"] = f"Dask scheduler {scheduler}: {len(nthreads)} worker(s), {sum(nthreads.values())} thread(s)"
    return client


def finish(campaign: Campaign, folder: Path, records: dict[int, dict[str, Any]], status: str,
           info: dict[str, Any]) -> CampaignResult:  # fmt: skip
    """Write ``runs.parquet``, ``failed.json``, the figures and ``report.md`` of ``records``."""
    from quadcosim.campaign.report import write_report

    counts = {s: sum(1 for r in records.values() if r.get("status") == s) for s in rec_io.FINAL}
    table = rec_io.write_table(folder, campaign, records)
    info = {**info, "status": status, "counts": counts}
    report = write_report(folder, campaign, records, info)
    return CampaignResult(folder, status, counts, report, table)


def _fly_all(client, campaign: Campaign, folder: Path, todo: list[PlannedRun], records: dict[int, dict[str, Any]],
             bar: CampaignProgress | None) -> str:  # fmt: skip
    """Submit ``todo`` and record each run as it finishes; ``interrupted`` after Ctrl-C."""
    from distributed import Event

    token = uuid.uuid4().hex[:10]
    stop_name = f"quadcosim-campaign-stop-{token}"
    stop = Event(stop_name, client=client)
    retries = campaign.campaign.retries
    pending: dict[Any, tuple[PlannedRun, int, str]] = {}

    def submit(run: PlannedRun, attempt: int, first_error: str) -> None:
        fut = client.submit(fly_run, job_of(campaign, run, folder, attempt, stop_name), pure=False,
                            key=f"quadcosim-{token}-{run.name}-a{attempt}")  # fmt: skip
        pending[fut] = (run, attempt, first_error)

    for run in todo:
        submit(run, 1, "")
    counts = _Counts(records)
    running = 0
    next_poll = 0.0
    try:
        while pending:
            news = []
            for fut in [f for f in pending if f.done()]:
                run, attempt, first_error = pending.pop(fut)
                rec = _outcome(fut, run, attempt)
                if rec["status"] == "interrupted":
                    continue
                if rec["status"] != "done" and attempt <= retries:
                    news.append(f"{run.label()}: {rec['status']} (attempt {attempt}), flown again: "
                                f"{_first_line(rec['error'])}")
                    submit(run, attempt + 1, rec["error"] or rec["status"])
                    continue
                final = complete_record(rec, run, attempt, first_error)
                rec_io.append_record(folder, final)
                records[run.run_id] = final
                news.append(f"{run.label()} {final['status']} in {duration_text(final['wall_time_s'])}"
                            + (f": {_first_line(final['error'])}" if final["status"] != "done" else ""))
            now = time.monotonic()
            if now >= next_poll:
                next_poll = now + 1.0
                running = _running(client, pending)
            if bar is not None:
                if not news:
                    bar.update(counts.done(), counts.failed(), running)
                for text in news:
                    bar.update(counts.done(), counts.failed(), min(running, len(pending)), event=text)
            if not news:
                time.sleep(0.2)
    except KeyboardInterrupt:
        if bar is not None:
            bar.message("stopping: the running runs stop their processes and write what they flew (Ctrl-C again: "
                        "do not wait)")
        _stop_running(client, stop, pending, records, folder, retries)
        return "interrupted"
    return "done"


class _Counts:
    def __init__(self, records: dict[int, dict[str, Any]]) -> None:
        self.records = records

    def done(self) -> int:
        return sum(1 for r in self.records.values() if r.get("status") == "done")

    def failed(self) -> int:
        return sum(1 for r in self.records.values() if r.get("status") != "done")


def _first_line(text: str) -> str:
    return (text or "").strip().splitlines()[0] if (text or "").strip() else ""


def _outcome(fut, run: PlannedRun, attempt: int) -> dict[str, Any]:
    """The record a finished future gives: the task's, or a failure for a lost worker or a task
    that raised."""
    from distributed import KilledWorker

    base = {"run_id": run.run_id, "attempt": attempt, "worker": "", "host": "", "started": "", "finished": "",
            "wall_time_s": math.nan, "metrics": {}, "folder": ""}
    try:
        return fut.result()
    except KilledWorker as exc:
        last = getattr(exc, "last_worker", None)
        worker = getattr(last, "address", "") or ""
        return {**base, "status": "failed", "worker": worker,
                "error": f"the worker running it died ({worker or 'unknown worker'}; Dask: {exc})"}
    except Exception as exc:
        return {**base, "status": "failed", "error": f"the task raised {type(exc).__name__}: {exc}"}


def _running(client, pending: dict) -> int:
    """Runs executing now: the campaign's tasks the scheduler has on workers, at most a worker's
    threads each."""
    try:
        processing = client.processing()
        nthreads = client.nthreads()
    except Exception:
        return 0
    keys = {f.key for f in pending}
    return sum(min(len(keys.intersection(tasks)), nthreads.get(w, 1)) for w, tasks in processing.items())


def _stop_running(client, stop, pending: dict, records: dict[int, dict[str, Any]], folder: Path, retries: int) -> None:
    """After Ctrl-C: tell the running runs to stop, keep those that finish meanwhile, cancel the rest."""
    try:
        stop.set()
        deadline = time.monotonic() + TERM_GRACE + 15.0
        while pending and time.monotonic() < deadline:
            for fut in [f for f in pending if f.done()]:
                run, attempt, first_error = pending.pop(fut)
                rec = _outcome(fut, run, attempt)
                if rec["status"] == "done" or (rec["status"] in ("failed", "timeout") and attempt > retries):
                    final = complete_record(rec, run, attempt, first_error)
                    rec_io.append_record(folder, final)
                    records[run.run_id] = final
            if not _running(client, pending):
                break
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass
    finally:
        with contextlib.suppress(Exception):
            client.cancel(list(pending), force=True)
