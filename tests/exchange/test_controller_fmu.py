"""The controller FMU (QuadrotorController) against the Python cascade it transcribes.

Bound: bitwise. The FMU runs native/cascade.c, which performs the Python laws' floating-point
operations in their order, and derives its constants from its parameters by the Python's own
operations, so every output of every step equals Cascade.step_floats's, sign of zero included.
"""

from __future__ import annotations

import ctypes
import dataclasses
import json
import math
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
from exchange_support import PLANT_STATE, Fmu, python_cascade, same_bits
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu
from quadcosim.controller.autopilot.cascades import build_cascade, nominal_params
from quadcosim.controller.laws.anfis import AnfisModel
from quadcosim.controller.laws.anfis_controller import AnfisAttitudeController
from quadcosim.controller.laws.attitude import AttitudeGains, BacksteppingAttitude
from quadcosim.controller.laws.backstepping import AxisGains
from quadcosim.controller.laws.cascade import Cascade
from quadcosim.controller.laws.fis_io import FisFile, save_fis, save_json
from quadcosim.controller.laws.native import _constants, compiled
from quadcosim.controller.laws.params import NominalParams
from quadcosim.controller.laws.position import PositionController, PositionGains
from quadcosim.fmu.variables import VARIABLES as PLANT_VARIABLES

from quadcosim.exchange import controller_variables as cv
from quadcosim.exchange.parameters import controller_parameters
from quadcosim.exchange.specs import with_fis

STATE_NAMES = [name for name, _u, _d in cv.STATE_INPUTS]
REF_NAMES = [name for name, _u, _d in cv.REFERENCE_INPUTS]
OUT_NAMES = [name for name, _u, _d in cv.OUTPUT_ROWS]  # Cascade.step_floats order
INNER = {"backstepping": 0, "anfis": 1}


def replay(inst, flight) -> list[list[float]]:
    """The FMU's outputs after each step of the recorded flight's inputs."""
    out = []
    for s, ref in zip(flight.states, flight.refs):
        inst.set_reals(STATE_NAMES, s[1:])
        inst.set_reals(REF_NAMES, ref)
        inst.step(flight.dt)
        out.append(inst.get(OUT_NAMES))
    return out


def first_difference(got, want) -> tuple[int, int] | None:
    for k, (g, w) in enumerate(zip(got, want)):
        for j, (a, b) in enumerate(zip(g, w)):
            if not same_bits(a, b):
                return k, j
    return None


# ---- the FMU as an FMU --------------------------------------------------------------------------


def test_fmpy_validates_the_controller_fmu(exchange_fmus):
    assert validate_fmu(str(exchange_fmus["controller"])) == []


def test_every_variable_has_a_description_and_a_unit_where_it_has_a_dimension():
    dimensionless = {"position.xy.k1", "position.z.k1", "position.thrust_min_fraction", "position.thrust_max_fraction"}
    for v in cv.VARIABLES:
        assert v.description.strip(), v.name
        if v.type == "Real" and v.name not in dimensionless and not v.name.endswith(".b"):
            assert v.unit, v.name


def test_inputs_and_outputs_are_named_like_the_plants():
    plant = {v.name: v for v in PLANT_VARIABLES}
    for name, unit, _d in cv.STATE_INPUTS:
        assert plant[name].causality == "output" and plant[name].unit == unit
    for j in range(1, 5):
        assert plant[f"omega_cmd_{j}"].causality == "input"
        assert cv.PARAMETERS.get(f"omega_cmd_{j}") is None and f"omega_cmd_{j}" in cv.OUTPUTS
    assert set(STATE_NAMES) | set(REF_NAMES) == set(cv.INPUTS)


def test_anfis_start_values_are_the_shipped_systems():
    systems = cv.shipped_systems()
    for ch, system in zip(("roll", "pitch", "yaw"), systems):
        m = system.model
        assert cv.PARAMETERS[f"anfis.{ch}.mf1[1].a"].start == float(m.premise[0, 0, 0])
        assert cv.PARAMETERS[f"anfis.{ch}.mf2[4].c"].start == float(m.premise[1, 3, 2])
        assert cv.PARAMETERS[f"anfis.{ch}.rule[2,3].q"].start == float(m.consequent[1 * 4 + 2, 1])
    assert cv.N_MF == systems[0].model.n_mf == 4


