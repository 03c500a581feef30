"""FMI 3.0 co-simulation of the plant: packaging, model description, agreement with FMI 2.0,
FMU state, unsupported interfaces, bad input."""

from __future__ import annotations

import argparse
import ctypes
import math
import re
import shutil
import subprocess
import zipfile

import numpy as np
import pytest
from fmu_support import HOVER, Instance3, instantiate3
from fmpy import read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.model_description import read_build_description
from fmpy.validation import validate_fmu

from quadcosim.fmu import build, cli
from quadcosim.fmu.variables import VARIABLES

#: every Float64 output, in declared order
OUT = tuple(v.name for v in VARIABLES if v.causality == "output" and v.type == "Real")
FMI3_ERROR = 3
LIBRARY = f"binaries/{build.platform_tuple()}/Quadrotor.so"


def test_fmpy_validation_passes(fmu3_path):
    assert validate_fmu(str(fmu3_path)) == []


def test_lands_in_fmi3_folder_and_does_not_rebuild(fmu3_path, fmu_path):
    assert fmu3_path == build.build_dir() / "fmi3" / "Quadrotor.fmu"
    assert fmu_path == build.build_dir() / "Quadrotor.fmu"
    mtime = fmu3_path.stat().st_mtime_ns
    assert build.ensure_fmu(fmi=3) == fmu3_path
    assert fmu3_path.stat().st_mtime_ns == mtime
    assert build.fmu_guid(fmu3_path) == build.guid_of(build.source_hash(fmi=3))
    assert build.fmu_guid(fmu3_path) != build.fmu_guid(fmu_path)


def test_zip_holds_binary_description_and_sources(fmu3_path):
    names = set(zipfile.ZipFile(fmu3_path).namelist())
    assert {"modelDescription.xml", LIBRARY, "sources/buildDescription.xml"} <= names
    for src in ("quadrotor.c", "model_quadrotor.c", "quadrotor.h", "model_variables.h",
                *build.FMI3_LAYER, *build.FMI_LAYER_HEADERS, *build.FMI3_HEADERS):
        assert f"sources/{src}" in names
    assert not any("fmi2" in n for n in names), names


def test_content_hash_covers_the_fmi3_layer(tmp_path, monkeypatch):
    """Editing fmi3_cosim.c changes the FMI 3.0 GUID, not the FMI 2.0 one."""
    for name in ("build.py", *build.FMI_LAYER, *build.FMI3_LAYER, *build.FMI_LAYER_HEADERS):
        shutil.copyfile(build.HERE / name, tmp_path / name)
    monkeypatch.setattr(build, "HERE", tmp_path)
    before = build.source_hash(fmi=2), build.source_hash(fmi=3)
    with open(tmp_path / "fmi3_cosim.c", "a") as f:
        f.write("\n/* edited */\n")
    assert build.source_hash(fmi=2) == before[0]
    assert build.source_hash(fmi=3) != before[1]


def test_model_description_matches_the_declaration(model_description3):
    md = model_description3
    assert md.fmiVersion == "3.0"
    (time,) = [v for v in md.modelVariables if v.causality == "independent"]
    assert (time.name, time.type, time.unit, time.valueReference) == ("time", "Float64", "s",
                                                                     build.time_value_reference())
    variables = [v for v in md.modelVariables if v is not time]
    assert [v.name for v in variables] == [v.name for v in VARIABLES]
    types = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}
    for x, v in zip(variables, VARIABLES):
        assert (x.valueReference, x.type, x.causality, x.variability) == (v.vr, types[v.type], v.causality,
                                                                          v.variability)
        assert (x.unit or "", x.description) == (v.unit, v.description)
        assert x.initial == (v.initial or "exact")  # an input's initial is exact by default
        start = None if x.start is None else (float(x.start) if v.type == "Real" else int(x.start))
        assert start == v.start, v.name
        for ours, theirs in ((v.minimum, x.min), (v.maximum, x.max)):
            assert (None if theirs is None else float(theirs)) == ours, v.name
    cs = md.coSimulation  # fmpy keeps FMI 2.0 spellings for the FMI 3.0 attributes it reads
    assert cs.canHandleVariableCommunicationStepSize and cs.canGetAndSetFMUstate and cs.canSerializeFMUstate
    assert not cs.hasEventMode and not cs.providesDirectionalDerivative and not cs.mightReturnEarlyFromDoStep
    outputs = {v.name for v in VARIABLES if v.causality == "output"}
    assert {o.variable.name for o in md.outputs} == outputs
    assert {u.variable.name for u in md.initialUnknowns} == outputs
    assert [c.name for c in md.logCategories] == [n for n, _ in build._LOG_CATEGORIES]
    ex = md.defaultExperiment
    assert tuple(map(float, (ex.startTime, ex.stopTime, ex.stepSize))) == build.PLANT.default_experiment


