"""Per-vehicle telemetry of a run: the plant and control CSVs merged on simulation time, units
of every column, and reading a telemetry file back.

The merge joins the plant and control CSVs on simulation time. Both sides stamp rows with the
same lockstep clock, whose resolution is the MAVLink ``time_usec`` microsecond, so rows are matched
on ``round(t · 1e6)``: exact on that clock, and immune to the last-bit differences between, e.g.,
``k · dt`` and ``time_usec / 1e6``.
"""

from __future__ import annotations

import csv
import io
import json
import logging
import re
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from quadcosim.results.layout import APPLIED_PREFIX, CONTROL_COLUMNS, PLANT_OUTPUTS, RAW_DIR, TELEMETRY_DIR, UNITS_FILE, ResultsError, raw_control_path, raw_plant_path, telemetry_path, vehicle_stem

log = logging.getLogger(__name__)

_UNITS: dict[str, str] = {
    "t": "s",
    "x": "m", "y": "m", "z": "m",
    "vx": "m/s", "vy": "m/s", "vz": "m/s",
    "phi": "rad", "theta": "rad", "psi": "rad",
    "p": "rad/s", "q": "rad/s", "r": "rad/s",
    "qw": "1", "qx": "1", "qy": "1", "qz": "1",
    "acc_x": "m/s^2", "acc_y": "m/s^2", "acc_z": "m/s^2",
    "on_ground": "1 (boolean)",
    "U1": "N", "U2": "N", "U3": "N", "U4": "N*m",
    "f_ext_x": "N", "f_ext_y": "N", "f_ext_z": "N",
    "tau_ext_x": "N*m", "tau_ext_y": "N*m", "tau_ext_z": "N*m",
    "wind_x": "m/s", "wind_y": "m/s", "wind_z": "m/s",
    "mode": "text",
}

_UNIT_PATTERNS: tuple[tuple[re.Pattern[str], str], ...] = (
    (re.compile(r"^omega(_cmd|_applied)?_\d+$"), "rad/s"),
    (re.compile(r"^(x|y|z)_ref$"), "m"),
    (re.compile(r"^v(x|y|z)_ref$"), "m/s"),
    (re.compile(r"^(phi|theta|psi)_ref$"), "rad"),
    (re.compile(r"^(x|y|z)_est$"), "m"),
    (re.compile(r"^v(x|y|z)_est$"), "m/s"),
    (re.compile(r"^(phi|theta|psi)_est$"), "rad"),
)

# --------------------------------------------------------------------------------------------
# deterministic number formatting


def format_value(token: str) -> str:
    """Canonical text of one CSV cell: full precision, the same on every run.

    Integers stay integers, other numbers become the shortest text that reads back to the same
    IEEE double (``repr``), booleans become ``1``/``0``, empty cells ``nan``; other text is kept.
    """
    tok = token.strip()
    try:
        value = float(tok)
    except ValueError:
        low = tok.lower()
        if tok == "":
            return "nan"
        if low == "true":
            return "1"
        if low == "false":
            return "0"
        return tok
    if tok.isdigit() or (tok[:1] in "+-" and tok[1:].isdigit()):
        return str(int(tok))
    return repr(value)


def time_key(t: float) -> int:
    """Join key of a sample time ``t`` [s]: integer microseconds of the simulation clock."""
    return int(round(t * 1e6))


# --------------------------------------------------------------------------------------------
# merge


@dataclass(frozen=True)
class MergeStats:
    """What the merge did.

    Attributes
    ----------
    rows : rows written
    unmatched_plant : plant rows with no control row at the same time (control cells ``nan``)
    unmatched_control : control rows with no plant row at the same time (dropped)
    bad_rows : malformed rows dropped (wrong cell count, unreadable time; e.g. a file cut by Ctrl-C)
    duplicates : rows dropped because an earlier row had the same time
    """

    rows: int
    unmatched_plant: int
    unmatched_control: int
    bad_rows: int
    duplicates: int


def _read_table(path: Path) -> tuple[list[str], dict[int, list[str]], list[int], int, int]:
    """Header, rows by time key, keys in file order, bad row count, duplicate count."""
    try:
        with path.open(encoding="utf-8", newline="") as f:
            text = f.read()
    except OSError as exc:
        raise ResultsError(f"cannot read telemetry file {path}: {exc}") from exc
    reader = csv.reader(io.StringIO(text))
    try:
        header = [h.strip() for h in next(reader)]
    except StopIteration:
        raise ResultsError(f"{path} is empty: it needs a header row starting with 't'") from None
    if not header or header[0] != "t":
        raise ResultsError(f"{path}: first column must be 't' (simulation time [s]), got {header[:1]}")
    if len(set(header)) != len(header):
        dup = sorted({h for h in header if header.count(h) > 1})
        raise ResultsError(f"{path}: duplicate column names {dup}; every column needs its own name")
    rows: dict[int, list[str]] = {}
    order: list[int] = []
    bad = dups = 0
    for row in reader:
        if not row:
            continue
        if len(row) != len(header):
            bad += 1
            continue
        try:
            t = float(row[0])
        except ValueError:
            bad += 1
            continue
        if not math.isfinite(t):
            bad += 1
            continue
        key = time_key(t)
        if key in rows:
            dups += 1
            continue
        rows[key] = [format_value(c) for c in row]
        order.append(key)
    if bad:
        log.warning("%s: dropped %d malformed row(s)", path, bad)
    if dups:
        log.warning("%s: dropped %d row(s) repeating an earlier time", path, dups)
    return header, rows, order, bad, dups


