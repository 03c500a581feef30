"""Per-vehicle telemetry of a run: the gateway's and the controller's rows merged on simulation
time into one Parquet file, the units of every column, and reading a telemetry file back.

While a run flies, each vehicle's rows are spooled binary by the two processes that have
them (:mod:`quadcosim.core.spool`): the gateway's plant rows (``t``, every FMU output, the
applied rotor commands) and the controller's rows (``t``, the references, the controls, the
mode). :func:`merge_telemetry` joins the two spools on time into ``telemetry/<sysid>_<name>.parquet``
(:mod:`quadcosim.core.telemetry_table`: float64 columns, ``mode`` as dictionary strings, the unit
of every column in the file) and removes them, so no second copy stays behind.

The merge streams: it reads both spools in blocks of :data:`~quadcosim.core.telemetry_table.READ_ROWS`
rows, merges them block by block and gathers the merged rows into row groups of
:data:`~quadcosim.core.telemetry_table.ROW_GROUP` rows (:meth:`TableWriter.append`), so it holds
a few blocks and one row group whatever the flight's length. Both sides stamp rows with the same lockstep
clock, whose resolution is the MAVLink ``time_usec`` microsecond, so rows are matched on
``round(t · 1e6)``: exact on that clock, and immune to the last-bit differences between, e.g.,
``k · dt`` and ``time_usec / 1e6``.
"""

from __future__ import annotations

import csv
import json
import logging
import os
from concurrent.futures import ThreadPoolExecutor
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from quadcosim.core import spool
from quadcosim.core.telemetry_table import READ_ROWS, ROW_GROUP, TableWriter  # noqa: F401 (ROW_GROUP: part of this interface)
from quadcosim.core.units import UNKNOWN, unit_of
from quadcosim.results.layout import (
    APPLIED_PREFIX, PLANT_PART_SUFFIX, TELEMETRY_DIR, TELEMETRY_SUFFIX, UNITS_FILE, WORK_DIR, ResultsError,
    control_part_path, plant_part_path, telemetry_path, vehicle_stem,
)  # fmt: skip

log = logging.getLogger(__name__)

__all__ = [
    "MergeStats", "merge_telemetry", "merged_columns", "merge_run", "merge_leftovers", "spooled_vehicles", "read_telemetry", "read_columns", "row_count",
    "telemetry_columns", "is_text_type", "time_key", "unit_of", "write_units",
]  # fmt: skip


def time_key(t: float | np.ndarray) -> int | np.ndarray:
    """Join key of sample times ``t`` [s]: integer microseconds of the simulation clock."""
    if isinstance(t, np.ndarray):
        return np.rint(t * 1e6).astype(np.int64)
    return int(round(t * 1e6))


# --------------------------------------------------------------------------------------------
# merge


@dataclass(frozen=True)
class MergeStats:
    """What the merge did.

    Attributes
    ----------
    rows : rows written
    unmatched_plant : plant rows with no control row at the same time (control cells empty)
    unmatched_control : control rows with no plant row at the same time (dropped)
    bad_rows : rows dropped because their time was not a finite number
    duplicates : rows dropped because their time did not come after the previous row's
    """

    rows: int
    unmatched_plant: int
    unmatched_control: int
    bad_rows: int
    duplicates: int


def merged_columns(plant_columns: Sequence[str], control_columns: Sequence[str] | None) -> list[str]:
    """Column order of a merged telemetry file.

    ``t``, the plant's outputs (FMU names, in the plant rows' order), the controller's columns
    (references, ``U1..U4``, ``omega_cmd_j``, then any others such as ``mode``), and last the
    plant's applied rotor commands renamed ``omega_applied_j``.
    """
    control_cols = list((control_columns or [])[1:])
    plant_cols = list(plant_columns[1:])
    applied = [c for c in plant_cols if c.startswith("omega_cmd_")]
    outputs = [c for c in plant_cols if not c.startswith("omega_cmd_")]
    clash = sorted(set(outputs) & set(control_cols))
    if clash:
        raise ResultsError(f"plant and control rows both have columns {clash}; a column may come from one side only")
    return ["t", *outputs, *control_cols, *(APPLIED_PREFIX + c[len("omega_cmd_"):] for c in applied)]


