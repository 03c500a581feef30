"""Build ``Quadrotor.fmu`` (FMI 2.0 and 3.0) from the C sources in this folder, whenever it is
missing or stale.

The FMU is identified by a content hash of everything that goes into it (sources, the variable
declaration, the FMI layer, this builder, the compiler flags, the FMI version); the hash is also
the FMU's GUID (FMI 2.0 ``guid``, FMI 3.0 ``instantiationToken``), so an FMU is up to date
exactly when the GUID in its ``modelDescription.xml`` matches. Parallel processes serialise on a
file lock and the finished FMU appears by an atomic rename.

One model (C sources bound to ``model.h``) and one variable table make both versions: only the
generic co-simulation layer (``fmi2_cosim.c`` or ``fmi3_cosim.c``), the standard's headers and
the XML differ. The FMI 2.0 FMU lands in :func:`build_dir`, the FMI 3.0 one in its ``fmi3/``.

Example
-------
>>> from quadcosim.fmu.build import ensure_fmu
>>> path = ensure_fmu()  # builds it first if missing or stale (needs gcc)
>>> path.name
'Quadrotor.fmu'
>>> ensure_fmu(fmi=3).parent.name
'fmi3'
"""

from __future__ import annotations

import fcntl
import hashlib
import logging
import os
import platform as _platform
import re
import shutil
import subprocess
import sys
import tempfile
import zipfile
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import escape

from quadcosim.fmu.variables import VARIABLES, Variable

log = logging.getLogger(__name__)

MODEL_IDENTIFIER = "Quadrotor"
HERE = Path(__file__).resolve().parent
#: the generic FMI 2.0 co-simulation layer every model is compiled with (and what both versions share)
FMI_LAYER = ("fmi_core.c", "fmi2_cosim.c")
#: the generic FMI 3.0 co-simulation layer
FMI3_LAYER = ("fmi_core.c", "fmi3_cosim.c")
#: what every layer compiles against (the model interface, the shared core)
FMI_LAYER_HEADERS = ("model.h", "model_table.h", "fmi_core.h")
#: the plant's hand-written C sources, compiled in this order (its model, then the FMI layer)
C_SOURCES = ("quadrotor.c", "model_quadrotor.c", *FMI_LAYER)
C_HEADERS = ("quadrotor.h", *FMI_LAYER_HEADERS)
#: the standard's headers (shipped with fmpy), copied into ``sources/``
FMI_HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")
FMI3_HEADERS = ("fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h")
# -ffp-contract=off: no fused multiply-adds (clang fuses by default on some targets), so the
# controller FMU's floating-point operations stay those of the Python laws it must equal bit for bit
CFLAGS = ("-std=c99", "-O2", "-ffp-contract=off", "-fPIC", "-shared", "-fvisibility=hidden",
          "-Wall", "-Wextra", "-Wpedantic", "-Werror")
LIBS = ("-lm",)
#: bump when the generated files change shape
GENERATOR_VERSION = "2"

