"""How a run behaves: deterministic folders, clear errors before anything starts, a dead
gateway or Ctrl-C still leaving what was flown."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from quadcosim.results.load import load_run
from quadcosim.core.schema.scenario import ScenarioError


ROOT = Path(__file__).resolve().parents[2]


def _tree(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.mark.slow
def test_two_runs_give_identical_folders(tmp_path, port_offset, flight, scenarios_dir):
    # the moving-obstacle scenario exercises the broadcast path as well as the team lockstep
    a, _ = flight("paper_scenario2_moving", tmp_path / "a", duration=8.0, port_offset=port_offset)
    b, _ = flight("paper_scenario2_moving", tmp_path / "b", duration=8.0, port_offset=port_offset)
    ta, tb = _tree(a.folder), _tree(b.folder)
    assert set(ta) == set(tb)
    assert "timing.json" in ta
    assert not any(k.startswith(".run") for k in ta)  # work files removed after success
    differ = sorted(k for k in ta if ta[k] != tb[k])
    assert differ == ["timing.json"]
    ground = [k for k in ta if k.startswith("mavlink/") and k.endswith(".gcs.tlog")]  # a GCS's view
    hil = [k for k in ta if k.startswith("mavlink/") and k.endswith(".tlog") and k not in ground]  # the HIL link
    assert len(hil) == len(ground) == 5
    assert len([k for k in ta if k.startswith("ulog/") and k.endswith(".ulg")]) == 5
    assert len([k for k in ta if k.startswith("telemetry/") and k.endswith(".parquet")]) == 5
    run = load_run(a.folder)
    assert len(run.vehicles) == 5
    assert len(run.leader().t) == 2001  # 8 s at 250 Hz, both ends


def test_malformed_scenario_is_refused_before_anything_starts(tmp_path, scenarios_dir):
    bad = tmp_path / "bad.toml"
    text = (scenarios_dir / "paper_scenario1.toml").read_text(encoding="utf-8")
    bad.write_text(text.replace('controller = "anfis"', 'controller = "pid"').replace("duration = 60.0", "duration = -1.0"),
                   encoding="utf-8")  # fmt: skip
    out = tmp_path / "results"
    from quadcosim.flight.runner import run_scenario

    with pytest.raises(ScenarioError) as info:
        run_scenario(bad, out, progress=False, port_offset=0)
    msg = str(info.value)
    assert "controller" in msg and "anfis" in msg and "duration" in msg
    assert not out.exists()  # no results folder, so no process was started either
    proc = subprocess.run([sys.executable, "-m", "quadcosim.cli", "run", str(bad), "--out", str(out)],
                          capture_output=True, text=True, timeout=60)  # fmt: skip
    assert proc.returncode == 2
    assert "controller" in proc.stderr and "duration" in proc.stderr
    assert not out.exists()


def _start_cli(scenario: Path, out: Path, offset: int) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "quadcosim.cli", "run", str(scenario), "--out", str(out), "--port-offset", str(offset),
         "--no-progress"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
    )  # fmt: skip


def _wait_flying(out: Path, t_min: float, proc: subprocess.Popen, timeout: float = 90.0) -> Path:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        for status in out.glob("*/.run/status.json"):
            try:
                st = json.loads(status.read_text(encoding="utf-8"))
            except ValueError:
                continue
            if st.get("phase") == "flying" and st.get("t", 0.0) >= t_min:
                return status.parents[1]
        time.sleep(0.05)
    raise AssertionError("the run did not start flying")


#: flight length [s] of the runs these tests stop: far longer than any test takes at any speed
LONG_FLIGHT = 3600.0


def _long_scenario1(tmp_path: Path, scenarios_dir: Path) -> Path:
    """Scenario 1 flying :data:`LONG_FLIGHT` s: its 60 s fly in about a second of wall clock,
    which a loaded machine's test could miss before it kills or interrupts the run."""
    import tomllib

    import tomli_w

    data = tomllib.loads((scenarios_dir / "paper_scenario1.toml").read_text(encoding="utf-8"))
    data["duration"] = LONG_FLIGHT
    path = tmp_path / "paper_scenario1_long.toml"
    path.write_text(tomli_w.dumps(data), encoding="utf-8")
    return path


