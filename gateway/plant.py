"""The quadrotor FMU in the project's SI names, over fmpy's low-level FMI 2.0 API.

Two layers, as around every foreign API here: the lowest turns a non-OK FMI status into a
:class:`PlantError` carrying the FMU's own logged reason; :class:`Plant` above it speaks SI
names (rotor speeds in rad/s, forces in N in NED, torques in N·m in body FRD, wind in m/s NED).

The hot path (``set_rotor_commands`` → ``step`` → ``outputs_view``) makes three raw ctypes
calls per step (fmi2SetReal, fmi2DoStep, fmi2GetReal, plus one fmi2GetBoolean for
``on_ground``) on value references and ctypes arrays prepared once, through prototypes
without argtypes so that ctypes converts no argument per call; nothing is allocated and the
instance is never re-instantiated.

Example
-------
>>> import math
>>> from quadcosim.fmu.build import ensure_fmu
>>> hover = math.sqrt(0.53 * 9.81 / (4 * 3.13e-5))  # rad/s: 4·b·Ω² = m·g (the OS4 defaults)
>>> with Plant(ensure_fmu(), {"z0": -1.0, "omega0": hover}) as plant:
...     plant.set_rotor_commands([hover] * 4)
...     for _ in range(250):
...         plant.step(0.004)
...     round(plant.time, 9), round(plant.output("z"), 9)
(1.0, -1.0)
"""

from __future__ import annotations

import ctypes
import hashlib
import itertools
import logging
import math
import os
import shutil
import tempfile
import threading
import zipfile
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import fmpy
from fmpy import fmi2
from fmpy.fmi1 import FMICallException  # fmpy raises it for FMI 2 calls too (it lives in fmi1)
from fmpy.logging import addLoggerProxy

from quadcosim.fmu.variables import OUTPUTS

log = logging.getLogger(__name__)

#: FMU inputs, in the order of :attr:`Plant.inputs` (DESIGN.md names; SI units).
ROTOR_INPUTS = ("omega_cmd_1", "omega_cmd_2", "omega_cmd_3", "omega_cmd_4")  # rad/s
FORCE_INPUTS = ("f_ext_x", "f_ext_y", "f_ext_z")  # N, NED
TORQUE_INPUTS = ("tau_ext_x", "tau_ext_y", "tau_ext_z")  # N·m, body FRD
WIND_INPUTS = ("wind_x", "wind_y", "wind_z")  # m/s, NED
INPUT_NAMES = ROTOR_INPUTS + FORCE_INPUTS + TORQUE_INPUTS + WIND_INPUTS

#: FMU outputs, in the order of :meth:`Plant.outputs`: the FMU's declared outputs (DESIGN.md
#: names, SI units: x y z [m] and vx vy vz [m/s] NED, phi theta psi [rad] ZYX, p q r [rad/s] body
#: FRD, qw qx qy qz body→NED, acc_x acc_y acc_z [m/s²] specific force body FRD, omega_1…4
#: [rad/s] actual rotor speeds, on_ground). ``on_ground`` is the one Boolean, given as 0.0 / 1.0.
OUTPUT_NAMES = OUTPUTS
OUTPUT_INDEX = {name: i for i, name in enumerate(OUTPUT_NAMES)}
_BOOLEAN_OUTPUTS = ("on_ground",)
_REAL_OUTPUTS = tuple(n for n in OUTPUT_NAMES if n not in _BOOLEAN_OUTPUTS)

_STATUS = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")


class PlantError(RuntimeError):
    """An FMI call returned Error/Fatal/Discard (or the FMU does not fit the contract).

    Attributes
    ----------
    function : str
        The FMI function that failed ("" for contract errors found when loading).
    status : int
        Its fmi2Status (-1 for contract errors).
    messages : list of str
        What the FMU logged just before failing.
    """

    def __init__(self, message: str, function: str = "", status: int = -1, messages: Iterable[str] = ()):
        super().__init__(message)
        self.function = function
        self.status = status
        self.messages = list(messages)


# fmpy's variadic-logger proxy keeps one Python logger per process, so one function serves
# every Plant and routes each message by the componentEnvironment pointer given to its FMU.
_instance_ids = itertools.count(1)
_message_sinks: dict[int, list[str]] = {}


