"""Bad input and a hostile environment, through the real command line: one line naming the path
or the field and the fix, the documented exit status, no traceback, nothing created."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import uuid
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "scenarios" / "paper_scenario1.toml"


def _cli(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "quadcosim.cli", *args], capture_output=True, text=True, timeout=timeout)


def _assert_clean_error(r: subprocess.CompletedProcess, status: int, *fragments: str) -> None:
    assert r.returncode == status, r.stderr
    assert "Traceback" not in r.stderr, r.stderr
    for f in fragments:
        assert f in r.stderr, r.stderr


def test_out_pointing_at_a_file(tmp_path):
    target = tmp_path / "a_file"
    target.write_text("not a folder")
    r = _cli("run", str(SCENARIO), "--out", str(target), "--no-progress")
    _assert_clean_error(r, 2, "cannot write", str(target), "choose another --out")


def test_port_offset_beyond_the_port_range_is_refused_before_anything_starts(tmp_path):
    r = _cli("run", str(SCENARIO), "--out", str(tmp_path / "out"), "--port-offset", "55000", "--ground-links",
             "--no-progress")  # fmt: skip
    _assert_clean_error(r, 2, "above 65535", "allowed: an offset of at most")
    assert not (tmp_path / "out").exists()


def test_validate_refuses_binary_garbage_and_accepts_a_byte_order_mark(tmp_path):
    garbage = tmp_path / "garbage.toml"
    garbage.write_bytes(os.urandom(512) + b"\xff\xfe")
    _assert_clean_error(_cli("validate", str(garbage)), 2, "not UTF-8 text")
    bom = tmp_path / "bom.toml"
    bom.write_bytes(b"\xef\xbb\xbf" + SCENARIO.read_bytes())
    r = _cli("validate", str(bom))
    assert r.returncode == 0, r.stderr


def test_an_overlong_name_is_refused_by_name(tmp_path):
    scenario = tmp_path / "long.toml"
    text = SCENARIO.read_text(encoding="utf-8")
    first = next(line for line in text.splitlines() if line.startswith("name"))
    scenario.write_text(text.replace(first, f'name = "{"x" * 300}"', 1), encoding="utf-8")
    r = _cli("run", str(scenario), "--out", str(tmp_path / "out"), "--no-progress")
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert "name" in r.stderr


@pytest.mark.skipif(os.geteuid() != 0 or shutil.which("mount") is None, reason="mounting a small tmpfs needs root")
def test_a_full_disk_is_one_line_naming_the_folder(tmp_path):
    mnt = tmp_path / f"full-{uuid.uuid4().hex[:8]}"
    mnt.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(mnt)], capture_output=True).returncode != 0:
        pytest.skip("cannot mount a tmpfs here")
    try:
        filler = mnt / "filler"
        with open(filler, "wb") as f:
            try:
                while True:
                    f.write(b"\0" * 65536)
            except OSError:
                pass
        r = _cli("run", str(SCENARIO), "--out", str(mnt / "out"), "--no-progress")
        _assert_clean_error(r, 2, "cannot write", "choose another --out")
    finally:
        subprocess.run(["umount", str(mnt)], capture_output=True)
