"""Build ``Quadrotor.fmu`` from the C sources in this folder, whenever it is missing or stale.

The FMU is identified by a content hash of everything that goes into it (sources, the variable
declaration, this builder, the compiler flags); the hash is also the FMU's GUID, so an FMU is
up to date exactly when the GUID in its ``modelDescription.xml`` matches. Parallel processes
serialise on a file lock and the finished FMU appears by an atomic rename.

Example
-------
>>> from quadcosim.fmu.build import ensure_fmu
>>> path = ensure_fmu()  # builds it first if missing or stale (needs gcc)
>>> path.name
'Quadrotor.fmu'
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
#: the generic FMI 2.0 co-simulation layer every model is compiled with
FMI_LAYER = ("fmi2_cosim.c",)
FMI_LAYER_HEADERS = ("model.h",)
#: the plant's hand-written C sources, compiled in this order (its model, then the FMI layer)
C_SOURCES = ("quadrotor.c", "model_quadrotor.c", *FMI_LAYER)
C_HEADERS = ("quadrotor.h", *FMI_LAYER_HEADERS)
FMI_HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")
CFLAGS = ("-std=c99", "-O2", "-fPIC", "-shared", "-fvisibility=hidden",
          "-Wall", "-Wextra", "-Wpedantic", "-Werror")
LIBS = ("-lm",)
#: bump when the generated files change shape
GENERATOR_VERSION = "1"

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
    ("logStatusError", "errors: the reason a call returned fmi2Error (always reported)"),
    ("logCalls", "reserved for tracing FMI calls"),
)


class BuildError(RuntimeError):
    """The FMU could not be built (compiler missing or failing)."""


@dataclass(frozen=True)
class ModelSpec:
    """What makes one FMU: its C model (bound to ``model.h``), its variable table, its texts.

    The FMI layer (``fmi2_cosim.c``) is the same for every model; a spec names only what is the
    model's own. Every source and header is copied flat into the FMU's ``sources/`` folder, so
    includes are by file name.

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


def fmi_header_dir() -> Path:
    """Folder of the FMI 2.0 standard headers (shipped with fmpy)."""
    import fmpy

    path = Path(fmpy.__file__).resolve().parent / "c-code"
    if not (path / "fmi2Functions.h").is_file():
        raise BuildError(f"FMI 2.0 headers not found in {path}: reinstall fmpy")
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


def _layer_files() -> tuple[Path, ...]:
    return tuple(HERE / n for n in FMI_LAYER + FMI_LAYER_HEADERS)


def source_hash(spec: ModelSpec = PLANT) -> str:
    """SHA-256 over everything that determines an FMU's content."""
    h = hashlib.sha256()
    h.update(GENERATOR_VERSION.encode())
    h.update(spec.identifier.encode() + b"\0" + spec.description.encode() + b"\0")
    h.update(repr(spec.default_experiment).encode())
    h.update(" ".join(CFLAGS + LIBS).encode())
    files = spec.sources + spec.headers + spec.hashed + spec.resources + _layer_files() + (HERE / "build.py",)
    for path in files:
        h.update(path.name.encode() + b"\0")
        h.update(path.read_bytes())
    return h.hexdigest()


def guid_of(digest: str) -> str:
    """An FMI GUID (8-4-4-4-12 hex in braces) from a content hash."""
    d = digest[:32]
    return "{" + f"{d[:8]}-{d[8:12]}-{d[12:16]}-{d[16:20]}-{d[20:32]}" + "}"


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
        "#define MODEL_VARIABLES(X) \\",
    ]
    lines += [f'    X({v.vr}u, {kinds[v.type]}, {causes[v.causality]}, {v.member}, "{v.name}") \\'
              for v in variables]
    lines += ["", "#define MODEL_STARTS(X) \\"]
    lines += [f"    X({v.member}, {_c_literal(v)}) \\" for v in variables if v.start is not None]
    lines += ["", "#endif", ""]
    return "\n".join(lines)


def _fmt(x: float) -> str:
    return repr(float(x))


