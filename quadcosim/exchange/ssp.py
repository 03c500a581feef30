"""A scenario's closed loop as an SSP 1.0 archive (System Structure and Parameterization).

:func:`export_ssp` writes ``<name>.ssp``: a zip holding ``SystemStructure.ssd`` and, in
``resources/``, one copy of each FMU — the plant (``Quadrotor.fmu``), the controller
(``QuadrotorController.fmu``) and the reference (``FormationReference.fmu``). Each team vehicle
``NAME`` is three components, ``NAME_reference``, ``NAME_controller`` and ``NAME_plant``, wired
by name: every reference output to the controller input of the same name (``x_ref`` …
``dpsi_ref``), every plant output the controller takes (``x`` … ``r``) and every controller
output to the plant input of the same name (``omega_cmd_1`` … ``omega_cmd_4``). Every parameter
of the scenario is bound to its component in one inline parameter set (``ssv:ParameterSet``
inside ``ssd:ParameterValues``; libcosim applies the first set of a component): the plant's
from the vehicle definition, its plant overrides and its start state (the hover rotor speed
``omega0`` when airborne, as the gateway sets it), the controller's and the reference's from
:mod:`quadcosim.exchange.parameters`. Connectors and parameter values carry their units (SI,
as the FMUs declare them). The ``DefaultExperiment`` runs from 0 to the scenario's duration,
and OSP's annotation ``osp:FixedStepAlgorithm`` gives libcosim the scenario's step ``dt``
(libcosim reads its step from there; SSP 1.0 itself has no step size).

The archive's bytes depend only on the scenario and the FMUs: entries in a fixed order with a
fixed date and mode, the XML written in a fixed order, numbers as the shortest text that reads
back to the same double.

Example
-------
>>> import tempfile
>>> from pathlib import Path
>>> from quadcosim.exchange.ssp import export_ssp, read_ssd, summarize_ssd
>>> out = export_ssp("scenarios/paper_scenario1.toml", Path(tempfile.mkdtemp()) / "s1.ssp")
>>> summary = summarize_ssd(read_ssd(out))
>>> sorted(summary.components)[:3]
['follower1_controller', 'follower1_plant', 'follower1_reference']
>>> summary.parameters["follower1_plant"]["x0"], summary.stop, summary.step
(7.0, 60.0, 0.004)
"""

from __future__ import annotations

import math
import os
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Union
from xml.sax.saxutils import quoteattr

from quadcosim.core.schema.scenario import Scenario, load_scenario
from quadcosim.core.vehicle import load_vehicle
from quadcosim.fmu.variables import PARAMETERS

#: the SSP 1.0 namespaces (and OSP's, for libcosim's step size), by the prefixes the standard uses
NAMESPACES: dict[str, str] = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "ssm": "http://ssp-standard.org/SSP1/SystemStructureParameterMapping",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
}
#: the system structure file at the archive's root
SSD_NAME = "SystemStructure.ssd"
#: the roles of a vehicle's components, in the order they are listed (also their name suffixes)
ROLES: tuple[str, ...] = ("reference", "controller", "plant")
#: (start role, end role) of the connections, each output to the input of the same name
WIRING: tuple[tuple[str, str], ...] = (("reference", "controller"), ("plant", "controller"), ("controller", "plant"))
#: the name of every component's parameter set: one name, so a master that applies a named set
#: to the whole system (Ecos: ``init(parameter_set="scenario")``) applies all of them
PARAMETER_SET = "scenario"
#: the zip entries' date (zip dates start in 1980; a fixed one keeps the bytes reproducible)
ZIP_DATE = (2020, 1, 1, 0, 0, 0)

Value = Union[float, int, bool, str]


class SSPError(RuntimeError):
    """The SSP cannot be written, read or run; the message names the reason and the fix."""


# --------------------------------------------------------------------------------------------
# What the export reads of each FMU


@dataclass(frozen=True)
class FmuVariable:
    """One variable of an FMU's ``modelDescription.xml``: ``type`` (``Real``, ``Integer``,
    ``Boolean``, ``String``), ``causality``, ``unit`` (``""``: none)."""

    name: str
    type: str
    causality: str
    unit: str = ""


@dataclass(frozen=True)
class FmuInterface:
    """An FMU file and the declarations the SSD needs: its variables (in declared order) and the
    base-unit exponents of its units (``{"m/s": {"m": 1, "s": -1}}``)."""

    path: Path
    identifier: str
    variables: tuple[FmuVariable, ...]
    units: Mapping[str, Mapping[str, float]]

    def variable(self, name: str) -> FmuVariable | None:
        """The variable called ``name``, or None."""
        return next((v for v in self.variables if v.name == name), None)

    def of_causality(self, causality: str) -> tuple[FmuVariable, ...]:
        """The variables of one causality, in declared order."""
        return tuple(v for v in self.variables if v.causality == causality)


