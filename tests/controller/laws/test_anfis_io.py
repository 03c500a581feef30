"""ANFIS files: versioned JSON and MATLAB .fis, both round-tripped exactly."""

from __future__ import annotations

import json

import numpy as np
import pytest

from quadcosim.controller.laws import anfis as A
from quadcosim.controller.laws import fis_io


@pytest.fixture
def fis() -> fis_io.FisFile:
    rng = np.random.default_rng(11)
    x = rng.uniform(-0.5, 0.4, (400, 2)) * [1.0, 4.0]
    y = -3.9 * x[:, 0] - 0.64 * x[:, 1] + 0.2 * np.sin(5 * x[:, 0])
    xt, yt, xc, yc = A.split_half(x, y)
    res = A.train(xt, yt, xc, yc, epochs=3)
    return fis_io.FisFile(
        model=res.best_check,
        name="anfis_roll",
        input_names=("e_roll", "edot_roll"),
        input_units=("rad", "rad/s"),
        output_name="U2",
        output_unit="N",
        input_ranges=np.array([[x[:, 0].min(), x[:, 0].max()], [x[:, 1].min(), x[:, 1].max()]]),
        output_range=(float(y.min()), float(y.max())),
        training={"train_rmse": res.train_rmse, "check_rmse": res.check_rmse, "epochs": 3},
        seed=5,
        provenance={"teacher": "test"},
    )


def test_json_round_trip_is_exact(fis, tmp_path):
    path = fis_io.save_json(fis, tmp_path / "roll.json")
    back = fis_io.load_json(path)
    assert np.array_equal(back.model.premise, fis.model.premise)
    assert np.array_equal(back.model.consequent, fis.model.consequent)
    assert back.input_names == fis.input_names and back.input_units == ("rad", "rad/s")
    assert (back.output_name, back.output_unit) == ("U2", "N")
    assert np.array_equal(back.input_ranges, fis.input_ranges)
    assert back.output_range == fis.output_range
    assert back.training["train_rmse"] == list(fis.training["train_rmse"])
    assert back.seed == 5 and back.provenance == {"teacher": "test"}
    doc = json.loads(path.read_text())
    assert doc["format"] == "quadcosim-anfis" and doc["format_version"] == 1
    x = np.array([[0.1, -0.3], [-0.4, 1.2]])
    np.testing.assert_array_equal(back.model(x), fis.model(x))


def test_json_rejects_other_versions_and_missing_fields(fis, tmp_path):
    doc = fis_io.to_dict(fis)
    doc["format_version"] = 99
    with pytest.raises(ValueError, match="format_version"):
        fis_io.from_dict(doc)
    doc = fis_io.to_dict(fis)
    del doc["premise"]
    with pytest.raises(ValueError, match="premise"):
        fis_io.from_dict(doc)
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ValueError, match="bad.json: not valid JSON"):
        fis_io.load_json(bad)


def test_fis_text_is_matlab_layout(fis):
    text = fis_io.to_fis_text(fis)
    lines = text.splitlines()
    assert lines[:12] == [
        "[System]",
        "Name='anfis_roll'",
        "Type='sugeno'",
        "Version=2.0",
        "NumInputs=2",
        "NumOutputs=1",
        "NumRules=16",
        "AndMethod='prod'",
        "OrMethod='probor'",
        "ImpMethod='prod'",
        "AggMethod='sum'",
        "DefuzzMethod='wtaver'",
    ]
    i = lines.index("[Input1]")
    assert lines[i + 1] == "Name='e_roll'" and lines[i + 3] == "NumMFs=4"
    a, b, c = (float(v) for v in fis.model.premise[0, 0])
    assert lines[i + 4] == f"MF1='in1mf1':'gbellmf',[{a!r} {b!r} {c!r}]"
    o = lines.index("[Output1]")
    assert lines[o + 3] == "NumMFs=16" and lines[o + 4].startswith("MF1='out1mf1':'linear',[")
    r = lines.index("[Rules]")
    assert lines[r + 1 : r + 3] == ["1 1, 1 (1) : 1", "1 2, 2 (1) : 1"]
    assert lines[r + 16] == "4 4, 16 (1) : 1"


def test_fis_round_trip_is_exact(fis, tmp_path):
    path = fis_io.save_fis(fis, tmp_path / "roll.fis")
    back = fis_io.load_fis(path)
    assert np.array_equal(back.model.premise, fis.model.premise)
    assert np.array_equal(back.model.consequent, fis.model.consequent)
    assert back.name == "anfis_roll" and back.input_names == ("e_roll", "edot_roll") and back.output_name == "U2"
    assert np.array_equal(back.input_ranges, fis.input_ranges)


def test_fis_rules_may_come_in_any_order(fis):
    text = fis_io.to_fis_text(fis)
    head, rules = text.split("[Rules]\n")
    shuffled = "\n".join(reversed(rules.strip().splitlines()))
    back = fis_io.parse_fis_text(head + "[Rules]\n" + shuffled + "\n")
    assert np.array_equal(back.model.consequent, fis.model.consequent)
    # Swap which output MF two rules use: the consequents follow the rules.
    swapped = rules.replace("1 1, 1 (1)", "1 1, X (1)").replace("1 2, 2 (1)", "1 2, 1 (1)").replace("X (1)", "2 (1)")
    back = fis_io.parse_fis_text(head + "[Rules]\n" + swapped)
    assert np.array_equal(back.model.consequent[0], fis.model.consequent[1])
    assert np.array_equal(back.model.consequent[1], fis.model.consequent[0])


@pytest.mark.parametrize(
    "old, new, match",
    [
        ("Type='sugeno'", "Type='mamdani'", "Type must be 'sugeno'"),
        ("NumRules=16", "NumRules=15", "NumRules=15"),
        ("'gbellmf',[", "'trimf',[", "expected 'gbellmf'"),
        ("4 4, 16 (1) : 1\n", "", "every one of the 16"),
        ("4 4, 16 (1) : 1", "4 4, 16 (0.5) : 1", "weight 1"),
        ("[Output1]", "[Output7]", r"\[Output1\]: expected MF1..MF16"),
    ],
)
def test_fis_parser_rejects_what_anfis_cannot_be(fis, old, new, match):
    text = fis_io.to_fis_text(fis)
    assert old in text
    with pytest.raises(ValueError, match=match):
        fis_io.parse_fis_text(text.replace(old, new, 1))


def test_fisfile_validates_fields(fis):
    with pytest.raises(ValueError, match="input_ranges"):
        fis_io.FisFile(model=fis.model, input_ranges=np.array([[1.0, 0.0], [0.0, 1.0]]))
    with pytest.raises(ValueError, match="quotes"):
        fis_io.FisFile(model=fis.model, name="it's")
