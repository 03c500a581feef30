"""The SSP export of a scenario: the archive's structure, libcosim running it, and its agreement
with ``quadcosim run``.

The agreement test flies paper scenario 1 four ways on the same FMUs and parameters — libcosim
from the archive, and a small fmpy master (:func:`fly_fmpy`) three ways — beside ``quadcosim run``
of the same scenario, so that each source of difference is measured on its own:

* **master**: libcosim against the fmpy master in libcosim's order (Jacobi: every FMU steps on
  the values of the step before) on exact doubles; the two masters must agree to rounding;
* **(b) the wire**: the fmpy Jacobi master with and without the MAVLink wire's float32 on the
  exchanged values (the state as ``ODOMETRY`` carries it, the commands as
  ``HIL_ACTUATOR_CONTROLS`` does, through the project's own codec);
* **(a) the one-step delay**: the fmpy master in ``quadcosim run``'s order (Gauss–Seidel: the
  controller answers the state of t before the plant steps from t) against the Jacobi one, both
  with the wire's float32;
* **the rest**: the Gauss–Seidel float32 master against ``quadcosim run``: what remains is the
  controller and reference FMUs against the Python cascade and planner.

``pytest -s`` prints each figure.
"""

from __future__ import annotations

import math
import struct
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest

from quadcosim.core.schema.errors import ScenarioError
from quadcosim.core.schema.scenario import load_scenario, replace_in
from quadcosim.exchange import ssp
from quadcosim.exchange.ssp import NAMESPACES, SSPError

ROOT = Path(__file__).resolve().parents[2]
SCENARIO1 = ROOT / "scenarios" / "paper_scenario1.toml"
SSP_SCHEMA = Path(__import__("fmpy").__file__).parent / "ssp" / "schema" / "SystemStructureDescription.xsd"

#: the names of the interface, as the issue defines it (an oracle independent of the FMUs' tables)
STATE = ("x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi", "p", "q", "r")
REFERENCE = ("x_ref", "y_ref", "z_ref", "vx_ref", "vy_ref", "vz_ref", "ax_ref", "ay_ref", "az_ref", "psi_ref",
             "dpsi_ref")
COMMANDS = ("omega_cmd_1", "omega_cmd_2", "omega_cmd_3", "omega_cmd_4")


def q(prefix: str, tag: str) -> str:
    return f"{{{NAMESPACES[prefix]}}}{tag}"


@pytest.fixture(scope="module")
def scenario1():
    return load_scenario(SCENARIO1)


@pytest.fixture(scope="module")
def archive(tmp_path_factory, scenario1) -> Path:
    return ssp.export_ssp(scenario1, tmp_path_factory.mktemp("ssp") / "paper_scenario1.ssp")


# --------------------------------------------------------------------------------------------
# structure


def test_archive_holds_the_ssd_and_one_copy_of_each_fmu(archive):
    with zipfile.ZipFile(archive) as zf:
        names = zf.namelist()
    assert names == ["SystemStructure.ssd", "resources/FormationReference.fmu", "resources/Quadrotor.fmu",
                     "resources/QuadrotorController.fmu"]


def test_ssd_is_well_formed_and_valid_against_the_ssp_1_0_schema(archive):
    lxml = pytest.importorskip("lxml.etree")
    schema = lxml.XMLSchema(lxml.parse(str(SSP_SCHEMA)))
    with zipfile.ZipFile(archive) as zf:
        text = zf.read("SystemStructure.ssd")
    ET.fromstring(text)  # well-formed
    doc = lxml.fromstring(text)
    assert schema.validate(doc), schema.error_log
    for prefix, uri in NAMESPACES.items():
        assert f'xmlns:{prefix}="{uri}"'.encode() in text


def test_every_component_and_connection_of_scenario_1(archive, scenario1):
    root = ssp.read_ssd(archive)
    comps = {c.get("name"): c.get("source")
             for c in root.iter(q("ssd", "Component"))}
    sources = {"plant": "resources/Quadrotor.fmu", "controller": "resources/QuadrotorController.fmu",
               "reference": "resources/FormationReference.fmu"}
    expected = {f"{v.name}_{role}": src for v in scenario1.team for role, src in sources.items()}
    assert comps == expected
    got = [(c.get("startElement"), c.get("startConnector"), c.get("endElement"), c.get("endConnector"))
           for c in root.iter(q("ssd", "Connection"))]
    want = []
    for v in scenario1.team:
        n = v.name
        want += [(f"{n}_reference", r, f"{n}_controller", r) for r in REFERENCE]
        want += [(f"{n}_plant", s, f"{n}_controller", s) for s in STATE]
        want += [(f"{n}_controller", c, f"{n}_plant", c) for c in COMMANDS]
    assert sorted(got) == sorted(want)
    assert len(got) == len(set(got))


