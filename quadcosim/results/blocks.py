"""A telemetry file read block by block, so that what reads it holds one block, never the flight.

A block is at most :data:`quadcosim.core.telemetry_table.READ_ROWS` rows of one Parquet row group
(the merge writes :data:`~quadcosim.core.telemetry_table.ROW_GROUP` rows per group), or fewer
when the reader asks for fewer (``block_rows``; the tests use it to cut a short flight into many
blocks). A row group is decoded a block at a time, so a reader's memory depends on neither the
flight's length nor the row group's size. Numeric columns come as float64 arrays,
text columns (``mode``) as object arrays of str (``""`` where a row has none).

:class:`Clock` summarises a file's time column in one pass over that column alone: row count,
first and last time [s], whether the spacing is uniform (every step bitwise equal, the test
:func:`numpy.gradient` makes) and a digest of the rows' microsecond keys, so two vehicles'
clocks can be compared without holding either.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from quadcosim.core.telemetry_table import READ_ROWS
from quadcosim.results.layout import ResultsError

__all__ = ["Block", "Clock", "iter_blocks", "vehicle_blocks", "clock_of", "Window"]

#: a block: column name → values of consecutive rows
Block = dict[str, np.ndarray]


def _file(path: str | Path):
    import pyarrow.parquet as pq

    try:
        return pq.ParquetFile(path)
    except (OSError, ValueError) as exc:
        raise ResultsError(f"cannot read telemetry file {path}: {exc}") from exc


def _numbers(arr) -> np.ndarray:
    """A pyarrow numeric array as NumPy: a view of its buffer when it has no nulls (nulls: NaN).

    ``Array.to_numpy`` would import pandas (a third of a second, some 30 MB)."""
    import pyarrow as pa

    if isinstance(arr, pa.ChunkedArray):
        arr = arr.combine_chunks()
    kind = _NUMPY_OF.get(str(arr.type))
    if kind is None or arr.null_count:
        return arr.to_numpy(zero_copy_only=False)
    size = np.dtype(kind).itemsize
    return np.frombuffer(arr.buffers()[1], dtype=kind, count=len(arr), offset=arr.offset * size)


#: pyarrow type → NumPy dtype of the arrays :func:`_numbers` views without a copy
_NUMPY_OF = {"double": "<f8", "float": "<f4", "int32": "<i4", "int64": "<i8", "int16": "<i2", "int8": "i1"}


def _values(col) -> np.ndarray:
    import pyarrow as pa

    from quadcosim.results.telemetry import is_text_type

    if not is_text_type(col.type):
        return _numbers(col).astype(np.float64, copy=False)
    if isinstance(col, pa.ChunkedArray):
        col = col.combine_chunks()
    if not pa.types.is_dictionary(col.type):
        return np.array(["" if v is None else v for v in col.to_pylist()], dtype=object)
    labels = np.array([*col.dictionary.to_pylist(), ""], dtype=object)
    idx = col.indices
    if not idx.null_count:
        return labels[_numbers(idx)]
    # null codes point at the last label, "" (``fill_null`` would import pandas)
    kind = _NUMPY_OF[str(idx.type)]
    codes = np.frombuffer(idx.buffers()[1], dtype=kind, count=len(idx), offset=idx.offset * np.dtype(kind).itemsize).copy()
    valid = np.unpackbits(np.frombuffer(idx.buffers()[0], dtype=np.uint8), bitorder="little")[idx.offset : idx.offset + len(idx)]
    codes[valid == 0] = len(labels) - 1
    return labels[codes]


def iter_blocks(path: str | Path, columns: Sequence[str], block_rows: int | None = None,
                t_from: float | None = None, groups: bool = False) -> Iterator[Block]:  # fmt: skip
    """The named columns of a Parquet telemetry file, one block after another, in row order.

    Parameters
    ----------
    path : the ``.parquet`` file
    columns : column names (each must be in the file)
    block_rows : at most this many rows per block (default :data:`~quadcosim.core.telemetry_table.READ_ROWS`)
    t_from : skip the row groups whose last time [s] is before this (read ``t`` among ``columns``
        to find where inside the first group kept it starts)
    groups : without ``block_rows``, one block per row group (for a reader whose result depends
        on where blocks start, such as the figure view; it then holds a row group of its columns)
    """
    pf = _file(path)
    names = list(dict.fromkeys(columns))
    missing = [c for c in names if c not in pf.schema_arrow.names]
    if missing:
        raise ResultsError(f"{path}: no column(s) {missing}")
    t_at = pf.schema_arrow.names.index("t") if t_from is not None else None
    step = max(int(block_rows), 1) if block_rows else None if groups else READ_ROWS
    for g in range(pf.num_row_groups):
        if t_at is not None:
            stats = pf.metadata.row_group(g).column(t_at).statistics
            if stats is not None and stats.has_min_max and float(stats.max) < t_from:
                continue
        # one group at a time, decoded ``step`` rows at a time: blocks never span two groups
        size = step or max(pf.metadata.row_group(g).num_rows, 1)
        batches = pf.iter_batches(batch_size=size, row_groups=[g], columns=names, use_threads=False)
        while True:
            try:
                batch = next(batches, None)
            except (OSError, ValueError) as exc:
                raise ResultsError(f"cannot read telemetry file {path}: {exc}") from exc
            if batch is None:
                break
            yield {n: _values(batch.column(n)) for n in names}


@dataclass(frozen=True)
class Clock:
    """A telemetry file's time column in brief (see the module docstring).

    Attributes
    ----------
    rows : row count
    t0, t1 : first and last time [s] (nan without rows)
    uniform : every step ``t[k+1] − t[k]`` is the same float
    digest : BLAKE2 digest of the rows' keys ``round(t · 1e6)`` (int64)
    median_step_us : median step of the keys clipped to ≥ 1 µs, as :func:`numpy.median` gives it
        (an int, the two middle steps' mean truncated); None with fewer than 2 rows
    """

    rows: int
    t0: float
    t1: float
    uniform: bool
    digest: bytes
    median_step_us: int | None

    def same_as(self, other: Clock) -> bool:
        """Whether two files have the same clock to the microsecond (the shared lockstep clock)."""
        return self.rows == other.rows and self.digest == other.digest


def clock_of(path: str | Path, block_rows: int | None = None) -> Clock:
    """The :class:`Clock` of a Parquet telemetry file (one pass over its ``t`` column)."""
    h = hashlib.blake2b(digest_size=16)
    rows, t0, t1 = 0, float("nan"), float("nan")
    step0: float | None = None
    uniform = True
    last_key: int | None = None
    steps: dict[int, int] = {}
    prev_t: float | None = None
    for block in iter_blocks(path, ["t"], block_rows):
        t = block["t"]
        if not t.size:
            continue
        if rows == 0:
            t0 = float(t[0])
        t1 = float(t[-1])
        rows += t.size
        keys = np.round(t * 1e6).astype(np.int64)
        h.update(keys.tobytes())
        tt = t if prev_t is None else np.concatenate(([prev_t], t))
        d = np.diff(tt)
        if d.size:
            if step0 is None:
                step0 = float(d[0])
            uniform = uniform and bool((d == step0).all())
        ts = np.maximum(np.round(t * 1e6).astype(np.int64), 1)
        kk = ts if last_key is None else np.concatenate(([last_key], ts))
        u, c = np.unique(np.diff(kk), return_counts=True)
        for a, b in zip(u.tolist(), c.tolist()):
            steps[a] = steps.get(a, 0) + b
        last_key, prev_t = int(ts[-1]), float(t[-1])
    return Clock(rows, t0, t1, uniform, h.digest(), _median(steps))


def _median(counts: dict[int, int]) -> int | None:
    """``int(numpy.median(values))`` of integer values given as value → count."""
    n = sum(counts.values())
    if n == 0:
        return None
    order = sorted(counts)
    lo_at, hi_at = (n - 1) // 2, n // 2
    lo = hi = None
    seen = 0
    for v in order:
        if lo is None and seen + counts[v] > lo_at:
            lo = v
        if seen + counts[v] > hi_at:
            hi = v
            break
        seen += counts[v]
    return int((lo + hi) / 2) if lo != hi else int(lo)


class Window:
    """Another vehicle's columns at a target's sample times, block by block, as
    :func:`quadcosim.results.metrics.resample` gives them over the whole flight.

    With ``same_clock`` (the two files share the clock, :meth:`Clock.same_as`) the rows are
    copied one to one; otherwise each value is interpolated linearly between the source rows
    around it (nan outside the source's span). The window keeps only the source rows around
    the target block asked for, so the values are those of the whole-flight interpolation,
    bit for bit: every target time is bracketed by the same two source rows.
    """

    def __init__(self, path: str | Path, columns: Sequence[str], same_clock: bool, block_rows: int | None = None) -> None:
        self.columns = list(columns)
        self.same_clock = same_clock
        self._blocks = iter_blocks(path, ["t", *[c for c in self.columns if c != "t"]], block_rows)
        self._buf: Block = {c: np.empty(0) for c in ["t", *self.columns]}
        self._done = False

    def _more(self) -> bool:
        if self._done:
            return False
        nxt = next(self._blocks, None)
        if nxt is None:
            self._done = True
            return False
        self._buf = {c: np.concatenate((self._buf[c], nxt[c])) for c in self._buf}
        return True

    def at(self, t: np.ndarray) -> np.ndarray:
        """(len(t), len(columns)) values at the target's next rows ``t`` (sorted) [their units]."""
        if self.same_clock:
            while len(self._buf["t"]) < len(t) and self._more():
                pass
            out = np.column_stack([self._buf[c][: len(t)] for c in self.columns]) if len(t) else np.empty((0, len(self.columns)))
            self._buf = {c: v[len(t) :] for c, v in self._buf.items()}
            return out.astype(float, copy=True)
        if not len(t):
            return np.empty((0, len(self.columns)))
        hi = float(t[-1])
        # the first source row after the block's last time brackets it as the whole flight does
        while (not len(self._buf["t"]) or self._buf["t"][-1] <= hi) and self._more():
            pass
        ts = self._buf["t"]
        if not len(ts):
            return np.full((len(t), len(self.columns)), np.nan)
        out = np.column_stack([np.interp(t, ts, self._buf[c], left=np.nan, right=np.nan) for c in self.columns])
        # keep the two rows before the next block's first time (t increases), drop the rest
        keep = max(int(np.searchsorted(ts, hi, side="right")) - 2, 0)
        self._buf = {c: v[keep:] for c, v in self._buf.items()}
        return out


def vehicle_blocks(vehicle, columns: Sequence[str] | None = None, block_rows: int | None = None) -> Iterator[Block]:
    """A vehicle's columns block by block (:func:`iter_blocks` of its Parquet file; a vehicle held
    in memory, e.g. read from CSV, is cut into blocks of ``block_rows`` rows, default one).

    ``columns``: numeric and text column names (default every numeric column and ``mode``);
    those the vehicle lacks are left out. Text columns come as object arrays of str.
    """
    from quadcosim.results.load import Columns

    data, text = vehicle.data, vehicle.text
    if columns is None:
        columns = [*data, *(["mode"] if "mode" in text else [])]
    names = [c for c in dict.fromkeys(["t", *columns]) if c in data or c in text]
    if isinstance(data, Columns) and (not any(c in text for c in names) or isinstance(text, Columns)):
        yield from iter_blocks(data.path, names, block_rows)
        return
    cols: Block = {}
    for c in names:
        cols[c] = np.asarray(data[c], dtype=np.float64) if c in data else np.array(list(text[c]), dtype=object)
    n = len(cols["t"])
    step = block_rows or max(n, 1)
    for lo in range(0, n, step):
        yield {c: v[lo : lo + step] for c, v in cols.items()}