def _fmu_logger(env, instance_name, status, category, message) -> None:  # noqa: ANN001 (ctypes)
    text = (message or b"").decode("utf-8", "replace")
    name = (instance_name or b"").decode("utf-8", "replace")
    sink = _message_sinks.get(env or 0)
    if sink is not None:
        sink.append(text)
        del sink[:-20]  # keep the latest few: they explain the failure
    level = logging.WARNING if status >= fmi2.fmi2Warning else logging.DEBUG
    log.log(level, "FMU %s [%s] %s", name, _STATUS[status] if 0 <= status < 6 else status, text)


_LOGGER_CALLBACK = fmi2.fmi2CallbackLoggerTYPE(_fmu_logger)


@dataclass(frozen=True)
class PlantState:
    """A saved plant state (see :meth:`Plant.get_state`); valid only for the Plant that made it."""

    handle: ctypes.c_void_p
    time: float
    inputs: tuple[float, ...]
    owner: int


#: Where FMU archives are extracted: one folder per archive content (SHA-256), shared by every
#: instance and process and kept, so a process that is killed leaves nothing behind that the next
#: run does not reuse (a folder per instance, removed at close, leaked one per killed vehicle).
EXTRACT_ROOT = Path(tempfile.gettempdir()) / f"quadcosim-fmu-{os.getuid() if hasattr(os, 'getuid') else 'user'}"
_extract_lock = threading.Lock()


def extracted(fmu_path: str | Path) -> Path:
    """The extracted folder of the FMU archive ``fmu_path`` (extracted once per content, atomically)."""
    fmu_path = Path(fmu_path)
    target = EXTRACT_ROOT / hashlib.sha256(fmu_path.read_bytes()).hexdigest()[:20]
    with _extract_lock:
        if (target / "modelDescription.xml").is_file():
            return target
        EXTRACT_ROOT.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=target.name + ".", dir=EXTRACT_ROOT))
        try:
            with zipfile.ZipFile(fmu_path) as archive:
                archive.extractall(tmp)
            try:
                os.rename(tmp, target)  # atomic: a process extracting the same archive at once wins or loses whole
            except OSError:
                shutil.rmtree(tmp, ignore_errors=True)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
    return target