#: BaseUnit exponents of every unit the plant's variables use (a spec may add its own)
UNITS: dict[str, dict[str, int]] = {
    "kg": {"kg": 1},
    "kg.m2": {"kg": 1, "m": 2},
    "m": {"m": 1},
    "m2": {"m": 2},
    "s": {"s": 1},
    "m/s": {"m": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
    "rad": {"rad": 1},
    "1/rad": {"rad": -1},
    "rad/s": {"rad": 1, "s": -1},
    "N": {"kg": 1, "m": 1, "s": -2},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "N.s2": {"kg": 1, "m": 1, "rad": -2},
    "N.m.s2": {"kg": 1, "m": 2, "rad": -2},
    "kg/m3": {"kg": 1, "m": -3},
}

_LOG_CATEGORIES = (
    ("logEvents", "instantiation, initialization and other events"),
    ("logStatusWarning", "warnings, e.g. a rotor command outside [0, omega_max] is clamped"),
    ("logStatusError", "errors: the reason a call returned an error status (always reported)"),
    ("logCalls", "reserved for tracing FMI calls"),
)

#: co-simulation capabilities of every model the layers serve:
#: (FMI 2.0 attribute, FMI 3.0 attribute, value); None where a version has no such attribute
_CAPABILITIES: tuple[tuple[str | None, str | None, str], ...] = (
    ("canHandleVariableCommunicationStepSize", "canHandleVariableCommunicationStepSize", "true"),
    ("canInterpolateInputs", None, "false"),
    ("maxOutputDerivativeOrder", "maxOutputDerivativeOrder", "0"),
    ("canRunAsynchronuously", None, "false"),
    ("canBeInstantiatedOnlyOncePerProcess", "canBeInstantiatedOnlyOncePerProcess", "false"),
    ("canNotUseMemoryManagementFunctions", None, "false"),
    ("canGetAndSetFMUstate", "canGetAndSetFMUState", "true"),
    ("canSerializeFMUstate", "canSerializeFMUState", "true"),
    ("providesDirectionalDerivative", "providesDirectionalDerivatives", "false"),
    (None, "hasEventMode", "false"),
    (None, "providesIntermediateUpdate", "false"),
    (None, "mightReturnEarlyFromDoStep", "false"),
)

#: FMI 3.0 element of each Variable.type
_FMI3_TYPES = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}


class BuildError(RuntimeError):
    """The FMU could not be built (compiler missing or failing)."""


@dataclass(frozen=True)
class FmiVersion:
    """What differs between the FMI versions one model is built for.

    Attributes
    ----------
    number : int
        2 or 3.
    layer : tuple of str
        C sources of the generic co-simulation layer (in this folder), compiled after the model.
    headers : tuple of str
        the standard's headers, copied from fmpy's ``c-code`` into ``sources/``.
    subfolder : str
        where :func:`ensure_fmu` puts the FMU below :func:`build_dir` ("" = that folder).
    """

    number: int
    layer: tuple[str, ...]
    headers: tuple[str, ...]
    subfolder: str


FMI_VERSIONS: dict[int, FmiVersion] = {
    2: FmiVersion(2, FMI_LAYER, FMI_HEADERS, ""),
    3: FmiVersion(3, FMI3_LAYER, FMI3_HEADERS, "fmi3"),
}


def fmi_version(fmi: int) -> FmiVersion:
    """The :class:`FmiVersion` of ``fmi`` (2 or 3); ValueError for any other."""
    try:
        return FMI_VERSIONS[int(fmi)]
    except (KeyError, TypeError, ValueError):
        raise ValueError(f"FMI version {fmi!r} is not built here: give 2 or 3") from None


@dataclass(frozen=True)
class ModelSpec:
    """What makes one FMU: its C model (bound to ``model.h``), its variable table, its texts.

    The FMI layers (``fmi2_cosim.c``, ``fmi3_cosim.c``) are the same for every model; a spec
    names only what is the model's own, and the same spec builds an FMI 2.0 and an FMI 3.0 FMU.
    Every source and header is copied flat into the FMU's ``sources/`` folder, so includes are
    by file name.

    Attributes
    ----------
    identifier : str
        FMI ``modelIdentifier`` (also the binary's and, by default, the file's name).
    description : str
        the ``modelDescription.xml`` description.
    variables : tuple of Variable
        the one declaration of its variables (generates the XML and ``model_variables.h``).
    sources, headers : tuple of Path
        the model's own C files, compiled in the given order before the FMI layer.
    hashed : tuple of Path
        further files that determine the content (the Python module declaring the variables).
    resources : tuple of Path
        files copied into the FMU's ``resources/`` folder.
    units : mapping
        base-unit exponents of units the variables use beyond :data:`UNITS`.
    default_experiment : (start, stop, step)
        [s], the XML's ``DefaultExperiment``.
    time_vr : int or None
        FMI 3.0 value reference of the independent variable ``time`` [s] (readable with
        ``fmi3GetFloat64``); None: one above the highest value reference of ``variables``.
    """

    identifier: str
    description: str
    variables: tuple[Variable, ...]
    sources: tuple[Path, ...]
    headers: tuple[Path, ...] = ()
    hashed: tuple[Path, ...] = ()
    resources: tuple[Path, ...] = ()
    units: Mapping[str, Mapping[str, int]] = field(default_factory=dict)
    default_experiment: tuple[float, float, float] = (0.0, 10.0, 0.004)
    time_vr: int | None = None


