"""A campaign's record of finished runs: ``runs.jsonl`` as they finish, ``runs.parquet`` and
``failed.json`` from it.

``runs.jsonl`` gets one JSON line per finished run (done, or failed / timed out after its
retry), appended and flushed to disk the moment the run ends, so a campaign process killed at
any point loses no finished run: ``--resume`` reads it back and flies only the others. A line
cut short by the kill is ignored.

``runs.parquet`` has one row per finished run, sorted by run id: ``run_id``, ``draw``,
``seed``, every varied parameter (a vector's components as ``key[i]``; a random direction's
length as ``key.magnitude``), every collected metric (NaN where the run gave none), ``status``,
``error``, ``first_error`` (the error of a first attempt that was retried), ``attempts``,
``wall_time_s``, ``worker``, ``host``, ``started``, ``finished`` (UTC, ISO 8601) and ``folder``
(the kept results folder, or empty).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from quadcosim.campaign.schema import Campaign

if TYPE_CHECKING:
    import pandas as pd

RECORDS_FILE = "runs.jsonl"
TABLE_FILE = "runs.parquet"
FAILED_FILE = "failed.json"
CAMPAIGN_FILE = "campaign.toml"
BASE_SCENARIO_FILE = "base_scenario.toml"
RUNS_DIR = "runs"
#: one JSON line per session of the campaign (its start, wall time, cluster and runs flown)
SESSIONS_FILE = "sessions.jsonl"
#: a run's final statuses (``interrupted`` runs are not finished: a resume flies them)
FINAL = ("done", "failed", "timeout")
#: the columns every row has, in order, around the parameters and the metrics
HEAD = ("run_id", "draw", "seed")
TAIL = ("status", "error", "first_error", "attempts", "wall_time_s", "worker", "host", "started", "finished", "folder")


def append_record(folder: Path, record: dict[str, Any]) -> None:
    """Append one finished run to ``runs.jsonl`` and push it to the disk."""
    line = json.dumps(record, allow_nan=False, default=str) + "\n"
    with open(folder / RECORDS_FILE, "a", encoding="utf-8") as f:
        f.write(line)
        f.flush()
        os.fsync(f.fileno())


def append_session(folder: Path, session: dict[str, Any]) -> None:
    """Append one session (a run of ``quadcosim campaign`` on this folder) to ``sessions.jsonl``."""
    with open(folder / SESSIONS_FILE, "a", encoding="utf-8") as f:
        f.write(json.dumps(session, default=str) + "\n")


def read_sessions(folder: Path) -> list[dict[str, Any]]:
    """The campaign's sessions, oldest first: each is appended when it starts (status
    ``running``) and again when it ends; a session killed outright keeps ``running``."""
    path = folder / SESSIONS_FILE
    out: dict[str, dict[str, Any]] = {}
    for line in (path.read_text(encoding="utf-8").splitlines() if path.exists() else []):
        try:
            ses = json.loads(line)
        except ValueError:
            continue
        if isinstance(ses, dict):
            out[str(ses.get("started"))] = {**out.get(str(ses.get("started")), {}), **ses}
    return list(out.values())


def read_records(folder: Path) -> dict[int, dict[str, Any]]:
    """Run id → its record, from ``runs.jsonl`` (the last line of a run wins; a torn line is skipped)."""
    out: dict[int, dict[str, Any]] = {}
    path = folder / RECORDS_FILE
    if not path.exists():
        return out
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            rec = json.loads(line)
        except ValueError:
            continue
        if isinstance(rec, dict) and rec.get("status") in FINAL and isinstance(rec.get("run_id"), int):
            out[rec["run_id"]] = rec
    return out


def parameter_columns(campaign: Campaign, values: dict[str, Any]) -> dict[str, Any]:
    """A run's varied values as scalar columns (see the module docstring)."""
    directions = {p.key for p in campaign.parameters if p.kind == "direction"}
    out: dict[str, Any] = {}
    for key, v in values.items():
        if isinstance(v, list) and v and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
            for i, x in enumerate(v):
                out[f"{key}[{i}]"] = float(x)
            if key in directions:
                out[f"{key}.magnitude"] = math.sqrt(sum(float(x) ** 2 for x in v))
        elif isinstance(v, (list, dict)):
            out[key] = json.dumps(v)
        else:
            out[key] = v
    return out


def parameter_names(campaign: Campaign, records: Iterable[dict[str, Any]]) -> list[str]:
    """The parameter columns of ``records``, in the campaign's key order."""
    names: list[str] = []
    for rec in records:
        for k in parameter_columns(campaign, rec.get("values", {})):
            if k not in names:
                names.append(k)
    return names


def table(campaign: Campaign, records: dict[int, dict[str, Any]]) -> pd.DataFrame:
    """The ``runs.parquet`` table of ``records`` (one row per run, sorted by run id)."""
    import pandas as pd

    metrics = [m.name for m in campaign.metrics]
    recs = [records[k] for k in sorted(records)]
    params = parameter_names(campaign, recs)
    rows = []
    for rec in recs:
        row: dict[str, Any] = {k: rec.get(k) for k in HEAD}
        cols = parameter_columns(campaign, rec.get("values", {}))
        row.update({k: cols.get(k) for k in params})
        row.update({m: (math.nan if rec.get("metrics", {}).get(m) is None else float(rec["metrics"][m])) for m in metrics})
        row.update({k: rec.get(k, "" if k != "attempts" else 1) for k in TAIL})
        rows.append(row)
    columns = [*HEAD, *params, *metrics, *TAIL]
    frame = pd.DataFrame(rows, columns=columns)
    for m in metrics:
        frame[m] = frame[m].astype("float64")
    for k in ("run_id", "draw", "seed", "attempts"):
        frame[k] = frame[k].astype("int64")
    frame["wall_time_s"] = frame["wall_time_s"].astype("float64")
    for k in ("status", "error", "first_error", "worker", "host", "started", "finished", "folder"):
        frame[k] = frame[k].fillna("").astype(str)
    for k in params:  # mixed choices (e.g. numbers and strings) are kept as text
        if frame[k].map(type).nunique() > 1 and not all(isinstance(x, (int, float)) for x in frame[k].dropna()):
            frame[k] = frame[k].astype(str)
    return frame


def write_table(folder: Path, campaign: Campaign, records: dict[int, dict[str, Any]]) -> Path:
    """Write ``runs.parquet`` and ``failed.json`` (the failed and timed-out runs with their errors)."""
    frame = table(campaign, records)
    path = folder / TABLE_FILE
    tmp = path.with_suffix(".parquet.part")
    frame.to_parquet(tmp, index=False)
    tmp.replace(path)
    failed = [{k: records[i].get(k) for k in ("run_id", "draw", "values", "status", "error", "first_error", "attempts",
                                                "worker", "host", "folder")}
              for i in sorted(records) if records[i].get("status") != "done"]  # fmt: skip
    (folder / FAILED_FILE).write_text(json.dumps(failed, indent=2) + "\n", encoding="utf-8")
    return path
