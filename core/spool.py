"""Telemetry rows kept binary while a run flies, and turned into a table file when it ends.

Writing a row of floats as text costs about 0.4 µs per number, which is a large share of a
lockstep step (a plant row of 31 numbers costs more than the plant step itself), and even a
columnar writer wants whole blocks. A :class:`RowSpool` therefore appends each row's float64
values to a binary *spool* file and writes the table only in :meth:`RowSpool.close`, after the
flight, in the format the target's suffix names: ``.parquet`` (see
:mod:`quadcosim.core.telemetry_table`), ``.csv``, or ``.spool`` (the spool itself is the
output, e.g. for the results merge, which reads spools directly). The spool of ``data.parquet``
is ``data.parquet.spool``.

A process killed before it closes leaves its spool behind; :func:`recover` turns it into the
table later (the results merge does so). What the spool has accepted is on disk within
:data:`FLUSH_PERIOD` of wall time (or one block, whichever comes first), so a killed writer
loses at most that.

Spool layout: one line of JSON (``header``: the column names joined by commas, ``width``:
numbers per row, ``labels``: for a column that holds text, its values, stored as their index),
then rows of ``width`` little-endian float64. :func:`open_spool` reads it block by block, so
its size never has to fit in memory.
"""

from __future__ import annotations

import json
import logging
import math
import os
import sys
import time
from array import array
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import BinaryIO

import numpy as np

log = logging.getLogger(__name__)

SUFFIX = ".spool"
#: rows formatted per write when a spool becomes its CSV
_FORMAT_CHUNK = 2048
#: longest wall time [s] complete rows wait in memory before they are written to the spool
FLUSH_PERIOD = 0.5
#: rows between two looks at the clock (reading it per row would cost more than the row)
_CLOCK_EVERY = 64


def spool_path(target: str | Path) -> Path:
    """Where the spool of the table file ``target`` lives (a ``.spool`` target is its own spool)."""
    p = Path(target)
    return p if p.suffix == SUFFIX else p.with_name(p.name + SUFFIX)


class RowSpool:
    """One telemetry table written through a binary spool.

    Parameters
    ----------
    target : path-like
        The table written at :meth:`close` (its folder is created): ``.parquet``, ``.csv``, or
        ``.spool`` to keep the spool itself.
    columns : sequence of str
        The columns' names; every row has one value per column.
    labels : mapping column index -> sequence of str, optional
        Columns holding text: the row gives the index of its text in this list (as a number),
        see :meth:`label_index`.
    block_rows : int
        Rows held in memory before one write to the spool.

    A row is added as numbers in column order, in one or more pieces: :meth:`add` (floats)
    and :meth:`add_array` (a float64 array); a row is complete when ``width`` numbers are in.
    """

    def __init__(self, target: str | Path, columns: Sequence[str], labels: Mapping[int, Sequence[str]] | None = None,
                 block_rows: int = 512) -> None:  # fmt: skip
        if block_rows < 1:
            raise ValueError(f"block_rows must be >= 1, got {block_rows!r}")
        if Path(target).suffix not in FORMATS:
            raise ValueError(f"{target}: a telemetry file ends in one of {sorted(FORMATS)}")
        self.target = Path(target)
        self.target.parent.mkdir(parents=True, exist_ok=True)
        self.columns = tuple(columns)
        self.width = len(self.columns)
        self.labels: dict[int, list[str]] = {int(k): list(v) for k, v in (labels or {}).items()}
        for k in self.labels:
            if not 0 <= k < self.width:
                raise ValueError(f"labels: column {k} is not one of the {self.width} columns")
        self._index = {k: {text: float(i) for i, text in enumerate(v)} for k, v in self.labels.items()}
        self._buf = array("d")
        self._block_len = block_rows * self.width
        self._spool_path = spool_path(self.target)
        self._spool: BinaryIO | None = open(self._spool_path, "wb")  # noqa: SIM115 (closed in close())
        head = {"header": ",".join(self.columns), "width": self.width, "labels": {str(k): v for k, v in self.labels.items()}}
        self._spool.write(json.dumps(head).encode("utf-8") + b"\n")
        self._spool.flush()
        self._written = 0
        self._clock_len = _CLOCK_EVERY * self.width  # buffer length at the next look at the clock
        # the first look at the clock starts the period: the time before the first rows (a
        # process starting, waiting for its peer) does not count
        self._flush_at: float | None = None

    @property
    def rows(self) -> int:
        """Complete rows added so far."""
        return (self._written + len(self._buf)) // self.width

    def label_index(self, column: int, text: str) -> float:
        """The number that stands for ``text`` in text column ``column``.

        Raises
        ------
        ValueError
            ``text`` is not one of the column's labels (they are fixed when the spool is made,
            so that a spool left by a killed process can still be read).
        """
        try:
            return self._index[column][text]
        except KeyError:
            raise ValueError(f"{self.target}: column {self.columns[column]!r} takes {self.labels.get(column)}, not {text!r}") from None

    def add(self, values: Sequence[float]) -> None:
        """Add numbers (floats) to the row being built; a full block goes to the spool."""
        buf = self._buf
        buf.extend(values)
        n = len(buf)
        if n >= self._block_len:
            self.write_block()
        elif n >= self._clock_len:
            now = time.monotonic()
            if self._flush_at is None:
                self._flush_at = now + FLUSH_PERIOD
            if now >= self._flush_at:
                self.write_block()
            else:
                self._clock_len = n + _CLOCK_EVERY * self.width

    def add_array(self, values: np.ndarray) -> None:
        """Add a contiguous float64 array's numbers to the row being built."""
        self._buf.frombytes(values.tobytes())

    def write_block(self) -> None:
        """Hand the complete rows held to the spool file."""
        if self._spool is None:
            return
        buf = self._buf
        n = len(buf) - len(buf) % self.width
        if n == 0:
            return
        chunk = buf[:n]
        if sys.byteorder != "little":
            chunk.byteswap()
        chunk.tofile(self._spool)
        self._spool.flush()
        del buf[:n]
        self._written += n
        self._clock_len = len(buf) + _CLOCK_EVERY * self.width
        self._flush_at = time.monotonic() + FLUSH_PERIOD

    def close(self) -> None:
        """Write the table from the spool and remove the spool (a ``.spool`` target keeps it); idempotent."""
        if self._spool is None:
            return
        self.write_block()
        self._spool.close()
        self._spool = None
        self._buf = array("d")
        if self.target != self._spool_path:
            recover(self.target)

    @property
    def closed(self) -> bool:
        return self._spool is None


