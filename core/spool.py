"""CSV files whose rows are kept binary while a run flies and turned into text when it ends.

Writing a row of floats as text costs about 0.4 µs per number (``repr``, the shortest text
that reads back to the same float), which is a large share of a lockstep step: a plant row
of 31 numbers costs more than the plant step itself. A :class:`RowSpool` therefore appends
each row's float64 values to a binary *spool* file next to the CSV (``<name>.csv.spool``, in
blocks of ``block_rows``) and writes the CSV only in :meth:`RowSpool.close`, after the flight.
The CSV's bytes are the same as if every row had been formatted at once.

A process killed before it closes leaves its spool behind; :func:`recover` turns it into the
CSV later (the results merge does so). What the spool has accepted is on disk within
:data:`FLUSH_PERIOD` of wall time (or one block, whichever comes first), so a killed writer
loses at most that.

Spool layout: one line of JSON (``header``: the CSV's header line, ``width``: numbers per row,
``labels``: for a column that holds text, its values, stored as their index), then rows of
``width`` little-endian float64.
"""

from __future__ import annotations

import json
import logging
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


def spool_path(csv_path: str | Path) -> Path:
    """Where the spool of ``csv_path`` lives."""
    p = Path(csv_path)
    return p.with_name(p.name + SUFFIX)


class RowSpool:
    """One CSV file written through a binary spool.

    Parameters
    ----------
    csv_path : path-like
        The CSV file written at :meth:`close` (its folder is created).
    columns : sequence of str
        The header's names; every row has one value per column.
    labels : mapping column index -> sequence of str, optional
        Columns holding text: the row gives the index of its text in this list (as a number),
        see :meth:`label_index`.
    block_rows : int
        Rows held in memory before one write to the spool.

    A row is added as numbers in column order, in one or more pieces: :meth:`add` (floats)
    and :meth:`add_array` (a float64 array); a row is complete when ``width`` numbers are in.
    """

    def __init__(self, csv_path: str | Path, columns: Sequence[str], labels: Mapping[int, Sequence[str]] | None = None,
                 block_rows: int = 512) -> None:  # fmt: skip
        if block_rows < 1:
            raise ValueError(f"block_rows must be >= 1, got {block_rows!r}")
        self.csv_path = Path(csv_path)
        self.csv_path.parent.mkdir(parents=True, exist_ok=True)
        self.columns = tuple(columns)
        self.width = len(self.columns)
        self.labels: dict[int, list[str]] = {int(k): list(v) for k, v in (labels or {}).items()}
        for k in self.labels:
            if not 0 <= k < self.width:
                raise ValueError(f"labels: column {k} is not one of the {self.width} columns")
        self._index = {k: {text: float(i) for i, text in enumerate(v)} for k, v in self.labels.items()}
        self._buf = array("d")
        self._block_len = block_rows * self.width
        self._spool_path = spool_path(self.csv_path)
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
            raise ValueError(f"{self.csv_path}: column {self.columns[column]!r} takes {self.labels.get(column)}, not {text!r}") from None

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
        """Write the CSV from the spool and remove the spool (idempotent)."""
        if self._spool is None:
            return
        self.write_block()
        self._spool.close()
        self._spool = None
        self._buf = array("d")
        recover(self.csv_path)

    @property
    def closed(self) -> bool:
        return self._spool is None


def _read_spool(path: Path) -> tuple[str, np.ndarray, dict[int, list[str]]]:
    raw = path.read_bytes()
    end = raw.find(b"\n")
    if end < 0:
        raise ValueError(f"{path}: no header line")
    head = json.loads(raw[:end].decode("utf-8"))
    width = int(head["width"])
    body = raw[end + 1 :]
    rows = len(body) // (8 * width)
    if len(body) % (8 * width):
        log.warning("%s: dropped a partial row at the end (the writer stopped mid-write)", path)
    values = np.frombuffer(body[: rows * 8 * width], dtype="<f8").reshape(rows, width)
    labels = {int(k): list(v) for k, v in head.get("labels", {}).items()}
    return head["header"], values, labels


def recover(csv_path: str | Path) -> bool:
    """Turn the spool of ``csv_path`` into the CSV and remove it; False when there is none.

    Numbers are written with ``repr``; text columns with their label.
    """
    csv_path = Path(csv_path)
    sp = spool_path(csv_path)
    if not sp.exists():
        return False
    header, values, labels = _read_spool(sp)
    width = values.shape[1] if values.ndim == 2 else len(header.split(","))
    fmt = ",".join("%s" if k in labels else "%r" for k in range(width)) + "\n"
    tmp = csv_path.with_name(csv_path.name + f".tmp{os.getpid()}")
    with open(tmp, "w", encoding="utf-8", buffering=1 << 16) as f:
        f.write(header + "\n")
        for start in range(0, len(values), _FORMAT_CHUNK):
            chunk = values[start : start + _FORMAT_CHUNK].tolist()
            for k, names in labels.items():
                for row in chunk:
                    row[k] = names[int(row[k])]
            f.write((fmt * len(chunk)) % tuple(v for row in chunk for v in row))
    os.replace(tmp, csv_path)
    sp.unlink()
    return True