_BASE_UNITS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad", "factor", "offset")


def read_interface(path: str | Path) -> FmuInterface:
    """The :class:`FmuInterface` of the FMU at ``path`` (its ``modelDescription.xml``).

    Raises
    ------
    SSPError
        The file is missing, not a zip, or has no readable FMI 2.0 model description.
    """
    path = Path(path)
    try:
        with zipfile.ZipFile(path) as zf:
            root = ET.fromstring(zf.read("modelDescription.xml"))
    except (OSError, KeyError, zipfile.BadZipFile, ET.ParseError) as exc:
        raise SSPError(f"cannot read the model description of {path}: {exc}") from None
    cosim = root.find("CoSimulation")
    identifier = cosim.get("modelIdentifier") if cosim is not None else root.get("modelName", path.stem)
    variables = []
    for sv in root.iterfind("ModelVariables/ScalarVariable"):
        kind = next((c for c in sv if c.tag in ("Real", "Integer", "Boolean", "String", "Enumeration")), None)
        variables.append(FmuVariable(sv.get("name", ""), kind.tag if kind is not None else "Real",
                                     sv.get("causality", "local"), (kind.get("unit", "") if kind is not None else "")))
    units: dict[str, dict[str, float]] = {}
    for unit in root.iterfind("UnitDefinitions/Unit"):
        base = unit.find("BaseUnit")
        exps = {} if base is None else {k: float(base.get(k)) for k in _BASE_UNITS if base.get(k) is not None}
        units[unit.get("name", "")] = exps
    return FmuInterface(path, str(identifier), tuple(variables), units)


# --------------------------------------------------------------------------------------------
# The system as data


@dataclass(frozen=True)
class Component:
    """One FMU instance of the system: ``role`` of vehicle ``vehicle``, its parameter values by
    FMU variable name (SI)."""

    name: str
    vehicle: str
    role: str
    fmu: FmuInterface
    parameters: Mapping[str, Value]

    @property
    def source(self) -> str:
        """The FMU's path inside the archive."""
        return f"resources/{self.fmu.path.name}"


@dataclass(frozen=True)
class Connection:
    """``start_element.start_connector`` (an output) drives ``end_element.end_connector`` (an input)."""

    start_element: str
    start_connector: str
    end_element: str
    end_connector: str


@dataclass(frozen=True)
class SystemPlan:
    """Everything :func:`ssd_text` writes: components, connections and the experiment
    (``start``, ``stop``, ``step`` [s])."""

    name: str
    description: str
    components: tuple[Component, ...]
    connections: tuple[Connection, ...]
    start: float
    stop: float
    step: float

    def component(self, name: str) -> Component:
        """The component called ``name`` (KeyError if none)."""
        for c in self.components:
            if c.name == name:
                return c
        raise KeyError(name)


def component_name(vehicle: str, role: str) -> str:
    """The SSD name of vehicle ``vehicle``'s component of ``role`` (``leader_plant``)."""
    return f"{vehicle}_{role}"


def split_component_name(name: str) -> tuple[str, str | None]:
    """(vehicle, role) of a component name written by :func:`component_name`; (name, None) for
    a name that does not end in a known role."""
    vehicle, _, role = name.rpartition("_")
    return (vehicle, role) if vehicle and role in ROLES else (name, None)


def plant_parameters(scenario: Scenario, index: int) -> dict[str, float]:
    """The plant FMU's parameters of team vehicle ``index`` [SI, FMU names], as the gateway sets them.

    The vehicle definition's values, then the scenario's plant overrides, then the start state:
    position (plus ``initial.offset``), attitude (``[0, 0, yaw]`` unless ``initial.euler``),
    velocity and body rates, and ``omega0``, the hover speed sqrt(m g / (4 b)) of every rotor
    when the start is airborne (z < 0), else 0.
    """
    v = scenario.team[index]
    params = dict(load_vehicle(v.vehicle))
    params.update(dict(v.plant))
    zero = (0.0, 0.0, 0.0)
    if v.initial is not None:
        position = tuple(a + b for a, b in zip(v.position, v.initial.offset))
        euler, velocity, rates = v.initial.euler, v.initial.velocity, v.initial.rates
    else:
        position, euler, velocity, rates = v.position, (0.0, 0.0, v.yaw), zero, zero
    for names, values in ((("x0", "y0", "z0"), position), (("phi0", "theta0", "psi0"), euler),
                          (("vx0", "vy0", "vz0"), velocity), (("p0", "q0", "r0"), rates)):  # fmt: skip
        params.update(zip(names, (float(x) for x in values)))
    m, b, g = (float(params.get(n, PARAMETERS[n].start)) for n in ("m", "b", "g"))
    params["omega0"] = math.sqrt(m * g / (4.0 * b)) if position[2] < 0.0 else 0.0
    return params