def test_c_table_agrees_with_the_xml(make_instance3, model_description3):
    """Every declared start value reads back through its value reference (C table == XML)."""
    q = make_instance3(init=False)
    for v in model_description3.modelVariables:
        if v.start is None:
            continue
        if v.type == "Int32":
            assert q.slave.getInt32([v.valueReference])[0] == int(v.start), v.name
        else:
            assert q.slave.getFloat64([v.valueReference])[0] == float(v.start), v.name


def test_only_fmi3_functions_are_exported_and_all_of_them(unzipped3):
    nm = subprocess.run(["nm", "-D", "--defined-only", str(unzipped3 / LIBRARY)],
                        check=True, capture_output=True, text=True).stdout
    symbols = {line.split()[-1] for line in nm.splitlines() if line.split()[1] in "TDBR"}
    header = (unzipped3 / "sources" / "fmi3Functions.h").read_text()
    declared = set(re.findall(r"^FMI3_Export\s+\w+TYPE\s+(\w+);", header, flags=re.MULTILINE))
    assert len(declared) == 75
    assert symbols == declared


def _flight(inst, steps: int = 600, h: float = 0.004) -> np.ndarray:
    """Hover 100 steps, then a step of rotor commands and external force/torque and wind, then
    varying commands; the outputs (and on_ground) after every step."""
    rows = []
    for k in range(steps):
        if k == 100:
            inst.set({"f_ext_x": 0.4, "f_ext_y": -0.2, "f_ext_z": -0.5, "tau_ext_z": 1e-3, "wind_x": 2.0})
        if k >= 100:
            inst.commands([HOVER * (1.0 + 0.02 * (-1) ** j + 0.01 * math.sin(0.05 * k + j)) for j in range(4)])
        else:
            inst.commands([HOVER] * 4)
        inst.step(h)
        rows.append([*inst.get(*OUT), float(inst.on_ground())])
    return np.array(rows)


def test_same_flight_in_fmi2_and_fmi3_is_bit_identical(make_instance, make_instance3):
    """The same C model behind both layers: the same flight agrees bit for bit (max |diff| = 0,
    tighter than the 1e-12 asked for)."""
    params = {"z0": -10.0, "omega0": HOVER}
    a = _flight(make_instance(params))
    b = _flight(make_instance3(params))
    assert np.abs(a[:, 2] + 10.0).max() > 0.1  # it really moved
    assert np.abs(a - b).max() == 0.0
    assert np.array_equal(a, b)


def test_simulate_fmu_with_inputs_agrees_between_versions(fmu_path, fmu3_path):
    t = np.array([0.0, 0.5, 0.5, 2.0])
    signals = np.zeros(len(t), dtype=[("time", float)] + [(f"omega_cmd_{j}", float) for j in range(1, 5)]
                       + [("f_ext_x", float)])
    signals["time"] = t
    for j in range(1, 5):
        signals[f"omega_cmd_{j}"] = [HOVER, HOVER, HOVER * (1.03 if j % 2 else 0.98), HOVER * (1.03 if j % 2 else 0.98)]
    signals["f_ext_x"] = [0.0, 0.0, 0.5, 0.5]
    runs = [simulate_fmu(str(p), start_values={"z0": -10.0, "omega0": HOVER}, input=signals,
                         stop_time=2.0, output_interval=0.004, output=list(OUT))
            for p in (fmu_path, fmu3_path)]
    assert len(runs[0]) == len(runs[1]) >= 500
    for name in OUT:
        assert np.array_equal(runs[0][name], runs[1][name]), name
    assert abs(runs[0]["psi"][-1]) > 1e-3  # the differential command yawed it