def test_connectors_carry_the_fmus_units(archive):
    root = ssp.read_ssd(archive)
    with zipfile.ZipFile(archive) as zf:
        interfaces = {}
        for c in root.iter(q("ssd", "Component")):
            src = c.get("source")
            if src not in interfaces:
                path = archive.parent / Path(src).name
                path.write_bytes(zf.read(src))
                interfaces[src] = ssp.read_interface(path)
    units = {u.get("name") for u in root.find(q("ssd", "Units"))}
    checked = 0
    for c in root.iter(q("ssd", "Component")):
        fmu = interfaces[c.get("source")]
        for conn in c.iter(q("ssd", "Connector")):
            var = fmu.variable(conn.get("name"))
            assert var is not None and conn.get("kind") == var.causality
            real = conn.find(q("ssc", "Real"))
            assert real is not None and (real.get("unit") or "") == var.unit
            assert not var.unit or var.unit in units
            checked += 1
    assert checked == 3 * 2 * (len(STATE) + len(REFERENCE) + len(COMMANDS))


def test_every_parameter_of_scenario_1_is_bound(archive, scenario1):
    from quadcosim.exchange.parameters import controller_parameters, reference_parameters

    summary = ssp.summarize_ssd(ssp.read_ssd(archive))
    for i, v in enumerate(scenario1.team):
        plant = summary.parameters[f"{v.name}_plant"]
        assert plant == ssp.plant_parameters(scenario1, i)
        assert plant["x0"] == v.position[0] and plant["z0"] == v.position[2] == -10.0
        assert plant["omega0"] == pytest.approx(math.sqrt(0.53 * 9.81 / (4 * 3.13e-5)), rel=1e-15)
        for name, expected in ((f"{v.name}_controller", controller_parameters(scenario1, i)),
                               (f"{v.name}_reference", reference_parameters(scenario1, i))):
            bound = summary.parameters[name]
            assert set(bound) == set(expected)
            for key, value in expected.items():
                assert bound[key] == value, (name, key)
    assert summary.start == 0.0 and summary.stop == scenario1.duration and summary.step == scenario1.dt


def test_the_fmus_in_the_archive_are_valid(archive, tmp_path):
    from fmpy.validation import validate_fmu

    with zipfile.ZipFile(archive) as zf:
        for name in zf.namelist():
            if name.endswith(".fmu"):
                path = tmp_path / Path(name).name
                path.write_bytes(zf.read(name))
                assert list(validate_fmu(str(path))) == [], name


def test_the_same_scenario_gives_the_same_bytes(archive, scenario1, tmp_path):
    again = ssp.export_ssp(SCENARIO1, tmp_path / "again.ssp")
    assert again.read_bytes() == archive.read_bytes()


# --------------------------------------------------------------------------------------------
# errors