def unsupported(scenario: Scenario) -> list[str]:
    """What of ``scenario`` the exported system cannot fly (empty when it can all be exported).

    The system is the team's references, controllers and plants on the plants' exact states:
    what the reference FMU cannot plan (:func:`quadcosim.exchange.parameters.reference_problems`:
    obstacles, paths other than straight …), and no disturbance events, gusts or sensor models.
    """
    from quadcosim.exchange.parameters import reference_problems

    found = list(reference_problems(scenario))
    if scenario.disturbances:
        found.append(f"{len(scenario.disturbances)} disturbance event(s) (timed force/torque inputs are not part "
                     "of the system)")
    if scenario.wind.gust_std > 0.0:
        found.append(f"wind.gust_std = {scenario.wind.gust_std:g} m/s (gusts are a random process of the "
                     "gateway; constant wind is exported)")
    if scenario.state_source != "ground_truth":
        found.append(f"state_source = {scenario.state_source!r} (the controllers read the plants' exact states: "
                     "use 'ground_truth')")
    if scenario.sensors.noise:
        found.append("sensors.noise = true (no sensor models in the system)")
    return found


def _wind_inputs(scenario: Scenario) -> dict[str, float]:
    """Constant wind as the plant's wind inputs' start values (none when calm)."""
    w = scenario.wind.velocity
    return {} if not any(w) else {f"wind_{a}": float(x) for a, x in zip("xyz", w)}


def _checked_values(component: str, fmu: FmuInterface, values: Mapping[str, object]) -> dict[str, Value]:
    """``values`` typed as ``fmu`` declares them; an unknown name or a value of the wrong kind is
    an error (libcosim would only log a warning and fly the FMU's default)."""
    declared = {v.name: k for k, v in enumerate(fmu.variables)}
    unknown = sorted(n for n in values if n not in declared or fmu.variables[declared[n]].causality
                     not in ("parameter", "input"))
    if unknown:
        raise SSPError(f"{component}: {fmu.identifier}.fmu has no parameter or input {', '.join(map(repr, unknown))}")
    out: dict[str, Value] = {}
    for name in sorted(values, key=declared.__getitem__):  # the FMU's declared order
        var = fmu.variables[declared[name]]
        value = values[name]
        if var.type == "Real":
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise SSPError(f"{component}.{name}: {value!r} is not a finite number")
            out[name] = float(value)
        elif var.type in ("Integer", "Enumeration"):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or value != int(value):
                raise SSPError(f"{component}.{name}: {value!r} is not an integer")
            out[name] = int(value)
        elif var.type == "Boolean":
            out[name] = bool(value)
        else:
            out[name] = str(value)
    return out


def _fmu_paths(fmus: Mapping[str, str | Path] | None) -> dict[str, Path]:
    """role -> FMU path: ``fmus`` where given, else the project's FMUs, built when missing or stale."""
    if fmus is not None:
        return {role: Path(p) for role, p in fmus.items()}
    from quadcosim.exchange.specs import ensure_exchange_fmus
    from quadcosim.fmu.build import ensure_fmu

    return {"plant": ensure_fmu(), **{role: Path(p) for role, p in ensure_exchange_fmus().items()}}


def _role_parameters(scenario: Scenario, index: int) -> dict[str, dict[str, object]]:
    """role -> parameter values of team vehicle ``index``."""
    from quadcosim.exchange.parameters import controller_parameters, reference_parameters

    return {
        "reference": dict(reference_parameters(scenario, index)),
        "controller": dict(controller_parameters(scenario, index)),
        "plant": {**plant_parameters(scenario, index), **_wind_inputs(scenario)},
    }


