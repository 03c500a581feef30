"""Telemetry tables as Parquet files, written block by block.

A telemetry table is what :class:`~quadcosim.core.spool.RowSpool` holds: rows of float64, one
per sample, and columns of text stored as the index of their label (``NaN``: no value). On disk
it becomes a Parquet file (pyarrow) whose numeric columns are float64 and whose text columns
are dictionary-encoded strings (null where the row had no value). Every field carries its unit
in its metadata (``unit``), and the file's metadata holds ``quadcosim.units`` (column → unit,
JSON) plus whatever the writer adds (e.g. the vehicle).

Floats are stored with Parquet's BYTE_STREAM_SPLIT encoding and zstd: a float's bytes of equal
significance are compressed together, which on slowly varying telemetry shrinks the file
several times more than compressing the plain values. The bytes depend only on the values
and the pyarrow version, so two identical runs write identical files.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from quadcosim.core.units import unit_of

#: rows per Parquet row group (a block of the writer is one row group)
ROW_GROUP = 65536
#: rows a reader or the merge works on at a time: a row group is read, merged and written in
#: pieces of this many rows, so what they hold does not depend on the row group's size
READ_ROWS = 8192
UNITS_KEY = b"quadcosim.units"
COMPRESSION = "zstd"


def _pa():
    import pyarrow as pa  # local: the gateway's hot path never needs it

    return pa


def _string_array(values: Sequence[str]):
    """A pyarrow string array of ``values``, built from its buffers: converting a Python list
    makes pyarrow import pandas, a third of a second the runner has no other use for."""
    pa = _pa()
    data = [v.encode("utf-8") for v in values]
    offsets = np.zeros(len(data) + 1, dtype=np.int32)
    np.cumsum([len(d) for d in data], out=offsets[1:])
    return pa.Array.from_buffers(pa.string(), len(data), [None, pa.py_buffer(offsets.tobytes()), pa.py_buffer(b"".join(data))])


def _numeric_array(kind, values: np.ndarray, missing: np.ndarray | None = None):
    """A pyarrow array of type ``kind`` on the buffer of the contiguous ``values`` (no copy), null
    where ``missing``. ``pa.array`` on a NumPy array would import pandas (a third of a second
    and some 30 MB the runner has no other use for) to check whether it was given a Series."""
    pa = _pa()
    validity = None
    nulls = 0
    if missing is not None and missing.any():
        validity = pa.py_buffer(np.packbits(~missing, bitorder="little").tobytes())
        nulls = int(np.count_nonzero(missing))
    return pa.Array.from_buffers(kind, len(values), [validity, pa.py_buffer(values)], null_count=nulls)


def table_schema(columns: Sequence[str], labels: Mapping[int, Sequence[str]] | None = None,
                 metadata: Mapping[str, str] | None = None):  # fmt: skip
    """The pyarrow schema of a telemetry table: float64 columns, dictionary strings for the
    columns in ``labels``, each field with its unit; ``metadata`` is added to the file's."""
    pa = _pa()
    labels = labels or {}
    fields = []
    for k, name in enumerate(columns):
        kind = pa.dictionary(pa.int32(), pa.string()) if k in labels else pa.float64()
        fields.append(pa.field(name, kind, nullable=True, metadata={b"unit": unit_of(name).encode()}))
    meta = {UNITS_KEY: json.dumps({c: unit_of(c) for c in columns}).encode()}
    meta.update({k.encode(): v.encode() for k, v in (metadata or {}).items()})
    return pa.schema(fields, metadata=meta)


