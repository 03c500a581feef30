"""A failing run and a timed-out run are recorded, retried once, and kept, while the others finish.

The failure is real: a torque of 10⁴ N·m (the scenario schema's bound, so the scenario is
valid) spins the plant up until the gateway cannot encode its sensor message and exits. The
time-out is a 3000 s flight under a 10 s time limit.
"""

from __future__ import annotations

import json

import pandas as pd
import pytest
from campaign_support import only_folder, run_cli, smoke_data, write_campaign

pytestmark = pytest.mark.slow

NORMAL = [0.03, 0.03, 0.01]
HUGE = [1e4, 1e4, 1e4]


def test_failed_and_timed_out_runs_are_recorded_while_the_others_finish(tmp_path):
    data = smoke_data()
    data["campaign"].update(name="failures", runs=1, time_limit=10.0, retries=1, keep="failed")
    data.pop("pairing")
    data.pop("statistics")
    data["parameters"] = [{"keys": ["duration", "disturbances[0].torque"],
                           "values": [[4.0, NORMAL], [4.0, HUGE], [3000.0, NORMAL], [4.0, NORMAL]]}]
    data["overrides"]["disturbances"] = [{"vehicle": "leader", "kind": "impulse", "time": 1.0, "duration": 0.5}]
    path = write_campaign(tmp_path, data)
    out = tmp_path / "out"
    done = run_cli(str(path), "--out", str(out), "--workers", "1", "--no-progress")
    assert done.returncode == 1, done.stderr[-3000:]  # finished, with failed runs
    folder = only_folder(out)
    runs = pd.read_parquet(folder / "runs.parquet")
    assert list(runs["status"]) == ["done", "failed", "timeout", "done"]
    assert list(runs["attempts"]) == [1, 2, 2, 1]
    assert list(runs["duration"]) == [4.0, 4.0, 3000.0, 4.0]
    failed, timeout = runs.iloc[1], runs.iloc[2]
    # the gateway fails; which process the runner reports first (the gateway, or the controller
    # that lost its link to it) depends on timing
    for error in (failed["error"], failed["first_error"]):
        assert "exited with status" in error and "gateway" in error, error
    assert timeout["error"] == "stopped after the time limit of 10 s (wall)" == timeout["first_error"]
    assert 10.0 <= timeout["wall_time_s"] < 10.0 + 35.0
    assert runs.iloc[[1, 2]][["rejection_time", "peak_deviation"]].isna().all().all()
    assert runs.iloc[[0, 3]][["rejection_time", "peak_deviation"]].notna().all().all()
    # the failed and timed-out runs keep their folders (what was flown), the good ones do not
    kept = sorted(p.name for p in (folder / "runs").iterdir())
    assert kept == ["r00001", "r00002"]
    assert failed["folder"].endswith("runs/r00001") and runs.iloc[0]["folder"] == ""
    assert (folder / "runs" / "r00002" / "scenario.toml").exists()
    listed = json.loads((folder / "failed.json").read_text())
    assert [(r["run_id"], r["status"]) for r in listed] == [(1, "failed"), (2, "timeout")]
    report = (folder / "report.md").read_text()
    assert "## Failed and timed-out runs" in report and "| 2 | timeout | 2 |" in report