def _advance(q, n, h=0.004, k0=0):
    for k in range(k0, k0 + n):
        q.commands([HOVER * (1 + 0.03 * math.sin(0.7 * k + j)) for j in range(4)])
        q.step(h)
    return q.get(*OUT)


def test_get_set_fmu_state_replays_bit_identically(make_instance3):
    q = make_instance3({"z0": -10.0, "omega0": HOVER})
    _advance(q, 50)
    snap = q.slave.getFMUState()
    t_snap = q.time
    first = _advance(q, 100, k0=50)
    q.slave.setFMUState(snap)
    q.time = t_snap
    assert q.slave.getFloat64([q.vr["time"]]) == [t_snap]
    again = _advance(q, 100, k0=50)
    assert np.array_equal(first, again)
    q.slave.freeFMUState(snap)


def test_serialized_state_round_trips_into_another_instance(make_instance3):
    a = make_instance3({"z0": -10.0, "omega0": HOVER})
    _advance(a, 30)
    snap = a.slave.getFMUState()
    blob = a.slave.serializeFMUState(snap)
    b = make_instance3()
    restored = b.slave.deserializeFMUState(blob)
    b.slave.setFMUState(restored)
    b.time = a.time
    assert b.slave.serializeFMUState(restored) == blob
    assert np.array_equal(a.get(*OUT), b.get(*OUT))
    assert np.array_equal(_advance(a, 40, k0=30), _advance(b, 40, k0=30))
    a.slave.freeFMUState(snap)
    b.slave.freeFMUState(restored)


def test_corrupt_or_fmi2_state_is_refused(make_instance, make_instance3):
    a = make_instance3({"z0": -10.0})
    blob = bytearray(a.slave.serializeFMUState(a.slave.getFMUState()))
    blob[0] ^= 0xFF
    with pytest.raises(FMICallException):
        a.slave.deserializeFMUState(bytes(blob))
    assert any("not a state of this FMU" in m for m in a.errors())
    two = make_instance({"z0": -10.0})
    blob2 = two.slave.serializeFMUstate(two.slave.getFMUstate())
    b = make_instance3({"z0": -10.0})
    with pytest.raises(FMICallException):
        b.slave.deserializeFMUState(blob2)
    assert any("not a state of this FMU" in m for m in b.errors())


@pytest.mark.parametrize(("params", "needle"), [({"m": 0.0}, "m = 0 kg: the mass must be > 0"),
                                                ({"layout": 2}, "layout")])
def test_bad_parameter_is_an_error_with_the_models_reason(make_instance3, params, needle):
    q = make_instance3(params, init=False)
    with pytest.raises(FMICallException) as exc:
        q.slave.exitInitializationMode()
    assert exc.value.status == FMI3_ERROR
    assert any(status == FMI3_ERROR and cat == "logStatusError" and "fmi3ExitInitializationMode" in m
               and needle in m for status, cat, m in q.messages), q.messages
    with pytest.raises(FMICallException):
        q.step(0.004)  # an error is terminal until reset


def test_reset_recovers_from_error(make_instance3):
    q = make_instance3({"z0": -10.0})
    with pytest.raises(FMICallException):
        q.set({"wind_x": float("nan")})
    assert any("wind_x" in m and "not finite" in m for m in q.errors())
    q.slave.reset()
    q.time = 0.0
    q.slave.enterInitializationMode(startTime=0.0)
    q.set({"z0": -10.0})
    q.slave.exitInitializationMode()
    q.step(0.004)
    assert q.get("z")[0] > -10.0


