"""Shared pieces of the campaign tests: the shipped smoke campaign, variants of it written to a
temporary folder, and the ``quadcosim campaign`` command as a subprocess."""

from __future__ import annotations

import os
import subprocess
import sys
import tomllib
from pathlib import Path

import tomli_w

ROOT = Path(__file__).resolve().parents[2]
SMOKE = ROOT / "scenarios" / "campaigns" / "smoke.toml"
#: the longest a test campaign may take [s wall] before the test fails
CAMPAIGN_TIMEOUT = 240.0


def smoke_data() -> dict:
    """The smoke campaign's TOML data, its base scenario made absolute (so a copy may live anywhere)."""
    data = tomllib.loads(SMOKE.read_text(encoding="utf-8"))
    data["campaign"]["scenario"] = str((SMOKE.parent / data["campaign"]["scenario"]).resolve())
    return data


def write_campaign(folder: Path, data: dict, name: str = "campaign.toml") -> Path:
    path = folder / name
    path.write_text(tomli_w.dumps(data), encoding="utf-8")
    return path


def campaign_command(*args: str) -> list[str]:
    return [sys.executable, "-m", "quadcosim.cli", "campaign", *args]


def run_cli(*args: str, timeout: float = CAMPAIGN_TIMEOUT) -> subprocess.CompletedProcess:
    return subprocess.run(campaign_command(*args), capture_output=True, text=True, timeout=timeout, cwd=ROOT,
                          env={**os.environ, "PYTHONUNBUFFERED": "1"})


def only_folder(out: Path) -> Path:
    folders = [p for p in out.iterdir() if p.is_dir()]
    assert len(folders) == 1, folders
    return folders[0]