def plan_system(scenario: Scenario | str | Path, fmus: Mapping[str, str | Path] | None = None) -> SystemPlan:
    """The SSP system of ``scenario``: components, connections, parameters, experiment.

    Parameters
    ----------
    scenario : Scenario or path
        The scenario (a file is loaded and validated).
    fmus : mapping, optional
        role (``plant``, ``controller``, ``reference``) -> FMU file; default: the project's FMUs,
        built when missing or stale.

    Raises
    ------
    ScenarioError
        The scenario file is malformed (every problem listed).
    SSPError
        The scenario uses what the system cannot fly (:func:`unsupported`), a parameter is not the
        FMU's, or an FMU's interface leaves a controller input unconnected.
    """
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    problems = unsupported(scenario)
    if problems:
        raise SSPError(f"{scenario.name} cannot be exported as an SSP: " + "; ".join(problems))
    paths = _fmu_paths(fmus)
    missing = [r for r in ROLES if r not in paths]
    if missing:
        raise SSPError(f"no FMU given for role(s) {', '.join(missing)}")
    interfaces = {role: read_interface(paths[role]) for role in ROLES}
    names = [p.name for p in paths.values()]
    if len(set(names)) != len(names):
        raise SSPError(f"the FMUs need distinct file names in resources/, got {', '.join(names)}")
    components: list[Component] = []
    connections: list[Connection] = []
    for index, vehicle in enumerate(scenario.team):
        values = _role_parameters(scenario, index)
        for role in ROLES:
            name = component_name(vehicle.name, role)
            components.append(Component(name, vehicle.name, role, interfaces[role],
                                        _checked_values(name, interfaces[role], values[role])))
        driven: dict[tuple[str, str], str] = {}
        for start, end in WIRING:
            inputs = {v.name for v in interfaces[end].of_causality("input")}
            for out in interfaces[start].of_causality("output"):
                if out.name not in inputs:
                    continue
                target = (component_name(vehicle.name, end), out.name)
                if target in driven:
                    raise SSPError(f"{target[0]}.{out.name} would be driven by both {driven[target]} and "
                                   f"{component_name(vehicle.name, start)}")
                driven[target] = component_name(vehicle.name, start)
                connections.append(Connection(component_name(vehicle.name, start), out.name, *target))
        controller = component_name(vehicle.name, "controller")
        loose = [v.name for v in interfaces["controller"].of_causality("input") if (controller, v.name) not in driven]
        if loose:
            raise SSPError(f"{controller}: input(s) {', '.join(loose)} are outputs of neither the reference nor the "
                           "plant FMU")
    return SystemPlan(scenario.name, scenario.description, tuple(components), tuple(connections),
                      0.0, float(scenario.duration), float(scenario.dt))


# --------------------------------------------------------------------------------------------
# Writing


def _num(x: float) -> str:
    """The shortest decimal text that reads back to the same double."""
    return repr(float(x))


def _attrs(**attrs: object) -> str:
    return "".join(f" {k}={quoteattr(str(v))}" for k, v in attrs.items() if v is not None)


def _unit_lines(units: Sequence[str], exponents: Mapping[str, Mapping[str, float]], indent: str) -> list[str]:
    out = []
    for unit in units:
        base = exponents.get(unit, {})
        fields = "".join(f" {k}={quoteattr(_num(e) if k in ('factor', 'offset') else str(int(e)))}"
                         for k, e in base.items())
        out += [f"{indent}<ssc:Unit name={quoteattr(unit)}>", f"{indent}  <ssc:BaseUnit{fields}/>",
                f"{indent}</ssc:Unit>"]
    return out


def _value_element(var: FmuVariable, value: Value) -> str:
    unit = var.unit or None
    if var.type == "Real":
        return f"<ssv:Real{_attrs(value=_num(value), unit=unit)}/>"  # type: ignore[arg-type]
    if var.type in ("Integer", "Enumeration"):
        return f"<ssv:Integer{_attrs(value=int(value))}/>"
    if var.type == "Boolean":
        return f"<ssv:Boolean{_attrs(value='true' if value else 'false')}/>"
    return f"<ssv:String{_attrs(value=value)}/>"


def _all_units(plan: SystemPlan) -> dict[str, Mapping[str, float]]:
    exps: dict[str, Mapping[str, float]] = {}
    for c in plan.components:
        exps.update(c.fmu.units)
    return exps


def _connector_lines(c: Component, names: set[str]) -> list[str]:
    """``ssd:Connectors`` of component ``c``: its variables ``names``, with their types and units."""
    out = []
    for v in (v for v in c.fmu.variables if v.name in names):
        typ = f"<ssc:Real{_attrs(unit=v.unit or None)}/>" if v.type == "Real" else f"<ssc:{v.type}/>"
        out.append(f"          <ssd:Connector{_attrs(name=v.name, kind=v.causality)}>{typ}</ssd:Connector>")
    return ["        <ssd:Connectors>", *out, "        </ssd:Connectors>"] if out else []


def _binding_lines(c: Component, exponents: Mapping[str, Mapping[str, float]]) -> list[str]:
    """``ssd:ParameterBindings`` of component ``c``: one inline parameter set of all its values,
    with the definitions of the units they use."""
    if not c.parameters:
        return []
    pad = " " * 18
    params, units = [], set()
    for name, value in c.parameters.items():
        var = c.fmu.variable(name)
        assert var is not None  # plan_system checked every name
        units.update([var.unit] if var.unit and var.type == "Real" else [])
        params.append(f"{pad}<ssv:Parameter{_attrs(name=name)}>{_value_element(var, value)}</ssv:Parameter>")
    unit_block = ([f"{pad[2:]}<ssv:Units>", *_unit_lines(sorted(units), exponents, pad), f"{pad[2:]}</ssv:Units>"]
                  if units else [])
    return ["        <ssd:ParameterBindings>", "          <ssd:ParameterBinding>", "            <ssd:ParameterValues>",
            f'              <ssv:ParameterSet version="1.0"{_attrs(name=PARAMETER_SET)}>',
            "                <ssv:Parameters>", *params, "                </ssv:Parameters>", *unit_block,
            "              </ssv:ParameterSet>", "            </ssd:ParameterValues>",
            "          </ssd:ParameterBinding>", "        </ssd:ParameterBindings>"]