def fmi_header_dir(fmi: int = 2) -> Path:
    """Folder of the FMI standard headers of version ``fmi`` (shipped with fmpy)."""
    import fmpy

    version = fmi_version(fmi)
    path = Path(fmpy.__file__).resolve().parent / "c-code"
    missing = [name for name in version.headers if not (path / name).is_file()]
    if missing:
        raise BuildError(f"FMI {version.number} headers {', '.join(missing)} not found in {path}: "
                         "reinstall fmpy")
    return path


def platform_tag() -> tuple[str, str]:
    """FMI 2.0 binaries folder name and shared-library suffix of this machine."""
    machine = _platform.machine().lower()
    bits = "64" if sys.maxsize > 2**32 else "32"
    if sys.platform.startswith("linux"):
        return f"linux{bits}", ".so"
    if sys.platform == "darwin":
        return "darwin64", ".dylib"
    if sys.platform == "win32":
        return f"win{bits}", ".dll"
    raise BuildError(f"no FMI 2.0 platform name for {sys.platform} / {machine}")


def platform_tuple() -> str:
    """FMI 3.0 platform tuple of this machine (``x86_64-linux``, ``aarch64-darwin``, ...)."""
    machine = _platform.machine().lower()
    arch = {"x86_64": "x86_64", "amd64": "x86_64", "aarch64": "aarch64", "arm64": "aarch64",
            "i386": "x86", "i686": "x86", "x86": "x86"}.get(machine)
    system = {"linux": "linux", "darwin": "darwin", "win32": "windows"}.get(
        "linux" if sys.platform.startswith("linux") else sys.platform)
    if arch is None or system is None:
        raise BuildError(f"no FMI 3.0 platform tuple for {sys.platform} / {machine}")
    return f"{arch}-{system}"


def binaries_folder(fmi: int = 2) -> str:
    """Folder below ``binaries/`` that holds this machine's library in an FMI ``fmi`` FMU."""
    return platform_tag()[0] if fmi_version(fmi).number == 2 else platform_tuple()


#: the plant FMU (the quadrotor of eq. (7)); other FMUs declare their own spec the same way
PLANT = ModelSpec(
    identifier=MODEL_IDENTIFIER,
    description="Nonlinear 6-DOF quadrotor (corrected eq. (7) of the cooperative backstepping-ANFIS "
                "paper; Bouabdallah OS4 defaults), NED world, FRD body, SI units",
    variables=VARIABLES,
    sources=tuple(HERE / n for n in C_SOURCES[: -len(FMI_LAYER)]),
    headers=tuple(HERE / n for n in C_HEADERS[: -len(FMI_LAYER_HEADERS)]),
    hashed=(HERE / "variables.py",),
)


def _layer_files(fmi: int = 2) -> tuple[Path, ...]:
    return tuple(HERE / n for n in fmi_version(fmi).layer + FMI_LAYER_HEADERS)