class _Stream:
    """One side's rows, block by block, with times kept strictly increasing (the rest dropped)."""

    def __init__(self, sp: spool.Spool, rows: int = READ_ROWS) -> None:
        self._blocks = sp.blocks(rows)
        self._last = np.iinfo(np.int64).min
        self.bad = self.duplicates = 0

    def next(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The next block and its time keys, or None at the end."""
        for block in self._blocks:
            t = block[:, 0]
            finite = np.isfinite(t)
            bad = len(t) - int(np.count_nonzero(finite))
            if bad:  # copies only when rows go
                self.bad += bad
                block = block[finite]
            keys = time_key(block[:, 0])
            # keep a row only if its time is after every earlier row's
            running = np.maximum.accumulate(np.concatenate(([self._last], keys)))[:-1]
            keep = keys > running
            kept = int(np.count_nonzero(keep))
            self.duplicates += len(keep) - kept
            if not kept:
                continue
            if kept < len(keep):
                block, keys = block[keep], keys[keep]
            self._last = int(keys[-1])
            return block, keys
        return None


def _merged_blocks(plant: spool.Spool, control: spool.Spool | None, counts: dict[str, int],
                   rows: int = READ_ROWS) -> Iterator[np.ndarray]:  # fmt: skip
    """Merged rows, one block per block of ``rows`` plant rows (see :func:`merge_telemetry`); the
    control rows held are those up to the plant block's last time (on the shared clock, about
    a block of them)."""
    p_cols = plant.columns[1:]
    out_idx = [i + 1 for i, c in enumerate(p_cols) if not c.startswith("omega_cmd_")]
    app_idx = [i + 1 for i, c in enumerate(p_cols) if c.startswith("omega_cmd_")]
    n_control = control.width - 1 if control is not None else 0
    ps = _Stream(plant, rows)
    cs = _Stream(control, rows) if control is not None else None
    c_rows = np.empty((0, control.width if control is not None else 1))
    c_keys = np.empty(0, dtype=np.int64)
    c_done = cs is None
    while (got := ps.next()) is not None:
        block, keys = got
        # control rows up to this block's last time
        while not c_done and (len(c_keys) == 0 or c_keys[-1] < keys[-1]):
            more = cs.next()
            if more is None:
                c_done = True
                break
            c_rows = np.concatenate((c_rows, more[0]))
            c_keys = np.concatenate((c_keys, more[1]))
        merged = np.empty((len(block), 1 + len(out_idx) + n_control + len(app_idx)))
        merged[:, 0] = block[:, 0]
        merged[:, 1 : 1 + len(out_idx)] = block[:, out_idx]
        merged[:, 1 + len(out_idx) + n_control :] = block[:, app_idx]
        if n_control:
            at = np.searchsorted(c_keys, keys)
            hit = at < len(c_keys)
            hit[hit] = c_keys[at[hit]] == keys[hit]
            ctrl = np.full((len(block), n_control), np.nan)
            ctrl[hit] = c_rows[at[hit], 1:]
            merged[:, 1 + len(out_idx) : 1 + len(out_idx) + n_control] = ctrl
            counts["unmatched_plant"] += int(np.count_nonzero(~hit))
            used = np.count_nonzero(hit)
            # control rows at or before this block's end are done with: matched or not
            done = int(np.searchsorted(c_keys, keys[-1], side="right"))
            counts["unmatched_control"] += done - int(used)
            c_rows, c_keys = c_rows[done:], c_keys[done:]
        counts["rows"] += len(block)
        yield merged
    if cs is not None:
        # control rows after the last plant row
        counts["unmatched_control"] += len(c_keys)
        while (more := cs.next()) is not None:
            counts["unmatched_control"] += len(more[1])
        counts["bad_rows"] += cs.bad
        counts["duplicates"] += cs.duplicates
    counts["bad_rows"] += ps.bad
    counts["duplicates"] += ps.duplicates


def merge_telemetry(plant_spool: str | Path, control_spool: str | Path | None, out: str | Path,
                    metadata: dict[str, str] | None = None, block_rows: int = READ_ROWS) -> MergeStats:  # fmt: skip
    """Join a vehicle's plant and control spools on time into its Parquet telemetry file.

    Parameters
    ----------
    plant_spool : path
        The gateway's rows: ``t`` [s], every FMU output, then the applied ``omega_cmd_1..4`` [rad/s].
    control_spool : path or None
        The controller's rows: ``t`` [s], the references tracked, ``U1..U4``, ``omega_cmd_1..4``,
        and a ``mode`` column. ``None`` (or a missing file) for a vehicle with no control log:
        its control columns are then absent.
    out : path
        The ``.parquet`` file written (see :func:`merged_columns` for its columns).
    metadata : dict, optional
        Added to the file's metadata (e.g. ``{"vehicle": "leader"}``).
    block_rows : int
        Rows read and merged at a time (the file is the same for any value: its row groups
        are always :data:`~quadcosim.core.telemetry_table.ROW_GROUP` rows).

    Returns
    -------
    MergeStats

    One output row per plant row, in time order; rows are matched on integer microseconds of
    ``t`` (see the module docstring). Plant rows without a control row get empty control cells
    (``NaN``, no mode); control rows without a plant row are dropped. A row whose time does not
    come after the one before (a repeat) is dropped. The spools are removed once the file is
    complete; the file's bytes depend only on the rows.
    """
    plant = spool.open_spool(plant_spool)
    control = None
    if control_spool is not None and Path(control_spool).exists():
        control = spool.open_spool(control_spool)
    elif control_spool is not None:
        log.info("%s does not exist; telemetry gets plant columns only", control_spool)
    columns = merged_columns(plant.columns, control.columns if control is not None else None)
    labels = {}
    if control is not None:
        # control column k (k >= 1, after its t) follows t and the plant's outputs
        n_outputs = sum(1 for c in plant.columns[1:] if not c.startswith("omega_cmd_"))
        labels = {n_outputs + k: v for k, v in control.labels.items()}
    counts = dict.fromkeys(("rows", "unmatched_plant", "unmatched_control", "bad_rows", "duplicates"), 0)
    with TableWriter(out, columns, labels, metadata) as writer:
        for block in _merged_blocks(plant, control, counts, block_rows):
            writer.append(block)
    stats = MergeStats(**counts)
    for path in (plant_spool, control_spool):
        if path is not None:
            Path(path).unlink(missing_ok=True)
    if stats.unmatched_plant or stats.unmatched_control:
        log.info("%s: %d plant row(s) without control, %d control row(s) without plant",
                 out, stats.unmatched_plant, stats.unmatched_control)  # fmt: skip
    if stats.bad_rows or stats.duplicates:
        log.warning("%s: dropped %d row(s) without a finite time and %d repeating an earlier time",
                    out, stats.bad_rows, stats.duplicates)  # fmt: skip
    return stats


def merge_run(folder: str | Path, vehicles: Sequence[tuple[int, str]]) -> dict[str, MergeStats]:
    """Merge every vehicle's spools of a run folder into ``telemetry/`` and write ``units.json``.

    Parameters
    ----------
    folder : run folder
    vehicles : (sysid, name) of every vehicle the run flew

    Returns
    -------
    dict
        ``<sysid>_<name>`` → :class:`MergeStats`. A vehicle without plant rows is skipped with a
        warning (e.g. a run stopped before it flew); a vehicle already merged is left as it is.
    """
    folder = Path(folder)
    jobs = []
    for sysid, name in sorted(vehicles):
        plant = plant_part_path(folder, sysid, name)
        out = telemetry_path(folder, sysid, name)
        if not plant.exists():
            if not out.exists():
                log.warning("no plant rows for vehicle %s (%s); it has no telemetry", name, plant)
            continue
        jobs.append((sysid, name, plant, out))

    def merge(job: tuple[int, str, Path, Path]) -> MergeStats:
        sysid, name, plant, out = job
        try:
            return merge_telemetry(plant, control_part_path(folder, sysid, name), out, {"sysid": str(sysid), "vehicle": name})
        except (ValueError, OSError) as exc:
            raise ResultsError(f"cannot merge the telemetry of {name}: {exc}") from exc

    # one vehicle per thread: Parquet's encoding and compression run outside the GIL
    with ThreadPoolExecutor(max_workers=max(1, min(len(jobs), os.cpu_count() or 1))) as pool:
        done = list(pool.map(merge, jobs))
    stats = {vehicle_stem(sysid, name): s for (sysid, name, _, _), s in zip(jobs, done)}
    write_units(folder / TELEMETRY_DIR)
    return stats


def spooled_vehicles(folder: str | Path) -> list[tuple[int, str]]:
    """(sysid, name) of every vehicle whose plant spool is still in the run's work folder."""
    out = []
    for p in (Path(folder) / WORK_DIR).glob("*" + PLANT_PART_SUFFIX):
        sysid, _, name = p.name[: -len(PLANT_PART_SUFFIX)].partition("_")
        if sysid.isdigit() and name:
            out.append((int(sysid), name))
    return sorted(out)


