"""The training pipeline on the real plant FMU: smoke run, determinism, the shipped default."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from quadcosim import cli
from quadcosim.closed_loop import fly
from quadcosim.controller import anfis as A
from quadcosim.controller import fis_io, training
from quadcosim.controller.anfis_controller import CHANNELS, AnfisAttitudeController
from quadcosim.controller.cascade import make_cascade
from quadcosim.controller.params import NominalParams
from quadcosim.controller.types import PositionReference

SCEN = Path(__file__).resolve().parents[2] / "scenarios" / "training"
SMOKE = SCEN / "smoke.toml"


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("anfis")
    return out, training.run_training(SMOKE, out)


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


@pytest.mark.parametrize(
    "text, match",
    [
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
