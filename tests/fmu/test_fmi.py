"""FMI 2.0 conformance of Quadrotor.fmu: packaging, model description, state, bad input."""

from __future__ import annotations

import ctypes
import math
import subprocess
import zipfile

import numpy as np
import pytest
from fmu_support import HOVER
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

from quadcosim.fmu import build
from quadcosim.fmu.variables import VARIABLES

OUT = ("x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi", "p", "q", "r", "qw", "qx", "qy", "qz",
       "acc_x", "acc_y", "acc_z", "omega_1", "omega_2", "omega_3", "omega_4")


def test_fmpy_validation_passes(fmu_path):
    assert validate_fmu(str(fmu_path)) == []


def test_zip_holds_binary_description_and_sources(fmu_path):
    names = set(zipfile.ZipFile(fmu_path).namelist())
    assert {"modelDescription.xml", "binaries/linux64/Quadrotor.so"} <= names
    for src in build.C_SOURCES + build.C_HEADERS + build.FMI_HEADERS + ("model_variables.h",):
        assert f"sources/{src}" in names


def test_ensure_fmu_is_up_to_date_and_does_not_rebuild(fmu_path):
    mtime = fmu_path.stat().st_mtime_ns
    assert build.ensure_fmu() == fmu_path
    assert fmu_path.stat().st_mtime_ns == mtime
    assert build.fmu_guid(fmu_path) == build.guid_of(build.source_hash())


def test_sources_in_the_fmu_rebuild_it(fmu_path, tmp_path):
    """Another platform can rebuild from sources/ alone."""
    with zipfile.ZipFile(fmu_path) as zf:
        zf.extractall(tmp_path)
    src = tmp_path / "sources"
    out = tmp_path / "rebuilt.so"
    cmd = ["gcc", *build.CFLAGS, f"-I{src}", *(str(src / s) for s in build.C_SOURCES), "-o", str(out), "-lm"]
    subprocess.run(cmd, check=True, capture_output=True)
    assert out.stat().st_size > 0


def test_only_fmi_functions_are_exported(unzipped):
    nm = subprocess.run(["nm", "-D", "--defined-only", str(unzipped / "binaries/linux64/Quadrotor.so")],
                        check=True, capture_output=True, text=True).stdout
    symbols = [line.split()[-1] for line in nm.splitlines() if line.split()[1] in "TDBR"]
    assert symbols and all(s.startswith("fmi2") for s in symbols), symbols


def test_model_description_matches_the_declaration(model_description):
    md = model_description
    by_name = {v.name: v for v in md.modelVariables}
    assert [v.name for v in md.modelVariables] == [v.name for v in VARIABLES]
    for v in VARIABLES:
        x = by_name[v.name]
        assert (x.valueReference, x.type, x.causality, x.variability) == (v.vr, v.type, v.causality, v.variability)
        assert (x.unit or "") == v.unit
        assert x.description
    cs = md.coSimulation
    assert cs.canHandleVariableCommunicationStepSize and cs.canGetAndSetFMUstate and cs.canSerializeFMUstate
    assert {o.variable.name for o in md.outputs} == {v.name for v in VARIABLES if v.causality == "output"}


def test_c_table_agrees_with_the_xml(make_instance, model_description):
    """Every declared start value reads back through its value reference (C table == XML)."""
    q = make_instance(init=False)
    for v in model_description.modelVariables:
        if v.start is None:
            continue
        if v.type == "Integer":
            got = q.slave.getInteger([v.valueReference])[0]
            assert got == int(v.start), v.name
        else:
            got = q.slave.getReal([v.valueReference])[0]
            assert got == float(v.start), v.name


def test_design_names_are_all_present(model_description):
    names = {v.name for v in model_description.modelVariables}
    inputs = [f"omega_cmd_{j}" for j in range(1, 5)] + [f"{k}_{a}" for k in ("f_ext", "tau_ext", "wind") for a in "xyz"]
    params = "m Ixx Iyy Izz l b d Jr g tau_motor omega_max x0 y0 z0 phi0 theta0 psi0 vx0 vy0 vz0 p0 q0 r0 omega0 dt_internal layout".split()
    assert set(inputs) | set(OUT) | {"on_ground"} | set(params) <= names


def _advance(q, n, h=0.004, k0=0):
    for k in range(k0, k0 + n):
        q.commands([HOVER * (1 + 0.03 * math.sin(0.7 * k + j)) for j in range(4)])
        q.step(h)
    return q.get(*OUT)