def merge_leftovers(folder: str | Path) -> dict[str, MergeStats]:
    """Merge the spools a killed run left in its work folder (nothing if there are none)."""
    vehicles = spooled_vehicles(folder)
    return merge_run(folder, vehicles) if vehicles else {}


# --------------------------------------------------------------------------------------------
# units


def telemetry_columns(path: str | Path) -> list[str]:
    """The column names of one telemetry file (Parquet, or CSV of an export)."""
    path = Path(path)
    if path.suffix == ".csv":
        with path.open(encoding="utf-8", newline="") as f:
            return [h.strip() for h in next(csv.reader(f), [])]
    import pyarrow.parquet as pq

    try:
        return list(pq.read_schema(path).names)
    except (OSError, ValueError) as exc:
        raise ResultsError(f"cannot read telemetry file {path}: {exc}") from exc


def write_units(telemetry_dir: str | Path) -> Path:
    """Write ``units.json`` (column → unit) for every column of the telemetry files in ``telemetry_dir``.

    Keys are sorted so the file is the same on every run.
    """
    telemetry_dir = Path(telemetry_dir)
    names: set[str] = set()
    for path in sorted(telemetry_dir.glob("*" + TELEMETRY_SUFFIX)):
        names.update(telemetry_columns(path))
    units = {n: unit_of(n) for n in sorted(names)}
    unknown = [n for n, u in units.items() if u == UNKNOWN]
    if unknown:
        log.warning("no unit known for telemetry column(s) %s; units.json says '?'", unknown)
    path = telemetry_dir / UNITS_FILE
    path.write_text(json.dumps(units, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    return path


# --------------------------------------------------------------------------------------------
# reading back


def row_count(path: str | Path) -> int:
    """Rows of a Parquet telemetry file (from its footer, nothing else read)."""
    import pyarrow.parquet as pq

    try:
        return int(pq.ParquetFile(path).metadata.num_rows)
    except (OSError, ValueError) as exc:
        raise ResultsError(f"cannot read telemetry file {path}: {exc}") from exc


def read_columns(path: str | Path, columns: Sequence[str]) -> dict[str, np.ndarray | tuple[str, ...]]:
    """Read the named columns of a Parquet telemetry file: numbers as float64 arrays, text as
    tuples of str (``""`` where a row has none)."""
    import pyarrow.parquet as pq

    try:
        table = pq.read_table(path, columns=list(columns))
    except (OSError, ValueError) as exc:
        raise ResultsError(f"cannot read telemetry file {path}: {exc}") from exc
    out: dict[str, np.ndarray | tuple[str, ...]] = {}
    for name in columns:
        col = table.column(name)
        if is_text_type(col.type):
            out[name] = _texts(col)
        else:
            out[name] = col.to_numpy().astype(np.float64, copy=False)
    return out


def _texts(col) -> tuple[str, ...]:
    """A text column's values ("" for none); a dictionary column through its codes, not row by row."""
    import pyarrow as pa

    if not pa.types.is_dictionary(col.type):
        return tuple("" if v is None else v for v in col.to_pylist())
    col = col.combine_chunks() if isinstance(col, pa.ChunkedArray) else col
    labels = np.array([*col.dictionary.to_pylist(), ""], dtype=object)
    codes = col.indices.fill_null(len(labels) - 1).to_numpy(zero_copy_only=False)
    return tuple(labels[codes].tolist())


def is_text_type(kind) -> bool:
    """Whether a pyarrow type holds text (a dictionary or string column, such as ``mode``)."""
    import pyarrow as pa

    return pa.types.is_dictionary(kind) or pa.types.is_string(kind) or pa.types.is_large_string(kind)


def read_telemetry(path: str | Path) -> tuple[dict[str, np.ndarray], dict[str, tuple[str, ...]]]:
    """Read one telemetry file whole into numeric columns (float arrays) and text columns.

    Parquet (a run's ``telemetry/``), or CSV (``quadcosim export --format csv``).
    """
    path = Path(path)
    data: dict[str, np.ndarray] = {}
    text: dict[str, tuple[str, ...]] = {}
    if path.suffix == ".csv":
        with path.open(encoding="utf-8", newline="") as f:
            reader = csv.reader(f)
            header = next(reader, None)
            if not header:
                raise ResultsError(f"{path} is empty: a telemetry file starts with a header row")
            rows = [r for r in reader if len(r) == len(header)]
        for j, name in enumerate(header):
            cells = [r[j] for r in rows]
            try:
                data[name] = np.array([float(c) if c else np.nan for c in cells], dtype=float)
            except ValueError:
                text[name] = tuple(cells)
    else:
        for name, values in read_columns(path, telemetry_columns(path)).items():
            if isinstance(values, tuple):
                text[name] = values
            else:
                data[name] = values
    if "t" not in data:
        raise ResultsError(f"{path}: no numeric 't' column (simulation time [s])")
    return data, text