def test_controller_parameters_cover_the_table(scenario1):
    values = controller_parameters(scenario1, 1)
    assert set(values) == set(cv.PARAMETERS)
    assert values["inner"] == 1 and values["anfis.n_mf"] == cv.N_MF
    assert controller_parameters(scenario1, 1, inner="backstepping")["inner"] == 0


# ---- step by step against the Python cascade ----------------------------------------------------


@pytest.mark.parametrize("inner", ["anfis", "backstepping"])
def test_outputs_equal_the_python_cascade_bit_for_bit(controller_fmu, flights, scenario1, inner):
    flight = flights[inner]
    inst = controller_fmu.instance(controller_parameters(scenario1, flight.index, inner))
    got = replay(inst, flight)
    assert first_difference(got, flight.outputs) is None
    # the compiled Python cascade on the same inputs gives the same bits too
    vehicle = scenario1.team[flight.index].vehicle
    fast = build_cascade(vehicle, inner)
    assert type(fast).__name__ == "CompiledCascade"
    again = [fast.step_floats(s, ref, flight.dt) for s, ref in zip(flight.states, flight.refs)]
    assert first_difference(got, again) is None
    # the flight did something: the follower joined (thrust, tilt and rotor speeds varied)
    u = np.array(got)
    assert np.ptp(u[:, 3]) > 1e-3 and np.ptp(u[:, 0]) > 0.01 and np.ptp(u[:, 7]) > 0.1


def test_outputs_before_the_first_step_are_its_outputs(controller_fmu, flights, scenario1):
    flight = flights["anfis"]
    inst = controller_fmu.instance(controller_parameters(scenario1, 1), init=False)
    inst.set_reals(STATE_NAMES, flight.states[0][1:])
    inst.set_reals(REF_NAMES, flight.refs[0])
    preview = inst.get(OUT_NAMES)
    inst.slave.exitInitializationMode()
    assert inst.get(OUT_NAMES) == preview
    inst.step(flight.dt)
    assert first_difference([inst.get(OUT_NAMES)], [preview]) is None
    assert first_difference([preview], [flight.outputs[0]]) is None


def test_a_zero_step_changes_nothing(controller_fmu, flights, scenario1):
    flight = flights["backstepping"]
    inst = controller_fmu.instance(controller_parameters(scenario1, 1, "backstepping"))
    got = []
    for s, ref in zip(flight.states[:50], flight.refs[:50]):
        inst.set_reals(STATE_NAMES, s[1:])
        inst.set_reals(REF_NAMES, ref)
        inst.step(flight.dt)
        before = inst.get(OUT_NAMES)
        inst.step(0.0)
        assert inst.get(OUT_NAMES) == before
        got.append(before)
    assert first_difference(got, flight.outputs[:50]) is None


def test_outer_divisor_holds_the_outer_loop(controller_fmu, flights):
    flight = flights["anfis"]
    p = nominal_params("os4")
    cascade = Cascade(p, PositionController(p), AnfisAttitudeController(p), outer_divisor=3)
    inst = controller_fmu.instance({"outer_divisor": 3})
    want = [cascade.step_floats(s, ref, flight.dt) for s, ref in zip(flight.states[:200], flight.refs[:200])]
    got = replay(inst, dataclasses.replace(flight, states=flight.states[:200], refs=flight.refs[:200]))
    assert first_difference(got, want) is None


# ---- the derived constants ----------------------------------------------------------------------

