"""Fixtures for the plant FMU tests: the real Quadrotor.fmu (FMI 2.0 and 3.0) through fmpy's
low-level API."""

from __future__ import annotations

import ctypes
import itertools
import math
import shutil
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import pytest
from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from fmpy.fmi3 import FMU3Slave
from fmpy.logging import addLoggerProxy

from quadcosim.fmu.build import ensure_fmu

#: parameters that switch off the non-smooth and aerodynamic extras
NO_AERO = {"Cx": 0.0, "Cy": 0.0, "Cz": 0.0, "rotor_solidity": 0.0, "hub_height": 0.0}
M, G, B = 0.53, 9.81, 3.13e-5
HOVER = math.sqrt(M * G / (4.0 * B))


# fmpy's native logger proxy (which formats the variadic arguments) keeps ONE process-wide
# Python callback: every addLoggerProxy call replaces it. So one dispatcher lives for the whole
# session and routes each message to its instance by name.
_LOGS: dict[str, list[tuple[int, str, str]]] = {}


def _dispatch(env, instance_name, status, category, message):  # noqa: ANN001 (ctypes)
    _LOGS.setdefault(instance_name.decode(), []).append((status, category.decode(), message.decode()))


_LOGGER = fmi2CallbackLoggerTYPE(_dispatch)
_COUNTER = itertools.count()


@pytest.fixture(scope="session")
def fmu_path():
    return ensure_fmu()


@pytest.fixture(scope="session")
def model_description(fmu_path):
    return read_model_description(str(fmu_path))


@pytest.fixture(scope="session")
def unzipped(fmu_path, tmp_path_factory):
    folder = tmp_path_factory.mktemp("fmu")
    extract(str(fmu_path), str(folder))
    yield folder
    shutil.rmtree(folder, ignore_errors=True)


@dataclass
class Instance:
    """One FMU instance and what it logged."""

    slave: FMU2Slave
    vr: dict[str, int]
    types: dict[str, str]
    messages: list[tuple[int, str, str]] = field(default_factory=list)
    time: float = 0.0

    def set(self, values: Mapping[str, float]) -> None:
        for name, value in values.items():
            if self.types[name] == "Integer":
                self.slave.setInteger([self.vr[name]], [int(value)])
            else:
                self.slave.setReal([self.vr[name]], [float(value)])

    def commands(self, omegas: Sequence[float]) -> None:
        self.set({f"omega_cmd_{j + 1}": w for j, w in enumerate(omegas)})

    def get(self, *names: str) -> np.ndarray:
        return np.array(self.slave.getReal([self.vr[n] for n in names]))

    def on_ground(self) -> bool:
        return bool(self.slave.getBoolean([self.vr["on_ground"]])[0])

    def step(self, h: float) -> None:
        self.slave.doStep(self.time, h)
        self.time += h

    def run(self, duration: float, h: float, names: Sequence[str]) -> np.ndarray:
        """Steps of h for duration; rows of [t, *names] after each step."""
        rows = []
        for _ in range(int(round(duration / h))):
            self.step(h)
            rows.append([self.time, *self.get(*names)])
        return np.array(rows)

    def errors(self) -> list[str]:
        return [m for status, _cat, m in self.messages if status >= 3]


@pytest.fixture
def make_instance(model_description, unzipped) -> Iterator[Callable[..., Instance]]:
    """Factory: ``make_instance(params, init=True)`` -> an initialized Instance."""
    md = model_description
    vr = {v.name: v.valueReference for v in md.modelVariables}
    types = {v.name: v.type for v in md.modelVariables}
    made: list[tuple[Instance, object]] = []

    def factory(params: Mapping[str, float] | None = None, init: bool = True, name: str = "q") -> Instance:
        instance_name = f"{name}{next(_COUNTER)}"
        inst = Instance(
            FMU2Slave(guid=md.guid, unzipDirectory=str(unzipped),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName=instance_name),
            vr, types, messages=_LOGS.setdefault(instance_name, []),
        )
        callbacks = fmi2CallbackFunctions()
        callbacks.logger = _LOGGER
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        addLoggerProxy(ctypes.byref(callbacks))
        inst.slave.instantiate(callbacks=callbacks, loggingOn=True)
        made.append((inst, callbacks))
        inst.slave.setupExperiment(startTime=0.0)
        inst.slave.enterInitializationMode()
        if params:
            inst.set(params)
        if init:
            inst.slave.exitInitializationMode()
        return inst

    yield factory
    for inst, _cb in made:
        inst.slave.fmi2FreeInstance(inst.slave.component)
    for inst, _cb in made:
        try:
            inst.slave.freeLibrary()
        except Exception:  # noqa: BLE001 (the library may already be unloaded)
            pass