def merged_columns(plant_header: Sequence[str], control_header: Sequence[str] | None) -> list[str]:
    """Column order of a merged telemetry file.

    ``t``, the plant's outputs (FMU names, in the plant file's order), the controller's columns
    (references, ``U1..U4``, ``omega_cmd_j``, then any others such as ``mode``), and last the
    plant's applied rotor commands renamed ``omega_applied_j``.
    """
    control_cols = [c for c in (control_header or [])[1:]]
    plant_cols = list(plant_header[1:])
    applied = [c for c in plant_cols if c.startswith("omega_cmd_")]
    outputs = [c for c in plant_cols if not c.startswith("omega_cmd_")]
    clash = sorted(set(outputs) & set(control_cols))
    if clash:
        raise ResultsError(
            f"plant and control CSVs both have columns {clash}; a column may come from one side only"
        )
    return ["t", *outputs, *control_cols, *(APPLIED_PREFIX + c[len("omega_cmd_"):] for c in applied)]


def merge_telemetry(plant_csv: str | Path, control_csv: str | Path | None, out_csv: str | Path) -> MergeStats:
    """Join a vehicle's plant CSV and control CSV on time into its telemetry file.

    Parameters
    ----------
    plant_csv : path
        The gateway's file: ``t`` [s], every FMU output, then the applied ``omega_cmd_1..4`` [rad/s].
    control_csv : path or None
        The controller's file: ``t`` [s], the references tracked, ``U1..U4``, ``omega_cmd_1..4``,
        and optionally a ``mode`` column. ``None`` (or a missing file) for a vehicle with no
        control log: its control columns are then absent.
    out_csv : path
        Where the merged file goes (see :func:`merged_columns` for its columns).

    Returns
    -------
    MergeStats

    Notes
    -----
    A raw file whose writer was killed before it closed is first written from its spool
    (:func:`quadcosim.core.spool.recover`). One output row per plant row, in time order; rows are matched on integer microseconds of
    ``t`` (see the module docstring). Plant rows without a control row get ``nan`` control cells;
    control rows without a plant row are dropped. Numbers are rewritten canonically
    (:func:`format_value`), so merging the same inputs twice gives byte-identical files.
    """
    from quadcosim.core import spool

    # a process killed mid-run leaves its rows in a binary spool, not yet in its CSV
    for path in (plant_csv, control_csv):
        if path is not None and spool.recover(path):
            log.info("%s: written from the spool its writer left", path)
    p_header, p_rows, p_order, p_bad, p_dup = _read_table(Path(plant_csv))
    c_header: list[str] | None = None
    c_rows: dict[int, list[str]] = {}
    c_bad = c_dup = 0
    if control_csv is not None and Path(control_csv).exists():
        c_header, c_rows, _, c_bad, c_dup = _read_table(Path(control_csv))
    elif control_csv is not None:
        log.info("control CSV %s does not exist; telemetry gets plant columns only", control_csv)
    columns = merged_columns(p_header, c_header)

    p_cols = p_header[1:]
    p_out_idx = [i + 1 for i, c in enumerate(p_cols) if not c.startswith("omega_cmd_")]
    p_app_idx = [i + 1 for i, c in enumerate(p_cols) if c.startswith("omega_cmd_")]
    n_control = len(c_header) - 1 if c_header else 0
    blank = ["nan"] * n_control

    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(columns)
    unmatched_plant = 0
    for key in sorted(p_order):
        prow = p_rows[key]
        crow = c_rows.get(key)
        if crow is None:
            if c_header is not None:
                unmatched_plant += 1
            control_cells = blank
        else:
            control_cells = crow[1:]
        writer.writerow([prow[0], *(prow[i] for i in p_out_idx), *control_cells, *(prow[i] for i in p_app_idx)])
    unmatched_control = len(set(c_rows) - set(p_rows))
    out_path = Path(out_csv)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    with out_path.open("w", encoding="utf-8", newline="") as f:
        f.write(out.getvalue())
    if unmatched_plant or unmatched_control:
        log.info(
            "%s: %d plant row(s) without control, %d control row(s) without plant",
            out_path, unmatched_plant, unmatched_control,
        )
    return MergeStats(
        rows=len(p_order),
        unmatched_plant=unmatched_plant,
        unmatched_control=unmatched_control,
        bad_rows=p_bad + c_bad,
        duplicates=p_dup + c_dup,
    )


def unit_of(column: str) -> str:
    """Unit of a telemetry column (SI; ``1`` dimensionless; ``?`` for a column this module does not know)."""
    if column in _UNITS:
        return _UNITS[column]
    for pattern, unit in _UNIT_PATTERNS:
        if pattern.match(column):
            return unit
    return "?"