_PROBE = r"""
/* Reads the controller model's derived constants (compiled into the same unit). */
#include <stdlib.h>
#include "controller_model.c"
#define API __attribute__((visibility("default")))
API void *probe_new(void) { void *d = calloc(1, model_data_size()); model_defaults(d, NULL); return d; }
API void probe_free(void *d) { free(d); }
API int probe_set(void *d, unsigned vr, double value)
{
    for (size_t i = 0; i < model_variable_count; i++) {
        const ModelVariable *v = &model_variables[i];
        if (v->vr != vr) continue;
        if (v->type == MV_REAL) memcpy((char *)d + v->offset, &value, sizeof value);
        else { int x = (int)value; memcpy((char *)d + v->offset, &x, sizeof x); }
        return 0;
    }
    return 1;
}
API int probe_init(void *d, char *msg, size_t n) { return model_initialize(d, msg, n); }
/* axes 24, limits 7, mixer 3, outer_divisor, inner, model 8, alpha 6, gyro, anfis limits 3,
   then per channel n, mf1 n*3, mf2 n*3, rows n*n*3 */
API size_t probe_constants(const void *data, double *o)
{
    const qc_cascade *c = &((const ModelData *)data)->c;
    size_t k = 0;
    for (int a = 0; a < 3; a++) {
        const qc_axis *x = &c->pos.axis[a];
        o[k++] = x->k1; o[k++] = x->k2; o[k++] = x->c1; o[k++] = x->c2;
        o[k++] = x->ke; o[k++] = x->kv; o[k++] = x->ki; o[k++] = x->vmax;
    }
    o[k++] = c->pos.m; o[k++] = c->pos.g; o[k++] = c->pos.sin_tilt; o[k++] = c->pos.cos_tilt;
    o[k++] = c->pos.thrust_min; o[k++] = c->pos.thrust_max; o[k++] = c->pos.integral_limit;
    o[k++] = c->b; o[k++] = c->d; o[k++] = c->omega_max;
    o[k++] = c->outer_divisor; o[k++] = c->inner;
    o[k++] = c->bs.a1; o[k++] = c->bs.a2; o[k++] = c->bs.a3; o[k++] = c->bs.a4; o[k++] = c->bs.a5;
    o[k++] = c->bs.b1; o[k++] = c->bs.b2; o[k++] = c->bs.b3;
    for (int j = 0; j < 6; j++) o[k++] = c->bs.alpha[j];
    o[k++] = c->bs.gyro_compensation;
    for (int j = 0; j < 3; j++) o[k++] = c->anfis.limits[j];
    for (int ch = 0; ch < 3; ch++) {
        const qc_anfis_channel *a = &c->anfis.ch[ch];
        o[k++] = a->n;
        for (int j = 0; j < a->n; j++) for (int v = 0; v < 3; v++) o[k++] = a->mf1[j][v];
        for (int j = 0; j < a->n; j++) for (int v = 0; v < 3; v++) o[k++] = a->mf2[j][v];
        for (int i = 0; i < a->n; i++) for (int j = 0; j < a->n; j++) for (int v = 0; v < 3; v++) o[k++] = a->rows[i][j][v];
    }
    return k;
}
"""


@pytest.fixture(scope="module")
def probe(controller_fmu, tmp_path_factory):
    """The FMU's own sources (sources/ of the FMU) compiled with a reader of the derived constants."""
    folder = tmp_path_factory.mktemp("probe")
    src = Path(controller_fmu.folder) / "sources"
    (folder / "probe.c").write_text(_PROBE)
    lib = folder / "probe.so"
    cmd = ["gcc", "-std=c99", "-O2", "-fPIC", "-shared", f"-I{src}", str(folder / "probe.c"), str(src / "cascade.c"),
           str(src / "anfis_resources.c"), "-o", str(lib), "-lm"]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    dll = ctypes.CDLL(str(lib))
    dll.probe_new.restype = ctypes.c_void_p
    dll.probe_free.argtypes = [ctypes.c_void_p]
    dll.probe_set.argtypes = [ctypes.c_void_p, ctypes.c_uint, ctypes.c_double]
    dll.probe_init.argtypes = [ctypes.c_void_p, ctypes.c_char_p, ctypes.c_size_t]
    dll.probe_constants.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_double)]
    dll.probe_constants.restype = ctypes.c_size_t
    return dll


