"""Benchmark of campaigns: runs per minute of a fixed small campaign on this machine.

The campaign is ``scenarios/campaigns/smoke.toml`` with ``--runs`` draws (default 4: 8 runs of
4 s of flight — ``--duration`` changes it —, the paper's triangle, one impulse each, both inner
loops). Measured:

1. **serial**: the same runs flown one after another in this process with
   :func:`quadcosim.flight.runner.run_scenario` (no figures), what one would write by hand;
2. **local cluster**: :func:`quadcosim.campaign.engine.run_campaign` on an embedded Dask
   ``LocalCluster`` with 1, 2, … workers (one thread each): each run a Dask task flying it in
   a process of its own, with its port slot, time limit and record, plus the campaign's
   ``runs.parquet``, figures and report.

Runs per minute = runs / wall time × 60, the wall time of the whole call (for the cluster: from
starting it to the report written); beside it the median wall time of one run (for the cluster,
as its task measured it). The machine's load average (``os.getloadavg``, as ``uptime`` shows
it) is printed before every measurement: other work on the machine slows every figure.

A run of the campaign pays for a Python process of its own (its flyer: start-up and imports,
about 0.8 s here) that the serial loop pays once; short flights show that cost, longer ones
(``--duration 20``) the flights themselves.

Run: ``python bench/campaign.py [--runs N] [--duration S] [--workers 1,2,4]``.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SMOKE = ROOT / "scenarios" / "campaigns" / "smoke.toml"


def _load() -> str:
    one, five, fifteen = os.getloadavg()
    return f"load average {one:.2f}, {five:.2f}, {fifteen:.2f} on {os.cpu_count()} cores"


def campaign_file(duration: float, folder: Path) -> Path:
    """The smoke campaign with ``duration`` seconds of flight, written to ``folder``."""
    import tomllib

    import tomli_w

    data = tomllib.loads(SMOKE.read_text(encoding="utf-8"))
    data["campaign"]["scenario"] = str((SMOKE.parent / data["campaign"]["scenario"]).resolve())
    data["overrides"]["duration"] = float(duration)
    path = folder / "bench_campaign.toml"
    path.write_text(tomli_w.dumps(data), encoding="utf-8")
    return path


def serial(path: Path, draws: int, out: Path) -> tuple[int, float, float, list[float]]:
    """Fly the campaign's runs one after another in this process; (runs, wall [s], span of the
    flights [s], per-run walls)."""
    from quadcosim.campaign.plan import make_plan
    from quadcosim.campaign.schema import load_campaign
    from quadcosim.flight.runner import run_scenario

    plan = make_plan(load_campaign(path), runs=draws)
    walls = []
    t0 = time.monotonic()
    for run in plan:
        t = time.monotonic()
        run_scenario(run.scenario, out, progress=False, figures=False, folder_name=run.name)
        walls.append(time.monotonic() - t)
    wall = time.monotonic() - t0
    return len(plan), wall, wall, walls


def cluster(path: Path, draws: int, workers: int, out: Path) -> tuple[int, float, float, list[float]]:
    """The campaign on a local cluster of ``workers``; (runs, wall [s], span from the first run's
    start to the last one's end [s], per-run walls)."""
    import pandas as pd

    from quadcosim.campaign.engine import run_campaign

    t0 = time.monotonic()
    result = run_campaign(path, out=out, workers=workers, runs=draws, progress=False)
    wall = time.monotonic() - t0
    runs = pd.read_parquet(result.table)
    if not (runs["status"] == "done").all():
        raise RuntimeError(f"runs failed: {runs[runs['status'] != 'done'][['run_id', 'error']]}")
    span = (pd.to_datetime(runs["finished"]).max() - pd.to_datetime(runs["started"]).min()).total_seconds()
    return len(runs), wall, span, list(runs["wall_time_s"])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=4, help="draws of the smoke campaign (x 2 inner loops)")
    parser.add_argument("--duration", type=float, default=4.0, help="simulated seconds per run (> 2)")
    parser.add_argument("--workers", default=None,
                        help="comma-separated worker counts of the local cluster (default: 1, the cores, 2 x cores)")
    args = parser.parse_args(argv)
    cores = os.cpu_count() or 1
    counts = [int(x) for x in args.workers.split(",")] if args.workers else sorted({1, cores, 2 * cores})
    tmp = Path(tempfile.mkdtemp(prefix="qcs_bench_campaign_"))
    rows = []
    try:
        path = campaign_file(args.duration, tmp)
        print(f"campaign benchmark: {SMOKE.name}, {args.runs} draws x 2 inner loops, {args.duration:g} s of flight per run")
        print(f"serial ({_load()}) ...", flush=True)
        rows.append(("serial, one process", *serial(path, args.runs, tmp / "serial")))
        for n in counts:
            print(f"local cluster, {n} worker(s) ({_load()}) ...", flush=True)
            rows.append((f"local cluster, {n} worker(s)", *cluster(path, args.runs, n, tmp / f"cluster{n}")))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print()
    print(f"{'how':30s} {'runs':>5s} {'wall [s]':>9s} {'runs/min':>9s} {'vs serial':>10s} {'flying [s]':>11s} "
          f"{'runs/min':>9s} {'median run [s]':>15s}")
    base = rows[0][1] / rows[0][2]
    for how, n, wall, span, walls in rows:
        rate = n / wall
        print(f"{how:30s} {n:5d} {wall:9.1f} {60 * rate:9.1f} {rate / base:9.2f}x {span:11.1f} {60 * n / span:9.1f} "
              f"{statistics.median(walls):15.2f}")
    print(f"\n{_load()} (after). wall: the whole call (cluster: its start, the runs, runs.parquet, figures and "
          "report); flying: from the first run's start to the last one's end.")
    print(f"Rule of the default local cluster: max(1, cores // 2) = {max(1, cores // 2)} worker(s) here "
          "(a lockstep run keeps 2 processes busy).")
    return 0


if __name__ == "__main__":
    sys.exit(main())