def _experiment_lines(plan: SystemPlan) -> list[str]:
    """``ssd:DefaultExperiment``: start and stop, and libcosim's fixed step as OSP annotates it."""
    return [f"  <ssd:DefaultExperiment{_attrs(startTime=_num(plan.start), stopTime=_num(plan.stop))}>",
            "    <ssd:Annotations>",
            '      <ssc:Annotation type="com.opensimulationplatform">',
            "        <osp:Algorithm>",
            f"          <osp:FixedStepAlgorithm{_attrs(baseStepSize=_num(plan.step))}/>",
            "        </osp:Algorithm>",
            "      </ssc:Annotation>",
            "    </ssd:Annotations>",
            "  </ssd:DefaultExperiment>"]


def ssd_text(plan: SystemPlan, generation_tool: str | None = None) -> str:
    """The ``SystemStructure.ssd`` text of ``plan`` (SSP 1.0; UTF-8).

    Components list as connectors only the variables their connections use; the units of those
    connectors are defined in the SSD's ``ssd:Units``, those of a parameter set in its own
    ``ssv:Units``.
    """
    if generation_tool is None:
        from quadcosim import __version__

        generation_tool = f"quadcosim {__version__}"
    exponents = _all_units(plan)
    used: dict[str, set[str]] = {}
    for conn in plan.connections:
        used.setdefault(conn.start_element, set()).add(conn.start_connector)
        used.setdefault(conn.end_element, set()).add(conn.end_connector)
    ns = "".join(f"\n    xmlns:{p}={quoteattr(u)}" for p, u in NAMESPACES.items())
    root = _attrs(name=plan.name, generationTool=generation_tool)
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             f'<ssd:SystemStructureDescription{ns}\n    version="1.0"{root}>',
             f"  <ssd:System{_attrs(name=plan.name, description=plan.description or None)}>",
             "    <ssd:Elements>"]
    for c in plan.components:
        source = _attrs(name=c.name, type="application/x-fmu-sharedlibrary", source=c.source)
        lines += [f"      <ssd:Component{source}>", *_connector_lines(c, used.get(c.name, set())),
                  *_binding_lines(c, exponents), "      </ssd:Component>"]
    lines.append("    </ssd:Elements>")
    if plan.connections:
        lines.append("    <ssd:Connections>")
        for conn in plan.connections:
            ends = _attrs(startElement=conn.start_element, startConnector=conn.start_connector,
                          endElement=conn.end_element, endConnector=conn.end_connector)
            lines.append(f"      <ssd:Connection{ends}/>")
        lines.append("    </ssd:Connections>")
    lines.append("  </ssd:System>")
    connector_units = sorted({v.unit for c in plan.components for v in c.fmu.variables
                              if v.name in used.get(c.name, ()) and v.type == "Real" and v.unit})
    if connector_units:
        lines += ["  <ssd:Units>", *_unit_lines(connector_units, exponents, "    "), "  </ssd:Units>"]
    lines += [*_experiment_lines(plan), "</ssd:SystemStructureDescription>", ""]
    return "\n".join(lines)


def _entry(name: str) -> zipfile.ZipInfo:
    info = zipfile.ZipInfo(name, date_time=ZIP_DATE)
    info.compress_type = zipfile.ZIP_DEFLATED
    info.create_system = 3  # Unix, whatever the machine (the default is the writer's)
    info.external_attr = 0o644 << 16
    return info


def write_archive(plan: SystemPlan, out: Path) -> Path:
    """Write ``plan`` as an SSP archive at ``out`` (replaced atomically). Returns ``out``.

    Raises
    ------
    SSPError
        ``out`` or its folder cannot be written, or an FMU cannot be read (the message names
        the path and the reason).
    """
    out = Path(out)
    fmus: dict[str, Path] = {}
    for c in plan.components:
        fmus.setdefault(c.source, c.fmu.path)
    text = ssd_text(plan).encode("utf-8")
    try:
        payloads = {name: path.read_bytes() for name, path in sorted(fmus.items())}
    except OSError as exc:
        raise SSPError(f"cannot read {exc.filename}: {exc.strerror or exc}") from None
    tmp = None
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=out.parent, prefix=f".{out.name}.", suffix=".part")
        with os.fdopen(fd, "wb") as fh, zipfile.ZipFile(fh, "w") as zf:
            zf.writestr(_entry(SSD_NAME), text)
            for name, data in payloads.items():
                zf.writestr(_entry(name), data)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # as a plain open() would have made it (mkstemp's is 0600)
        os.replace(tmp, out)
        tmp = None
    except OSError as exc:
        raise SSPError(f"cannot write {exc.filename or out}: {exc.strerror or exc}") from None
    finally:
        if tmp is not None:
            Path(tmp).unlink(missing_ok=True)
    return out