class TableWriter:
    """Write a telemetry table to ``path`` block by block.

    ``columns`` name the block's columns in order; a column in ``labels`` holds label indices
    (float, ``NaN`` for none) that become its strings. The file is complete after :meth:`close`;
    it is written to ``<path>.tmp`` and renamed then, so a reader never sees half a file.

    Two ways in: :meth:`write` makes each block one row group; :meth:`append` gathers blocks of
    any size into row groups of :data:`ROW_GROUP` rows (the last one shorter), so the file is the
    same whatever the blocks' sizes. The rows gathered are held column by column in one buffer of
    one row group (each column then goes to Parquet without a copy): the writer holds at most
    one row group, never the table.
    """

    def __init__(self, path: str | Path, columns: Sequence[str], labels: Mapping[int, Sequence[str]] | None = None,
                 metadata: Mapping[str, str] | None = None) -> None:  # fmt: skip
        import pyarrow.parquet as pq

        self.path = Path(path)
        self.columns = tuple(columns)
        self.labels = {int(k): list(v) for k, v in (labels or {}).items()}
        self.schema = table_schema(self.columns, self.labels, metadata)
        self._tmp = self.path.with_name(self.path.name + ".tmp")
        floats = [c for k, c in enumerate(self.columns) if k not in self.labels]
        self._writer = pq.ParquetWriter(
            self._tmp, self.schema, compression=COMPRESSION, use_dictionary=[self.columns[k] for k in self.labels],
            use_byte_stream_split=floats, write_statistics=True,
        )  # fmt: skip
        self._dicts = {k: _string_array(v) for k, v in self.labels.items()}
        self.rows = 0
        #: rows gathered by :meth:`append`, column-major (column k is ``_buf[k, :_held]``)
        self._buf: np.ndarray | None = None
        self._held = 0

    def _check(self, block: np.ndarray) -> None:
        if block.ndim != 2 or block.shape[1] != len(self.columns):
            raise ValueError(f"{self.path}: a block needs {len(self.columns)} columns, got shape {block.shape}")

    def write(self, block: np.ndarray) -> None:
        """Append ``block`` (rows × columns, float64) as one row group (rows gathered by
        :meth:`append` are written first, as their own row group)."""
        self._check(block)
        self.flush()
        self._write_columns(block.T, len(block))

    def append(self, block: np.ndarray) -> None:
        """Add ``block`` (rows × columns, float64) to the row group being gathered; each full
        one (:data:`ROW_GROUP` rows) is written."""
        self._check(block)
        at = 0
        while at < len(block):
            if self._buf is None:
                # pages are touched only as rows arrive: a short table costs only its rows
                self._buf = np.empty((len(self.columns), ROW_GROUP))
            n = min(ROW_GROUP - self._held, len(block) - at)
            self._buf[:, self._held : self._held + n] = block[at : at + n].T
            self._held += n
            at += n
            if self._held == ROW_GROUP:
                self.flush()

    def flush(self) -> None:
        """Write the rows gathered by :meth:`append` as one row group (nothing without any)."""
        if self._held:
            held, self._held = self._held, 0
            self._write_columns(self._buf, held)

    @property
    def held_rows(self) -> int:
        """Rows gathered by :meth:`append` and not yet written (at most :data:`ROW_GROUP`)."""
        return self._held

    def _write_columns(self, cols: np.ndarray, n: int) -> None:
        """Write one row group of ``n`` rows from ``cols`` (columns × ≥ n rows)."""
        pa = _pa()
        if n == 0:
            return
        arrays = []
        for k in range(len(self.columns)):
            col = np.ascontiguousarray(cols[k, :n])
            if k in self.labels:
                missing = ~np.isfinite(col)
                codes = np.where(missing, 0, col).astype(np.int32)
                indices = _numeric_array(pa.int32(), codes, missing)
                arrays.append(pa.DictionaryArray.from_arrays(indices, self._dicts[k]))
            else:
                arrays.append(_numeric_array(pa.float64(), col))
        self._writer.write_table(pa.Table.from_arrays(arrays, schema=self.schema), row_group_size=ROW_GROUP)
        self.rows += n

    def close(self) -> Path:
        """Write the rows still gathered, finish the file and put it at ``path``."""
        if self._writer is not None:
            self.flush()
            self._buf = None
            self._writer.close()
            self._writer = None
            self._tmp.replace(self.path)
        return self.path

    def abort(self) -> None:
        """Drop the half-written file."""
        self._buf, self._held = None, 0
        if self._writer is not None:
            self._writer.close()
            self._writer = None
        self._tmp.unlink(missing_ok=True)

    def __enter__(self) -> "TableWriter":
        return self

    def __exit__(self, exc_type, *exc) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()
