"""The binary row spool behind the raw telemetry CSVs: same text as formatting each row, and
recoverable when its writer dies."""

from __future__ import annotations

import math

import numpy as np
import pytest

from quadcosim.core import spool


def _direct_csv(columns, rows, labels=None):
    labels = labels or {}
    out = [",".join(columns)]
    for r in rows:
        out.append(",".join(labels[k][int(v)] if k in labels else repr(float(v)) for k, v in enumerate(r)))
    return "\n".join(out) + "\n"


def test_spool_writes_the_same_text_as_formatting_each_row(tmp_path):
    rng = np.random.default_rng(3)
    rows = rng.normal(scale=[1e-9, 1.0, 1e6], size=(1100, 3))
    rows[5, 1] = math.inf
    rows[6, 2] = -0.0
    path = tmp_path / "a.csv"
    sp = spool.RowSpool(path, ("t", "x", "y"), block_rows=100)
    for r in rows:
        sp.add((float(r[0]),))
        sp.add_array(np.ascontiguousarray(r[1:]))
    assert sp.rows == 1100
    assert not path.exists()  # the text is written at close
    sp.close()
    assert path.read_text() == _direct_csv(("t", "x", "y"), rows)
    assert not spool.spool_path(path).exists()
    sp.close()  # idempotent


def test_text_columns_take_their_labels(tmp_path):
    path = tmp_path / "m.csv"
    sp = spool.RowSpool(path, ("t", "mode"), {1: ("takeoff", "formation")})
    sp.add((0.0, sp.label_index(1, "takeoff")))
    sp.add((0.004, sp.label_index(1, "formation")))
    with pytest.raises(ValueError, match="'mode' takes .*not 'flip'"):
        sp.label_index(1, "flip")
    sp.close()
    assert path.read_text() == "t,mode\n0.0,takeoff\n0.004,formation\n"


def test_a_spool_left_by_a_killed_writer_is_recovered_up_to_its_last_block(tmp_path):
    path = tmp_path / "k.csv"
    sp = spool.RowSpool(path, ("t", "v"), block_rows=4)
    for k in range(10):  # blocks of 4 reach the file: rows 0..7; rows 8, 9 are lost with the writer
        sp.add((k * 0.004, float(k)))
    sp._spool.close()  # the process dies: no close(), no CSV
    assert not path.exists() and spool.spool_path(path).exists()
    # a write cut mid-row leaves a partial row, which is dropped
    with open(spool.spool_path(path), "ab") as f:
        f.write(b"\x00" * 5)
    assert spool.recover(path)
    lines = path.read_text().splitlines()
    assert lines[0] == "t,v"
    assert [float(x.split(",")[1]) for x in lines[1:]] == [float(k) for k in range(8)]
    assert not spool.recover(path)  # nothing left to recover


def test_bad_arguments_are_refused(tmp_path):
    with pytest.raises(ValueError, match="block_rows"):
        spool.RowSpool(tmp_path / "b.csv", ("t",), block_rows=0)
    with pytest.raises(ValueError, match="column 3"):
        spool.RowSpool(tmp_path / "c.csv", ("t", "m"), {3: ("a",)})


def test_a_killed_writer_loses_at_most_its_last_rows_not_a_block(tmp_path):
    import signal
    import subprocess
    import sys
    import textwrap

    path = tmp_path / "k.csv"
    script = textwrap.dedent(f"""
        import sys, time
        from quadcosim.core import spool
        sp = spool.RowSpool({str(path)!r}, ("t", "x"), block_rows=512)
        for k in range(1000):           # about 2 s of rows, 2 ms apart: under two blocks
            sp.add((k * 0.004, float(k)))
            time.sleep(0.002)
        print("added", flush=True)
        time.sleep(60)                  # killed here, without closing
    """)
    p = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "added"
    p.send_signal(signal.SIGKILL)
    p.wait()
    assert spool.recover(path)
    lines = path.read_text().splitlines()[1:]
    # at most the rows of one FLUSH_PERIOD and one look at the clock are lost (not up to a block of 512)
    assert 1000 - (spool.FLUSH_PERIOD / 0.002 + spool._CLOCK_EVERY) <= len(lines) <= 1000
    assert lines[0] == "0.0,0.0"


def test_a_parquet_target_gets_a_table_with_units_and_labels(tmp_path):
    import pyarrow.parquet as pq

    path = tmp_path / "t.parquet"
    sp = spool.RowSpool(path, ("t", "vz", "mode"), {2: ("hover", "climb")}, block_rows=3)
    for k in range(7):
        sp.add((k * 0.004, -0.5 * k, sp.label_index(2, "climb" if k > 3 else "hover")))
    sp.close()
    assert not spool.spool_path(path).exists()
    table = pq.read_table(path)
    assert table.column("vz").to_pylist() == [-0.5 * k for k in range(7)]
    assert table.column("mode").to_pylist() == ["hover"] * 4 + ["climb"] * 3
    assert table.schema.field("vz").metadata == {b"unit": b"m/s"}


def test_a_spool_target_stays_the_spool_and_reads_back_block_by_block(tmp_path):
    path = tmp_path / "rows.spool"
    sp = spool.RowSpool(path, ("t", "x"), block_rows=4)
    for k in range(10):
        sp.add((float(k), 2.0 * k))
    sp.close()
    assert path.exists() and spool.spool_path(path) == path
    opened = spool.open_spool(path)
    assert opened.columns == ("t", "x") and opened.rows == 10
    blocks = list(opened.blocks(rows=4))
    assert [len(b) for b in blocks] == [4, 4, 2]
    assert blocks[2].tolist() == [[8.0, 16.0], [9.0, 18.0]]
    assert not spool.recover(path)  # a spool target has nothing to become


def test_an_unknown_table_suffix_is_refused_naming_the_allowed(tmp_path):
    with pytest.raises(ValueError, match=r"\.parquet"):
        spool.RowSpool(tmp_path / "x.txt", ("t",))
