"""The smoke campaign on a real ``dask scheduler`` and ``dask worker`` started as processes of
their own on 127.0.0.1 and passed by ``--scheduler``: the same code path, the same metrics as on
the local cluster, a worker killed in the middle of a run recorded and retried, and runs flying at the same time on
the two workers holding different ports."""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import time

import pandas as pd
import psutil
import pytest
from campaign_support import (
    CAMPAIGN_TIMEOUT,
    ROOT,
    SMOKE,
    campaign_command,
    only_folder,
)

pytestmark = pytest.mark.slow

METRICS = ["rejection_time", "peak_deviation", "formation_rmse", "control_effort"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _flying(cli: psutil.Process) -> list[tuple[psutil.Process, int]]:
    """(worker process, run id) of every run flying under the ``dask worker`` command ``cli``: a
    run's gateway works in the run's folder ``runs/r<run id>``; its worker is the ancestor that
    is a child of ``cli`` (the command's nannies live in it, its workers are its children)."""
    out = []
    try:
        for p in cli.children(recursive=True):
            try:
                if "quadcosim.gateway.cli" not in " ".join(p.cmdline()):
                    continue
                run = re.search(r"runs/r(\d+)$", p.cwd())
                worker = next(a for a in p.parents() if a.ppid() == cli.pid)
            except (psutil.Error, StopIteration):
                continue
            if run:
                out.append((worker, int(run.group(1))))
    except psutil.Error:
        pass
    return out


@pytest.fixture
def dask_cluster(tmp_path):
    """A scheduler and a worker process (two single-thread workers under one nanny each) on
    127.0.0.1; the scheduler does not retry a task whose worker died (allowed-failures 0)."""
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = {**os.environ, "DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": "0"}
    logs = [open(tmp_path / name, "w") for name in ("scheduler.log", "worker.log")]
    scheduler = subprocess.Popen([sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1", "--port", str(port),
                                  "--dashboard-address", "127.0.0.1:0"], stdout=logs[0], stderr=subprocess.STDOUT,
                                 env=env, start_new_session=True)  # fmt: skip
    worker = subprocess.Popen([sys.executable, "-m", "dask", "worker", address, "--nworkers", "2", "--nthreads", "1",
                               "--host", "127.0.0.1", "--no-dashboard"], stdout=logs[1], stderr=subprocess.STDOUT,
                              env=env, start_new_session=True, cwd=tmp_path)  # fmt: skip
    try:
        yield address, worker
    finally:
        for p in (worker, scheduler):
            with_tree = [p.pid, *(c.pid for c in psutil.Process(p.pid).children(recursive=True))] if p.poll() is None else []
            for pid in with_tree:
                try:
                    os.kill(pid, signal.SIGKILL)
                except OSError:
                    pass
            p.wait()
        for f in logs:
            f.close()


def test_smoke_on_a_dask_scheduler_and_workers(dask_cluster, smoke_local, tmp_path):
    address, worker = dask_cluster
    out = tmp_path / "out"
    campaign = subprocess.Popen(campaign_command(str(SMOKE), "--out", str(out), "--scheduler", address, "--no-progress"),
                                cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        # kill the worker process that flies the first run, in the middle of its flight
        killed = None
        deadline = time.monotonic() + 120
        while killed is None and time.monotonic() < deadline and campaign.poll() is None:
            flying = _flying(psutil.Process(worker.pid))
            if flying:
                time.sleep(0.3)
                victim, killed = flying[0]
                victim.kill()
            time.sleep(0.1)
        assert killed is not None, f"no run was seen flying; the campaign: {campaign.poll()} {campaign.stderr.read() if campaign.poll() is not None else ''}"
        stdout, stderr = campaign.communicate(timeout=CAMPAIGN_TIMEOUT)
    finally:
        if campaign.poll() is None:
            campaign.kill()
            campaign.wait()
    assert campaign.returncode == 0, stderr[-3000:]
    runs = pd.read_parquet(only_folder(out) / "runs.parquet")
    assert list(runs["status"]) == ["done"] * 4
    # the lost run was recorded with its worker's death and flown again (so was a run queued on
    # that worker: Dask counts it lost with it)
    retried = runs[runs["attempts"] == 2]
    assert killed in set(retried["run_id"]), runs[["run_id", "attempts", "first_error"]]
    assert retried["first_error"].str.startswith("the worker running it died").all()
    assert len(retried) < 4 and (runs[runs["attempts"] == 1]["first_error"] == "").all()
    # the same runs as on the local cluster: identical metrics for identical seeds
    local = pd.read_parquet(smoke_local / "runs.parquet")
    pd.testing.assert_frame_equal(runs[["run_id", "seed", *METRICS]], local[["run_id", "seed", *METRICS]])
    # ... flown by the outside cluster's workers, as its worker log names them (an address alone
    # could be a local cluster's: the OS hands out the same ephemeral ports again)
    started = set(re.findall(r"Start worker at:\s+(tcp://[0-9.:]+)", (tmp_path / "worker.log").read_text()))
    assert set(runs["worker"]) <= started, (set(runs["worker"]), started)
    assert stdout.strip().splitlines()[0].endswith("(done: 4 done, 0 failed, 0 timed out)")
    # runs that held their port slots at the same time on the two workers held different ones
    records = [json.loads(line) for line in (only_folder(out) / "runs.jsonl").read_text().splitlines()]
    held = {r["run_id"]: r["port_slot_held"] for r in records}
    together = [(a, b) for a in records for b in records if a["run_id"] < b["run_id"]
                and held[a["run_id"]][0] < held[b["run_id"]][1] and held[b["run_id"]][0] < held[a["run_id"]][1]]
    assert together, "no two runs flew at the same time"
    assert all(a["port_offset"] != b["port_offset"] for a, b in together)
