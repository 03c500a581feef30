"""The training pipeline through the co-simulation: smoke run, determinism, the shipped default."""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from quadcosim import cli
from quadcosim.flight.closed_loop import fly
from quadcosim.controller.laws import anfis as A
from quadcosim.controller.laws import fis_io
from quadcosim.training import train as training
from quadcosim.controller.laws.anfis_controller import CHANNELS, AnfisAttitudeController
from quadcosim.controller.laws.cascade import make_cascade
from quadcosim.controller.laws.params import NominalParams
from quadcosim.controller.laws.types import PositionReference
from quadcosim.flight.runner import gateway_configs
from quadcosim.core.schema.scenario import parse_scenario

SCEN = Path(__file__).resolve().parents[2] / "scenarios" / "training"
SMOKE = SCEN / "smoke.toml"


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("anfis")
    runs = tmp_path_factory.mktemp("runs")
    rep = training.run_training(SMOKE, out, runs_dir=runs)
    rep["runs_dir"] = runs
    return out, rep


def test_smoke_points_fly_as_scenario_runs_of_the_co_simulation(smoke_run):
    _, rep = smoke_run
    runs = rep["runs_dir"]
    # five hold/step points and the random point share one run; the leg (leader + follower) is another
    assert sorted(p.name for p in runs.iterdir()) == ["train_leg005", "train_points0"]
    assert rep["provenance"]["n_runs"] == 2 and "MAVLink HIL" in rep["provenance"]["flown_by"]
    for run, names in (("train_points0", ["p000", "p001", "p002", "p003", "p004", "p006"]),
                       ("train_leg005", ["p005", "p005f1"])):
        scenario = tomllib.loads((runs / run / "scenario.toml").read_text())
        assert scenario["controller"] == "backstepping" and scenario["mode"] == "lockstep"
        assert [v["name"] for v in scenario["team"]] == names
        tel = sorted(p.name for p in (runs / run / "telemetry").glob("*.parquet"))
        assert tel == [f"{i + 1}_{n}.parquet" for i, n in enumerate(names)]
        assert all((runs / run / "mavlink" / f"{i + 1}_{n}.tlog").stat().st_size > 0 for i, n in enumerate(names))
    # the tilted start of point 0 is in its telemetry: the plant began at φ = 0.3 rad, θ = −0.2 rad
    from quadcosim.results import telemetry

    tel, _ = telemetry.read_telemetry(runs / "train_points0" / "telemetry" / "1_p000.parquet")
    assert tel["phi"][0] == pytest.approx(0.3) and tel["theta"][0] == pytest.approx(-0.2)
    assert tel["t"][1] - tel["t"][0] == pytest.approx(0.008)  # decimate = 2 at dt = 4 ms


def test_smoke_pipeline_writes_three_systems_that_match_their_teacher(smoke_run):
    out, rep = smoke_run
    for ch in CHANNELS:
        js = fis_io.load_json(out / f"anfis_{ch}.json")
        fis = fis_io.load_fis(out / f"anfis_{ch}.fis")
        assert np.array_equal(js.model.premise, fis.model.premise)
        assert np.array_equal(js.model.consequent, fis.model.consequent)
        r = rep["channels"][ch]
        assert len(r["train_rmse"]) == 2 and len(r["check_rmse"]) == 2  # the smoke file's 2 epochs
        span = r["output_range"][1] - r["output_range"][0]
        # The checking data are other manoeuvres than the training data (split = "points").
        assert min(r["check_rmse"]) < 0.05 * span, ch
        assert js.training["selected"] == "minimum checking error"
        assert js.training["selected_epoch"] == int(np.argmin(r["check_rmse"])) + 1
    assert json.loads((out / "training_report.json").read_text())["channels"]["roll"]["paper"]["e"] == [-0.3123, 0.0156]
    assert rep["channels"]["yaw"]["output"] == "U4 [N*m]" and rep["channels"]["roll"]["output"] == "U2 [N]"


def test_pipeline_is_deterministic(smoke_run, tmp_path):
    out, _ = smoke_run
    assert cli.main(["train-anfis", "--points", str(SMOKE), "--out", str(tmp_path)]) == 0
    for ch in CHANNELS:
        for ext in ("json", "fis"):
            assert (tmp_path / f"anfis_{ch}.{ext}").read_bytes() == (out / f"anfis_{ch}.{ext}").read_bytes()