def fmu_constants(probe, values: dict) -> dict:
    """The FMU's derived constants for parameter ``values``, in the shape of native._constants."""
    d = probe.probe_new()
    try:
        for name, value in values.items():
            assert probe.probe_set(d, cv.PARAMETERS[name].vr, float(value)) == 0
        msg = ctypes.create_string_buffer(512)
        assert probe.probe_init(d, msg, 512) == 0, msg.value.decode()
        buf = (ctypes.c_double * 2000)()
        n = probe.probe_constants(d, buf)
        o = list(buf[:n])
    finally:
        probe.probe_free(d)
    spec = {"axes": o[0:24], "limits": tuple(o[24:31]), "mixer": tuple(o[31:34]), "outer_divisor": int(o[34]),
            "inner": int(o[35])}
    if spec["inner"] == 0:
        spec.update(model=tuple(o[36:44]), alpha=tuple(o[44:50]), gyro=int(o[50]))
    else:
        k = 54
        channels = []
        for _ch in range(3):
            n_mf = int(o[k])
            k += 1
            mf1 = tuple(tuple(o[k + 3 * j:k + 3 * j + 3]) for j in range(n_mf))
            k += 3 * n_mf
            mf2 = tuple(tuple(o[k + 3 * j:k + 3 * j + 3]) for j in range(n_mf))
            k += 3 * n_mf
            rows = tuple(tuple(tuple(o[k + 3 * (i * n_mf + j):k + 3 * (i * n_mf + j) + 3]) for j in range(n_mf))
                         for i in range(n_mf))
            k += 3 * n_mf * n_mf
            channels.append((mf1, mf2, rows))
        spec.update(anfis_limits=tuple(o[51:54]), channels=tuple(channels))
    return spec


def _flat(value) -> list[float]:
    if isinstance(value, (list, tuple)):
        return [x for item in value for x in _flat(item)]
    return [float(value)]


def assert_same_constants(got, want) -> None:
    assert set(got) == set(want)
    for key in want:
        a, b = _flat(got[key]), _flat(want[key])
        assert len(a) == len(b), key
        bad = [i for i, (x, y) in enumerate(zip(a, b)) if not same_bits(x, y)]
        assert not bad, f"{key}[{bad[0]}]: FMU {a[bad[0]]!r}, Python {b[bad[0]]!r}"


@pytest.mark.parametrize("inner", ["anfis", "backstepping"])
def test_derived_constants_equal_the_native_cascades(probe, scenario1, inner):
    values = controller_parameters(scenario1, 2, inner)
    cascade = python_cascade(scenario1.team[2].vehicle, inner)
    assert_same_constants(fmu_constants(probe, values), _constants(cascade))


@pytest.mark.parametrize("inner", ["anfis", "backstepping"])
def test_derived_constants_equal_for_other_gains_and_vehicles(probe, inner):
    rng = np.random.default_rng(7)
    r = lambda lo, hi: float(rng.uniform(lo, hi))
    nom = NominalParams(m=r(0.4, 2.0), Ixx=r(4e-3, 2e-2), Iyy=r(4e-3, 2e-2), Izz=r(8e-3, 4e-2), l=r(0.15, 0.4),
                        b=r(2e-5, 6e-5), d=r(5e-7, 2e-6), Jr=r(1e-5, 1e-4), g=r(9.7, 9.9), omega_max=r(700.0, 900.0))
    gains = PositionGains(xy=AxisGains(r(0.5, 2), r(0, 0.5), r(1, 3), r(1, 3)), z=AxisGains(r(0.5, 2), r(0, 0.5),
                          r(1, 3), r(1, 3)), v_max=(r(1, 3), r(1, 3), r(0.5, 2)), tilt_max=r(0.2, 0.8),
                          thrust_min_fraction=r(0.1, 0.3), thrust_max_fraction=r(0.7, 0.95), integral_limit=r(1, 3))
    alpha = AttitudeGains(*(r(3, 20) for _ in range(6)))
    att = AnfisAttitudeController(nom) if inner == "anfis" else BacksteppingAttitude(nom, alpha, gyro_compensation=False)
    cascade = Cascade(nom, PositionController(nom, gains), att, outer_divisor=2)
    values = {f"position.{a}.{k}": getattr(getattr(gains, a), k) for a in ("xy", "z") for k in ("k1", "k2", "c1", "c2")}
    values.update({f"position.v_max_{x}": v for x, v in zip("xyz", gains.v_max)})
    values.update({"position.tilt_max": gains.tilt_max, "position.thrust_min_fraction": gains.thrust_min_fraction,
                   "position.thrust_max_fraction": gains.thrust_max_fraction,
                   "position.integral_limit": gains.integral_limit, "outer_divisor": 2, "inner": INNER[inner],
                   "attitude.gyro_compensation": 0})
    values.update({f"attitude.alpha{k}": getattr(alpha, f"alpha{k}") for k in range(1, 7)})
    values.update({f: getattr(nom, f) for f in ("m", "Ixx", "Iyy", "Izz", "l", "b", "d", "Jr", "g", "omega_max")})
    assert_same_constants(fmu_constants(probe, values), _constants(cascade))
    # and the compiled cascade built from them flies what the FMU is given
    assert compiled(cascade) is cascade


