"""The results folder of a run: its layout, the per-vehicle telemetry merge, and loading it back.

Layout (the project's DESIGN conventions)::

    <root>/<scenario>_<YYYYmmdd-HHMMSS>/
        scenario.toml                    the scenario as run (defaults filled in)
        telemetry/<sysid>_<name>.parquet plant + controller telemetry, one row per plant sample
        telemetry/units.json             unit of every telemetry column
        mavlink/<sysid>_<name>.tlog      the HIL link: every message between gateway and autopilot
        mavlink/<sysid>_<name>.gcs.tlog  what a ground station connected to the vehicle receives
        ulog/<sysid>_<name>.ulg          PX4 ULog of the vehicle (Flight Review, PlotJuggler, pyulog)
        metrics.json                     see :mod:`quadcosim.results.metrics`
        figures/*.png, figures/flight.gif  see :mod:`quadcosim.results.figures`
        report.md, report.html           see :mod:`quadcosim.results.report`
        timing.json                      machine-dependent figures (the only file that differs between reruns)
        .run/                            the run's work folder (configs, logs, status, and while it
                                         flies the telemetry spools <sysid>_<name>.plant.spool and
                                         .control.spool); removed after a good run

"""


from __future__ import annotations

import datetime as _dt
import json
import logging
import re
from pathlib import Path

from quadcosim.fmu.variables import OUTPUTS

log = logging.getLogger(__name__)


TELEMETRY_DIR = "telemetry"
TELEMETRY_SUFFIX = ".parquet"
MAVLINK_DIR = "mavlink"
ULOG_DIR = "ulog"
FIGURES_DIR = "figures"
#: the run's private work folder (configs, logs, status, telemetry spools)
WORK_DIR = ".run"
SCENARIO_FILE = "scenario.toml"
METRICS_FILE = "metrics.json"
TIMING_FILE = "timing.json"
REPORT_FILE = "report.md"
REPORT_HTML_FILE = "report.html"
#: the team's flight in the XY plane, under FIGURES_DIR
ANIMATION_FILE = "flight.gif"
UNITS_FILE = "units.json"

#: FMU outputs in the order the gateway writes them: the FMU's declared outputs.
PLANT_OUTPUTS: tuple[str, ...] = OUTPUTS
#: Controller columns (DESIGN: "Results folder").
CONTROL_COLUMNS: tuple[str, ...] = (
    "x_ref", "y_ref", "z_ref", "phi_ref", "theta_ref", "psi_ref",
    "U1", "U2", "U3", "U4", "omega_cmd_1", "omega_cmd_2", "omega_cmd_3", "omega_cmd_4",
)
#: The plant CSV's applied rotor commands keep their meaning under this prefix in the merged
#: file, because ``omega_cmd_j`` there is the controller's command (DESIGN's telemetry columns).
APPLIED_PREFIX = "omega_applied_"




class ResultsError(RuntimeError):
    """A results folder or one of its files is unusable; the message names the file and the fix."""


# --------------------------------------------------------------------------------------------
# layout


#: the subfolders every run folder has
RESULT_DIRS = (TELEMETRY_DIR, MAVLINK_DIR, ULOG_DIR, FIGURES_DIR)


def run_folder_name(scenario_name: str, when: _dt.datetime) -> str:
    """``<scenario>_<YYYYmmdd-HHMMSS>``; characters unsafe in file names become ``-``."""
    safe = re.sub(r"[^A-Za-z0-9_.-]+", "-", scenario_name).strip("-") or "run"
    return f"{safe}_{when.strftime('%Y%m%d-%H%M%S')}"


def create_run_folder(root: str | Path, scenario_name: str, when: _dt.datetime | None = None) -> Path:
    """Create and return a fresh run folder under ``root`` with its subfolders.

    If the name is taken (two runs in the same second), ``-2``, ``-3`` … is appended.
    """
    root = Path(root)
    when = when or _dt.datetime.now()
    base = run_folder_name(scenario_name, when)
    folder = root / base
    n = 2
    while folder.exists():
        folder = root / f"{base}-{n}"
        n += 1
    for sub in RESULT_DIRS:
        (folder / sub).mkdir(parents=True, exist_ok=True)
    return folder