def test_seed_changes_the_random_points(tmp_path):
    settings, points, _ = training.load_points(SMOKE)
    assert [p.name for p in points][-1] == "random0"
    a = training.random_points({"count": 2}, 1)
    b = training.random_points({"count": 2}, 2)
    assert a == training.random_points({"count": 2}, 1)
    assert a[0].initial != b[0].initial


def test_shipped_default_reproduces_its_teacher_on_an_unseen_manoeuvre():
    # A diagonal step with a yaw change and a tilted start, flown by the backstepping teacher:
    # the shipped ANFIS, fed the same (e, ė), gives the teacher's commands.
    p = NominalParams()
    ref = PositionReference(np.array([2.5, -3.5, -11.0]), yaw=-0.7)
    flight = fly(make_cascade(p), lambda t: ref, 5.0, initial={"phi0": -0.2, "theta0": 0.25, "r0": 0.8})
    samples = training.channel_samples(flight)
    ctl = AnfisAttitudeController(p)
    for ch, system in zip(CHANNELS, ctl.systems):
        x, u = samples[ch]
        span = float(np.ptp(u))
        err = A.rmse(system.model, x, u)
        assert err < 0.02 * span, (ch, err, span)


@pytest.mark.parametrize("inner", ["backstepping", "anfis"])
def test_closed_loop_step_with_shipped_anfis_settles(inner):
    p = NominalParams()
    attitude = AnfisAttitudeController(p) if inner == "anfis" else None
    target = np.array([4.0, 3.0, -11.0])
    ref = PositionReference(target, yaw=0.8)
    flight = fly(make_cascade(p, attitude), lambda t: ref, 12.0)
    s = flight["state"]
    assert np.linalg.norm(s[-1, :3] - target) < 0.1  # m, after 12 s
    assert abs(s[-1, 8] - 0.8) < 0.01  # rad
    assert np.max(np.abs(s[:, 6:8])) < 0.6  # rad: never near flipping (tilt limit 30°)


def test_telemetry_samples_are_plant_attitude_minus_logged_reference():
    # φ = 0.1, φ_ref = 0.04 → e = 0.06; level with p = 0.2 → φ̇ = 0.2. θ = 0.3 rad, q = 0.5,
    # r = 0.4, φ = 0.1: θ̇ = q cos φ − r sin φ, ψ̇ = (q sin φ + r cos φ)/cos θ. Yaw 3.1 vs −3.1
    # wraps to 3.1 + 3.1 − 2π. The third row is after the duration, the second has no reference.
    nan = math.nan
    tel = {
        "t": np.array([0.0, 0.004, 0.008]),
        "phi": np.array([0.1, 0.1, 0.1]), "theta": np.array([0.3, 0.3, 0.3]), "psi": np.array([3.1, 3.1, 3.1]),
        "p": np.array([0.2, 0.2, 0.2]), "q": np.array([0.5, 0.5, 0.5]), "r": np.array([0.4, 0.4, 0.4]),
        "phi_ref": np.array([0.04, nan, 0.0]), "theta_ref": np.array([0.2, nan, 0.0]),
        "psi_ref": np.array([-3.1, nan, 0.0]),
        "U2": np.array([1.0, 9.0, 9.0]), "U3": np.array([2.0, 9.0, 9.0]), "U4": np.array([0.3, 9.0, 9.0]),
    }
    s = training.telemetry_samples(tel, duration=0.004)
    tq = 0.5 * math.sin(0.1) + 0.4 * math.cos(0.1)
    expect = {
        "roll": ((0.06, 0.2 + tq * math.tan(0.3)), 1.0),
        "pitch": ((0.1, 0.5 * math.cos(0.1) - 0.4 * math.sin(0.1)), 2.0),
        "yaw": ((6.2 - 2 * math.pi, tq / math.cos(0.3)), 0.3),
    }
    for ch, ((e, edot), u) in expect.items():
        x, y = s[ch]
        assert x.shape == (1, 2) and y.tolist() == [u]
        assert x[0, 0] == pytest.approx(e, abs=1e-12) and x[0, 1] == pytest.approx(edot, abs=1e-12)
    with pytest.raises(ValueError, match=r"lacks the columns \['U4'\]"):
        training.telemetry_samples({k: v for k, v in tel.items() if k != "U4"})