def test_get_set_fmu_state_replays_bit_identically(make_instance):
    q = make_instance({"z0": -10.0, "omega0": HOVER})
    _advance(q, 50)
    snap = q.slave.getFMUstate()
    t_snap = q.time
    first = _advance(q, 100, k0=50)
    q.slave.setFMUstate(snap)
    q.time = t_snap
    again = _advance(q, 100, k0=50)
    assert np.array_equal(first, again)
    q.slave.freeFMUstate(snap)


def test_serialized_state_round_trips_into_another_instance(make_instance):
    a = make_instance({"z0": -10.0, "omega0": HOVER})
    _advance(a, 30)
    snap = a.slave.getFMUstate()
    blob = a.slave.serializeFMUstate(snap)
    b = make_instance()
    restored = b.slave.deSerializeFMUstate(blob)
    b.slave.setFMUstate(restored)
    b.time = a.time
    assert np.array_equal(a.get(*OUT), b.get(*OUT))
    assert np.array_equal(_advance(a, 40, k0=30), _advance(b, 40, k0=30))
    a.slave.freeFMUstate(snap)
    b.slave.freeFMUstate(restored)


def test_corrupt_serialized_state_is_refused(make_instance):
    a = make_instance({"z0": -10.0})
    blob = bytearray(a.slave.serializeFMUstate(a.slave.getFMUstate()))
    blob[0] ^= 0xFF
    with pytest.raises(FMICallException):
        a.slave.deSerializeFMUstate(bytes(blob))
    assert any("not a state of this FMU" in m for m in a.errors())


def test_two_instances_are_independent(make_instance):
    a = make_instance({"z0": -10.0, "omega0": HOVER})
    b = make_instance({"z0": -3.0, "m": 0.65, "omega0": 0.0})
    a.commands([HOVER] * 4)
    for _ in range(100):
        a.step(0.004)
        b.step(0.004)
    assert a.get("z")[0] == pytest.approx(-10.0, abs=1e-9)
    assert b.get("z")[0] > -3.0  # falling
    solo = make_instance({"z0": -3.0, "m": 0.65, "omega0": 0.0})
    solo.run(0.4, 0.004, ("z",))
    assert np.array_equal(solo.get(*OUT), b.get(*OUT))


@pytest.mark.parametrize(
    ("params", "needle"),
    [
        ({"m": 0.0}, "m = 0"),
        ({"m": -1.0}, "mass must be > 0"),
        ({"Ixx": -1e-3}, "Ixx"),
        ({"Izz": 1.0}, "triangle inequality"),
        ({"dt_internal": 0.0}, "dt_internal"),
        ({"dt_internal": -1e-3}, "dt_internal"),
        ({"dt_internal": 0.1}, "tau_motor"),
        ({"z0": 1.0}, "below the ground"),
        ({"vz0": 1.0}, "on the ground"),
        ({"omega0": 700.0}, "omega0"),
        ({"layout": 2}, "layout"),
        ({"b": 0.0}, "thrust factor"),
    ],
)
def test_non_physical_parameters_refused_at_exit_initialization(make_instance, params, needle):
    q = make_instance(params, init=False)
    with pytest.raises(FMICallException):
        q.slave.exitInitializationMode()
    assert any("fmi2ExitInitializationMode" in m and needle in m for m in q.errors()), q.messages


def test_non_finite_input_is_an_error_with_reason(make_instance):
    q = make_instance({"z0": -10.0})
    with pytest.raises(FMICallException):
        q.set({"omega_cmd_2": float("nan")})
    assert any("omega_cmd_2" in m and "not finite" in m for m in q.errors())
    # an error is terminal: the instance refuses to step until reset
    with pytest.raises(FMICallException):
        q.step(0.004)


def test_non_finite_parameter_is_refused(make_instance):
    q = make_instance(init=False)
    with pytest.raises(FMICallException):
        q.set({"Ixx": float("inf")})
    assert any("Ixx" in m for m in q.errors())


def test_unknown_value_reference_is_refused(make_instance):
    q = make_instance({"z0": -10.0})
    with pytest.raises(FMICallException):
        q.slave.getReal([999999])
    assert any("unknown value reference 999999" in m for m in q.errors())
    r = make_instance({"z0": -10.0})
    with pytest.raises(FMICallException):
        r.slave.setReal([424242], [1.0])
    assert any("unknown value reference 424242" in m for m in r.errors())