def test_out_of_range_command_warns_and_clamps(make_instance3):
    from fmpy.fmi3 import fmi3Float64, fmi3ValueReference

    q = make_instance3({"z0": -10.0})
    status = q.slave.fmi3SetFloat64(q.slave.component, (fmi3ValueReference * 1)(q.vr["omega_cmd_1"]), 1,
                                    (fmi3Float64 * 1)(700.0), 1)
    assert status == 1  # fmi3Warning
    assert any(s == 1 and c == "logStatusWarning" and "omega_cmd_1" in m for s, c, m in q.messages)
    q.step(0.004)  # a warning is not an error


def test_refusals_name_the_reason(make_instance3):
    q = make_instance3({"z0": -10.0})
    with pytest.raises(FMICallException):
        q.slave.getFloat64([999999])
    assert any("unknown value reference 999999" in m for m in q.errors())
    r = make_instance3({"z0": -10.0})
    with pytest.raises(FMICallException):
        r.slave.setFloat64([r.vr["layout"]], [1.0])
    assert any("layout" in m and "Int32" in m for m in r.errors())
    s = make_instance3({"z0": -10.0})
    with pytest.raises(FMICallException):
        s.set({"m": 1.0})
    assert any("parameter m is fixed" in m for m in s.errors())
    t = make_instance3({"z0": -10.0})
    with pytest.raises(FMICallException):
        t.slave.setFloat64([t.vr["time"]], [1.0])
    assert any("independent variable" in m for m in t.errors())
    u = make_instance3({"z0": -10.0})
    with pytest.raises(FMICallException):
        u.slave.getFloat64([u.vr["x"], u.vr["y"]], nValues=1)
    assert any("nValues = 1" in m for m in u.errors())
    w = make_instance3({"z0": -10.0})
    with pytest.raises(FMICallException):
        w.slave.doStep(1.0, 0.004)
    assert any("currentCommunicationPoint" in m for m in w.errors())


@pytest.mark.parametrize("call", [
    lambda s: s.enterEventMode(),
    lambda s: s.enterStepMode(),
    lambda s: s.getClock([0]),
    lambda s: s.getDirectionalDerivative([2000], [1000], [1.0]),
    lambda s: s.getOutputDerivatives([2000], [1]),
    lambda s: s.fmi3SetTime(s.component, 0.0),
    lambda s: s.enterConfigurationMode(),
    lambda s: s.updateDiscreteStates(),
    lambda s: s.fmi3GetNumberOfVariableDependencies(s.component, 2000, ctypes.byref(ctypes.c_size_t())),
])
def test_unsupported_functions_are_errors_saying_so(make_instance3, call):
    q = make_instance3({"z0": -10.0})
    with pytest.raises(FMICallException) as exc:
        call(q.slave)
    assert exc.value.status == FMI3_ERROR
    assert any("is not supported" in m for m in q.errors()), q.messages


def test_other_interface_types_and_options_are_refused_at_instantiation(model_description3, unzipped3):
    from fmpy.fmi3 import FMU3Model

    md = model_description3
    messages: list[tuple[int, str, str]] = []
    with pytest.raises(Exception, match="instantiate"):
        instantiate3(md, unzipped3, "events", messages, eventModeUsed=True)
    assert any("no event mode" in m for _, _, m in messages)
    messages.clear()
    with pytest.raises(Exception, match="instantiate"):
        instantiate3(md, unzipped3, "token", messages, guid="{00000000-0000-0000-0000-000000000000}")
    assert any("instantiationToken" in m and "different builds" in m for _, _, m in messages)
    me = FMU3Model(guid=md.guid, unzipDirectory=str(unzipped3), modelIdentifier="Quadrotor", instanceName="me")
    with pytest.raises(Exception, match="instantiate"):
        me.instantiate()
    me.freeLibrary()


def test_terminate_then_free(make_instance3):
    q = make_instance3({"z0": -10.0})
    q.step(0.004)
    q.slave.terminate()
    with pytest.raises(FMICallException):
        q.step(0.004)
    assert any("not allowed in Terminated" in m for m in q.errors())


