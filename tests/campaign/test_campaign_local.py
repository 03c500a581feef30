"""The smoke campaign end to end on a local Dask cluster: the files of its folder, and the
cluster's workers may start processes."""

from __future__ import annotations

import json
import multiprocessing

import pandas as pd
import pytest
from campaign_support import SMOKE

from quadcosim.campaign.engine import default_workers, local_cluster
from quadcosim.campaign.plan import make_plan
from quadcosim.campaign.schema import load_campaign

pytestmark = pytest.mark.slow

METRICS = ["rejection_time", "peak_deviation", "formation_rmse", "control_effort"]


def test_smoke_on_a_local_cluster(smoke_local):
    folder = smoke_local
    runs = pd.read_parquet(folder / "runs.parquet")
    assert list(runs["run_id"]) == [0, 1, 2, 3]
    assert list(runs["status"]) == ["done"] * 4
    assert list(runs["controller"]) == ["anfis", "backstepping"] * 2
    for column in ("draw", "seed", "disturbances[0].time", "disturbances[0].vehicle", "disturbances[0].force[2]",
                   "disturbances[0].force.magnitude", *METRICS, "error", "wall_time_s", "worker", "attempts"):
        assert column in runs.columns, column
    assert runs[METRICS].notna().all().all()
    assert (runs["wall_time_s"] > 0).all() and (runs["attempts"] == 1).all()
    assert runs["worker"].str.startswith("tcp://127.0.0.1:").all()
    # the runs are those of the plan, with its random values
    plan = make_plan(load_campaign(SMOKE))
    assert list(runs["disturbances[0].time"]) == [r.values["disturbances[0].time"] for r in plan]
    assert list(runs["seed"]) == [r.seed for r in plan]
    assert json.loads((folder / "failed.json").read_text()) == []
    # the folder holds the campaign as run (valid on its own) and no run folders (keep = failed)
    again = load_campaign(folder / "campaign.toml")
    assert again.campaign.runs == 2 and again.campaign.scenario.endswith("paper_disturbance.toml")
    assert not any((folder / "runs").iterdir())
    report = (folder / "report.md").read_text()
    for part in ("## Summary statistics", "## Paired comparison: anfis − backstepping", "**Verdict.** Over 2 paired",
                 "Wilcoxon", "95% CI of mean d", "![paired_differences](figures/paired_differences.png)"):
        assert part in report, part
    figures = sorted(p.name for p in (folder / "figures").glob("*.png"))
    assert "paired_differences.png" in figures
    assert all(f"distribution_{m}.png" in figures and f"{m}_vs_parameters.png" in figures for m in METRICS)
    stats = json.loads((folder / "statistics.json").read_text())
    assert [t["metric"] for t in stats["paired"]] == METRICS and all(t["n"] == 2 for t in stats["paired"])


def _child() -> None:
    pass


def _start_a_process() -> int:
    p = multiprocessing.get_context("spawn").Process(target=_child)
    p.start()
    p.join()
    return p.exitcode


def test_the_local_cluster_workers_may_start_processes():
    from distributed import Client

    with local_cluster(1) as cluster, Client(cluster) as client:
        assert client.submit(_start_a_process).result(timeout=60) == 0


def test_sizing_rule():
    assert [default_workers(c) for c in (1, 2, 3, 4, 8, 64)] == [1, 1, 1, 2, 4, 32]