def source_hash(spec: ModelSpec = PLANT, fmi: int = 2) -> str:
    """SHA-256 over everything that determines an FMU's content (``fmi``: 2 or 3)."""
    version = fmi_version(fmi)
    h = hashlib.sha256()
    h.update(GENERATOR_VERSION.encode())
    h.update(f"FMI {version.number}\0".encode())
    h.update(spec.identifier.encode() + b"\0" + spec.description.encode() + b"\0")
    h.update(repr(spec.default_experiment).encode())
    h.update(repr(spec.time_vr).encode())
    h.update(" ".join(CFLAGS + LIBS).encode())
    files = (spec.sources + spec.headers + spec.hashed + spec.resources + _layer_files(fmi)
             + (HERE / "build.py",))
    for path in files:
        h.update(path.name.encode() + b"\0")
        h.update(path.read_bytes())
    return h.hexdigest()


def guid_of(digest: str) -> str:
    """An FMI GUID (8-4-4-4-12 hex in braces) from a content hash."""
    d = digest[:32]
    return "{" + f"{d[:8]}-{d[8:12]}-{d[12:16]}-{d[16:20]}-{d[20:32]}" + "}"


def time_value_reference(spec: ModelSpec = PLANT) -> int:
    """Value reference of FMI 3.0's independent variable ``time`` for ``spec``."""
    taken = {v.vr for v in spec.variables}
    vr = spec.time_vr if spec.time_vr is not None else max(taken, default=-1) + 1
    if vr in taken:
        raise BuildError(f"{spec.identifier}: time_vr = {vr} is already the value reference of a variable")
    if any(v.name == "time" for v in spec.variables):
        raise BuildError(f"{spec.identifier}: a variable is named 'time', the name of FMI 3.0's "
                         "independent variable: rename it")
    return vr


def _c_literal(v: Variable) -> str:
    if v.type == "Real":
        return repr(float(v.start))
    return str(int(v.start))


def generate_header(guid: str, spec: ModelSpec = PLANT) -> str:
    """C header with the variable table and start values (``model_variables.h``)."""
    variables = sorted(spec.variables, key=lambda v: v.vr)
    kinds = {"Real": "MV_REAL", "Integer": "MV_INTEGER", "Boolean": "MV_BOOLEAN"}
    causes = {"parameter": "MV_PARAMETER", "input": "MV_INPUT", "output": "MV_OUTPUT"}
    lines = [
        "/* Generated by quadcosim.fmu.build from variables.py: do not edit. */",
        "#ifndef MODEL_VARIABLES_H",
        "#define MODEL_VARIABLES_H",
        f'#define MODEL_IDENTIFIER_STR "{spec.identifier}"',
        f'#define MODEL_GUID_STR "{guid}"',
        f"#define MODEL_TIME_VR {time_value_reference(spec)}u",
        "#define MODEL_VARIABLES(X) \\",
    ]
    lines += [f'    X({v.vr}u, {kinds[v.type]}, {causes[v.causality]}, {v.member}, "{v.name}") \\'
              for v in variables]
    lines += ["", "#define MODEL_STARTS(X) \\"]
    lines += [f"    X({v.member}, {_c_literal(v)}) \\" for v in variables if v.start is not None]
    lines += ["", "#endif", ""]
    return "\n".join(lines)


# ---- modelDescription.xml: what both versions share ----

def _fmt(x: float) -> str:
    return repr(float(x))


def _q(text: str) -> str:
    """``text`` escaped for a double-quoted XML attribute."""
    return escape(text, {'"': "&quot;"})


def _number(v: Variable, x: float) -> str:
    if v.type == "Real":
        return _fmt(x)
    if v.type == "Boolean":
        return "true" if x else "false"
    return str(int(x))


def _opening(spec: ModelSpec, fmi: int, guid: str) -> list[str]:
    from quadcosim import __version__ as version  # noqa: PLC0415 (package metadata)

    token = "guid" if fmi == 2 else "instantiationToken"
    tail = ' numberOfEventIndicators="0">' if fmi == 2 else ">"
    return [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<fmiModelDescription fmiVersion="{fmi}.0" modelName="{spec.identifier}"',
        f'  {token}="{guid}"',
        f'  description="{_q(spec.description)}"',
        f'  version="{escape(str(version))}" generationTool="quadcosim.fmu.build"',
        f'  variableNamingConvention="structured"{tail}',
    ]