def default_path(scenario: Scenario) -> Path:
    """Where ``quadcosim ssp export`` writes by default: ``<scenario name>.ssp`` in the working directory."""
    return Path(f"{scenario.name}.ssp")


def export_ssp(scenario: Scenario | str | Path, out: str | Path | None = None, *,
               fmus: Mapping[str, str | Path] | None = None) -> Path:  # fmt: skip
    """Write ``scenario``'s closed loop as an SSP 1.0 archive and return its path.

    Parameters
    ----------
    scenario : Scenario or path
        The scenario (a file is loaded and validated first).
    out : path, optional
        The ``.ssp`` file to write (replaced); default :func:`default_path`.
    fmus : mapping, optional
        role -> FMU file, as :func:`plan_system` takes it (default: the project's FMUs).

    Returns
    -------
    pathlib.Path
        ``out``.

    Raises
    ------
    ScenarioError
        The scenario file is malformed (every problem listed).
    SSPError
        The scenario cannot be exported (see :func:`plan_system`), or ``out`` cannot be written.
    """
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    plan = plan_system(scenario, fmus)
    return write_archive(plan, Path(out) if out is not None else default_path(scenario))


def read_ssd(path: str | Path) -> ET.Element:
    """The parsed ``SystemStructure.ssd`` of an SSP archive (or of an ``.ssd`` file).

    Raises
    ------
    SSPError
        The file is unreadable, not a zip with a ``SystemStructure.ssd``, or not well-formed XML.
    """
    path = Path(path)
    try:
        if zipfile.is_zipfile(path):
            with zipfile.ZipFile(path) as zf:
                data = zf.read(SSD_NAME)
        else:
            data = path.read_bytes()
        return ET.fromstring(data)
    except KeyError:
        raise SSPError(f"{path} holds no {SSD_NAME}: not an SSP archive") from None
    except OSError as exc:
        raise SSPError(f"cannot read {path}: {exc.strerror or exc}") from None
    except (zipfile.BadZipFile, ET.ParseError) as exc:
        raise SSPError(f"{path}: {exc}") from None


# --------------------------------------------------------------------------------------------
# Running an SSP in libcosim


_LIBCOSIM_MISSING = ("running an SSP needs libcosim's Python package, which is not installed: "
                     "pip install libcosimpy (or pip install 'quadcosim[exchange]')")


#: the order of a vehicle's components' columns in :func:`simulate_ssp`'s frames
_COLUMN_ORDER = ("plant", "reference", "controller")


def _q(prefix: str, tag: str) -> str:
    return f"{{{NAMESPACES[prefix]}}}{tag}"


@dataclass(frozen=True)
class SsdSummary:
    """What running an SSP needs of its ``SystemStructure.ssd``: component name -> FMU source,
    component name -> bound parameter values (the first parameter set, as libcosim applies
    it), and the experiment (``start``, ``stop``, ``step`` [s]; None where not given)."""

    components: Mapping[str, str]
    parameters: Mapping[str, Mapping[str, Value]]
    start: float
    stop: float | None
    step: float | None


def summarize_ssd(root: ET.Element) -> SsdSummary:
    """The :class:`SsdSummary` of a parsed ``SystemStructure.ssd``."""
    components: dict[str, str] = {}
    parameters: dict[str, dict[str, Value]] = {}
    for comp in root.iterfind(f"{_q('ssd', 'System')}/{_q('ssd', 'Elements')}/{_q('ssd', 'Component')}"):
        name = comp.get("name", "")
        components[name] = comp.get("source", "")
        values: dict[str, Value] = {}
        pset = comp.find(f"{_q('ssd', 'ParameterBindings')}/{_q('ssd', 'ParameterBinding')}/"
                         f"{_q('ssd', 'ParameterValues')}/{_q('ssv', 'ParameterSet')}")
        for par in [] if pset is None else pset.iterfind(f"{_q('ssv', 'Parameters')}/{_q('ssv', 'Parameter')}"):
            for kind, cast in (("Real", float), ("Integer", int), ("Boolean", lambda s: s in ("true", "1")),
                               ("String", str)):
                el = par.find(_q("ssv", kind))
                if el is not None:
                    values[par.get("name", "")] = cast(el.get("value", ""))  # type: ignore[operator]
        parameters[name] = values
    exp = root.find(_q("ssd", "DefaultExperiment"))
    start, stop, step = 0.0, None, None
    if exp is not None:
        start = float(exp.get("startTime", 0.0))
        stop = float(exp.get("stopTime")) if exp.get("stopTime") is not None else None
        algo = exp.find(f"{_q('ssd', 'Annotations')}/{_q('ssc', 'Annotation')}/{_q('osp', 'Algorithm')}/"
                        f"{_q('osp', 'FixedStepAlgorithm')}")
        if algo is not None and algo.get("baseStepSize") is not None:
            step = float(algo.get("baseStepSize"))
    return SsdSummary(components, parameters, start, stop, step)