def test_a_malformed_scenario_is_the_schemas_error(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(SCENARIO1.read_text().replace("duration = 60.0", "duration = -1.0"))
    with pytest.raises(ScenarioError, match="duration"):
        ssp.export_ssp(bad, tmp_path / "bad.ssp")
    res = subprocess.run([sys.executable, "-m", "quadcosim.cli", "ssp", "export", str(bad), "--out",
                          str(tmp_path / "bad.ssp")], capture_output=True, text=True, check=False)
    assert res.returncode == 2 and "duration" in res.stderr and not (tmp_path / "bad.ssp").exists()


def test_what_the_system_cannot_fly_is_named(scenarios_dir, tmp_path):
    with pytest.raises(SSPError, match="stationary obstacle"):
        ssp.export_ssp(scenarios_dir / "paper_scenario2_static.toml", tmp_path / "x.ssp")
    with pytest.raises(SSPError, match="disturbance event"):
        ssp.export_ssp(scenarios_dir / "paper_disturbance.toml", tmp_path / "x.ssp")


def test_an_os_error_on_the_output_is_one_line_naming_it(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    out = blocker / "x.ssp"  # its folder is a file
    with pytest.raises(SSPError, match=str(blocker)):
        ssp.export_ssp(SCENARIO1, out)
    res = subprocess.run([sys.executable, "-m", "quadcosim.cli", "ssp", "export", str(SCENARIO1), "--out", str(out)],
                         capture_output=True, text=True, check=False)
    assert res.returncode == 1
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and str(blocker) in lines[0], res.stderr


def test_running_without_libcosim_names_the_package(archive, monkeypatch):
    monkeypatch.setitem(sys.modules, "libcosimpy", None)
    with pytest.raises(SSPError, match="libcosimpy"):
        ssp.simulate_ssp(archive, stop_time=0.1)


# --------------------------------------------------------------------------------------------
# running


def test_cli_exports_and_runs_a_short_flight(tmp_path, scenario1):
    pytest.importorskip("libcosimpy")
    short = tmp_path / "short.toml"
    short.write_text(SCENARIO1.read_text().replace("duration = 60.0", "duration = 0.2"))
    cli = [sys.executable, "-m", "quadcosim.cli", "ssp"]
    res = subprocess.run([*cli, "export", str(short)], capture_output=True, text=True, check=False, cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    archive = tmp_path / "paper_scenario1.ssp"
    assert res.stdout.strip().endswith("paper_scenario1.ssp") and archive.is_file()
    res = subprocess.run([*cli, "run", str(archive), "--out", str(tmp_path / "out")], capture_output=True, text=True,
                         check=False)
    assert res.returncode == 0, res.stderr
    import pandas as pd

    leader = pd.read_csv(tmp_path / "out" / "leader.csv", index_col="t")
    assert len(leader) == 51 and leader.index[-1] == pytest.approx(0.2)
    assert {"x", "z", "x_ref", "omega_cmd_1"} <= set(leader.columns)
    assert leader["z"].iloc[0] == -10.0
    assert (tmp_path / "out" / "units.json").is_file()


# --------------------------------------------------------------------------------------------
# agreement with `quadcosim run`, and what each source of difference accounts for

#: [s] the flight of the agreement test: scenario 1 in full (the followers join by 15 s, the
#: leader cruises to 75 m at 1.5 m/s)
DURATION = 60.0
#: the wire's quaternion, as the plant's outputs name it
QUATERNION = ("qw", "qx", "qy", "qz")


def _wire_state(values: dict[str, float]) -> list[float]:
    """The controller's state inputs as ``ODOMETRY`` carries the plant's state (float32 position,
    quaternion, body velocity and rates; Euler angles and NED velocity from those), through the
    project's own codec, in the order of :data:`STATE`."""
    from quadcosim.core.link.messages import decode_odometry_values, encode_odometry_fields

    v = values
    frame = encode_odometry_fields(_WIRE, 0, v["x"], v["y"], v["z"], v["qw"], v["qx"], v["qy"], v["qz"],
                                   v["vx"], v["vy"], v["vz"], v["p"], v["q"], v["r"])
    payload = frame[10:10 + frame[1]] + bytes(256)  # MAVLink 2 strips trailing zeros
    return list(decode_odometry_values(payload)[1:])


def _encoder():
    from quadcosim.core.link.framing import Encoder

    return Encoder(1, 1)


_WIRE = _encoder()
_F32 = struct.Struct("<f")


def _wire_command(omega: float, omega_max: float) -> float:
    """A rotor command as ``HIL_ACTUATOR_CONTROLS`` carries it: Ω/Ω_max clipped to [0, 1] in
    float32, times the plant's Ω_max (the gateway's conversion)."""
    u = min(max(omega / omega_max, 0.0), 1.0)
    return _F32.unpack(_F32.pack(u))[0] * omega_max


class _Instance:
    """One component of the archive in fmpy: its FMU instantiated, parameters set, in
    initialization mode."""

    def __init__(self, name: str, unzipped: Path, parameters: dict) -> None:
        from fmpy import read_model_description
        from fmpy.fmi2 import FMU2Slave

        md = read_model_description(str(unzipped))
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        types = {v.name: v.type for v in md.modelVariables}
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=str(unzipped),
                             modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        self.fmu.instantiate()
        for key, value in parameters.items():
            kind = types[key]
            if kind == "Real":
                self.fmu.setReal([self.vr[key]], [float(value)])
            elif kind == "Boolean":
                self.fmu.setBoolean([self.vr[key]], [bool(value)])
            else:
                self.fmu.setInteger([self.vr[key]], [int(value)])
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()

    def get(self, names) -> list[float]:
        return self.fmu.getReal([self.vr[n] for n in names])

    def set(self, names, values) -> None:
        self.fmu.setReal([self.vr[n] for n in names], list(values))


def fly_fmpy(archive: Path, duration: float, order: str, wire: bool, workdir: Path) -> dict:
    """Fly the archive's system in fmpy: ``order`` ``"jacobi"`` (libcosim's fixed-step master:
    every FMU steps from t on the values of t, the controller's commands reach the plant one
    step later) or ``"gauss-seidel"`` (``quadcosim run``'s lockstep: the controller answers the
    state of t, then the plant steps from t with that answer); ``wire``: the exchanged state
    and commands as the MAVLink wire carries them (:func:`_wire_state`, :func:`_wire_command`).

    Returns vehicle -> {"t": (N,), "pos": (N, 3), "ref": (N, 3)} [s, m].
    """
    from fmpy import extract

    summary = ssp.summarize_ssd(ssp.read_ssd(archive))
    unzipped: dict[str, Path] = {}
    with zipfile.ZipFile(archive) as zf:
        for source in sorted(set(summary.components.values())):
            path = workdir / Path(source).name
            path.write_bytes(zf.read(source))
            unzipped[source] = Path(extract(str(path), unzipdir=str(workdir / Path(source).stem)))
    vehicles = sorted({ssp.split_component_name(n)[0] for n in summary.components})
    inst = {n: _Instance(n, unzipped[src], summary.parameters[n]) for n, src in summary.components.items()}
    omega_max = {v: summary.parameters[f"{v}_plant"]["omega_max"] for v in vehicles}
    plant_out = STATE + QUATERNION

    def feed_controller(v: str) -> None:
        values = dict(zip(plant_out, inst[f"{v}_plant"].get(plant_out)))
        state = _wire_state(values) if wire else [values[n] for n in STATE]
        inst[f"{v}_controller"].set(STATE, state)
        inst[f"{v}_controller"].set(REFERENCE, inst[f"{v}_reference"].get(REFERENCE))

    def feed_plant(v: str) -> None:
        cmd = inst[f"{v}_controller"].get(COMMANDS)
        if wire:
            cmd = [_wire_command(w, omega_max[v]) for w in cmd]
        inst[f"{v}_plant"].set(COMMANDS, cmd)

    def transfer() -> None:  # libcosim's: every output read, then every input set
        for v in vehicles:
            feed_plant(v)  # the commands of before the controller sees the new state
            feed_controller(v)

    for _ in range(len(inst)):  # libcosim's initialisation: one round of transfers per component
        transfer()
    for i in inst.values():
        i.fmu.exitInitializationMode()
    transfer()
    h = float(summary.step)
    n = int(round(duration / h))
    log = {v: {"pos": [], "ref": []} for v in vehicles}

    def record() -> None:
        for v in vehicles:
            log[v]["pos"].append(inst[f"{v}_plant"].get(("x", "y", "z")))
            log[v]["ref"].append(inst[f"{v}_reference"].get(("x_ref", "y_ref", "z_ref")))

    record()
    for k in range(n):
        t = k * h
        if order == "jacobi":
            for i in inst.values():
                i.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
            transfer()
        else:
            for v in vehicles:
                feed_controller(v)
                inst[f"{v}_controller"].fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
                feed_plant(v)
                inst[f"{v}_plant"].fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
                inst[f"{v}_reference"].fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
        record()
    for i in inst.values():
        i.fmu.terminate()
        i.fmu.freeInstance()
    t = np.arange(n + 1) * h
    return {v: {"t": t, "pos": np.array(log[v]["pos"]), "ref": np.array(log[v]["ref"])} for v in vehicles}


def _from_frames(frames: dict) -> dict:
    """vehicle -> {"t", "pos", "ref"} of :func:`quadcosim.exchange.ssp.simulate_ssp`'s frames."""
    return {v: {"t": f.index.to_numpy(), "pos": f[["x", "y", "z"]].to_numpy(),
                "ref": f[["x_ref", "y_ref", "z_ref"]].to_numpy()} for v, f in frames.items()}


def _from_run(run, names) -> dict:
    out = {}
    for name in names:
        f = run.telemetry(name)
        out[name] = {"t": f.index.to_numpy(), "pos": f[["x", "y", "z"]].to_numpy(),
                     "ref": f[["x_ref", "y_ref", "z_ref"]].to_numpy()}
    return out


def _formation_error(flight: dict, leader: str, follower: str) -> np.ndarray:
    """|e(t)| [m], e = (p_f − p_L) − (r_f − r_L): the definition of quadcosim.results.metrics."""
    lf, ff = flight[leader], flight[follower]
    return np.linalg.norm((ff["pos"] - lf["pos"]) - (ff["ref"] - lf["ref"]), axis=1)


def compare(a: dict, b: dict, leader: str, followers) -> dict[str, float]:
    """Differences of two flights on their common samples [m]: the largest position difference
    of any vehicle at any time, of the final positions, of the formation error |e| at any time,
    and of the followers' formation-error RMSE."""
    t = np.intersect1d(np.round(a[leader]["t"], 9), np.round(b[leader]["t"], 9))

    def on(f, v):
        idx = np.searchsorted(np.round(f[v]["t"], 9), t)
        return {"pos": f[v]["pos"][idx], "ref": f[v]["ref"][idx]}

    aa = {v: on(a, v) for v in a}
    bb = {v: on(b, v) for v in b}
    pos = max(float(np.max(np.linalg.norm(aa[v]["pos"] - bb[v]["pos"], axis=1))) for v in aa)
    final = max(float(np.linalg.norm(aa[v]["pos"][-1] - bb[v]["pos"][-1])) for v in aa)
    ea = {f: _formation_error(aa, leader, f) for f in followers}
    eb = {f: _formation_error(bb, leader, f) for f in followers}
    err = max(float(np.max(np.abs(ea[f] - eb[f]))) for f in followers)
    rmse = max(abs(float(np.sqrt(np.mean(ea[f] ** 2)) - np.sqrt(np.mean(eb[f] ** 2)))) for f in followers)
    return {"position": pos, "final_position": final, "formation_error": err, "formation_rmse": rmse,
            "rmse_a": max(float(np.sqrt(np.mean(ea[f] ** 2))) for f in followers)}


@pytest.mark.slow
def test_libcosim_flies_scenario_1_and_agrees_with_quadcosim_run(tmp_path, scenario1):
    """libcosim flies the controller FMUs on the plant FMUs from the archive, and agrees with
    ``quadcosim run`` of the same scenario; each source of the difference is measured apart."""
    pytest.importorskip("libcosimpy")
    import quadcosim

    sc = replace_in(scenario1, duration=DURATION)
    archive = ssp.export_ssp(sc, tmp_path / "s1.ssp")
    leader = sc.team[sc.leader_index].name
    followers = [sc.team[i].name for i in sc.follower_indices]
    names = [v.name for v in sc.team]

    libcosim = _from_frames(ssp.simulate_ssp(archive))
    run = quadcosim.run(sc, out=tmp_path / "runs", figures=False)
    ours = _from_run(run, names)
    flights = {}
    for order, wire in (("jacobi", False), ("jacobi", True), ("gauss-seidel", True)):
        work = tmp_path / f"{order}-{wire}"
        work.mkdir()
        flights[order, wire] = fly_fmpy(archive, DURATION, order, wire, work)

    master = compare(libcosim, flights["jacobi", False], leader, followers)
    wire = compare(flights["jacobi", True], flights["jacobi", False], leader, followers)
    delay = compare(flights["gauss-seidel", True], flights["jacobi", True], leader, followers)
    rest = compare(ours, flights["gauss-seidel", True], leader, followers)
    total = compare(libcosim, ours, leader, followers)
    for label, d in (("libcosim vs fmpy Jacobi (master)", master), ("(b) wire float32, Jacobi", wire),
                     ("(a) one-step delay: Gauss-Seidel vs Jacobi, float32", delay),
                     ("quadcosim run vs fmpy Gauss-Seidel float32 (FMUs vs Python)", rest),
                     ("libcosim vs quadcosim run (total)", total)):
        print(f"{label}: " + ", ".join(f"{k} {v:.3g} m" for k, v in d.items()))

    # libcosim is the fmpy master in libcosim's order, to rounding
    assert master["position"] < 1e-9
    # in quadcosim run's order and with the wire's float32, the FMUs fly what quadcosim run flies
    # (measured: bit for bit)
    assert rest["position"] < 1e-9
    # what is left between libcosim and quadcosim run: the one-step delay (measured 1.5e-5 m at
    # most) and the wire's float32 (1.2e-6 m); the delay is most of it
    assert wire["position"] < 1e-5
    assert delay["position"] < 1e-4
    assert wire["position"] < delay["position"]
    # libcosim flies the formation: every follower joins its slot and holds it (RMSE 1.5 cm)
    assert total["rmse_a"] < 0.05
    # agreement with quadcosim run: about ten times the differences measured (4.4e-6 m,
    # 1.1e-5 m, 2.7e-7 m)
    assert total["final_position"] < 5e-5
    assert total["formation_error"] < 1e-4
    assert total["formation_rmse"] < 3e-6
