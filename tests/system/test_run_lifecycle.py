"""A run's processes end with it, whatever ends the runner: reproduced with real signals on a
real run (gateway and controller processes)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _children(pid: int) -> list[int]:
    """Pids of the live processes whose parent is ``pid``."""
    out = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid and fields[0] != "Z":
            out.append(int(entry.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _start_run(tmp_path: Path, port_offset: int, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "quadcosim.cli", "run", str(ROOT / "scenarios" / "paper_scenario1.toml"),
         "--out", str(tmp_path), "--no-progress", "--port-offset", str(port_offset), *extra],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
    )  # fmt: skip


def _wait_for_children(runner: subprocess.Popen, count: int, timeout: float = 60.0) -> list[int]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        kids = _children(runner.pid)
        if len(kids) >= count:
            return kids
        assert runner.poll() is None, "the run ended before its processes started"
        time.sleep(0.05)
    raise AssertionError(f"fewer than {count} processes after {timeout:g} s")


def _all_gone(pids: list[int], timeout: float = 20.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if not any(_alive(p) for p in pids):
            return True
        time.sleep(0.05)
    return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc to find the run's processes")
def test_a_killed_runner_takes_its_processes_with_it(tmp_path, port_offset):
    runner = _start_run(tmp_path, port_offset, "--realtime")
    kids = _wait_for_children(runner, 2)  # the gateway and the team's controller
    time.sleep(2.0)  # a little real-time flight
    runner.send_signal(signal.SIGKILL)  # no chance to stop them itself
    runner.wait()
    try:
        assert _all_gone(kids), f"processes {kids} outlived their runner"
    finally:
        for pid in kids:
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
    # nothing that was flown is lost: the spools the processes left become the telemetry
    import quadcosim

    (folder,) = tmp_path.iterdir()
    assert sorted(p.name for p in (folder / ".run").glob("*.spool")) == [
        "1_leader.control.spool", "1_leader.plant.spool", "2_follower1.control.spool", "2_follower1.plant.spool",
        "3_follower2.control.spool", "3_follower2.plant.spool"]
    run = quadcosim.load(folder)
    assert not list((folder / ".run").glob("*.spool"))
    for name in run.vehicles:
        t = run.telemetry(name).index
        assert 0.5 < t[-1] < 10.0 and t[0] == 0.0, name


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc to find the run's processes")
def test_sigint_then_sigterm_leaves_no_process_behind(tmp_path, port_offset):
    runner = _start_run(tmp_path, port_offset, "--realtime", "--ground-links")
    kids = _wait_for_children(runner, 2)
    time.sleep(1.0)
    runner.send_signal(signal.SIGINT)
    time.sleep(0.3)
    runner.send_signal(signal.SIGTERM)
    try:
        runner.wait(30.0)
        assert _all_gone(kids), f"processes {kids} outlived their runner"
    finally:
        for pid in [runner.pid, *kids]:
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