def vehicle_stem(sysid: int, name: str) -> str:
    """``<sysid>_<name>``, the stem of every per-vehicle file."""
    if sysid < 1:
        raise ValueError(f"sysid must be >= 1 (vehicle i has sysid i + 1), got {sysid}")
    return f"{sysid}_{name}"


def telemetry_path(folder: str | Path, sysid: int, name: str) -> Path:
    """``telemetry/<sysid>_<name>.parquet`` of a run folder."""
    return Path(folder) / TELEMETRY_DIR / f"{vehicle_stem(sysid, name)}{TELEMETRY_SUFFIX}"


def tlog_path(folder: str | Path, sysid: int, name: str) -> Path:
    """``mavlink/<sysid>_<name>.tlog``: the vehicle's HIL link as the gateway saw it."""
    return Path(folder) / MAVLINK_DIR / f"{vehicle_stem(sysid, name)}.tlog"


def gcs_tlog_path(folder: str | Path, sysid: int, name: str) -> Path:
    """``mavlink/<sysid>_<name>.gcs.tlog``: what a ground station connected to the vehicle receives."""
    return Path(folder) / MAVLINK_DIR / f"{vehicle_stem(sysid, name)}.gcs.tlog"


def ulog_path(folder: str | Path, sysid: int, name: str) -> Path:
    """``ulog/<sysid>_<name>.ulg`` of a run folder."""
    return Path(folder) / ULOG_DIR / f"{vehicle_stem(sysid, name)}.ulg"


PLANT_PART_SUFFIX = ".plant.spool"
CONTROL_PART_SUFFIX = ".control.spool"


def plant_part_path(folder: str | Path, sysid: int, name: str) -> Path:
    """The gateway's spool of a vehicle's plant rows while the run flies (input of the merge)."""
    return Path(folder) / WORK_DIR / f"{vehicle_stem(sysid, name)}{PLANT_PART_SUFFIX}"


def control_part_path(folder: str | Path, sysid: int, name: str) -> Path:
    """The controller's spool of a vehicle's control rows while the run flies (input of the merge)."""
    return Path(folder) / WORK_DIR / f"{vehicle_stem(sysid, name)}{CONTROL_PART_SUFFIX}"


# --------------------------------------------------------------------------------------------
# timing.json


def write_timing(folder: str | Path, *, wall_time_s: float, sim_time_s: float, **extra: object) -> Path:
    """Write ``timing.json``: the machine-dependent figures of a run, kept apart from ``metrics.json``.

    Parameters
    ----------
    folder : run folder
    wall_time_s : wall-clock duration of the flight [s]
    sim_time_s : simulated duration [s]
    **extra : further JSON-able figures (e.g. ``steps``, ``n_vehicles``, ``peak_rss_mb``)

    The real-time factor is ``sim_time_s / wall_time_s`` (> 1: faster than real time).
    """
    if wall_time_s < 0 or sim_time_s < 0:
        raise ValueError(f"wall_time_s and sim_time_s must be >= 0, got {wall_time_s}, {sim_time_s}")
    data: dict[str, object] = {
        "wall_time_s": float(wall_time_s),
        "sim_time_s": float(sim_time_s),
        "real_time_factor": float(sim_time_s / wall_time_s) if wall_time_s > 0 else None,
    }
    clash = sorted(set(extra) & set(data))
    if clash:
        raise ValueError(f"timing fields {clash} are computed here; do not pass them in **extra")
    data.update(extra)
    path = Path(folder) / TIMING_FILE
    path.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    return path


def write_scenario(folder: str | Path, toml_text: str) -> Path:
    """Store the scenario as run (e.g. ``quadcosim.core.schema.scenario.dump_scenario(s)``) as ``scenario.toml``."""
    path = Path(folder) / SCENARIO_FILE
    path.write_text(toml_text, encoding="utf-8")
    return path
