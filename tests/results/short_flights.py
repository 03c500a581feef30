"""Real flights for the results tests: a shipped scenario cut short, flown by the CLI."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

import tomli_w

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"


def fly(tmp: Path, name: str, duration: float, *extra: str) -> Path:
    """Fly ``scenarios/<name>.toml`` cut to ``duration`` seconds (disturbances after the cut left
    out) with ``quadcosim run --no-figures`` and ``extra`` arguments; its run folder."""
    data = tomllib.loads((SCENARIOS / f"{name}.toml").read_text(encoding="utf-8"))
    data["duration"] = duration
    data["disturbances"] = [d for d in data.get("disturbances", []) if d["time"] + d["duration"] < duration]
    scenario = tmp / f"{name}.toml"
    scenario.write_text(tomli_w.dumps(data), encoding="utf-8")
    out = tmp / "runs"
    r = subprocess.run([sys.executable, "-m", "quadcosim.cli", "run", str(scenario), "--out", str(out),
                        "--no-figures", "--no-progress", *extra], check=False, capture_output=True, text=True,
                       timeout=300)  # fmt: skip
    assert r.returncode == 0, r.stdout + r.stderr
    (folder,) = [p for p in out.iterdir() if p.is_dir()]
    return folder
