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
    """Write a telemetry table to ``path`` block by block (each :meth:`write` is one row group).

    ``columns`` name the block's columns in order; a column in ``labels`` holds label indices
    (float, ``NaN`` for none) that become its strings. The file is complete after :meth:`close`;
    it is written to ``<path>.tmp`` and renamed then, so a reader never sees half a file.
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

    def write(self, block: np.ndarray) -> None:
        """Append ``block`` (rows × columns, float64) as one row group."""
        pa = _pa()
        if block.ndim != 2 or block.shape[1] != len(self.columns):
            raise ValueError(f"{self.path}: a block needs {len(self.columns)} columns, got shape {block.shape}")
        if len(block) == 0:
            return
        arrays = []
        for k in range(len(self.columns)):
            col = np.ascontiguousarray(block[:, k])
            if k in self.labels:
                missing = ~np.isfinite(col)
                codes = np.where(missing, 0, col).astype(np.int32)
                indices = pa.array(codes, type=pa.int32(), mask=missing)
                arrays.append(pa.DictionaryArray.from_arrays(indices, self._dicts[k]))
            else:
                arrays.append(pa.array(col, type=pa.float64()))
        self._writer.write_table(pa.Table.from_arrays(arrays, schema=self.schema), row_group_size=ROW_GROUP)
        self.rows += len(block)

    def close(self) -> Path:
        """Finish the file and put it at ``path``."""
        if self._writer is not None:
            self._writer.close()
            self._writer = None
            self._tmp.replace(self.path)
        return self.path

    def abort(self) -> None:
        """Drop the half-written file."""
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
