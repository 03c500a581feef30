"""Benchmark of a run's results: disk per part of the results folder, and how long the end of a
run takes.

For each flight (scenario 1, 3 vehicles, lockstep, ANFIS) of the given lengths, with and
without figures, it runs ``quadcosim run`` as a user does (a subprocess, measured from start to
exit) and prints:

- the flight's wall time and real-time factor (``timing.json``);
- the end of the run: the processes closing their files (``stop_wall_time_s``), then the
  results written (``results_wall_time_s``: telemetry merge, ground-station tlogs, ULogs,
  metrics, figures, reports), and their sum, the time from the last step to the finished folder;
- the whole command's wall time against the flight's wall time (the difference is start-up
  plus the end);
- disk use per part of the results folder (``telemetry/``, ``mavlink/``, ``ulog/``, ``figures/``, …);
- peak resident memory of the runner process, of each flying process and of the helpers that
  write the results beside the runner (``logs``: the ground-station tlogs, ``draw``: the
  animation) (``timing.json``). The runner's must not grow with the flight's length: compare
  ``--durations 60 1500 --figures off``.

The machine's load average is printed before and after each run: figures measured while other
work ran are not comparable with idle ones.

Run: ``python bench/results.py [--durations 60 400] [--figures both|on|off]``
(``--durations 1500 --figures off`` gives the memory figure of a long flight).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _load() -> str:
    return "load %.2f %.2f %.2f" % os.getloadavg()


def _scenario(duration: float, folder: Path) -> Path:
    text = (ROOT / "scenarios" / "paper_scenario1.toml").read_text(encoding="utf-8")
    text = re.sub(r"(?m)^duration = .*$", f"duration = {duration!r}", text)
    text = re.sub(r'(?m)\A(.*?)^name = "paper_scenario1"', lambda m: m.group(1) + f'name = "s1_{duration:g}s"',
                  text, count=1, flags=re.S)  # fmt: skip
    path = folder / f"s1_{duration:g}s.toml"
    path.write_text(text, encoding="utf-8")
    return path


def _disk(folder: Path) -> dict[str, int]:
    out: dict[str, int] = {}
    for p in folder.rglob("*"):
        if p.is_file():
            part = p.relative_to(folder).parts[0]
            out[part] = out.get(part, 0) + p.stat().st_size
    return out


def fly(duration: float, figures: bool, where: Path) -> dict:
    """One ``quadcosim run`` of scenario 1 shortened/lengthened to ``duration`` [s]."""
    scenario = _scenario(duration, where)
    out = where / ("fig" if figures else "nofig")
    args = [sys.executable, "-m", "quadcosim.cli", "run", str(scenario), "--out", str(out), "--no-progress"]
    if not figures:
        args.append("--no-figures")
    before = _load()
    t0 = time.monotonic()
    proc = subprocess.run(args, capture_output=True, text=True, cwd=ROOT)
    command = time.monotonic() - t0
    if proc.returncode != 0:
        raise SystemExit(f"quadcosim run failed ({proc.returncode}):\n{proc.stderr}")
    (folder,) = [p for p in out.iterdir() if p.is_dir()]
    timing = json.loads((folder / "timing.json").read_text(encoding="utf-8"))
    return {"duration": duration, "figures": figures, "command_s": command, "timing": timing,
            "disk": _disk(folder), "load_before": before, "load_after": _load()}  # fmt: skip


def _mb(n: int) -> str:
    return f"{n / 1e6:8.2f} MB"


def report(r: dict) -> None:
    t = r["timing"]
    end = t["stop_wall_time_s"] + t["results_wall_time_s"]
    print(f"\n== scenario 1, {r['duration']:g} s of flight, figures {'on' if r['figures'] else 'off'}"
          f"  ({r['load_before']} before, {r['load_after']} after)")  # fmt: skip
    print(f"flight: {t['wall_time_s']:.2f} s wall, x{t['real_time_factor']:.1f} real time")
    print(f"end of the run: processes closing {t['stop_wall_time_s']:.2f} s + results {t['results_wall_time_s']:.2f} s"
          f" = {end:.2f} s from the last step to the finished folder")  # fmt: skip
    print(f"whole command: {r['command_s']:.2f} s = flight + {r['command_s'] - t['wall_time_s']:.2f} s")
    for part, size in sorted(r["disk"].items()):
        print(f"  {part:<16}{_mb(size)}")
    print(f"  {'total':<16}{_mb(sum(r['disk'].values()))}")
    print("peak RSS [MB]: " + ", ".join(f"{k} {v:g}" for k, v in sorted(t["peak_rss_mb"].items())))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--durations", type=float, nargs="+", default=[60.0, 400.0], metavar="S")
    parser.add_argument("--figures", choices=("both", "on", "off"), default="both")
    args = parser.parse_args(argv)
    kinds = {"both": (False, True), "on": (True,), "off": (False,)}[args.figures]
    print(f"bench/results.py on {os.cpu_count()} cores; measured: one `quadcosim run` per line (subprocess, "
          "wall clock from start to exit), timing.json of its results folder, file sizes on disk")  # fmt: skip
    with tempfile.TemporaryDirectory(prefix="qcs_bench_results_") as tmp:
        for duration in args.durations:
            for figures in kinds:
                where = Path(tmp) / f"{duration:g}_{figures}"
                where.mkdir()
                report(fly(duration, figures, where))
    return 0


if __name__ == "__main__":
    sys.exit(main())
