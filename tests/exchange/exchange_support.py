"""Helpers of the exchange FMU tests: the built FMUs, an fmpy driver, recorded closed-loop flights (fixtures in conftest.py)."""

from __future__ import annotations

import ctypes
import itertools
import math
import shutil
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CoSimulation,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from quadcosim.controller.autopilot.cascades import nominal_params
from quadcosim.controller.laws.cascade import Cascade
from quadcosim.controller.laws.inner_loops import make_inner_loop
from quadcosim.controller.laws.position import PositionController
from quadcosim.controller.team.planner import TeamPlanner
from quadcosim.core.schema.scenario import load_scenario
from quadcosim.core.vehicle import load_vehicle
from quadcosim.fmu.build import ensure_fmu

from quadcosim.exchange.specs import ensure_exchange_fmus

ROOT = Path(__file__).resolve().parents[2]
SCENARIO1 = ROOT / "scenarios" / "paper_scenario1.toml"
#: recorded flight: scenario 1's follower 1 (it joins the triangle), this long [s]
FLIGHT_SECONDS = 6.0

# The layer calls the logger as logger(env, name, status, category, "%s", text): a callback with
# one argument more than the fixed ones reads the text (the first variadic argument, passed like
# a fixed one on the platforms built here). No fmpy logger proxy (a process-wide global) is used.
_LOGGER_T = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p,
                             ctypes.c_char_p, ctypes.c_char_p)
_LOGS: dict[str, list[tuple[int, str, str]]] = {}


def _log(env, name, status, category, fmt, arg):
    text = arg if fmt == b"%s" and arg is not None else fmt
    _LOGS.setdefault(name.decode(), []).append((status, category.decode(), text.decode(errors="replace")))


_LOGGER = _LOGGER_T(_log)
_COUNTER = itertools.count()


@dataclass
class Slave:
    """One FMU instance through fmpy's FMU2Slave, variables by name."""

    slave: FMU2Slave
    vr: dict[str, int]
    types: dict[str, str]
    messages: list[tuple[int, str, str]]
    callbacks: object
    time: float = 0.0
    closed: bool = field(default=False)

    def set(self, values: Mapping[str, float | int | bool]) -> None:
        for name, value in values.items():
            kind = self.types[name]
            if kind == "Integer":
                self.slave.setInteger([self.vr[name]], [int(value)])
            elif kind == "Boolean":
                self.slave.setBoolean([self.vr[name]], [bool(value)])
            else:
                self.slave.setReal([self.vr[name]], [float(value)])

    def set_reals(self, names: Sequence[str], values: Sequence[float]) -> None:
        self.slave.setReal([self.vr[n] for n in names], list(values))

    def get(self, names: Sequence[str]) -> list[float]:
        return list(self.slave.getReal([self.vr[n] for n in names]))

    def step(self, h: float) -> None:
        self.slave.doStep(self.time, h)
        self.time += h

    def errors(self) -> list[str]:
        return [m for status, _c, m in self.messages if status >= 3]

    def close(self) -> None:
        if not self.closed:
            self.slave.fmi2FreeInstance(self.slave.component)
            self.closed = True


