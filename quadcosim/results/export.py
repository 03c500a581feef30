"""``quadcosim export RUN [--csv | --format FMT] [--out DIR]``: a run's telemetry in other formats.

The results folder keeps each vehicle's telemetry once, as Parquet. Tools that want another
format get it here, one file per vehicle, named as in ``telemetry/`` with the format's suffix,
in ``--out`` (default ``<RUN>/export/``). Columns and order are the Parquet file's: ``t`` [s]
first, SI units (``telemetry/units.json``); ``mode`` as text, empty where a row has none.

Formats are those pandas and pyarrow write without further packages: ``csv`` (numbers as the
shortest text that reads back to the same float), ``tsv``, ``json`` (one JSON object per line; numbers with 15 significant digits, pandas's most),
``feather`` (Arrow IPC, memory-mappable), ``orc``, ``parquet`` (a copy).
"""

from __future__ import annotations

import argparse
import shutil
import sys
from collections.abc import Callable
from pathlib import Path

from quadcosim.results.layout import TELEMETRY_DIR, TELEMETRY_SUFFIX, UNITS_FILE, ResultsError


def _frame(path: Path):
    import pandas as pd

    return pd.read_parquet(path)


def _csv(sep: str) -> Callable[[Path, Path], None]:
    def write(src: Path, dst: Path) -> None:
        # float_format None: pandas writes repr, the shortest text that reads back to the same float
        _frame(src).to_csv(dst, sep=sep, index=False, lineterminator="\n")

    return write


def _json(src: Path, dst: Path) -> None:
    _frame(src).to_json(dst, orient="records", lines=True, double_precision=15)


def _feather(src: Path, dst: Path) -> None:
    import pyarrow.feather as feather
    import pyarrow.parquet as pq

    feather.write_feather(pq.read_table(src), dst, compression="zstd")


def _orc(src: Path, dst: Path) -> None:
    import pyarrow as pa
    import pyarrow.orc as orc
    import pyarrow.parquet as pq

    table = pq.read_table(src)
    # ORC's writer takes no dictionary columns: text as plain strings
    plain = pa.schema([f.with_type(f.type.value_type) if pa.types.is_dictionary(f.type) else f for f in table.schema],
                      metadata=table.schema.metadata)  # fmt: skip
    orc.write_table(table.cast(plain), dst)


def _copy(src: Path, dst: Path) -> None:
    shutil.copyfile(src, dst)


#: format -> (file suffix, writer)
FORMATS: dict[str, tuple[str, Callable[[Path, Path], None]]] = {
    "csv": (".csv", _csv(",")),
    "tsv": (".tsv", _csv("\t")),
    "json": (".jsonl", _json),
    "feather": (".feather", _feather),
    "orc": (".orc", _orc),
    "parquet": (".parquet", _copy),
}


def export_run(folder: str | Path, fmt: str = "csv", out: str | Path | None = None) -> list[Path]:
    """Write every vehicle's telemetry of run ``folder`` as ``fmt`` into ``out``; return the files.

    Raises
    ------
    ResultsError
        ``folder`` has no telemetry, or ``fmt`` is unknown (the message lists the formats).
    """
    if fmt not in FORMATS:
        raise ResultsError(f"unknown format {fmt!r}; allowed: {', '.join(FORMATS)}")
    folder = Path(folder)
    sources = sorted((folder / TELEMETRY_DIR).glob("*" + TELEMETRY_SUFFIX))
    if not sources:
        raise ResultsError(f"{folder} has no {TELEMETRY_DIR}/*{TELEMETRY_SUFFIX} files: give a results folder "
                           "written by 'quadcosim run'")  # fmt: skip
    out = Path(out) if out is not None else folder / "export"
    out.mkdir(parents=True, exist_ok=True)
    suffix, write = FORMATS[fmt]
    written = []
    for src in sources:
        dst = out / (src.name[: -len(TELEMETRY_SUFFIX)] + suffix)
        write(src, dst)
        written.append(dst)
    units = folder / TELEMETRY_DIR / UNITS_FILE
    if units.exists() and units.resolve() != (out / UNITS_FILE).resolve():
        shutil.copyfile(units, out / UNITS_FILE)
    return written


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the ``export`` subcommand's arguments."""
    parser.add_argument("run", type=Path, metavar="RUN", help="results folder written by 'quadcosim run'")
    kind = parser.add_mutually_exclusive_group()
    kind.add_argument("--csv", dest="format", action="store_const", const="csv", help="CSV (the default)")
    kind.add_argument("--format", dest="format", choices=tuple(FORMATS), help="output format")
    parser.add_argument("--out", type=Path, default=None, metavar="DIR", help="output folder (default: RUN/export)")
    parser.set_defaults(format="csv")


def main(args: argparse.Namespace) -> int:
    """Entry point of ``quadcosim export``: 0 on success, 2 on unusable input, 1 on an OS error."""
    if not args.run.is_dir():
        print(f"error: {args.run} is not a folder (give a results folder written by 'quadcosim run')", file=sys.stderr)
        return 2
    try:
        for path in export_run(args.run, args.format, args.out):
            print(path)
    except ResultsError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"error: {exc.filename or args.out}: {exc.strerror or exc}", file=sys.stderr)
        return 1
    return 0
