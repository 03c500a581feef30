"""The end of a run holds blocks, never the flight: structural checks of what each stage holds
(no timed or RSS assertions), and that holding less changes no byte of the results."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from quadcosim.core import spool, telemetry_table
from quadcosim.core.telemetry_table import READ_ROWS, TableWriter
from test_results import MODES, make_run

from quadcosim.results import blocks, finish, layout, memory, telemetry
from quadcosim.results.load import Columns, load_run


def _spools(folder: Path, n: int) -> tuple[Path, Path]:
    t = np.arange(n) * 0.004
    plant = spool.RowSpool(folder / "p.spool", ("t", "x", "y", "omega_cmd_1"))
    plant.add_array(np.column_stack([t, np.sin(t), np.cos(t), np.full(n, 400.0)]).ravel())
    plant.close()
    control = spool.RowSpool(folder / "c.spool", ("t", "U1", "mode"), {2: MODES})
    tc = t[::3]
    control.add_array(np.column_stack([tc, tc * 2.0, np.arange(len(tc)) % len(MODES)]).ravel())
    control.close()
    return folder / "p.spool", folder / "c.spool"


def test_the_table_writer_gathers_any_blocks_into_the_row_groups_whole_blocks_make(tmp_path, monkeypatch):
    monkeypatch.setattr(telemetry_table, "ROW_GROUP", 1000)
    rng = np.random.default_rng(1)
    rows = rng.normal(size=(3500, 3))
    rows[:, 2] = np.arange(len(rows)) % 2  # label codes
    rows[::7, 2] = np.nan  # no label
    labels = {2: ["a", "b"]}
    with TableWriter(tmp_path / "whole.parquet", ("t", "x", "mode"), labels) as w:
        for lo in range(0, len(rows), 1000):
            w.write(rows[lo : lo + 1000])
    held = []
    with TableWriter(tmp_path / "gathered.parquet", ("t", "x", "mode"), labels) as w:
        at = 0
        for size in [1, 999, 5, 1500, 7, 988]:
            w.append(rows[at : at + size])
            at += size
            held.append(w.held_rows)
            assert w._buf.shape == (3, 1000)  # one row group of buffer, whatever was appended
    assert at == len(rows) and max(held) < 1000
    assert (tmp_path / "gathered.parquet").read_bytes() == (tmp_path / "whole.parquet").read_bytes()


@pytest.mark.parametrize("block_rows", [97, 1000])
def test_the_merge_reads_and_hands_on_blocks_and_writes_the_same_file(tmp_path, monkeypatch, block_rows):
    monkeypatch.setattr(telemetry_table, "ROW_GROUP", 2048)
    n = 3 * 2048 + 17
    ref_dir, dir_ = tmp_path / "ref", tmp_path / "b"
    ref_dir.mkdir(), dir_.mkdir()
    telemetry.merge_telemetry(*_spools(ref_dir, n), ref_dir / "m.parquet", block_rows=n)  # one block: the reference
    read, handed = [], []
    blocks_of = spool.Spool.blocks

    def spy_blocks(self, rows=65536):
        read.append(rows)
        yield from blocks_of(self, rows)

    append = TableWriter.append

    def spy_append(self, block):
        handed.append(len(block))
        append(self, block)

    monkeypatch.setattr(spool.Spool, "blocks", spy_blocks)
    monkeypatch.setattr(TableWriter, "append", spy_append)
    stats = telemetry.merge_telemetry(*_spools(dir_, n), dir_ / "m.parquet", block_rows=block_rows)
    assert stats.rows == n and read == [block_rows, block_rows] and max(handed) <= block_rows
    assert (dir_ / "m.parquet").read_bytes() == (ref_dir / "m.parquet").read_bytes()
    assert telemetry.row_count(dir_ / "m.parquet") == n


def test_readers_get_bounded_blocks_or_whole_row_groups_when_asked(tmp_path, monkeypatch):
    monkeypatch.setattr(telemetry_table, "ROW_GROUP", 3 * READ_ROWS)
    n = 2 * 3 * READ_ROWS + 5
    t = np.arange(n) * 0.004
    with TableWriter(tmp_path / "a.parquet", ("t", "x")) as w:
        w.append(np.column_stack([t, 2 * t]))
    sizes = [len(b["t"]) for b in blocks.iter_blocks(tmp_path / "a.parquet", ["t", "x"])]
    assert max(sizes) == READ_ROWS and sum(sizes) == n
    groups = [len(b["t"]) for b in blocks.iter_blocks(tmp_path / "a.parquet", ["t"], groups=True)]
    assert groups == [3 * READ_ROWS, 3 * READ_ROWS, 5]
    got = np.concatenate([b["x"] for b in blocks.iter_blocks(tmp_path / "a.parquet", ["x"])])
    assert np.array_equal(got, 2 * t)


def test_loading_a_run_reads_no_column(tmp_path):
    folder = make_run(tmp_path)
    telemetry.merge_leftovers(folder)
    run = load_run(folder)
    assert len(run.vehicles) >= 3
    for v in run.vehicles:
        assert isinstance(v.data, Columns) and v.data._cache == {}  # the row count came from the footer


def test_the_log_worker_writes_the_files_the_runner_writes(tmp_path):
    a, b = make_run(tmp_path / "a"), make_run(tmp_path / "b")
    finish.finish_run(a, figures=False)
    finish.prestart(b, figures=False)
    finish.finish_run(b, figures=False)
    assert "logs" in finish.helper_peak_rss(b)  # the tlogs were written by the child
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file() and layout.WORK_DIR not in p.parts)
    assert any(p.suffix == ".tlog" for p in files) and any(p.suffix == ".ulg" for p in files)
    for rel in files:
        assert (b / rel).read_bytes() == (a / rel).read_bytes(), rel


def test_a_prestarted_helper_not_used_is_stopped(tmp_path):
    folder = make_run(tmp_path)
    finish.prestart(folder, figures=False)
    (worker,) = [w for k, w in finish._LOG_WORKERS.items() if k == folder.resolve()]
    finish.cancel_prestarted(folder)
    assert worker._proc.poll() is not None and folder.resolve() not in finish._LOG_WORKERS


def test_writing_the_results_does_not_import_pandas(tmp_path):
    # pa.array / Array.to_numpy / fill_null on NumPy data import pandas: ~30 MB and a third of
    # a second the runner has no other use for
    folder = make_run(tmp_path)
    code = ("import sys; from quadcosim.results import finish; finish.finish_run(sys.argv[1], figures=False); "
            "print(__import__('json').dumps('pandas' in sys.modules))")  # fmt: skip
    r = subprocess.run([sys.executable, "-c", code, str(folder)], check=False, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout.strip().splitlines()[-1]) is False


def test_the_results_switch_pyarrow_to_the_system_pool_and_back():
    import pyarrow as pa

    before = pa.default_memory_pool().backend_name
    with memory.bounded_memory():
        assert pa.default_memory_pool().backend_name == "system"
    assert pa.default_memory_pool().backend_name == before
