"""A finished run loaded back: its scenario and every vehicle's telemetry as arrays.

A vehicle's columns are read from its Parquet file when first asked for (:class:`Columns`), so
loading a run costs only what its reader uses: a metric of positions never reads the rotor
speeds.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from quadcosim.core.schema.scenario import Scenario, ScenarioError, load_scenario
from quadcosim.results.layout import SCENARIO_FILE, TELEMETRY_DIR, TELEMETRY_SUFFIX, ResultsError
from quadcosim.results.telemetry import is_text_type, read_columns, read_telemetry, row_count

log = logging.getLogger(__name__)

_TELEMETRY_NAME = re.compile(r"^(?P<sysid>\d+)_(?P<name>.+)\.(?P<kind>parquet|csv)$")


class Columns(Mapping):
    """The numeric (or the text) columns of one telemetry file, read on first access and kept.

    The first access reads every column of its kind at once: one pass over the file costs
    less than many, and a reader that needs one column of a vehicle needs most of them."""

    def __init__(self, path: Path, names: tuple[str, ...]) -> None:
        self.path = path
        self._names = names
        self._cache: dict[str, object] = {}

    def __getitem__(self, name: str):
        if name not in self._cache:
            if name not in self._names:
                raise KeyError(name)
            self._cache.update(read_columns(self.path, [n for n in self._names if n not in self._cache]))
        return self._cache[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._names)

    def __len__(self) -> int:
        return len(self._names)

    def __contains__(self, name: object) -> bool:
        return name in self._names

    def fresh(self) -> Columns:
        """The same columns with nothing read yet (what a reader that drops them when done uses)."""
        return Columns(self.path, self._names)


def _columns(path: Path) -> tuple[Mapping[str, np.ndarray], Mapping[str, tuple[str, ...]]]:
    """A telemetry file's numeric and text columns: lazy for Parquet, read whole for CSV."""
    if path.suffix == ".csv":
        return read_telemetry(path)
    import pyarrow.parquet as pq

    try:
        schema = pq.read_schema(path)
    except (OSError, ValueError) as exc:
        raise ResultsError(f"cannot read telemetry file {path}: {exc}") from exc
    text = tuple(f.name for f in schema if is_text_type(f.type))
    numeric = tuple(n for n in schema.names if n not in text)
    if "t" not in numeric:
        raise ResultsError(f"{path}: no numeric 't' column (simulation time [s])")
    return Columns(path, numeric), Columns(path, text)

def _rows(path: Path, data: Mapping[str, np.ndarray]) -> int:
    """Row count of a telemetry file: a Parquet file's from its footer (reading ``t`` would read
    every numeric column of the vehicle, see :class:`Columns`), a CSV's from its columns."""
    if isinstance(data, Columns):
        return row_count(path)
    return len(data["t"])


# --------------------------------------------------------------------------------------------
# loading a run back


@dataclass(frozen=True)
class VehicleRun:
    """The telemetry of one vehicle.

    Attributes
    ----------
    sysid : MAVLink system id (vehicle index + 1)
    name : vehicle name from the scenario
    role : ``leader``, ``follower`` or ``obstacle``
    data : column name → 1-D float array (text columns such as ``mode`` are in ``text``)
    text : column name → tuple of strings
    """

    sysid: int
    name: str
    role: str
    data: Mapping[str, np.ndarray]
    text: Mapping[str, tuple[str, ...]] = field(default_factory=dict)

    @property
    def t(self) -> np.ndarray:
        """Sample times [s]."""
        return self.data["t"]

    def has(self, *columns: str) -> bool:
        """Whether every named numeric column is present."""
        return all(c in self.data for c in columns)

    def position(self) -> np.ndarray:
        """(N, 3) positions, NED [m]."""
        return np.column_stack([self.data["x"], self.data["y"], self.data["z"]])

    def fresh(self) -> VehicleRun:
        """This vehicle with its file-backed columns not yet read (see :meth:`Columns.fresh`), so
        what one reader loads is freed when it is done with it."""
        data = self.data.fresh() if isinstance(self.data, Columns) else self.data
        text = self.text.fresh() if isinstance(self.text, Columns) else self.text
        return VehicleRun(sysid=self.sysid, name=self.name, role=self.role, data=data, text=text)

    def reference(self) -> np.ndarray | None:
        """(N, 3) position references, NED [m], or None without reference columns."""
        if not self.has("x_ref", "y_ref", "z_ref"):
            return None
        return np.column_stack([self.data["x_ref"], self.data["y_ref"], self.data["z_ref"]])