def simulate_ssp(path: str | Path, stop_time: float | None = None, *, check_parameters: bool = True) -> dict:
    """Run an SSP archive in libcosim (its fixed-step master) and return each vehicle's trajectory.

    Parameters
    ----------
    path : path
        An ``.ssp`` archive (as :func:`export_ssp` writes; any SSP with the OSP step annotation runs).
    stop_time : float, optional
        [s] end of the run (default: the ``DefaultExperiment``'s ``stopTime``).
    check_parameters : bool
        Read every bound parameter back after initialisation and raise if libcosim did not apply
        it (libcosim only logs a warning for a parameter it cannot set).

    Returns
    -------
    dict
        vehicle name -> pandas DataFrame indexed by ``t`` [s] (one row at the start and one per
        step), columns the Real outputs of its components (plant: ``x`` … ``omega_4``;
        reference: ``x_ref`` …; controller: ``omega_cmd_1`` …; a name two components share is
        prefixed with the role), SI, NED; ``.attrs["units"]`` column -> unit. Components whose
        names do not follow :func:`component_name` are vehicles of their own.

    Raises
    ------
    SSPError
        libcosim is not installed, the archive cannot be loaded or run, or a parameter was not applied.
    """
    try:
        from libcosimpy._internal import get_last_error_message
        from libcosimpy.CosimEnums import CosimVariableType
        from libcosimpy.CosimExecution import CosimExecution
        from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
        from libcosimpy.CosimObserver import CosimObserver
    except ImportError:
        raise SSPError(_LIBCOSIM_MISSING) from None
    import numpy as np
    import pandas as pd

    path = Path(path)
    summary = summarize_ssd(read_ssd(path))
    if summary.step is None:
        raise SSPError(f"{path}: no osp:FixedStepAlgorithm baseStepSize in its DefaultExperiment (libcosim's step)")
    stop = stop_time if stop_time is not None else summary.stop
    if stop is None or not stop > summary.start:
        raise SSPError(f"{path}: no stop time after the start (give stop_time or a DefaultExperiment stopTime)")
    log_output_level(CosimLogLevel.WARNING)
    try:
        execution = CosimExecution.from_ssp_file(str(path.absolute()))
    except AssertionError:
        raise SSPError(f"libcosim cannot load {path}: {get_last_error_message()}") from None
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    # libcosim initialises the system in its first step; only a time-series observer keeps the
    # values of the start (its step 0)
    start_values = CosimObserver.create_time_series(buffer_size=4)
    execution.add_observer(start_values)
    slaves = {s.name.decode(): s.index for s in execution.slave_infos()}
    interfaces = _archive_interfaces(path, summary)
    # per vehicle: (role, slave index, [(column, vr)] of the component's Real outputs)
    recorded: dict[str, list[tuple[str, int, list[tuple[str, int]]]]] = {}
    units: dict[str, dict[str, str]] = {}
    variables: dict[str, dict[str, int]] = {}
    for name in summary.components:
        index = slaves[name]
        vrs = variables[name] = {v.name.decode(): v.reference for v in execution.slave_variables(index)}
        vehicle, role = split_component_name(name)
        outputs = [(v.name, vrs[v.name], v.unit) for v in interfaces[name].of_causality("output") if v.type == "Real"]
        recorded.setdefault(vehicle, []).append((role or name, index, [(n, vr) for n, vr, _ in outputs]))
        units.setdefault(vehicle, {}).update({n: u for n, _, u in outputs})
        for _, vr, _ in outputs:
            start_values.start_time_series(index, vr, CosimVariableType.REAL)
    for parts in recorded.values():  # the plant's columns first, then the reference's, the controller's
        parts.sort(key=lambda part: _COLUMN_ORDER.index(part[0]) if part[0] in _COLUMN_ORDER else len(_COLUMN_ORDER))
    n_steps = int(round((stop - summary.start) / summary.step))
    rows: dict[str, list[np.ndarray]] = {v: [] for v in recorded}

    def step(k: int) -> None:
        if not execution.step(1):
            raise SSPError(f"libcosim failed at step {k + 1} (t = {summary.start + k * summary.step:g} s): "
                           f"{get_last_error_message()}")

    def sample() -> None:
        for vehicle, parts in recorded.items():
            rows[vehicle].append(np.concatenate(
                [observer.last_real_values(index, [vr for _, vr in cols]) for _, index, cols in parts]))

    step(0)
    for vehicle, parts in recorded.items():
        # samples of steps 0 and 1 (libcosimpy drops as many samples as there are step numbers 0)
        rows[vehicle].append(np.array([start_values.time_series_real_samples(index, vr, 0, 2)[2][0]
                                       for _, index, cols in parts for _, vr in cols]))
    sample()
    if check_parameters:
        for name in summary.components:
            _check_applied(observer, slaves[name], name, summary.parameters.get(name, {}), variables[name],
                           interfaces[name])
    for k in range(1, n_steps):
        step(k)
        sample()
    t = summary.start + np.arange(n_steps + 1) * summary.step
    out = {}
    for vehicle, parts in recorded.items():
        names = [n for _, _, cols in parts for n, _ in cols]
        dup = {n for n in names if names.count(n) > 1}
        columns = [f"{role}_{n}" if n in dup else n for role, _, cols in parts for n, _ in cols]
        frame = pd.DataFrame(np.vstack(rows[vehicle]), index=pd.Index(t, name="t"), columns=columns)
        frame.attrs["units"] = {"t": "s", **{c: units[vehicle].get(c, "") for c in columns}}
        out[vehicle] = frame
    return out


