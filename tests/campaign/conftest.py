"""The smoke campaign flown once on a local cluster, shared by the tests that compare against it."""

from __future__ import annotations

from pathlib import Path

import pytest
from campaign_support import SMOKE, only_folder, run_cli


@pytest.fixture(scope="session")
def smoke_local(tmp_path_factory) -> Path:
    """The shipped smoke campaign flown on a local cluster of one worker; its folder."""
    out = tmp_path_factory.mktemp("smoke_local")
    done = run_cli(str(SMOKE), "--out", str(out), "--workers", "1")
    assert done.returncode == 0, done.stderr[-3000:]
    return only_folder(out)