@dataclass(frozen=True)
class Run:
    """A loaded results folder: its scenario (``scenario.toml``, typed; None when the folder has
    none) and vehicles."""

    folder: Path
    scenario: Scenario | None
    vehicles: tuple[VehicleRun, ...]

    @property
    def name(self) -> str:
        """Scenario name, or the folder's name."""
        return self.scenario.name if self.scenario is not None else self.folder.name

    def team(self) -> tuple[VehicleRun, ...]:
        """Leader and followers, in sysid order."""
        return tuple(v for v in self.vehicles if v.role != "obstacle")

    def obstacles(self) -> tuple[VehicleRun, ...]:
        """Moving-obstacle vehicles."""
        return tuple(v for v in self.vehicles if v.role == "obstacle")

    def leader(self) -> VehicleRun | None:
        """The leader (the first vehicle with role ``leader``), or None."""
        return next((v for v in self.vehicles if v.role == "leader"), None)

    def vehicle(self, name: str) -> VehicleRun:
        """The vehicle called ``name``; KeyError lists the names there are."""
        for v in self.vehicles:
            if v.name == name:
                return v
        raise KeyError(f"no vehicle {name!r} in run {self.folder}; vehicles: {[v.name for v in self.vehicles]}")


def read_scenario(folder: str | Path) -> Scenario | None:
    """The run's ``scenario.toml`` (None if the file is absent).

    Raises
    ------
    ResultsError
        The file is there but is not a valid scenario (every problem listed).
    """
    path = Path(folder) / SCENARIO_FILE
    if not path.exists():
        log.warning("%s has no %s; roles are guessed (sysid 1 = leader)", folder, SCENARIO_FILE)
        return None
    try:
        return load_scenario(path)
    except ScenarioError as exc:
        raise ResultsError(str(exc)) from exc


def scenario_roles(scenario: Scenario | None) -> dict[str, str]:
    """Vehicle name → role (``leader``/``follower``/``obstacle``) of a scenario's vehicles (empty without one)."""
    if scenario is None:
        return {}
    roles = {v.name: v.role for v in scenario.team}
    roles.update({m.name: "obstacle" for m in scenario.moving_obstacles})
    return roles


def load_run(folder: str | Path) -> Run:
    """Load a results folder: ``scenario.toml`` and every ``telemetry/<sysid>_<name>.parquet``
    (or ``.csv``, as ``quadcosim export`` writes them).

    Roles come from the scenario; a vehicle the scenario does not name is the leader if its
    sysid is 1 and a follower otherwise. A telemetry file without rows is left out (logged).
    """
    folder = Path(folder)
    tdir = folder / TELEMETRY_DIR
    if not tdir.is_dir():
        raise ResultsError(f"{folder} is not a run folder: it has no {TELEMETRY_DIR}/ subfolder")
    scenario = read_scenario(folder)
    roles = scenario_roles(scenario)
    found: dict[tuple[int, str], Path] = {}
    for p in sorted(tdir.iterdir(), key=lambda q: q.suffix != TELEMETRY_SUFFIX):  # Parquet first
        m = _TELEMETRY_NAME.match(p.name)
        if m:
            found.setdefault((int(m["sysid"]), m["name"]), p)
    if not found:
        raise ResultsError(f"{tdir} holds no <sysid>_<name>{TELEMETRY_SUFFIX} telemetry files")
    vehicles = []
    for (sysid, name), p in sorted(found.items()):
        data, text = _columns(p)
        if _rows(p, data) == 0:
            log.warning("%s has no rows (the run stopped before this vehicle flew); it is left out", p)
            continue
        role = roles.get(name, "leader" if sysid == 1 else "follower")
        vehicles.append(VehicleRun(sysid=sysid, name=name, role=role, data=data, text=text))
    return Run(folder=folder, scenario=scenario, vehicles=tuple(vehicles))