def _co_simulation_attrs(spec: ModelSpec, fmi: int) -> str:
    names = [(v2 if fmi == 2 else v3, value) for v2, v3, value in _CAPABILITIES]
    return " ".join([f'modelIdentifier="{spec.identifier}"'] +
                    [f'{name}="{value}"' for name, value in names if name])


def _unit_definitions(spec: ModelSpec, used: Iterable[str]) -> list[str]:
    units = {**UNITS, **spec.units}
    out = ["  <UnitDefinitions>"]
    for unit in sorted(set(used)):
        base = " ".join(f'{k}="{e}"' for k, e in units[unit].items())
        out.append(f'    <Unit name="{escape(unit)}"><BaseUnit {base}/></Unit>')
    return out + ["  </UnitDefinitions>"]


def _log_and_experiment(spec: ModelSpec) -> list[str]:
    out = ["  <LogCategories>"]
    out += [f'    <Category name="{n}" description="{escape(d)}"/>' for n, d in _LOG_CATEGORIES]
    out += ["  </LogCategories>",
            '  <DefaultExperiment startTime="{}" stopTime="{}" stepSize="{}"/>'.format(*spec.default_experiment)]
    return out


def _variable_attrs(v: Variable) -> list[str]:
    attrs = [f'name="{v.name}"', f'valueReference="{v.vr}"', f'description="{_q(v.description)}"',
             f'causality="{v.causality}"', f'variability="{v.variability}"']
    if v.initial:
        attrs.append(f'initial="{v.initial}"')
    return attrs


def _value_attrs(v: Variable) -> list[str]:
    attrs = []
    if v.type == "Real" and v.unit:
        attrs.append(f'unit="{escape(v.unit)}"')
    if v.start is not None:
        attrs.append(f'start="{_number(v, v.start)}"')
    if v.minimum is not None:
        attrs.append(f'min="{_number(v, v.minimum)}"')
    if v.maximum is not None:
        attrs.append(f'max="{_number(v, v.maximum)}"')
    return attrs


def _compiled_sources(spec: ModelSpec, fmi: int) -> list[str]:
    """File names in ``sources/`` to compile, in order: the model's, then the layer."""
    return [path.name for path in spec.sources] + list(fmi_version(fmi).layer)


# ---- one generator per version ----

def _model_description_2(guid: str, spec: ModelSpec) -> str:
    variables = list(spec.variables)
    out = _opening(spec, 2, guid)
    out += [f"  <CoSimulation {_co_simulation_attrs(spec, 2)}>", "    <SourceFiles>"]
    out += [f'      <File name="{name}"/>' for name in _compiled_sources(spec, 2)]
    out += ["    </SourceFiles>", "  </CoSimulation>"]
    out += _unit_definitions(spec, (v.unit for v in variables if v.unit))
    out += _log_and_experiment(spec)
    out.append("  <ModelVariables>")
    for index, v in enumerate(variables, start=1):
        out.append(f"    <!-- {index} -->")
        out.append(f'    <ScalarVariable {" ".join(_variable_attrs(v))}>')
        out.append(f'      <{v.type} {" ".join(_value_attrs(v))}/>'.replace(" />", "/>"))
        out.append("    </ScalarVariable>")
    out += ["  </ModelVariables>", "  <ModelStructure>", "    <Outputs>"]
    outputs = [i for i, v in enumerate(variables, start=1) if v.causality == "output"]
    out += [f'      <Unknown index="{i}"/>' for i in outputs]
    out += ["    </Outputs>", "    <InitialUnknowns>"]
    out += [f'      <Unknown index="{i}"/>' for i in outputs]
    out += ["    </InitialUnknowns>", "  </ModelStructure>", "</fmiModelDescription>", ""]
    return "\n".join(out)


