"""Stopping a campaign: SIGKILL of the campaign process in the middle of the smoke campaign,
after which ``--resume`` flies only the runs that had not finished and leaves the finished ones
as they were; and Ctrl-C, which stops it cleanly."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time

import pandas as pd
import psutil
import pytest
from campaign_support import ROOT, SMOKE, campaign_command, only_folder, run_cli

pytestmark = pytest.mark.slow


def _records(folder) -> list[dict]:
    path = folder / "runs.jsonl"
    return [json.loads(line) for line in path.read_text().splitlines()] if path.exists() else []


def _quadcosim_processes_under(pid: int) -> list[int]:
    try:
        return [p.pid for p in psutil.Process(pid).children(recursive=True)]
    except psutil.Error:
        return []


def test_resume_after_the_campaign_process_is_killed(tmp_path):
    out = tmp_path / "out"
    campaign = subprocess.Popen(campaign_command(str(SMOKE), "--out", str(out), "--workers", "1", "--no-progress"),
                                cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                start_new_session=True)  # fmt: skip
    folder = None
    deadline = time.monotonic() + 180
    while time.monotonic() < deadline and campaign.poll() is None:
        if out.is_dir() and any(out.iterdir()):
            folder = only_folder(out)
            if len(_records(folder)) >= 1:
                break
        time.sleep(0.2)
    assert folder is not None and campaign.poll() is None, "the campaign ended before a run had finished"
    children = _quadcosim_processes_under(campaign.pid)
    os.kill(campaign.pid, signal.SIGKILL)
    campaign.wait()
    # the cluster's workers, the flyer and the run's processes end with it
    gone_by = time.monotonic() + 60
    while time.monotonic() < gone_by and any(psutil.pid_exists(p) and psutil.Process(p).status() != "zombie"
                                             for p in children):
        time.sleep(0.2)
    assert not [p for p in children if psutil.pid_exists(p) and psutil.Process(p).status() != "zombie"]
    before = {r["run_id"]: r for r in _records(folder)}
    assert 1 <= len(before) < 4
    assert not (folder / "runs.parquet").exists()

    done = run_cli("--resume", str(folder), "--no-progress")
    assert done.returncode == 0, done.stderr[-3000:]
    after = {r["run_id"]: r for r in _records(folder)}
    assert sorted(after) == [0, 1, 2, 3]
    # the runs finished before the kill were not flown again: same records, same stamps
    for run_id, rec in before.items():
        assert after[run_id] == rec
    lines = (folder / "runs.jsonl").read_text().splitlines()
    assert len(lines) == 4
    runs = pd.read_parquet(folder / "runs.parquet")
    assert list(runs["status"]) == ["done"] * 4
    kill_time = max(r["finished"] for r in before.values())
    for run_id in set(after) - set(before):
        assert after[run_id]["started"] > kill_time
    report = (folder / "report.md").read_text()
    assert "- session 1, " in report and ": killed before its end (4 run(s) to fly" in report
    assert "- session 2, " in report and f": {4 - len(before)} of {4 - len(before)} run(s) finished (done)" in report


def test_ctrl_c_stops_cleanly_and_writes_what_finished(tmp_path):
    """SIGINT to the campaign's process group, as a terminal's Ctrl-C: exit 130, the running run
    stopped (not recorded), runs.parquet and the report of the finished ones, nothing left running."""
    out = tmp_path / "out"
    campaign = subprocess.Popen(campaign_command(str(SMOKE), "--out", str(out), "--workers", "1", "--no-progress"),
                                cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                start_new_session=True)  # fmt: skip
    folder = None
    deadline = time.monotonic() + 180
    while time.monotonic() < deadline and campaign.poll() is None:
        if out.is_dir() and any(out.iterdir()):
            folder = only_folder(out)
            if len(_records(folder)) >= 1:
                break
        time.sleep(0.1)
    assert folder is not None and campaign.poll() is None
    children = _quadcosim_processes_under(campaign.pid)
    os.killpg(campaign.pid, signal.SIGINT)
    stdout, stderr = campaign.communicate(timeout=90)
    assert campaign.returncode == 130, stderr[-3000:]
    assert "Traceback" not in stderr
    assert "(interrupted: " in stdout
    finished = _records(folder)
    runs = pd.read_parquet(folder / "runs.parquet")
    assert list(runs["run_id"]) == [r["run_id"] for r in finished] and len(runs) < 4
    assert (runs["status"] == "done").all()
    assert "status: **interrupted**" in (folder / "report.md").read_text()
    time.sleep(1.0)
    assert not [p for p in children if psutil.pid_exists(p) and psutil.Process(p).status() != "zombie"]