def test_points_become_valid_scenarios_with_their_start_states():
    _, points, _ = training.load_points(SMOKE)
    runs = training.training_runs(points, training.TrainingSettings(batch=4))
    assert [r.scenario["name"] for r in runs] == ["train_points0", "train_points1", "train_leg005"]
    first = parse_scenario(runs[0].scenario)
    # point 3: a 2 m step north with a yaw step to 0.6 rad: the plant starts 2 m south, heading 0
    v = first.team[3]
    assert v.position == (0.0, 3 * training.GRID_SPACING, -10.0) and v.yaw == 0.6
    assert v.initial.offset == (-2.0, 0.0, 0.0) and v.initial.euler == (0.0, 0.0, 0.0)
    assert first.team[0].initial.euler == (0.3, -0.2, 0.0) and first.team[0].initial.rates == (0.0, 0.0, 0.5)
    assert first.path.start_time == first.duration == 2.0  # the leader holds: every slot is fixed
    assert first.formation.offsets[2] == (0.0, 3 * training.GRID_SPACING, 0.0)
    # the gateway starts the plant in that state
    vehicles = gateway_configs(first, 0)[0].vehicles
    assert vehicles[3].initial.position == (-2.0, 3 * training.GRID_SPACING, -10.0)
    assert vehicles[3].initial.euler == (0.0, 0.0, 0.0)
    assert vehicles[0].initial.rates == (0.0, 0.0, 0.5)
    leg = parse_scenario(runs[2].scenario)
    assert [t.role for t in leg.team] == ["leader", "follower"] and leg.path.waypoints == ((10.0, 0.0),)
    assert runs[2].vehicles == ((1, "p005", 5, 2.0), (2, "p005f1", 5, 2.0))
    assert sorted(i for r in runs for _, _, i, _ in r.vehicles) == [0, 1, 2, 3, 4, 5, 5, 6]


@pytest.mark.parametrize(
    "text, match",
    [
        ("[[point]]\nkind='hold'\nduration=1.0\ninitial={x0=1.0}\n", r"unknown keys \['x0'\].*placed by the pipeline"),
        ("[[point]]\nkind='leg'\nduration=1.0\nwaypoints=[[1.0, 2.0, 0.5]]\n", r"waypoints\[0\] must be a list of 2"),
        ("[[point]]\nkind='leg'\nduration=1.0\nspeed=3.0\nwaypoints=[[9.0, 0.0]]\n", r"point\[0\].speed 3.0 m/s exceeds"),
        ("[[point]]\nkind='hold'\nduration=1.0\nfollowers=[[1.0, 0.0]]\n", r"followers applies only to kind 'leg'"),
        ("[[point]]\nkind='hold'\nduration=1.0\nyaw=4.0\n", r"point\[0\].yaw must be in \[-pi, pi\]"),
        ("[[point]]\nname='a'\nkind='flip'\nduration=1.0\n", r"point\[0\].kind must be one of"),
        ("[[point]]\nkind='hold'\nduration=-1.0\n", r"point\[0\].duration must be > 0"),
        ("[[point]]\nkind='hold'\nduration=1.0\ninitial={phi=0.1}\n", r"point\[0\].initial: unknown keys \['phi'\]"),
        ("[[point]]\nkind='leg'\nduration=1.0\n", r"point\[0\].waypoints"),
        ("[settings]\nsplit='random'\n", "split must be one of"),
        ("[settings]\nepoch=3\n", r"unknown keys \['epoch'\]"),
        ("[[point]]\nkind='hold'\nduration=1.0\n", "at least 2 operating points"),
    ],
)
def test_bad_points_file_names_the_field(tmp_path, text, match):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ValueError, match=match):
        training.load_points(path)


def test_default_points_file_parses():
    settings, points, _ = training.load_points(SCEN / "default.toml")
    assert settings.epochs == 2 and settings.n_mf == 4 and settings.split == "points"
    kinds = {p.kind for p in points}
    assert kinds == {"hold", "step", "leg"}
    assert len(points) % 2 == 0  # pairs: one trains, one checks


def test_options_of_other_kinds_are_refused(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[[point]]\nkind='hold'\nduration=1.0\noffset=[1.0, 0.0, 0.0]\n")
    with pytest.raises(ValueError, match=r"point\[0\].offset applies only to kind 'step'"):
        training.load_points(path)


def test_overrides_of_epochs_and_seed():
    s, pts, _ = training.load_points(SMOKE, epochs=5, seed=9)
    assert s.epochs == 5 and s.seed == 9
    assert pts[-1] == training.random_points({"count": 1, "duration": 1.5}, 9)[0]
    with pytest.raises(ValueError, match="epochs"):
        training.load_points(SMOKE, epochs=0)