# ---- a user's ANFIS systems as resources ------------------------------------------------------


def _altered(system: FisFile, scale: float, shift: float) -> FisFile:
    m = system.model
    premise = m.premise.copy()
    premise[0, :, 2] += shift  # move the angle-error MFs
    return dataclasses.replace(system, model=AnfisModel(premise, m.consequent * scale))


def _python_anfis(systems) -> Cascade:
    p = nominal_params("os4")
    return Cascade(p, PositionController(p), AnfisAttitudeController(p, systems=systems))


def test_a_user_fis_resource_changes_the_outputs_as_that_fis_says(controller_fmu, flights, tmp_path):
    shipped = list(cv.shipped_systems())
    user = [_altered(shipped[0], 1.7, 0.01), _altered(shipped[1], 0.6, -0.02), shipped[2]]
    folder = tmp_path / "mine"
    folder.mkdir()
    save_fis(user[0], folder / "anfis_roll.fis")  # MATLAB text
    save_json(user[1], folder / "anfis_pitch.json")  # the package's JSON; yaw keeps the shipped one
    fmu_file = with_fis(controller_fmu.path, folder, tmp_path / "Mine.fmu")
    with zipfile.ZipFile(fmu_file) as zf:
        assert {"resources/anfis_roll.fis", "resources/anfis_pitch.json"} <= set(zf.namelist())
    assert validate_fmu(str(fmu_file)) == []
    fmu = Fmu(fmu_file, tmp_path / "unzipped")
    try:
        flight = flights["anfis"]
        got = replay(fmu.instance({"inner": 1}), flight)
        python = _python_anfis(user)
        want = [python.step_floats(s, ref, flight.dt) for s, ref in zip(flight.states, flight.refs)]
        assert first_difference(got, want) is None
        assert first_difference(got, flight.outputs) is not None  # they did change
        # values the master sets override the resource: the shipped systems set explicitly
        shipped_values = {n: v.start for n, v in cv.PARAMETERS.items() if n.startswith("anfis.")}
        again = replay(fmu.instance({"inner": 1, **shipped_values}), flight)
        assert first_difference(again, flight.outputs) is None
    finally:
        fmu.close()


def test_the_resources_are_read_where_the_importer_says(controller_fmu, flights, tmp_path):
    """fmuResourceLocation names the folder (a percent-encoded file URI here), not the binary's place."""
    shipped = list(cv.shipped_systems())
    user = [_altered(shipped[0], 1.3, 0.02), shipped[1], shipped[2]]
    folder = tmp_path / "user systems"  # a space: %20 in the URI
    folder.mkdir()
    save_fis(user[0], folder / "anfis_roll.fis")
    fmu = Fmu(controller_fmu.path, tmp_path / "unzipped")  # the shipped FMU: no user systems beside it
    try:
        flight = flights["anfis"]
        got = replay(fmu.instance({"inner": 1}, resources=folder), flight)
        python = _python_anfis(user)
        want = [python.step_floats(s, ref, flight.dt) for s, ref in zip(flight.states, flight.refs)]
        assert first_difference(got, want) is None
        assert first_difference(replay(fmu.instance({"inner": 1}), flight), flight.outputs) is None
    finally:
        fmu.close()