def _model_description_3(guid: str, spec: ModelSpec) -> str:
    variables = list(spec.variables)
    out = _opening(spec, 3, guid)
    out.append(f"  <CoSimulation {_co_simulation_attrs(spec, 3)}/>")
    out += _unit_definitions(spec, [v.unit for v in variables if v.unit] + ["s"])
    out += _log_and_experiment(spec)
    time = (f'    <Float64 name="time" valueReference="{time_value_reference(spec)}" '
            'causality="independent" variability="continuous" unit="s" description="simulation time"/>')
    out += ["  <ModelVariables>", time]
    for v in variables:
        out.append(f'    <{_FMI3_TYPES[v.type]} {" ".join(_variable_attrs(v) + _value_attrs(v))}/>')
    out += ["  </ModelVariables>", "  <ModelStructure>"]
    outputs = [v.vr for v in variables if v.causality == "output"]
    out += [f'    <Output valueReference="{vr}"/>' for vr in outputs]
    out += [f'    <InitialUnknown valueReference="{vr}"/>' for vr in outputs]
    out += ["  </ModelStructure>", "</fmiModelDescription>", ""]
    return "\n".join(out)


def generate_model_description(guid: str, spec: ModelSpec = PLANT, fmi: int = 2) -> str:
    """The ``modelDescription.xml`` text of FMI version ``fmi`` (2 or 3)."""
    number = fmi_version(fmi).number
    return _model_description_2(guid, spec) if number == 2 else _model_description_3(guid, spec)


def generate_build_description(spec: ModelSpec = PLANT) -> str:
    """FMI 3.0 ``sources/buildDescription.xml``: what to compile to rebuild the binary."""
    out = ['<?xml version="1.0" encoding="UTF-8"?>',
           '<fmiBuildDescription fmiVersion="3.0">',
           f'  <BuildConfiguration modelIdentifier="{spec.identifier}">',
           '    <SourceFileSet language="C99">']
    out += [f'      <SourceFile name="{name}"/>' for name in _compiled_sources(spec, 3)]
    out += ["    </SourceFileSet>",
            '    <Library name="m" external="true" description="the C math library (-lm)"/>',
            "  </BuildConfiguration>", "</fmiBuildDescription>", ""]
    return "\n".join(out)


# ---- building ----

def _writable(folder: Path) -> bool:
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return False
    return os.access(folder, os.W_OK)


def build_dir() -> Path:
    """``fmu/build`` when writable, else ``$XDG_CACHE_HOME/quadcosim`` (``~/.cache/quadcosim``)."""
    local = HERE / "build"
    if _writable(local):
        return local
    cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "quadcosim"
    if _writable(cache):
        return cache
    raise BuildError(f"neither {local} nor {cache} is writable: set XDG_CACHE_HOME to a writable folder")


def default_path(spec: ModelSpec = PLANT, fmi: int = 2) -> Path:
    """Where :func:`ensure_fmu` keeps ``spec``'s FMI ``fmi`` FMU (it may not exist yet)."""
    subfolder = fmi_version(fmi).subfolder
    folder = build_dir() / subfolder if subfolder else build_dir()
    return folder / f"{spec.identifier}.fmu"


def fmu_guid(path: Path) -> str | None:
    """GUID (FMI 2.0) or instantiationToken (FMI 3.0) in an FMU's modelDescription.xml, or None
    when unreadable."""
    try:
        with zipfile.ZipFile(path) as zf:
            text = zf.read("modelDescription.xml").decode("utf-8")
    except (OSError, KeyError, zipfile.BadZipFile):
        return None
    match = re.search(r'\b(?:guid|instantiationToken)="([^"]+)"', text)
    return match.group(1) if match else None