class Fmu:
    """An unpacked FMU and a factory of its instances."""

    def __init__(self, path: Path, folder: Path) -> None:
        self.path = path
        self.folder = folder
        extract(str(path), str(folder))
        self.md = read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.types = {v.name: v.type for v in self.md.modelVariables}
        self.made: list[Slave] = []

    def instance(self, params: Mapping[str, float | int | bool] | None = None, init: bool = True,
                 resources: Path | None = None) -> Slave:
        """An instance in Initialization Mode with ``params`` set; initialized unless ``init`` is False.

        ``resources``: the resource location to instantiate with (fmpy's ``instantiate`` always
        names the unpacked FMU's own ``resources/``; this calls ``fmi2Instantiate`` itself)."""
        name = f"{self.md.coSimulation.modelIdentifier}{next(_COUNTER)}"
        callbacks = fmi2CallbackFunctions()
        callbacks.logger = ctypes.cast(_LOGGER, fmi2CallbackLoggerTYPE)
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        slave = FMU2Slave(guid=self.md.guid, unzipDirectory=str(self.folder),
                          modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        if resources is None:
            slave.instantiate(callbacks=callbacks, loggingOn=True)
        else:
            slave.callbacks = callbacks
            slave.component = slave.fmi2Instantiate(name.encode(), fmi2CoSimulation, self.md.guid.encode(),
                                                     resources.as_uri().encode(), ctypes.byref(callbacks), False, True)
            assert slave.component, _LOGS.get(name)
        inst = Slave(slave, self.vr, self.types, _LOGS.setdefault(name, []), callbacks)
        self.made.append(inst)
        slave.setupExperiment(startTime=0.0)
        slave.enterInitializationMode()
        if params:
            inst.set(params)
        if init:
            slave.exitInitializationMode()
        return inst

    def close(self) -> None:
        for inst in self.made:
            inst.close()


@pytest.fixture(scope="session")
def exchange_fmus() -> dict[str, Path]:
    return ensure_exchange_fmus()


@pytest.fixture(scope="session")
def controller_fmu(exchange_fmus, tmp_path_factory) -> Iterator[Fmu]:
    fmu = Fmu(exchange_fmus["controller"], tmp_path_factory.mktemp("controller"))
    yield fmu
    fmu.close()
    shutil.rmtree(fmu.folder, ignore_errors=True)


@pytest.fixture(scope="session")
def reference_fmu(exchange_fmus, tmp_path_factory) -> Iterator[Fmu]:
    fmu = Fmu(exchange_fmus["reference"], tmp_path_factory.mktemp("reference"))
    yield fmu
    fmu.close()
    shutil.rmtree(fmu.folder, ignore_errors=True)


@pytest.fixture(scope="session")
def scenario1():
    return load_scenario(SCENARIO1)


@dataclass(frozen=True)
class Flight:
    """A closed-loop flight of the plant FMU with the Python cascade: per step the cascade's
    13 state floats, 11 reference floats and its 11 outputs (Cascade.step_floats)."""

    inner: str
    index: int
    dt: float
    states: list[tuple[float, ...]]
    refs: list[tuple[float, ...]]
    outputs: list[tuple[float, ...]]


PLANT_STATE = ("x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi", "p", "q", "r")


def python_cascade(vehicle: str, inner: str) -> Cascade:
    """The cascade ``build_cascade(vehicle, inner)`` builds, not compiled: the Python reference."""
    p = nominal_params(vehicle)
    return Cascade(p, PositionController(p), make_inner_loop(inner, p))


def fly(scenario, index: int, inner: str, seconds: float, tmp: Path) -> Flight:
    """Fly vehicle ``index`` of ``scenario`` with the plant FMU (fmpy) and the Python cascade
    (:func:`python_cascade`) on TeamPlanner's references, recording each step."""
    vehicle = scenario.team[index]
    plant = Fmu(ensure_fmu(), tmp)
    params = dict(load_vehicle(vehicle.vehicle))
    px, py, pz = vehicle.position
    params.update(x0=px, y0=py, z0=pz, psi0=vehicle.yaw, omega0=nominal_params(vehicle.vehicle).hover_omega)
    inst = plant.instance({k: v for k, v in params.items() if k in plant.vr})
    cascade = python_cascade(vehicle.vehicle, inner)
    planner = TeamPlanner(scenario)
    none = [None] * len(scenario.team)
    dt = scenario.dt
    states, refs, outputs = [], [], []
    try:
        for k in range(round(seconds / dt)):
            t = k * dt
            s = (t, *inst.get(PLANT_STATE))
            ref = planner.update_values(t, none)[index]
            v = cascade.step_floats(s, ref, dt)
            states.append(s)
            refs.append(tuple(ref))
            outputs.append(tuple(v))
            inst.set_reals([f"omega_cmd_{j}" for j in range(1, 5)], v[7:11])
            inst.step(dt)
    finally:
        plant.close()
    return Flight(inner, index, dt, states, refs, outputs)


@pytest.fixture(scope="session")
def flights(scenario1, tmp_path_factory) -> dict[str, Flight]:
    """Scenario 1's follower 1 flown for FLIGHT_SECONDS with each inner loop."""
    return {inner: fly(scenario1, 1, inner, FLIGHT_SECONDS, tmp_path_factory.mktemp(f"plant_{inner}"))
            for inner in ("anfis", "backstepping")}


def same_bits(a: float, b: float) -> bool:
    """Equal as IEEE doubles, sign of zero included (NaN equals NaN)."""
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return a == b and math.copysign(1.0, a) == math.copysign(1.0, b)