def _archive_interfaces(path: Path, summary: SsdSummary) -> dict[str, FmuInterface]:
    """component -> the interface of its FMU inside the archive."""
    out: dict[str, FmuInterface] = {}
    cache: dict[str, FmuInterface] = {}
    with tempfile.TemporaryDirectory(prefix="quadcosim-ssp-") as tmp:
        try:
            with zipfile.ZipFile(path) as zf:
                for name, source in summary.components.items():
                    if source not in cache:
                        target = Path(tmp) / f"{len(cache)}.fmu"
                        target.write_bytes(zf.read(source))
                        cache[source] = read_interface(target)
                    out[name] = cache[source]
        except KeyError as exc:
            raise SSPError(f"{path}: the archive holds no {exc.args[0]}") from None
        except (OSError, zipfile.BadZipFile) as exc:
            raise SSPError(f"cannot read {path}: {exc}") from None
    return out


def _check_applied(observer, index: int, name: str, values: Mapping[str, Value], vrs: Mapping[str, int],
                   fmu: FmuInterface) -> None:  # fmt: skip
    """Raise when a bound parameter does not hold its bound value after libcosim's initialisation."""
    wrong = []
    for kind, read in (("Real", observer.last_real_values), ("Integer", observer.last_integer_values),
                       ("Boolean", observer.last_boolean_values)):
        names = [n for n in values if n in vrs and (v := fmu.variable(n)) is not None and v.type == kind]
        if not names:
            continue
        got = read(index, [vrs[n] for n in names])
        wrong += [f"{n} = {g!r} (bound {values[n]!r})" for n, g in zip(names, got) if g != values[n]]
    missing = [n for n in values if n not in vrs]
    if wrong or missing:
        raise SSPError(f"libcosim did not apply {name}'s parameters: " + ", ".join(wrong + [f"{n} (no such variable)"
                                                                                          for n in missing]))


def run_ssp(path: str | Path, out: str | Path, stop_time: float | None = None) -> list[Path]:
    """Run an SSP archive in libcosim and write each vehicle's trajectory as CSV.

    Writes ``out/<vehicle>.csv`` (column ``t`` [s], then the columns of :func:`simulate_ssp`,
    every value as the shortest text that reads back to the same double) and
    ``out/units.json`` (vehicle -> column -> unit). Returns the files written.

    Raises
    ------
    SSPError
        As :func:`simulate_ssp`, or ``out`` cannot be written.
    """
    import json

    frames = simulate_ssp(path, stop_time)
    out = Path(out)
    written = []
    try:
        out.mkdir(parents=True, exist_ok=True)
        for vehicle, frame in frames.items():
            target = out / f"{vehicle}.csv"
            frame.to_csv(target)  # floats as Python writes them: the shortest text that reads back the same
            written.append(target)
        units = out / "units.json"
        units.write_text(json.dumps({v: f.attrs["units"] for v, f in frames.items()}, indent=1, sort_keys=True) + "\n")
        written.append(units)
    except OSError as exc:
        raise SSPError(f"cannot write {exc.filename or out}: {exc.strerror or exc}") from None
    return written


__all__ = [
    "Component", "Connection", "FmuInterface", "FmuVariable", "NAMESPACES", "PARAMETER_SET", "ROLES", "SSD_NAME", "SSPError",
    "SystemPlan", "component_name", "default_path", "export_ssp", "plan_system", "plant_parameters",
    "read_interface", "read_ssd", "split_component_name", "ssd_text", "unsupported", "write_archive",
    "SsdSummary", "run_ssp", "simulate_ssp", "summarize_ssd",
]