def test_wrong_type_and_fixed_parameter_are_refused(make_instance):
    q = make_instance({"z0": -10.0})
    with pytest.raises(FMICallException):
        q.slave.setReal([q.vr["layout"]], [1.0])
    assert any("layout" in m and "Integer" in m for m in q.errors())
    r = make_instance({"z0": -10.0})
    with pytest.raises(FMICallException):
        r.set({"m": 1.0})  # after initialization
    assert any("parameter m is fixed" in m for m in r.errors())
    s = make_instance({"z0": -10.0})
    with pytest.raises(FMICallException):
        s.set({"z": 1.0})
    assert any("z is an output" in m for m in s.errors())


def test_do_step_at_the_wrong_time_or_negative_size_is_refused(make_instance):
    q = make_instance({"z0": -10.0})
    with pytest.raises(FMICallException):
        q.slave.doStep(1.0, 0.004)
    assert any("currentCommunicationPoint" in m for m in q.errors())
    r = make_instance({"z0": -10.0})
    with pytest.raises(FMICallException):
        r.slave.doStep(0.0, -0.004)
    assert any("communicationStepSize" in m for m in r.errors())


def test_reset_recovers_from_error(make_instance):
    q = make_instance({"z0": -10.0})
    with pytest.raises(FMICallException):
        q.set({"wind_x": float("nan")})
    q.slave.reset()
    q.time = 0.0
    q.slave.setupExperiment(startTime=0.0)
    q.slave.enterInitializationMode()
    q.set({"z0": -10.0})
    q.slave.exitInitializationMode()
    q.step(0.004)
    assert q.get("z")[0] > -10.0


def test_wrong_guid_is_refused(model_description, unzipped):
    from fmpy.fmi2 import FMU2Slave

    slave = FMU2Slave(guid="{00000000-0000-0000-0000-000000000000}", unzipDirectory=str(unzipped),
                      modelIdentifier="Quadrotor", instanceName="bad")
    with pytest.raises(Exception, match="instantiate"):
        slave.instantiate()
    slave.freeLibrary()


def test_unknown_log_category_is_refused(make_instance):
    q = make_instance({"z0": -10.0})
    q.slave.setDebugLogging(True, ["logEvents", "logStatusWarning"])
    with pytest.raises(FMICallException):
        q.slave.setDebugLogging(True, ["logNonsense"])
    assert any("logNonsense" in m for m in q.errors())


def test_simulate_fmu_runs_the_default_experiment(fmu_path):
    from fmpy import simulate_fmu

    res = simulate_fmu(str(fmu_path), start_values={"z0": -5.0, "omega0": HOVER,
                                                    **{f"omega_cmd_{j}": HOVER for j in range(1, 5)}},
                       stop_time=1.0, output=["z", "on_ground"])
    assert abs(res["z"][-1] + 5.0) < 1e-6
    assert not res["on_ground"].any()


def test_initialization_mode_reads_initial_outputs(make_instance):
    q = make_instance({"z0": -7.0, "psi0": 0.5}, init=False)
    assert q.get("z", "psi")[0] == -7.0
    assert q.get("psi")[0] == pytest.approx(0.5, abs=1e-15)
    q.slave.exitInitializationMode()
    assert q.get("z")[0] == -7.0


def test_status_queries(make_instance):
    from fmpy.fmi2 import fmi2LastSuccessfulTime, fmi2Real

    q = make_instance({"z0": -10.0})
    q.step(0.01)
    value = fmi2Real()
    assert q.slave.fmi2GetRealStatus(q.slave.component, fmi2LastSuccessfulTime, ctypes.byref(value)) == 0
    assert value.value == pytest.approx(0.01)


def test_parallel_builds_do_not_race(tmp_path):
    """Three processes ask for the same missing FMU at once: one builds, all get a valid FMU."""
    import sys

    target = tmp_path / "Quadrotor.fmu"
    code = ("import sys; from pathlib import Path; from quadcosim.fmu.build import ensure_at; "
            "print(ensure_at(Path(sys.argv[1])))")
    procs = [subprocess.Popen([sys.executable, "-c", code, str(target)], stdout=subprocess.PIPE, text=True)
             for _ in range(3)]
    outs = [p.communicate(timeout=300)[0].strip() for p in procs]
    assert [p.returncode for p in procs] == [0, 0, 0]
    assert outs == [str(target)] * 3
    assert validate_fmu(str(target)) == []
    assert build.fmu_guid(target) == build.guid_of(build.source_hash())
    assert sorted(p.name for p in tmp_path.iterdir()) == [".Quadrotor.fmu.lock", "Quadrotor.fmu"]