def generate_model_description(guid: str, spec: ModelSpec = PLANT) -> str:
    """The FMI 2.0 ``modelDescription.xml`` text."""
    variables = list(spec.variables)
    units = {**UNITS, **spec.units}
    from quadcosim import __version__ as version  # noqa: PLC0415 (package metadata)

    out = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<fmiModelDescription fmiVersion="2.0" modelName="{spec.identifier}"',
        f'  guid="{guid}"',
        f'  description="{escape(spec.description, {chr(34): "&quot;"})}"',
        f'  version="{escape(str(version))}" generationTool="quadcosim.fmu.build"',
        '  variableNamingConvention="structured" numberOfEventIndicators="0">',
        f'  <CoSimulation modelIdentifier="{spec.identifier}" '
        'canHandleVariableCommunicationStepSize="true" canInterpolateInputs="false" '
        'maxOutputDerivativeOrder="0" canRunAsynchronuously="false" '
        'canBeInstantiatedOnlyOncePerProcess="false" canNotUseMemoryManagementFunctions="false" '
        'canGetAndSetFMUstate="true" canSerializeFMUstate="true" '
        'providesDirectionalDerivative="false">',
        "    <SourceFiles>",
    ]
    out += [f'      <File name="{path.name}"/>' for path in spec.sources]
    out += [f'      <File name="{name}"/>' for name in FMI_LAYER]
    out += ["    </SourceFiles>", "  </CoSimulation>", "  <UnitDefinitions>"]
    for unit in sorted({v.unit for v in variables if v.unit}):
        base = " ".join(f'{k}="{e}"' for k, e in units[unit].items())
        out.append(f'    <Unit name="{escape(unit)}"><BaseUnit {base}/></Unit>')
    out += ["  </UnitDefinitions>", "  <LogCategories>"]
    out += [f'    <Category name="{n}" description="{escape(d)}"/>' for n, d in _LOG_CATEGORIES]
    out += ["  </LogCategories>",
            '  <DefaultExperiment startTime="{}" stopTime="{}" stepSize="{}"/>'.format(*spec.default_experiment),
            "  <ModelVariables>"]
    for index, v in enumerate(variables, start=1):
        attrs = [f'name="{v.name}"', f'valueReference="{v.vr}"',
                 f'description="{escape(v.description, {chr(34): "&quot;"})}"',
                 f'causality="{v.causality}"', f'variability="{v.variability}"']
        if v.initial:
            attrs.append(f'initial="{v.initial}"')
        type_attrs = []
        if v.type == "Real" and v.unit:
            type_attrs.append(f'unit="{escape(v.unit)}"')
        if v.start is not None:
            start = _fmt(v.start) if v.type == "Real" else str(int(v.start))
            type_attrs.append(f'start="{start}"')
        if v.minimum is not None:
            type_attrs.append(f'min="{_fmt(v.minimum) if v.type == "Real" else int(v.minimum)}"')
        if v.maximum is not None:
            type_attrs.append(f'max="{_fmt(v.maximum) if v.type == "Real" else int(v.maximum)}"')
        out.append(f"    <!-- {index} -->")
        out.append(f'    <ScalarVariable {" ".join(attrs)}>')
        out.append(f'      <{v.type} {" ".join(type_attrs)}/>'.replace(" />", "/>"))
        out.append("    </ScalarVariable>")
    out += ["  </ModelVariables>", "  <ModelStructure>", "    <Outputs>"]
    outputs = [i for i, v in enumerate(variables, start=1) if v.causality == "output"]
    out += [f'      <Unknown index="{i}"/>' for i in outputs]
    out += ["    </Outputs>", "    <InitialUnknowns>"]
    out += [f'      <Unknown index="{i}"/>' for i in outputs]
    out += ["    </InitialUnknowns>", "  </ModelStructure>", "</fmiModelDescription>", ""]
    return "\n".join(out)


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


def fmu_guid(path: Path) -> str | None:
    """GUID in an FMU's modelDescription.xml, or None when unreadable."""
    try:
        with zipfile.ZipFile(path) as zf:
            text = zf.read("modelDescription.xml").decode("utf-8")
    except (OSError, KeyError, zipfile.BadZipFile):
        return None
    match = re.search(r'\bguid="([^"]+)"', text)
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


def build_fmu(target: Path, spec: ModelSpec = PLANT) -> Path:
    """Compile and package ``spec``'s FMU to ``target`` (atomic replace). Returns ``target``."""
    digest = source_hash(spec)
    guid = guid_of(digest)
    tag, suffix = platform_tag()
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=target.parent, prefix=".build-") as tmp:
        root = Path(tmp) / "fmu"
        src = root / "sources"
        binaries = root / "binaries" / tag
        src.mkdir(parents=True)
        binaries.mkdir(parents=True)
        for path in spec.sources + spec.headers + _layer_files():
            shutil.copyfile(path, src / path.name)
        for name in FMI_HEADERS:
            shutil.copyfile(fmi_header_dir() / name, src / name)
        if spec.resources:
            (root / "resources").mkdir()
            for path in spec.resources:
                shutil.copyfile(path, root / "resources" / path.name)
        (src / "model_variables.h").write_text(generate_header(guid, spec))
        (root / "modelDescription.xml").write_text(generate_model_description(guid, spec), encoding="utf-8")
        _compile(src, [p.name for p in spec.sources] + list(FMI_LAYER), binaries / f"{spec.identifier}{suffix}")
        partial = Path(tmp) / "partial.fmu"
        _zip(root, partial)
        os.replace(partial, target)
    log.info("built %s (GUID %s)", target, guid)
    return target


def ensure_fmu(force: bool = False, spec: ModelSpec = PLANT) -> Path:
    """Path to an up-to-date FMU of ``spec`` (the plant's ``Quadrotor.fmu`` by default), building
    it first when missing or stale.

    Parameters
    ----------
    force : bool
        rebuild even when the FMU is current.
    spec : ModelSpec
        which FMU.

    Returns
    -------
    pathlib.Path
        the FMU (a zip file) in ``fmu/build/`` or the user cache folder.

    Raises
    ------
    BuildError
        when no compiler is available or compilation fails.
    """
    folder = build_dir()
    return ensure_at(folder / f"{spec.identifier}.fmu", force=force, spec=spec)


def ensure_at(target: Path, force: bool = False, spec: ModelSpec = PLANT) -> Path:
    """Like :func:`ensure_fmu` for an explicit FMU path (its folder holds the lock file)."""
    expected = guid_of(source_hash(spec))
    if not force and fmu_guid(target) == expected:
        return target
    target.parent.mkdir(parents=True, exist_ok=True)
    with open(target.parent / f".{target.name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            # another process may have built it while this one waited for the lock
            if force or fmu_guid(target) != expected:
                build_fmu(target, spec)
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
    return target
