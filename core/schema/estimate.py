"""What a run will cost before it flies: the disk its results folder takes and its wall time.

Both are estimates from the scenario alone, calibrated on a real run (``paper_scenario1``: 60 s,
3 vehicles, dt 4 ms, every step written: 86.2 MB, i.e. ~1,910 bytes per vehicle and step, and
2.65 s of lockstep flight, ~17,000 vehicle steps per wall second, on the development machine):

* every written row of a vehicle (``duration / dt / results.decimation`` of them) is CSV text
  twice over: the merged ``telemetry/<sysid>_<name>.csv`` (44 columns) and the ``raw/``
  plant and control CSVs it was merged from (29 + 16 columns), about 18 bytes per cell
  (measured 810 + 815 bytes per row): :data:`CSV_CELLS_PER_ROW` × :data:`BYTES_PER_CELL`;
* every step, written or not, is a HIL exchange in ``mavlink/<sysid>_<name>.tlog``: 269 bytes
  measured, :data:`TLOG_BYTES_PER_STEP`;
* figures, report and metrics: about 1 MB a run, :data:`FIXED_BYTES`.

On the six shipped scenarios the estimate is within -8 % (``scenario1_estimator``: noisy sensors
write longer numbers) and +20 % (``paper_scenario2_moving``: its obstacles' telemetry has 29
columns, no control log) of the folder's size, +9 % for ``paper_scenario1``. A lockstep run takes
``steps × vehicles / VEHICLE_STEPS_PER_S`` plus start-up and file writing (:data:`FIXED_WALL_S`);
a real-time run ``duration / speed`` plus the same.

:meth:`quadcosim.core.schema.scenario.Scenario.estimated_disk_bytes` and
:meth:`~quadcosim.core.schema.scenario.Scenario.estimated_wall_s` call these;
``quadcosim validate`` and ``quadcosim run`` print :func:`warnings` before a run.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the scenario module calls this one
    from quadcosim.core.schema.scenario import Scenario

#: CSV cells of one written row of a vehicle: merged telemetry (44) + raw plant (29) + raw control (16)
CSV_CELLS_PER_ROW = 44 + 29 + 16
#: bytes of one CSV cell, digits and separator (measured ~18 in paper_scenario1; noisy sensors, more)
BYTES_PER_CELL = 20
#: bytes of one step in a vehicle's tlog (HIL_SENSOR, HIL_GPS, state and actuator frames, stamps)
TLOG_BYTES_PER_STEP = 270
#: figures, report, metrics and scenario of a run
FIXED_BYTES = 2_000_000
#: lockstep throughput, vehicle steps per wall second: conservative, 2000 steps/s for a team of
#: three (17,000 vehicle steps/s measured on the development machine for paper_scenario1)
VEHICLE_STEPS_PER_S = 6000.0
#: start-up of the processes, the CSV text, metrics and figures of a run [s]
FIXED_WALL_S = 15.0

#: above these, ``quadcosim validate`` and ``quadcosim run`` warn before the run
DISK_WARNING_BYTES = 5e9
WALL_WARNING_S = 3600.0


def estimated_disk_bytes(scenario: Scenario) -> int:
    """Bytes of the results folder of one run of ``scenario`` (see the module's calibration)."""
    steps = scenario.steps + 1  # the first row is at t = 0
    rows = -(-steps // scenario.results.decimation)
    per_vehicle = rows * CSV_CELLS_PER_ROW * BYTES_PER_CELL + steps * TLOG_BYTES_PER_STEP
    return int(len(scenario.vehicles) * per_vehicle + FIXED_BYTES)


def estimated_wall_s(scenario: Scenario, mode: str | None = None, speed: float | None = None) -> float:
    """Wall-clock seconds of one run of ``scenario`` (``mode`` and ``speed`` override the
    scenario's, as ``quadcosim run --realtime --speed X`` does)."""
    mode = mode or scenario.mode
    if mode == "realtime":
        return scenario.duration / (speed or scenario.speed) + FIXED_WALL_S
    return (scenario.steps + 1) * len(scenario.vehicles) / VEHICLE_STEPS_PER_S + FIXED_WALL_S


def _size(n: float) -> str:
    return f"{n / 1e9:.1f} GB" if n >= 1e9 else f"{n / 1e6:.0f} MB"


def _duration(s: float) -> str:
    return f"{s / 3600:.1f} h" if s >= 3600 else f"{s / 60:.0f} min"


def warnings(scenario: Scenario, runs: int = 1, mode: str | None = None, speed: float | None = None) -> list[str]:
    """The warnings before ``runs`` runs of ``scenario`` (``--compare`` flies two): a results
    folder above :data:`DISK_WARNING_BYTES`, a wall time above :data:`WALL_WARNING_S`; each
    says what to change. Empty when neither is exceeded."""
    out = []
    disk = estimated_disk_bytes(scenario) * runs
    wall = estimated_wall_s(scenario, mode, speed) * runs
    what = f"{scenario.duration:g} s × {len(scenario.vehicles)} vehicle(s)" + (f", {runs} runs" if runs > 1 else "")
    d = scenario.results.decimation
    if disk > DISK_WARNING_BYTES:
        written = "every step written" if d == 1 else f"1 step in {d} written"
        out.append(f"{scenario.name}: the results will take about {_size(disk)} of disk ({what} at dt "
                   f"{scenario.dt * 1e3:g} ms, {written}; over {_size(DISK_WARNING_BYTES)}): raise "
                   "results.decimation, shorten duration or fly fewer vehicles")
    if wall > WALL_WARNING_S:
        if (mode or scenario.mode) == "realtime":
            how, fix = f"in real time at speed {speed or scenario.speed:g}", "raise the speed, shorten duration"
        else:
            how, fix = f"{scenario.steps + 1} lockstep steps", "shorten duration, raise dt or fly fewer vehicles"
        out.append(f"{scenario.name}: the run will take about {_duration(wall)} of wall time ({what}, {how}; "
                   f"over {_duration(WALL_WARNING_S)}): {fix}")
    return out