class Spool:
    """A spool file opened for reading: its ``columns``, ``labels`` and ``rows``, read
    block by block with :meth:`blocks`."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        with self.path.open("rb") as f:
            line = f.readline()
        if not line.endswith(b"\n"):
            raise ValueError(f"{self.path}: no header line (the writer stopped before its first write)")
        head = json.loads(line.decode("utf-8"))
        self.columns: tuple[str, ...] = tuple(head["header"].split(","))
        self.width = int(head["width"])
        if self.width != len(self.columns):
            raise ValueError(f"{self.path}: header names {len(self.columns)} columns but rows have {self.width}")
        self.labels: dict[int, list[str]] = {int(k): list(v) for k, v in head.get("labels", {}).items()}
        self._offset = len(line)
        body = self.path.stat().st_size - self._offset
        self.rows = body // (8 * self.width)
        if body % (8 * self.width):
            log.warning("%s: dropped a partial row at the end (the writer stopped mid-write)", self.path)

    def blocks(self, rows: int = 65536):
        """Yield the rows as float64 arrays of at most ``rows`` × ``width``."""
        with self.path.open("rb") as f:
            f.seek(self._offset)
            left = self.rows
            while left > 0:
                n = min(rows, left)
                block = np.fromfile(f, dtype="<f8", count=n * self.width)
                if len(block) < n * self.width:  # the file shrank under us
                    block = block[: len(block) - len(block) % self.width]
                    left = 0
                yield block.reshape(-1, self.width).astype(np.float64, copy=False)
                left -= n


def open_spool(path: str | Path) -> Spool:
    """Open a spool file for reading (see :class:`Spool`)."""
    return Spool(path)


def _write_csv(sp: Spool, target: Path) -> None:
    fmt = ",".join("%s" if k in sp.labels else "%r" for k in range(sp.width)) + "\n"
    tmp = target.with_name(target.name + ".tmp")
    with open(tmp, "w", encoding="utf-8", buffering=1 << 16) as f:
        f.write(",".join(sp.columns) + "\n")
        for block in sp.blocks(_FORMAT_CHUNK):
            chunk = block.tolist()
            for k, names in sp.labels.items():
                for row in chunk:
                    row[k] = names[int(row[k])] if math.isfinite(row[k]) else ""
            f.write((fmt * len(chunk)) % tuple(v for row in chunk for v in row))
    os.replace(tmp, target)


def _write_parquet(sp: Spool, target: Path) -> None:
    from quadcosim.core.telemetry_table import READ_ROWS, TableWriter

    # read in pieces, written in whole row groups: one row group held, never the table
    with TableWriter(target, sp.columns, sp.labels) as w:
        for block in sp.blocks(READ_ROWS):
            w.append(block)


#: table formats a spool becomes, by the target's suffix (``.spool``: it stays a spool)
FORMATS = {".parquet": _write_parquet, ".csv": _write_csv, SUFFIX: None}


def recover(target: str | Path) -> bool:
    """Turn the spool of ``target`` into the table (format by suffix) and remove the spool;
    False when there is none.

    In a CSV, numbers are written with ``repr`` (the shortest text that reads back to the same
    float) and text columns with their label.
    """
    target = Path(target)
    sp_path = spool_path(target)
    write = FORMATS.get(target.suffix)
    if write is None or not sp_path.exists():
        return False
    write(open_spool(sp_path), target)
    sp_path.unlink()
    return True