def test_sources_in_the_fmu_rebuild_it(fmu3_path, unzipped3, make_instance3, tmp_path):
    """sources/ alone (its buildDescription.xml says what to compile) rebuild a binary that flies
    exactly like the shipped one."""
    with zipfile.ZipFile(fmu3_path) as zf:
        zf.extractall(tmp_path)
    (config,) = read_build_description(str(tmp_path))
    (file_set,) = config.sourceFileSets
    src = tmp_path / "sources"
    assert file_set.sourceFiles == [*[p.name for p in build.PLANT.sources], *build.FMI3_LAYER]
    lib = tmp_path / LIBRARY
    lib.unlink()
    cmd = ["gcc", *build.CFLAGS, f"-I{src}", *(str(src / s) for s in file_set.sourceFiles), "-o", str(lib), "-lm"]
    subprocess.run(cmd, check=True, capture_output=True)
    shipped = make_instance3({"z0": -10.0, "omega0": HOVER})
    messages: list[tuple[int, str, str]] = []
    md = read_model_description(str(tmp_path))
    slave = instantiate3(md, tmp_path, "rebuilt", messages)
    rebuilt = Instance3(slave, shipped.vr, shipped.types, messages=messages)
    slave.enterInitializationMode(startTime=0.0)
    rebuilt.set({"z0": -10.0, "omega0": HOVER})
    slave.exitInitializationMode()
    try:
        assert np.array_equal(_advance(shipped, 50), _advance(rebuilt, 50))
    finally:
        slave.fmi3FreeInstance(slave.component)
        slave.freeLibrary()


def test_cli_builds_and_validates_both_versions(capsys):
    ns = argparse.Namespace(action="build", force=False, fmi=None)
    assert cli.main(ns) == 0
    printed = capsys.readouterr().out.split()
    assert printed == [str(build.ensure_fmu()), str(build.ensure_fmu(fmi=3))]
    assert cli.main(argparse.Namespace(action="validate", fmu=None, fmi=3)) == 0
    assert capsys.readouterr().out.strip().endswith("fmi3/Quadrotor.fmu: valid")
    parser = argparse.ArgumentParser()
    cli.configure(parser)
    assert parser.parse_args(["build", "--fmi", "3"]).fmi == 3
    with pytest.raises(SystemExit):
        parser.parse_args(["build", "--fmi", "4"])


def test_unknown_fmi_version_is_refused():
    with pytest.raises(ValueError, match="give 2 or 3"):
        build.ensure_fmu(fmi=1)


def _ecospy():
    """Import ecospy (a test dependency). Its native library links libtbb.so.12, which the ``tbb``
    wheel installs into the environment's ``lib/`` where the loader does not look: load it first."""
    import ctypes
    import sys
    from pathlib import Path

    tbb = Path(sys.prefix) / "lib" / "libtbb.so.12"
    if tbb.is_file():
        ctypes.CDLL(str(tbb), mode=ctypes.RTLD_GLOBAL)
    import ecospy

    return ecospy


def test_ecos_flies_both_versions_like_fmpy(fmu_path, fmu3_path, make_instance3):
    """Another FMI 3.0 importer (Ecos, through fmi4c) gives the fmpy flight bit for bit."""
    ecospy = _ecospy()
    commands = [HOVER * (1.02 if j % 2 else 0.99) for j in range(4)]
    names = ("x", "y", "z", "phi", "theta", "psi", "vx", "omega_1")
    ours = make_instance3({"z0": -10.0, "omega0": HOVER})
    ours.commands(commands)
    ours.set({"f_ext_x": 0.3})
    for _ in range(500):
        ours.step(0.004)
    expected = ours.get(*names)
    for path in (fmu_path, fmu3_path):
        structure = ecospy.EcosSimulationStructure()
        structure.add_model("q", str(path))
        structure.add_parameter_set("init", {"q::z0": -10.0, "q::omega0": HOVER})
        with ecospy.EcosSimulation(structure=structure, step_size=0.004) as sim:
            sim.init(parameter_set="init")
            for j, w in enumerate(commands, start=1):
                sim.set_real(f"q::omega_cmd_{j}", w)
            sim.set_real("q::f_ext_x", 0.3)
            sim.step(500)
            got = np.array([sim.get_real(f"q::{n}") for n in names])
            sim.terminate()
        assert np.array_equal(got, expected), path