def write_units(telemetry_dir: str | Path, columns: Iterable[str] | None = None) -> Path:
    """Write ``units.json`` (column → unit) for every column of the telemetry files in ``telemetry_dir``.

    ``columns`` adds names not (yet) in any file. Keys are sorted so the file is the same on every run.
    """
    telemetry_dir = Path(telemetry_dir)
    names: set[str] = set(columns or ())
    for csv_path in sorted(telemetry_dir.glob("*.csv")):
        with csv_path.open(encoding="utf-8", newline="") as f:
            names.update(h.strip() for h in next(csv.reader(f), []))
    units = {n: unit_of(n) for n in sorted(names)}
    unknown = [n for n, u in units.items() if u == "?"]
    if unknown:
        log.warning("no unit known for telemetry column(s) %s; units.json says '?'", unknown)
    path = telemetry_dir / UNITS_FILE
    path.write_text(json.dumps(units, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    return path


def read_telemetry(path: str | Path) -> tuple[dict[str, np.ndarray], dict[str, tuple[str, ...]]]:
    """Read one telemetry CSV into numeric columns (float arrays) and text columns."""
    path = Path(path)
    with path.open(encoding="utf-8", newline="") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        if not header:
            raise ResultsError(f"{path} is empty: a telemetry file starts with a header row")
        rows = [r for r in reader if len(r) == len(header)]
    data: dict[str, np.ndarray] = {}
    text: dict[str, tuple[str, ...]] = {}
    for j, name in enumerate(header):
        cells = [r[j] for r in rows]
        try:
            data[name] = np.array([float(c) for c in cells], dtype=float)
        except ValueError:
            text[name] = tuple(cells)
    if "t" not in data:
        raise ResultsError(f"{path}: no numeric 't' column (simulation time [s])")
    return data, text


#: A vehicle to merge: (sysid, name), or (sysid, name, plant_csv, control_csv or None) when its
#: raw files are not at :func:`raw_plant_path` / :func:`raw_control_path`.
VehicleSource = tuple[int, str] | tuple[int, str, "str | Path", "str | Path | None"]


def merge_run(folder: str | Path, vehicles: Sequence[VehicleSource] | None = None) -> dict[str, MergeStats]:
    """Merge every vehicle's raw plant/control CSVs of a run folder and write ``units.json``.

    Raw files whose writer was killed before it closed are first written from their spools
    (:func:`quadcosim.core.spool.recover`).

    Parameters
    ----------
    folder : run folder
    vehicles : sequence of :data:`VehicleSource`
        By default every ``raw/<sysid>_<name>.plant.csv`` found, with its ``.control.csv``.

    Returns
    -------
    dict
        ``<sysid>_<name>`` → :class:`MergeStats`. A vehicle without a plant CSV is skipped with a
        warning (e.g. a run stopped before it flew).
    """
    from quadcosim.core import spool

    folder = Path(folder)
    # a process killed mid-run leaves its rows in a binary spool, not yet in its CSV
    for left in sorted((folder / RAW_DIR).glob("*.csv" + spool.SUFFIX)):
        spool.recover(left.with_name(left.name[: -len(spool.SUFFIX)]))
        log.info("%s: written from the spool its writer left", left.name[: -len(spool.SUFFIX)])
    # half-written CSVs of a writer killed while it turned its spool into text (the spool was
    # kept until the CSV was complete, and has just been recovered above)
    for stale in sorted((folder / RAW_DIR).glob("*.csv.tmp*")):
        stale.unlink()
    sources: list[tuple[int, str, Path, Path | None]] = []
    if vehicles is None:
        for p in sorted((folder / RAW_DIR).glob("*.plant.csv")):
            stem = p.name[: -len(".plant.csv")]
            sysid, _, name = stem.partition("_")
            if sysid.isdigit() and name:
                sources.append((int(sysid), name, p, raw_control_path(folder, int(sysid), name)))
    else:
        for entry in vehicles:
            if len(entry) == 2:
                sysid, name = entry  # type: ignore[misc]
                sources.append((sysid, name, raw_plant_path(folder, sysid, name), raw_control_path(folder, sysid, name)))
            elif len(entry) == 4:
                sysid, name, plant, control = entry  # type: ignore[misc]
                sources.append((sysid, name, Path(plant), Path(control) if control is not None else None))
            else:
                raise ValueError(f"vehicles entry {entry!r}: give (sysid, name) or (sysid, name, plant_csv, control_csv)")
    stats: dict[str, MergeStats] = {}
    for sysid, name, plant, control in sorted(sources, key=lambda s: (s[0], s[1])):
        if not plant.exists():
            log.warning("no plant CSV for vehicle %s (%s); it has no telemetry", name, plant)
            continue
        stats[vehicle_stem(sysid, name)] = merge_telemetry(plant, control, telemetry_path(folder, sysid, name))
    write_units(folder / TELEMETRY_DIR, ["t", *PLANT_OUTPUTS, *CONTROL_COLUMNS])
    return stats