# ---- FMI 3.0: the same plant through fmpy's FMU3Slave ----

@pytest.fixture(scope="session")
def fmu3_path():
    return ensure_fmu(fmi=3)


@pytest.fixture(scope="session")
def model_description3(fmu3_path):
    return read_model_description(str(fmu3_path))


@pytest.fixture(scope="session")
def unzipped3(fmu3_path, tmp_path_factory):
    folder = tmp_path_factory.mktemp("fmu3")
    extract(str(fmu3_path), str(folder))
    yield folder
    shutil.rmtree(folder, ignore_errors=True)


@dataclass
class Instance3(Instance):
    """One FMI 3.0 instance (``slave`` is an FMU3Slave) with the FMI 2.0 Instance's methods."""

    def set(self, values: Mapping[str, float]) -> None:
        for name, value in values.items():
            if self.types[name] == "Int32":
                self.slave.setInt32([self.vr[name]], [int(value)])
            else:
                self.slave.setFloat64([self.vr[name]], [float(value)])

    def get(self, *names: str) -> np.ndarray:
        return np.array(self.slave.getFloat64([self.vr[n] for n in names]))

    def on_ground(self) -> bool:
        return bool(self.slave.getBoolean([self.vr["on_ground"]])[0])

    def step(self, h: float) -> None:
        event, terminate, early, last = self.slave.doStep(self.time, h)
        assert (event, terminate, early) == (False, False, False)
        self.time += h
        assert last == self.time


def instantiate3(md, unzipped, name: str, messages: list[tuple[int, str, str]], guid: str | None = None,
                 **kwargs) -> FMU3Slave:
    """An instantiated FMU3Slave whose log messages go to ``messages`` as (status, category, text);
    ``guid`` replaces the instantiationToken of ``md``."""

    def log(env, status, category, message):  # noqa: ANN001 (ctypes)
        messages.append((status, category.decode(), message.decode()))

    slave = FMU3Slave(guid=guid or md.guid, unzipDirectory=str(unzipped),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
    slave.instantiate(loggingOn=True, logMessage=log, **kwargs)
    return slave


@pytest.fixture
def make_instance3(model_description3, unzipped3) -> Iterator[Callable[..., Instance3]]:
    """Factory: ``make_instance3(params, init=True)`` -> an initialized Instance3."""
    md = model_description3
    vr = {v.name: v.valueReference for v in md.modelVariables}
    types = {v.name: v.type for v in md.modelVariables}
    made: list[Instance3] = []

    def factory(params: Mapping[str, float] | None = None, init: bool = True, name: str = "q") -> Instance3:
        messages: list[tuple[int, str, str]] = []
        slave = instantiate3(md, unzipped3, f"{name}{next(_COUNTER)}", messages)
        inst = Instance3(slave, vr, types, messages=messages)
        made.append(inst)
        slave.enterInitializationMode(startTime=0.0)
        if params:
            inst.set(params)
        if init:
            slave.exitInitializationMode()
        return inst

    yield factory
    for inst in made:
        inst.slave.fmi3FreeInstance(inst.slave.component)
    for inst in made:
        try:
            inst.slave.freeLibrary()
        except Exception:  # noqa: BLE001 (the library may already be unloaded)
            pass