def test_killed_gateway_ends_the_run_with_partial_results(tmp_path, port_offset, flight, scenarios_dir):
    out = tmp_path / "results"
    proc = _start_cli(_long_scenario1(tmp_path, scenarios_dir), out, port_offset)
    folder = _wait_flying(out, 2.0, proc)
    ready = json.loads((folder / ".run" / "gateway0.ready.json").read_text(encoding="utf-8"))
    os.kill(ready["pid"], signal.SIGKILL)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 3, stderr
    assert "gateway0 was killed by signal SIGKILL" in stderr
    assert str(folder) in stderr
    run = load_run(folder)
    for v in run.vehicles:
        # what was flown up to the kill is there (the plant rows are spooled in blocks, at
        # least every FLUSH_PERIOD, so the last fraction of a second may be missing)
        assert 1.0 < v.t[-1] < LONG_FLIGHT
    assert (folder / "metrics.json").exists() and (folder / "report.md").exists()
    assert (folder / ".run" / "gateway0.log").exists()  # kept for diagnosis
    # the run says it is partial wherever its results are read
    assert json.loads((folder / "metrics.json").read_text(encoding="utf-8"))["status"] == "failed"
    assert "**Partial run** (status `failed`)" in (folder / "report.md").read_text(encoding="utf-8")
    assert "partial results" in stderr


def test_interrupt_stops_every_process_and_keeps_the_flight(tmp_path, port_offset, flight, scenarios_dir):
    out = tmp_path / "results"
    proc = _start_cli(_long_scenario1(tmp_path, scenarios_dir), out, port_offset)
    folder = _wait_flying(out, 2.0, proc)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    assert "interrupted, partial: t = " in stdout.strip().splitlines()[-2 if "report.md" in stdout else -1]
    run = load_run(folder)
    t_end = [v.t[-1] for v in run.vehicles]
    assert all(2.0 <= t < LONG_FLIGHT for t in t_end)
    assert (folder / "timing.json").exists()
    assert json.loads((folder / "metrics.json").read_text(encoding="utf-8"))["status"] == "interrupted"
    assert "**Partial run** (status `interrupted`)" in (folder / "report.md").read_text(encoding="utf-8")


def test_ground_stations_see_every_team_vehicle(tmp_path, port_offset, flight):
    import threading

    from pymavlink.dialects.v20 import common as mavlink

    from quadcosim.core.ports import gcs_port

    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", gcs_port(port_offset)))
    gcs.settimeout(0.2)
    seen: dict[int, set[str]] = {}
    done = threading.Event()

    def listen() -> None:
        mav = mavlink.MAVLink(None)
        mav.robust_parsing = True
        while not done.is_set():
            try:
                data = gcs.recv(65535)
            except TimeoutError:
                continue
            for msg in mav.parse_buffer(data) or []:
                seen.setdefault(msg.get_srcSystem(), set()).add(msg.get_type())

    t = threading.Thread(target=listen)
    t.start()
    try:
        result, _ = flight("paper_scenario1", tmp_path, duration=4.0, port_offset=port_offset, ground_links=True)
    finally:
        done.set()
        t.join()
        gcs.close()
    assert result.status == "done"
    for sysid in (1, 2, 3):
        assert {"HEARTBEAT", "GLOBAL_POSITION_INT"} <= seen.get(sysid, set()), (sysid, seen)


def test_realtime_run_flies_on_the_wall_clock(tmp_path, port_offset, flight):
    # 2 s of flight at 4x: the gateways pace the plant, the controller answers what comes
    result, m = flight("paper_scenario1", tmp_path, duration=2.0, port_offset=port_offset, realtime=True, speed=4.0)
    assert result.status == "done"
    run = load_run(result.folder)
    for v in run.team():
        assert v.t[-1] == pytest.approx(2.0)
        assert abs(v.data["z"] + 10.0).max() < 0.1, v.name  # hovering at 10 m throughout
