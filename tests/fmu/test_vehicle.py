"""Vehicle definitions against the FMU's declared parameters."""

from __future__ import annotations

import pytest

from quadcosim.core.vehicle import VehicleError, load_vehicle, packaged_vehicles, parse_vehicle


def test_os4_equals_the_fmu_defaults(model_description):
    params = {v.name: v for v in model_description.modelVariables if v.causality == "parameter"}
    os4 = load_vehicle("os4")
    assert set(os4) == set(params)  # every parameter, nothing else
    for name, value in os4.items():
        assert value == float(params[name].start), name


def test_os4_units_are_the_fmu_units(model_description):
    import tomllib
    from importlib import resources

    text = (resources.files("quadcosim.scenarios") / "vehicles" / "os4.toml").read_text()
    doc = tomllib.loads(text)
    units = {v.name: v.unit or "" for v in model_description.modelVariables}
    for table, entries in doc.items():
        if table == "vehicle":
            continue
        for name, entry in entries.items():
            assert entry["unit"] == units[name], name
            if table == "parameters":
                assert entry.get("source"), f"{name} has no source"


def test_icra2005_set_loads_and_differs_where_published():
    icra, os4 = load_vehicle("os4_icra2005"), load_vehicle("os4")
    assert (icra["m"], icra["l"], icra["Ixx"], icra["Izz"], icra["Jr"]) == (0.65, 0.23, 7.5e-3, 1.3e-2, 6e-5)
    assert icra["b"] == os4["b"] and icra["d"] == os4["d"]
    assert "os4_icra2005" in packaged_vehicles()


def test_path_reference(tmp_path):
    f = tmp_path / "v.toml"
    f.write_text('[parameters]\nm = { value = 0.7, unit = "kg" }\nl = 0.25\n')
    assert load_vehicle(f) == {"m": 0.7, "l": 0.25}
    assert load_vehicle(str(f)) == {"m": 0.7, "l": 0.25}


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ('[parameters]\nmass = 1.0\n', "parameters.mass is not a parameter"),
        ('[parameters]\nm = "heavy"\n', "is not a number"),
        ('[parameters]\nm = true\n', "is not a number"),
        ('[parameters]\nm = { value = 530, unit = "g" }\n', "convert the value to 'kg'"),
        ('[parameters]\nm = { valu = 0.5 }\n', "unknown key"),
        ('[parameters]\nm = { unit = "kg" }\n', "has no value"),
        ('[parameters]\nm = 0.5\n[initial]\nm = 0.6\n', "given twice"),
        ('[numerics]\nlayout = 0.5\n', "must be an integer"),
        ('[parameters]\nm = nan\n', "not finite"),
        ('m = 0.5\n', "must be a table"),
        ('[parameters\n', "not valid TOML"),
    ],
)
def test_bad_definitions_name_the_entry(text, needle):
    with pytest.raises(VehicleError, match=None) as exc:
        parse_vehicle(text, "test.toml")
    assert needle in str(exc.value)
    assert "test.toml" in str(exc.value)


def test_unknown_vehicle_and_missing_file(tmp_path):
    with pytest.raises(VehicleError, match="unknown vehicle 'os5'.*os4"):
        load_vehicle("os5")
    with pytest.raises(VehicleError, match="does not exist"):
        load_vehicle(tmp_path / "nope.toml")