def _compile(src_dir: Path, sources: Iterable[str], out: Path) -> None:
    cc = os.environ.get("CC", "gcc")
    if shutil.which(cc) is None:
        raise BuildError(f"C compiler {cc!r} not found: install gcc or set CC")
    cmd = [cc, *CFLAGS, f"-I{src_dir}", *(str(src_dir / s) for s in sources), "-o", str(out), *LIBS]
    log.info("compiling: %s", " ".join(cmd))
    res = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if res.returncode != 0:
        raise BuildError(f"compiling the FMU failed ({' '.join(cmd)}):\n{res.stderr}")


def _zip(folder: Path, target: Path) -> None:
    with zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as zf:
        for path in sorted(p for p in folder.rglob("*") if p.is_file()):
            info = zipfile.ZipInfo(path.relative_to(folder).as_posix(), date_time=(2020, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            zf.writestr(info, path.read_bytes())


def build_fmu(target: Path, spec: ModelSpec = PLANT, fmi: int = 2) -> Path:
    """Compile and package ``spec``'s FMI ``fmi`` (2 or 3) FMU to ``target`` (atomic replace).
    Returns ``target``."""
    version = fmi_version(fmi)
    guid = guid_of(source_hash(spec, version.number))
    suffix = platform_tag()[1]
    headers = fmi_header_dir(version.number)
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=target.parent, prefix=".build-") as tmp:
        root = Path(tmp) / "fmu"
        src = root / "sources"
        binaries = root / "binaries" / binaries_folder(version.number)
        src.mkdir(parents=True)
        binaries.mkdir(parents=True)
        for path in spec.sources + spec.headers + _layer_files(version.number):
            shutil.copyfile(path, src / path.name)
        for name in version.headers:
            shutil.copyfile(headers / name, src / name)
        if spec.resources:
            (root / "resources").mkdir()
            for path in spec.resources:
                shutil.copyfile(path, root / "resources" / path.name)
        (src / "model_variables.h").write_text(generate_header(guid, spec))
        if version.number == 3:
            (src / "buildDescription.xml").write_text(generate_build_description(spec), encoding="utf-8")
        (root / "modelDescription.xml").write_text(
            generate_model_description(guid, spec, version.number), encoding="utf-8")
        _compile(src, _compiled_sources(spec, version.number), binaries / f"{spec.identifier}{suffix}")
        partial = Path(tmp) / "partial.fmu"
        _zip(root, partial)
        os.replace(partial, target)
    log.info("built %s (FMI %d, GUID %s)", target, version.number, guid)
    return target


def ensure_fmu(force: bool = False, spec: ModelSpec = PLANT, fmi: int = 2) -> Path:
    """Path to an up-to-date FMU of ``spec`` (the plant's ``Quadrotor.fmu`` by default), building
    it first when missing or stale.

    Parameters
    ----------
    force : bool
        rebuild even when the FMU is current.
    spec : ModelSpec
        which FMU.
    fmi : int
        FMI version, 2 (``<build dir>/<identifier>.fmu``) or 3
        (``<build dir>/fmi3/<identifier>.fmu``).

    Returns
    -------
    pathlib.Path
        the FMU (a zip file) in ``fmu/build/`` or the user cache folder.

    Raises
    ------
    BuildError
        when no compiler is available or compilation fails.
    ValueError
        for an FMI version other than 2 or 3.
    """
    return ensure_at(default_path(spec, fmi), force=force, spec=spec, fmi=fmi)


def ensure_at(target: Path, force: bool = False, spec: ModelSpec = PLANT, fmi: int = 2) -> Path:
    """Like :func:`ensure_fmu` for an explicit FMU path (its folder holds the lock file)."""
    expected = guid_of(source_hash(spec, fmi))
    if not force and fmu_guid(target) == expected:
        return target
    target.parent.mkdir(parents=True, exist_ok=True)
    with open(target.parent / f".{target.name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            # another process may have built it while this one waited for the lock
            if force or fmu_guid(target) != expected:
                build_fmu(target, spec, fmi)
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
    return target