class Plant:
    """One instance of ``Quadrotor.fmu``, stepped in co-simulation.

    Parameters
    ----------
    fmu_path : path-like
        The ``Quadrotor.fmu`` archive (extracted once per content, see :func:`extracted`) or an
        already extracted folder.
    parameters : mapping of str to float, optional
        FMU parameter values by DESIGN.md name (``m``, ``Ixx``, ``omega_max``, ``z0`` …), SI.
        Unknown names and non-finite values raise ValueError naming the parameter.
    instance_name : str
        FMI instance name (shows in the FMU's log messages).
    start_time : float
        Simulation time of the first communication point [s].

    Notes
    -----
    Inputs keep their value until set again (FMI semantics); they are written to the FMU once,
    at the next :meth:`step`.
    """

    def __init__(
        self,
        fmu_path: str | Path,
        parameters: Mapping[str, float] = (),
        instance_name: str = "quadrotor",
        start_time: float = 0.0,
    ) -> None:
        self._id = next(_instance_ids)
        self._messages: list[str] = []
        self._fmu: fmi2.FMU2Slave | None = None
        self._states: list[ctypes.c_void_p] = []
        self._failed = False
        fmu_path = Path(fmu_path)
        if not fmu_path.exists():
            raise FileNotFoundError(f"FMU not found: {fmu_path} (build it with `quadcosim fmu build`)")
        md = fmpy.read_model_description(str(fmu_path))
        if md.coSimulation is None:
            raise PlantError(f"{fmu_path} has no co-simulation interface")
        self.model_description = md
        self._variables = {v.name: v for v in md.modelVariables}
        self._check_contract(fmu_path)
        self.can_get_set_state = bool(md.coSimulation.canGetAndSetFMUstate)
        params = dict(parameters or {})
        self._check_parameters(params)

        unzip_dir = str(fmu_path if fmu_path.is_dir() else extracted(fmu_path))
        fmu = fmi2.FMU2Slave(
            guid=md.guid,
            unzipDirectory=unzip_dir,
            modelIdentifier=md.coSimulation.modelIdentifier,
            instanceName=instance_name,
        )
        self._fmu = fmu
        self._fn = fmu._functions  # raw ctypes functions, argtypes already declared by fmpy
        self._callbacks = fmi2.fmi2CallbackFunctions()
        self._callbacks.logger = _LOGGER_CALLBACK
        self._callbacks.allocateMemory = fmi2.fmi2CallbackAllocateMemoryTYPE(fmpy.calloc)
        self._callbacks.freeMemory = fmi2.fmi2CallbackFreeMemoryTYPE(fmpy.free)
        self._callbacks.stepFinished = fmi2.fmi2StepFinishedTYPE()
        self._callbacks.componentEnvironment = self._id
        addLoggerProxy(ctypes.byref(self._callbacks))
        _message_sinks[self._id] = self._messages
        try:
            self._guard("fmi2Instantiate", lambda: fmu.instantiate(callbacks=self._callbacks, loggingOn=False))
            self._c = fmu.component
            self._guard("fmi2SetupExperiment", lambda: fmu.setupExperiment(startTime=start_time))
            self._apply_parameters(params)
            self._guard("fmi2EnterInitializationMode", fmu.enterInitializationMode)
            self._guard("fmi2ExitInitializationMode", fmu.exitInitializationMode)
        except BaseException:
            self.close()
            raise
        self.parameters = params
        self._time = float(start_time)

        def vrs(names: Iterable[str]) -> ctypes.Array:
            names = tuple(names)
            return (fmi2.fmi2ValueReference * len(names))(*(self._variables[n].valueReference for n in names))

        self._in_vr = vrs(INPUT_NAMES)
        self._in_buf = (ctypes.c_double * len(INPUT_NAMES))()
        self._in_np = np.ctypeslib.as_array(self._in_buf)
        self._in_dirty = True
        self._real_out_vr = vrs(_REAL_OUTPUTS)
        self._bool_out_vr = vrs(_BOOLEAN_OUTPUTS)
        self._out_buf = (ctypes.c_double * len(OUTPUT_NAMES))()
        self._out_np = np.ctypeslib.as_array(self._out_buf)
        self._real_out_buf = (ctypes.c_double * len(_REAL_OUTPUTS))()
        self._real_out_np = np.ctypeslib.as_array(self._real_out_buf)
        self._bool_out_buf = (ctypes.c_int * len(_BOOLEAN_OUTPUTS))()
        self._real_slots = np.array([OUTPUT_INDEX[n] for n in _REAL_OUTPUTS])
        self._bool_slots = [OUTPUT_INDEX[n] for n in _BOOLEAN_OUTPUTS]
        self._n_real_out = len(_REAL_OUTPUTS)
        self._n_bool_out = len(_BOOLEAN_OUTPUTS)
        self._contiguous = bool(np.all(self._real_slots == np.arange(len(_REAL_OUTPUTS))))
        # The per-step calls go through prototypes without argtypes, every argument already a
        # ctypes object (component pointer, sizes, times): ctypes then converts nothing per
        # argument, about half of what a call costs. Same C functions, same arguments.
        bare = ctypes.CFUNCTYPE(ctypes.c_int)
        self._do_step, self._set_real, self._get_real, self._get_bool = (
            bare(ctypes.cast(self._fn[name], ctypes.c_void_p).value)
            for name in ("fmi2DoStep", "fmi2SetReal", "fmi2GetReal", "fmi2GetBoolean")
        )
        self._cp = ctypes.c_void_p(self._c)
        self._n_in_c = ctypes.c_size_t(len(INPUT_NAMES))
        self._n_real_out_c = ctypes.c_size_t(self._n_real_out)
        self._n_bool_out_c = ctypes.c_size_t(self._n_bool_out)
        self._t_c = ctypes.c_double(0.0)  # fmi2DoStep's arguments [s], set before each call
        self._dt_c = ctypes.c_double(0.0)
        self._bool_slot = self._bool_slots[0] if len(self._bool_slots) == 1 else None
        # The start values of the inputs are the FMU's, so the first step changes nothing.
        self._get_real(self._cp, self._in_vr, self._n_in_c, self._in_buf)
        self._refresh()

    # -- contract checks ---------------------------------------------------------------------

    def _check_contract(self, fmu_path: Path) -> None:
        problems = []
        for name in INPUT_NAMES:
            v = self._variables.get(name)
            if v is None or v.causality != "input" or v.type != "Real":
                problems.append(f"input {name!r} (Real)")
        for name in OUTPUT_NAMES:
            v = self._variables.get(name)
            want = "Boolean" if name in _BOOLEAN_OUTPUTS else "Real"
            if v is None or v.causality != "output" or v.type != want:
                problems.append(f"output {name!r} ({want})")
        if problems:
            raise PlantError(f"{fmu_path} does not match the DESIGN.md variable contract; missing or wrong: " + ", ".join(problems))

    def _check_parameters(self, params: Mapping[str, float]) -> None:
        settable = {n for n, v in self._variables.items() if v.causality == "parameter" and v.variability != "constant"}
        for name, value in params.items():
            if name not in settable:
                raise ValueError(f"unknown plant parameter {name!r}; the FMU's parameters are: {', '.join(sorted(settable))}")
            v = self._variables[name]
            if v.type == "Real":
                try:
                    fvalue = float(value)
                except (TypeError, ValueError):
                    raise ValueError(f"plant parameter {name!r} must be a number, got {value!r}") from None
                if not math.isfinite(fvalue):
                    raise ValueError(f"plant parameter {name!r} must be finite, got {value!r}")

    def _apply_parameters(self, params: Mapping[str, float]) -> None:
        fmu = self._fmu
        for name, value in params.items():
            v = self._variables[name]
            vr = [v.valueReference]
            if v.type == "Real":
                self._guard("fmi2SetReal", lambda: fmu.setReal(vr, [float(value)]))
            elif v.type in ("Integer", "Enumeration"):
                self._guard("fmi2SetInteger", lambda: fmu.setInteger(vr, [int(value)]))
            elif v.type == "Boolean":
                self._guard("fmi2SetBoolean", lambda: fmu.setBoolean(vr, [bool(value)]))
            else:
                raise ValueError(f"plant parameter {name!r} has type {v.type}, which cannot be set from a number")

    # -- the low layer -----------------------------------------------------------------------

    def _fail(self, function: str, status: int) -> PlantError:
        self._failed = status >= fmi2.fmi2Error
        label = _STATUS[status] if 0 <= status < len(_STATUS) else "illegal status"
        reason = "; ".join(self._messages[-5:]) or "the FMU logged no reason"
        return PlantError(f"{function} returned {label} at t = {self._time_or_nan():.6f} s: {reason}", function, status, self._messages[-5:])

    def _time_or_nan(self) -> float:
        return getattr(self, "_time", float("nan"))

    def _guard(self, function: str, call):  # noqa: ANN001, ANN202
        try:
            return call()
        except FMICallException as exc:
            raise self._fail(function, exc.status) from None
        except Exception as exc:  # fmpy raises a bare Exception when instantiation returns NULL
            reason = "; ".join(self._messages[-5:])
            raise PlantError(f"{function} failed: {exc}" + (f": {reason}" if reason else ""), function) from exc

    def _check(self, function: str, status: int) -> None:
        if status > fmi2.fmi2Warning:
            raise self._fail(function, status)

    def _refresh(self) -> None:
        c = self._cp
        # Real outputs come first in OUTPUT_NAMES (checked at start-up): read them in place.
        target = self._out_buf if self._contiguous else self._real_out_buf
        status = self._get_real(c, self._real_out_vr, self._n_real_out_c, target)
        if status > fmi2.fmi2Warning:
            raise self._fail("fmi2GetReal", status)
        status = self._get_bool(c, self._bool_out_vr, self._n_bool_out_c, self._bool_out_buf)
        if status > fmi2.fmi2Warning:
            raise self._fail("fmi2GetBoolean", status)
        out = self._out_buf
        if not self._contiguous:
            self._out_np[self._real_slots] = self._real_out_np
        if self._bool_slot is not None:  # the contract's one Boolean (on_ground)
            out[self._bool_slot] = 1.0 if self._bool_out_buf[0] else 0.0
        else:
            for slot, value in zip(self._bool_slots, self._bool_out_buf):
                out[slot] = 1.0 if value else 0.0

    # -- the SI layer ------------------------------------------------------------------------

    @property
    def time(self) -> float:
        """Simulation time of the current communication point [s]."""
        return self._time

    @property
    def inputs(self) -> np.ndarray:
        """Copy of the current input values, in :data:`INPUT_NAMES` order (SI)."""
        return self._in_np.copy()

    def set_rotor_commands(self, omega) -> None:  # noqa: ANN001 (array-like)
        """Set the four rotor speed commands ``omega_cmd_1..4`` [rad/s].

        The caller checks range and finiteness (the gateway clamps and counts bad commands);
        a non-finite value here raises ValueError rather than reach the FMU.
        """
        buf = self._in_buf
        w0, w1, w2, w3 = omega
        if not (math.isfinite(w0) and math.isfinite(w1) and math.isfinite(w2) and math.isfinite(w3)):
            raise ValueError(f"rotor commands must be finite, got {list(omega)!r}")
        buf[0] = w0
        buf[1] = w1
        buf[2] = w2
        buf[3] = w3
        self._in_dirty = True

    def set_disturbance(self, force_ned, torque_body) -> None:  # noqa: ANN001 (array-like)
        """Set the external force [N] (NED, at the centre of mass) and torque [N·m] (body FRD)."""
        self._set_block(4, force_ned, "force_ned")
        self._set_block(7, torque_body, "torque_body")

    def set_wind(self, wind_ned) -> None:  # noqa: ANN001 (array-like)
        """Set the wind velocity, NED [m/s]."""
        self._set_block(10, wind_ned, "wind_ned")

    def _set_block(self, start: int, values, what: str) -> None:  # noqa: ANN001
        a, b, c = values
        if not (math.isfinite(a) and math.isfinite(b) and math.isfinite(c)):
            raise ValueError(f"{what} must be three finite numbers, got {list(values)!r}")
        buf = self._in_buf
        buf[start] = a
        buf[start + 1] = b
        buf[start + 2] = c
        self._in_dirty = True

    def step(self, dt: float) -> None:
        """Advance the plant by one communication step ``dt`` [s] and read its outputs."""
        c = self._cp
        if self._in_dirty:
            status = self._set_real(c, self._in_vr, self._n_in_c, self._in_buf)
            if status > fmi2.fmi2Warning:
                raise self._fail("fmi2SetReal", status)
            self._in_dirty = False
        self._t_c.value = self._time
        self._dt_c.value = dt
        status = self._do_step(c, self._t_c, self._dt_c, 1)
        if status > fmi2.fmi2Warning:
            raise self._fail("fmi2DoStep", status)
        self._time += dt
        self._refresh()

    def outputs(self) -> np.ndarray:
        """All outputs at the current time, in :data:`OUTPUT_NAMES` order (SI; a copy)."""
        return self._out_np.copy()

    def outputs_view(self) -> np.ndarray:
        """The live output buffer (no copy): overwritten by the next :meth:`step`; do not modify."""
        return self._out_np

    def output(self, name: str) -> float:
        """One output by DESIGN.md name, SI."""
        try:
            return float(self._out_np[OUTPUT_INDEX[name]])
        except KeyError:
            raise KeyError(f"unknown plant output {name!r}; outputs are {', '.join(OUTPUT_NAMES)}") from None

    def get_real(self, names: Iterable[str]) -> list[float]:
        """Any Real variables by name (parameters included), for inspection; not the hot path."""
        names = list(names)
        unknown = [n for n in names if n not in self._variables]
        if unknown:
            raise KeyError(f"unknown FMU variable(s) {unknown}")
        return self._guard("fmi2GetReal", lambda: self._fmu.getReal([self._variables[n].valueReference for n in names]))

    def get_state(self) -> PlantState:
        """Save the full plant state (FMU state, time, inputs) to restore it with :meth:`set_state`."""
        if not self.can_get_set_state:
            raise PlantError("this FMU does not declare canGetAndSetFMUState; get_state is unavailable")
        handle = self._guard("fmi2GetFMUstate", self._fmu.getFMUstate)
        self._states.append(handle)
        return PlantState(handle, self._time, tuple(self._in_np), self._id)

    def set_state(self, state: PlantState) -> None:
        """Restore a state saved by :meth:`get_state` of this same Plant."""
        if state.owner != self._id:
            raise ValueError("this PlantState was saved by another Plant instance")
        self._guard("fmi2SetFMUstate", lambda: self._fmu.setFMUstate(state.handle))
        self._time = state.time
        self._in_np[:] = state.inputs
        self._in_dirty = True
        self._refresh()

    def close(self) -> None:
        """Terminate and free the instance (idempotent); the extracted files stay for the next one."""
        fmu, self._fmu = self._fmu, None
        if fmu is not None:
            try:
                if getattr(fmu, "component", None) is not None:
                    for handle in self._states:
                        try:
                            fmu.freeFMUstate(handle)
                        except Exception:  # noqa: BLE001 (best effort at shutdown)
                            log.debug("freeing an FMU state failed", exc_info=True)
                    try:
                        if not self._failed:  # an FMU in Error/Fatal may only be freed
                            fmu.terminate()
                    except Exception:  # noqa: BLE001
                        log.debug("fmi2Terminate failed at close", exc_info=True)
                    fmu.freeInstance()
                else:
                    fmu.freeLibrary()
            finally:
                self._states.clear()
        _message_sinks.pop(self._id, None)

    def __enter__(self) -> "Plant":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # noqa: BLE001 (interpreter shutdown)
            pass