def test_a_resource_of_another_size_or_form_is_refused_by_name(controller_fmu, tmp_path):
    shipped = cv.shipped_systems()
    m = shipped[0].model
    n = m.n_mf + 1
    premise = np.concatenate([m.premise, m.premise[:, -1:, :]], axis=1)
    bigger = dataclasses.replace(shipped[0], model=AnfisModel(premise, np.ones((n * n, 3))))
    cases = {
        "size": ("anfis_roll.fis", lambda p: save_fis(bigger, p), "built for 4 MFs per input"),
        "json": ("anfis_yaw.json", lambda p: p.write_text(json.dumps({"format": "other"})), "quadcosim-anfis"),
        "rules": ("anfis_pitch.fis", lambda p: save_fis(shipped[1], p) and p.write_text(
            p.read_text().replace("1 1, 1 (1) : 1", "1 1, 1 (0.5) : 1")), "weight 1"),
    }
    for key, (name, write, expect) in cases.items():
        folder = tmp_path / key
        folder.mkdir()
        write(folder / name)
        fmu = Fmu(with_fis(controller_fmu.path, folder, tmp_path / f"{key}.fmu"), tmp_path / f"{key}_unzipped")
        try:
            inst = fmu.instance(init=False)
            with pytest.raises(FMICallException):
                inst.slave.exitInitializationMode()
            assert any(expect in m and name.split(".")[0] in m for m in inst.errors()), inst.errors()
        finally:
            fmu.close()
    with pytest.raises(ValueError, match="both"):
        folder = tmp_path / "both"
        folder.mkdir()
        save_fis(shipped[2], folder / "anfis_yaw.fis")
        save_json(shipped[2], folder / "anfis_yaw.json")
        with_fis(controller_fmu.path, folder, tmp_path / "both.fmu")


# ---- errors -------------------------------------------------------------------------------------


@pytest.mark.parametrize(("values", "expect"), [
    ({"position.xy.k1": 0.0}, "position.xy.k1 = 0 must be finite and > 0"),
    ({"position.tilt_max": 1.5}, "position.tilt_max"),
    ({"attitude.alpha4": -1.0}, "attitude.alpha4"),
    ({"omega_max": 100.0}, "cannot hover"),
    ({"inner": 2}, "inner = 2"),
    ({"anfis.n_mf": 3}, "anfis.n_mf = 3"),
    ({"anfis.yaw.mf2[3].a": 0.0}, "anfis.yaw.mf2[3].a"),
    ({"outer_divisor": 0}, "outer_divisor = 0"),
])
def test_bad_parameters_fail_initialization_naming_the_parameter(controller_fmu, values, expect):
    inst = controller_fmu.instance(values, init=False)
    with pytest.raises(FMICallException):
        inst.slave.exitInitializationMode()
    assert any(expect in m for m in inst.errors()), inst.errors()


def test_inputs_that_overflow_fail_the_step_naming_the_input(controller_fmu):
    inst = controller_fmu.instance()
    inst.set({"x": 1e308, "y": 1e308})
    with pytest.raises(FMICallException):
        inst.step(0.004)
    assert any("state inputs overflow" in m and "x = 1e+308" in m for m in inst.errors()), inst.errors()
    other = controller_fmu.instance()
    with pytest.raises(FMICallException):
        other.set({"vz_ref": math.inf})
    assert any("vz_ref" in m and "not finite" in m for m in other.errors()), other.errors()


def test_fmu_state_round_trip_repeats_the_steps(controller_fmu, flights, scenario1):
    flight = flights["anfis"]
    inst = controller_fmu.instance(controller_parameters(scenario1, 1))
    part = dataclasses.replace(flight, states=flight.states[:100], refs=flight.refs[:100])
    replay(inst, part)
    state = inst.slave.getFMUstate()
    rest = dataclasses.replace(flight, states=flight.states[100:200], refs=flight.refs[100:200])
    first = replay(inst, rest)
    inst.slave.setFMUstate(state)
    inst.time = 100 * flight.dt
    assert replay(inst, rest) == first
    inst.slave.freeFMUstate(state)
    assert first_difference(first, flight.outputs[100:200]) is None


def test_the_plant_state_names_are_the_plants(controller_fmu):
    assert tuple(STATE_NAMES) == PLANT_STATE
